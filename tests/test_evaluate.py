"""The test of a final policy (protocol §7, issue 13): every robot starts at its world's start pose, the
per-pose rows belong to those poses, and the diagnostics that tell a trap from a bad controller."""

import json
import math

import numpy as np
import pytest
import torch

from torch_garl.cli import main
from torch_garl.config import RunConfig, load_config
from torch_garl.experiments.compare import _current_test
from torch_garl.files.runs import RunDir
from torch_garl.learners.tabular import read_visits
from torch_garl.learners.train import train
from torch_garl.perception.build import make_env
from torch_garl.perception.som import load_som
from torch_garl.reports.evaluate import TEST_VERSION, evaluate_run, test_policy
from torch_garl.reports.scoring import failure_sites, laps, longest_clean_run, room_centre, unvisited_share, wall_followed
from torch_garl.rules.policy import ActionTablePolicy
from torch_garl.sim.world import load_world

test_policy.__test__ = False  # a library function named test_*, not a pytest test


def random_table(seed=0):
    """A fixed greedy table over the default SOM's states: a policy that fails, differently per pose."""
    n_states = load_som("default").n_states
    return torch.randint(9, (n_states,), generator=torch.Generator().manual_seed(seed))


def batched_env(world, profile="ideal", seed=3):
    k = len(load_world(world).start_poses)
    return make_env(world, batch_size=(k,), profile=profile, seed=seed)


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize("world", ["testing", "training"])
def test_every_robot_starts_at_its_worlds_start_pose(world):
    """The first pose of robot k is start pose k (x, y, heading): not a second, random reset."""
    env = batched_env(world, profile="noisy")
    metrics, traj = test_policy(env, ActionTablePolicy(random_table()), minutes=0.05)
    starts = load_world(world).start_poses  # [K, 3], heading in radians
    first = traj["pose"][:, 0]  # [K, 3]
    assert first.shape == starts.shape
    np.testing.assert_allclose(first[:, :2], starts[:, :2], atol=1e-4)
    np.testing.assert_allclose(wrap(first[:, 2] - starts[:, 2]), 0.0, atol=1e-4)
    for k, row in enumerate(metrics["per_start_pose"]):
        np.testing.assert_allclose(row["start_pose"][:2], starts[k, :2], atol=1e-3)
        np.testing.assert_allclose(row["first_pose"][:2], starts[k, :2], atol=1e-3)


def test_per_start_pose_rows_are_the_runs_from_those_poses():
    """Row k of ``per_start_pose`` equals one robot run alone from start pose k (ideal sonar: no noise,
    so the batched robot and the lone one drive the same path), and the poses differ in outcome."""
    table = random_table(1)
    minutes = 0.5
    steps = int(round(minutes * 60 / 0.3))
    metrics, _ = test_policy(batched_env("testing"), ActionTablePolicy(table), minutes=minutes)
    single = make_env("testing", profile="ideal", seed=11)
    alone = []
    for pose in load_world("testing").start_poses:
        td = single.reset(pose=torch.as_tensor(pose, dtype=torch.float32))
        with torch.no_grad():
            tr = single.rollout(steps, ActionTablePolicy(table), auto_reset=False, tensordict=td,
                                break_when_any_done=False)
        alone.append((int(tr.get(("next", "failure")).sum()), float((tr.get(("next", "reward")) == 0).float().mean())))
    rows = [(round(r["failures_per_10min"] * minutes / 10), r["fraction_r0"]) for r in metrics["per_start_pose"]]
    assert [f for f, _ in rows] == [f for f, _ in alone]
    np.testing.assert_allclose([x for _, x in rows], [x for _, x in alone])
    assert len(set(rows)) > 1  # the poses differ, so a permutation of the rows would show


# ----------------------------------------------------------------------------- diagnostics, by hand


def test_failure_sites_cluster_greedily_within_one_metre():
    xy = [(0, 0), (0.5, 0), (3, 0), (0.9, 0.1), (3.5, 0.5), (1.5, 0)]
    centres, counts = failure_sites(xy)
    # (1.5, 0) is 1.5 m from the first site's centre (0, 0): a new site, though 0.6 m from (0.9, 0.1)
    np.testing.assert_allclose(centres, [(0, 0), (3, 0), (1.5, 0)])
    assert counts.tolist() == [3, 2, 1]
    assert len(failure_sites([(0, 0), (1.01, 0)])[0]) == 2
    assert len(failure_sites(np.zeros((0, 2)))[0]) == 0


def test_longest_clean_run():
    f = np.array([[0, 0, 1, 0, 0, 0, 1, 0], [0] * 8, [1] * 8, [1, 0, 0, 0, 0, 0, 0, 0]], dtype=bool)
    assert longest_clean_run(f).tolist() == [3, 8, 0, 7]


LINE_WORLD = """
name: line
walls:
  - closed: true
    points: [[0, 0], [10, 0], [10, 5], [0, 5]]
start_poses:
  - [1, 0.73, 0]
"""


def test_wall_followed_counts_the_wall_on_the_right_within_reach_of_in_band_steps(tmp_world):
    world = load_world(str(tmp_world(LINE_WORLD)))
    x = np.arange(2.0, 4.0 + 1e-9, 0.05)
    along = np.stack([x, np.full_like(x, 0.73), np.zeros_like(x)], 1)  # heading +x: the wall is on the right
    band = np.ones(len(x), dtype=bool)
    reach = 0.90 + 0.2305
    share, samples, followed = wall_followed(world, along, band, reach)
    # in band from x = 2 to 4, the 45-degree cone reaches 0.73 m beyond each end: x in [1.27, 4.73]
    # of the bottom wall; the room's other walls (30 m in all) are out of reach
    assert share == pytest.approx((4.73 - 1.27) / 30, abs=0.01)
    assert followed[samples[:, 0] < 1.2].sum() == 0 and followed[samples[:, 0] > 4.8].sum() == 0
    backwards = along.copy()
    backwards[:, 2] = math.pi  # the wall on its left
    assert wall_followed(world, backwards, band, reach)[0] == 0.0
    assert wall_followed(world, along, ~band, reach)[0] == 0.0  # no in-band step
    far = along.copy()
    far[:, 1] = 1.5  # beyond the band's reach
    assert wall_followed(world, far, band, reach)[0] == 0.0


def test_wall_followed_takes_only_the_pieces_near_each_stretch_and_finds_what_every_piece_would(tmp_world):
    """``wall_followed`` compares each stretch of in-band poses with the wall pieces near it only; every
    piece it marks, and only those, is one that some pose has within reach and on its right, the test
    over every piece and every pose at once (poses along the testing world's walls, in wall order as a
    path goes, up to 1.5 m off them on either side, headings at random), and a short stretch whose
    followed wall lies beyond its box by more than half the reach."""
    def every_piece(world, poses, band, reach):
        samples = wall_followed(world, poses[:0], band[:0], reach)[1]
        c = poses[band]
        d = samples[None, :, :] - c[:, None, :2]
        dist = np.linalg.norm(d, axis=-1)
        right = np.stack([np.sin(c[:, 2]), -np.cos(c[:, 2])], axis=1)
        cos = (d * right[:, None, :]).sum(-1) / np.maximum(dist, 1e-12)
        return ((dist <= reach) & (cos >= math.cos(math.radians(45)))).any(0)

    reach = 0.90 + 0.2305
    line = load_world(str(tmp_world(LINE_WORLD)))
    y = np.linspace(1.5, 3.5, 40)
    for stretch in (np.column_stack([np.linspace(8.95, 9.1, 40), y, np.full(40, math.pi / 2)]),  # the wall x = 10 on its right
                    np.column_stack([np.linspace(0.9, 1.05, 40), y, np.full(40, -math.pi / 2)])):  # x = 0
        followed = wall_followed(line, stretch, np.ones(40, dtype=bool), reach)[2]
        assert followed.any() and np.array_equal(followed, every_piece(line, stretch, np.ones(40, dtype=bool), reach))
    world = load_world("testing")
    rng = np.random.default_rng(5)
    points = []
    for x1, y1, x2, y2 in world.segments:
        n = max(1, int(math.hypot(x2 - x1, y2 - y1) / 0.15))
        t = rng.random(n)
        normal = np.array([y1 - y2, x2 - x1]) / max(math.hypot(x2 - x1, y2 - y1), 1e-12)
        off = rng.uniform(-1.5, 1.5, n)
        points.append(np.column_stack([x1 + t * (x2 - x1) + off * normal[0], y1 + t * (y2 - y1) + off * normal[1]]))
    xy = np.concatenate(points)
    poses = np.column_stack([xy, rng.uniform(-4, 4, len(xy))])
    band = rng.random(len(xy)) < 0.3
    followed = wall_followed(world, poses, band, reach)[2]
    assert 0 < followed.sum() < len(followed) and np.array_equal(followed, every_piece(world, poses, band, reach))


def test_laps_count_turns_round_the_centre_and_restarts_undo_progress():
    t = np.linspace(0, 4 * math.pi, 801)
    path = np.stack([np.cos(t), np.sin(t), t], 1)[None]  # two turns counter-clockwise
    pose, next_pose = path[:, :-1], path[:, 1:]
    assert laps(pose, next_pose, np.zeros(2))[0] == pytest.approx(2.0)
    assert laps(next_pose[:, ::-1], pose[:, ::-1], np.zeros(2))[0] == pytest.approx(-2.0)
    # failing at one place again and again: 20 steps forward, then back to the restart pose, 30 times
    seg = path[0, :21]
    trap_pose = np.concatenate([seg[:-1]] * 30)[None]
    trap_next = np.concatenate([seg[1:]] * 30)[None]
    # net: the last stretch alone (0.05 of a turn), not the 30 x 0.05 = 1.5 turns the steps alone add up to
    assert laps(trap_pose, trap_next, np.zeros(2))[0] == pytest.approx(0.05)
    assert abs(laps(pose, next_pose, np.array([5.0, 5.0]))[0]) < 1e-9  # a point outside the loop


def test_room_centre_is_free_space_inside_the_room():
    for name in ("training", "testing", "corridor"):
        world = load_world(name)
        c = room_centre(world)
        assert not world.inside_solid(c[None])[0]
        xmin, ymin, xmax, ymax = world.bounds
        assert xmin < c[0] < xmax and ymin < c[1] < ymax
    corridor = room_centre(load_world("corridor"))
    assert not (2.0 <= corridor[0] <= 6.0 and 2.0 <= corridor[1] <= 3.0)  # not in the central block


def test_unvisited_share():
    share, met, unseen = unvisited_share(np.array([[0, 1, 1, 2]]), np.array([5, 0, 3]))
    assert (share, met, unseen) == (0.5, 3, 1)


# ----------------------------------------------------------------------------- a run end to end


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "run"
    cfg = load_config(RunConfig, "ga_rl", ["convergence.max_steps=400", "logging.checkpoint_every=100000",
                                          "test.minutes=0.1"])  # the standard test of this run: 0.1 min
    summary = train(cfg, out)
    return out, summary


def test_visit_record_counts_every_learning_step(small_run):
    out, summary = small_run
    record = read_visits(out)
    assert record is not None and record["counted_from"] == 0
    assert int(record["visits"].sum()) == summary["steps"] == record["steps"]
    assert 0 < int((record["visits"] > 0).sum()) < len(record["visits"])


def test_evaluate_run_reports_profile_training_and_diagnostics(small_run):
    out, _ = small_run
    metrics, path = evaluate_run(out, minutes=0.1, profile="ideal")
    saved = json.loads(path.read_text())
    assert saved["test_version"] == TEST_VERSION and saved["profile"] == "ideal"
    assert saved["training"]["converged"] is False and saved["training"]["steps"] == 400
    assert saved["training_world"]["world"] == "training"
    for key in ("distinct_failure_sites", "longest_clean_run_steps", "wall_followed", "laps_per_start",
                "unvisited_state_share"):
        assert key in saved
    for key in ("distinct_failure_sites", "longest_clean_run_steps", "wall_followed", "laps", "unvisited_state_share"):
        assert key in saved["per_start_pose"][0]
    assert 0 <= saved["unvisited_state_share"] <= 1 and saved["test_states"] >= saved["unvisited_test_states"]
    sites = saved["failure_sites"]
    assert sum(s["failures"] for s in sites) == round(saved["failures_per_10min"] * 0.1 / 10 * saved["start_poses"])
    # another profile than the run's own (noisy) is written beside the standard test, not over it,
    # and is not the standard test that experiments reuse; neither is a result of the old test
    assert path.name == "eval_testing_ideal.json" and path.with_suffix(".npz").exists()
    assert not _current_test(RunDir(out), RunDir(out).read_config())
    ideal_text = path.read_text()
    metrics, path = evaluate_run(out, minutes=0.1)
    assert path.name == "eval_testing.json" and (out / "eval_testing_ideal.json").read_text() == ideal_text
    assert metrics["profile"] == "noisy" and _current_test(RunDir(out), RunDir(out).read_config())
    assert evaluate_run(out, minutes=0.1, profile="noisy")[1].name == "eval_testing.json"  # its own profile: the standard
    old = dict(metrics)
    del old["test_version"]
    path.write_text(json.dumps(old))
    assert not _current_test(RunDir(out), RunDir(out).read_config())


def test_cli_evaluate_prints_training_beside_testing(small_run, capsys):
    out, _ = small_run
    assert main(["evaluate", "--run", str(out), "--minutes", "0.1", "--profile", "ideal"]) == 0
    text = capsys.readouterr().out
    assert "sonar profile           ideal" in text
    header = next(line for line in text.splitlines() if "training: training" in line)
    assert "test: testing" in header
    for label in ("converged / learning time", "distinct failure sites", "longest run without a failure",
                  "wall followed in band", "laps per start pose", "test steps in unvisited states"):
        assert label in text
    assert "did not converge in training" in text


def test_a_checkpoint_without_visit_counts_resumes_counting_from_its_step():
    from torch_garl.errors import CheckpointError
    from torch_garl.learners import TTDLearner

    cfg = load_config(RunConfig, "ttd", ["convergence.max_steps=200"])
    first = TTDLearner(cfg)
    first.run()
    state = first.state_dict()
    assert int(state["visits"].sum()) == 200
    bad = dict(state, visits=-torch.ones_like(state["visits"]))
    with pytest.raises(CheckpointError, match="'visits' holds negative counts"):
        TTDLearner(cfg).load_state_dict(bad)
    old = {k: v for k, v in state.items() if k not in ("visits", "visits_from")}  # written before visits were kept
    later = TTDLearner(load_config(RunConfig, "ttd", ["convergence.max_steps=300"]))
    later.load_state_dict(old)
    assert later.visits_from == 200 and int(later.visits.sum()) == 0
    later.run()
    assert int(later.visits.sum()) == 100


def test_verdict_tells_a_trap_from_failures_everywhere():
    from torch_garl.reports.evaluate import verdict

    site = lambda x, n: {"x": x, "y": 0.0, "failures": n}  # noqa: E731
    base = {"world": "testing", "training": {"converged": True, "final_greedy_run_steps": 2000}}
    one = dict(base, failures_per_10min=50.0, failure_sites=[site(1, 90), site(5, 10)],
               per_start_pose=[{"failure_sites": [site(1, 90)]}, {"failure_sites": [site(5, 10)]}])
    assert "converged in training (2000 greedy steps without a failure), yet fails in testing" in verdict(one)
    assert "a trap" in verdict(one)
    each = dict(base, failures_per_10min=50.0, failure_sites=[site(1, 50), site(5, 50)],
                per_start_pose=[{"failure_sites": [site(1, 50)]}, {"failure_sites": [site(5, 50)]}])
    assert "each failing robot caught at one place (2 places in all)" in verdict(each)
    spread = dict(base, failures_per_10min=50.0, failure_sites=[site(x, 10) for x in range(0, 20, 2)],
                  per_start_pose=[{"failure_sites": [site(x, 10) for x in range(0, 20, 2)]}])
    assert "at 10 distinct places: the controller does not do the task there" in verdict(spread)
    clean = dict(base, failures_per_10min=0.0, failure_sites=[], per_start_pose=[])
    assert verdict(clean).endswith("no failure in testing")
