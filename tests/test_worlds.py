"""Worlds that can be done and a held-out suite (issue 13, items 2 and 3): every shipped world has its proof
(a shipped controller drives it from every start pose for 10 minutes without a failure, ideal sonar; with
the noisy sonar too, except the sharp variants kept for ideal-sonar tests, issue 22 item 5);
`worlds generate` writes valid, feasible rooms, byte-identical for one seed; `evaluate --worlds` tests a
run over a folder of worlds; bad arguments are one line and exit code 2."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_garl.cli import main
from torch_garl.config import RunConfig, load_config
from torch_garl.learners.train import train
from torch_garl.rules.controllers import NearestWallFollower, nearest_echo
from torch_garl.sim.world import available_worlds, load_world, world_path
from torch_garl.worlds.feasibility import prove_world
from torch_garl.worlds.worldgen import CLEARANCE, FEATURES, _clearance_fault, chamfer, generate_room, generate_suite

ROOT = Path(__file__).resolve().parents[1]


def one_error_line(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    assert "Traceback" not in err
    return err


# ------------------------------------------------------------------------------ the proof's controller


def parallel_wall(distance: float, n: int = 16, mount: float = 0.2305) -> torch.Tensor:
    """Ideal readings [16] of a straight wall on the right, parallel, ``distance`` m from the centre (axes only)."""
    angle = torch.arange(n) * 2 * math.pi / n
    s = torch.sin(angle)  # a wall at y = -distance; a ray at angle a meets it after (distance + mount s) / -s
    r = torch.where(s < -0.2, (distance + mount * s) / (-s), torch.full_like(s, 6.5))
    return r.clamp(0.15, 6.5)


def test_nearest_echo_finds_the_wall_on_the_right():
    direction, rho = nearest_echo(parallel_wall(0.73)[None])
    assert abs(math.degrees(direction.item()) + 90) < 1.0
    assert abs(rho.item() - 0.73) < 1e-4


def test_the_follower_holds_a_parallel_wall_turns_left_at_a_wall_ahead_and_right_where_the_wall_ends():
    f = NearestWallFollower()
    assert abs(f(parallel_wall(0.73)[None]).item()) < 0.05  # in the band, parallel: straight on
    assert f(parallel_wall(0.55)[None]).item() > 0.2  # too close: away from the wall (left)
    assert f(parallel_wall(1.0)[None]).item() < -0.2  # too far: towards it (right)
    ahead = parallel_wall(0.73)
    ahead[[15, 0, 1]] = 0.45  # a wall ahead (a concave corner)
    assert f(ahead[None]).item() == pytest.approx(math.radians(40))  # full left, at the drive limit
    ended = torch.full((16,), 6.5)
    ended[[9, 10]] = torch.tensor([0.62, 0.62])  # only behind-right: the wall turned away (a convex corner)
    assert f(ended[None]).item() < -0.3


# ------------------------------------------------------------------------------ shipped worlds: the proof


@pytest.mark.slow
@pytest.mark.parametrize("world", available_worlds())
def test_every_shipped_world_is_proved_feasible(world):
    """Protocol §1: the nearest-echo follower drives the world from every start pose for 10 simulated
    minutes (2,000 steps) without a failure, ideal sonar (about 30-60 s per world on 2 cores)."""
    proof = prove_world(world, controller="nearest", minutes=10.0, profile="ideal")
    assert proof.steps == 2000
    assert proof.feasible, proof.as_dict()


SHARP = [w for w in available_worlds() if w.endswith("-sharp")]  # kept for ideal-sonar tests


@pytest.mark.slow  # also proved in the slow suite's every-shipped-world test; kept for its named message
def test_the_testing_world_passes_the_noisy_proof():
    """Issue 22 item 5: the world where learned controllers are judged is one the proof's controller drives
    with the sonar it is tested with (noisy, sonar seed 0, 10 minutes per start pose; a few seconds)."""
    proof = prove_world("testing", controller="nearest", minutes=10.0, profile="noisy", seed=0)
    assert proof.steps == 2000 and len(proof.poses) == 4
    assert proof.feasible, proof.as_dict()


@pytest.mark.slow
@pytest.mark.parametrize("world", available_worlds())
def test_every_shipped_world_passes_the_proof_with_its_sonar(world):
    """Every shipped world passes the noisy proof (sonar seed 0); a sharp variant the ideal one (~5 s each)."""
    profile = "ideal" if world in SHARP else "noisy"
    proof = prove_world(world, controller="nearest", minutes=10.0, profile=profile, seed=0)
    assert proof.steps == 2000
    assert proof.feasible, proof.as_dict()


def test_the_testing_world_is_the_sharp_one_chamfered():
    """``testing`` is ``testing-sharp`` with worldgen.chamfer's rule: 0.21 m cuts (the generator's
    ``--chamfer 0.21``), 0.3 m at the wedge's two convex corners (the training world's cut); the same
    start poses, the wedge's tip and the round pillar untouched."""
    assert "testing-sharp" in SHARP
    sharp, cut = load_world("testing-sharp"), load_world("testing")
    np.testing.assert_array_equal(sharp.start_poses, cut.start_poses)
    assert [w.name for w in sharp.walls] == [w.name for w in cut.walls]
    for a, b in zip(sharp.walls, cut.walls):
        sign = +1 if a.solid else -1
        small, large = chamfer(a.points, 0.21, sign), chamfer(a.points, 0.3, sign)
        assert b.points.shape == small.shape == large.shape
        as_small = np.isclose(b.points, small, atol=1e-3).all(axis=1)
        as_large = np.isclose(b.points, large, atol=1e-3).all(axis=1)
        assert (as_small | as_large).all(), a.name
        wedge = b.points[~as_small]
        assert len(wedge) == (4 if a.name == "outer boundary" else 0) and (wedge[:, 1] >= 7.0).all() and (abs(wedge[:, 0] - 5.0) < 1.5).all()
    outer, round_pillar = cut.walls[0].points, cut.walls[2].points
    assert len(outer) == len(sharp.walls[0].points) + 4 and [5.0, 9.0] in outer.tolist()  # 6 corners cut, tip kept
    np.testing.assert_array_equal(round_pillar, sharp.walls[2].points)  # 45-degree turns stay


def test_the_proof_counts_failures_per_start_pose():
    """A proof that must fail (the straight-ahead drive of the fuzzy rules cannot be forced, so: the data
    follower's known failures in the testing world, at its wedge, short) names the pose, the step and the place."""
    proof = prove_world("testing", controller="wall", minutes=1.0, profile="ideal")
    assert proof.steps == 200 and len(proof.poses) == len(load_world("testing").start_poses)
    failing = [p for p in proof.poses if p["failures"]]
    assert failing and not proof.feasible
    for p in failing:
        assert p["verdict"] == "fails" and 1 <= p["first_failure_step"] <= 200 and len(p["first_failure_at"]) == 2
    assert proof.failures == sum(p["failures"] for p in proof.poses)


def test_worlds_check_prints_every_start_pose_and_its_verdict(capsys):
    assert main(["worlds", "check", "corridor", "--minutes", "0.5"]) == 0
    out = capsys.readouterr().out
    assert out.count("  start pose ") == len(load_world("corridor").start_poses)
    assert "0 failures in 100 steps: ok" in out and "corridor: feasible" in out
    assert main(["worlds", "check", "testing", "--controller", "wall", "--minutes", "1"]) == 1
    assert "NOT proved" in capsys.readouterr().out


# ------------------------------------------------------------------------------ generated rooms


def test_a_generated_room_is_valid_and_clear(tmp_path):
    for index in range(len(FEATURES)):
        text, world, info = generate_room(11, index)
        path = tmp_path / f"r{index}.yaml"
        path.write_text(text)
        loaded = load_world(path)  # the project's own loader and validator
        assert loaded.name == world.name == f"gen-11-{index:03d}"
        assert 1 <= len(loaded.start_poses) <= 4
        assert _clearance_fault(loaded) is None
        assert FEATURES[index] in " ".join(info["features"]) or FEATURES[index] == "arc" and "curved" in " ".join(
            info["features"])


def test_the_clearance_rule_refuses_a_narrow_passage(tmp_world):
    narrow = tmp_world(f"""name: narrow
walls:
  - closed: true
    points: [[0, 0], [8, 0], [8, 6], [0, 6]]
  - closed: true
    solid: true
    points: [[3, {CLEARANCE - 0.2}], [5, {CLEARANCE - 0.2}], [5, 3], [3, 3]]
start_poses:
  - [1.0, 0.73, 0.0]
""")
    assert "apart" in _clearance_fault(load_world(narrow))


def test_one_seed_gives_byte_identical_rooms_and_another_seed_other_rooms(tmp_path):
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        assert main(["worlds", "generate", "--seed", str(seed), "--out", str(tmp_path / name), "--count", "2",
                     "--proof-minutes", "0.1"]) == 0
    files = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert files == ["room-000.yaml", "room-001.yaml", "suite.json"]
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    assert (tmp_path / "a" / "room-000.yaml").read_bytes() != (tmp_path / "c" / "room-000.yaml").read_bytes()
    suite = json.loads((tmp_path / "a" / "suite.json").read_text())
    assert suite["seed"] == 5 and [r["file"] for r in suite["rooms"]] == ["room-000.yaml", "room-001.yaml"]
    assert all(r["proof"]["failures"] == 0 for r in suite["rooms"])
    text = (tmp_path / "a" / "room-000.yaml").read_text()
    rows = [line.split("#")[0].strip()[3:-1].split(", ") for line in text.splitlines() if line.strip().startswith("- [")]
    assert rows and all(len(v.split(".")[1]) == 3 for row in rows for v in row[:2])  # x, y in mm
    assert all(len(row[2].split(".")[1]) == 1 for row in rows if len(row) == 3)  # headings to 0.1 deg


def test_chamfer_cuts_only_the_corners_that_jut_towards_the_robot():
    # a room (counter-clockwise) with a notch standing into it from the bottom wall: the notch's two top
    # corners jut towards the robot, its two feet and the room's four corners do not
    room = np.array([[0, 0], [3, 0], [3, 1], [5, 1], [5, 0], [8, 0], [8, 6], [0, 6]], dtype=float)
    cut = chamfer(room, 0.2, -1)
    assert len(cut) == len(room) + 2
    assert np.allclose(cut[:2], room[:2]) and np.allclose(cut[-4:], room[-4:])  # untouched corners
    assert np.allclose(cut[2:6], [[3, 0.8], [3.2, 1], [4.8, 1], [5, 0.8]])  # each jutting corner: 0.2 m along each wall
    pillar = np.array([[4, 3], [4.5, 3], [4.5, 3.5], [4, 3.5]])  # counter-clockwise: every corner juts out
    assert len(chamfer(pillar, 0.2, +1)) == 8
    assert np.allclose(chamfer(pillar, 0.5, +1)[1:3], [[4.225, 3], [4.275, 3]])  # at most 0.45 of a wall
    octagon = np.stack([[math.cos(a), math.sin(a)] for a in np.arange(8) * math.pi / 4])
    assert len(chamfer(octagon, 0.2, +1)) == 8  # 45-degree turns stay


def test_chamfered_rooms_proved_with_noisy_sonar(tmp_path):
    out = tmp_path / "noisy"
    assert main(["worlds", "generate", "--seed", "1001", "--out", str(out), "--count", "1", "--chamfer", "0.21",
                 "--proof-profile", "noisy", "--proof-minutes", "2"]) == 0
    suite = json.loads((out / "suite.json").read_text())
    assert suite["proof_profile"] == "noisy" and suite["chamfer_m"] == 0.21
    assert suite["rooms"][0]["proof"]["profile"] == "noisy"
    assert prove_world(out / "room-000.yaml", minutes=2.0, profile="noisy").feasible  # proved again, from the file
    text = (out / "room-000.yaml").read_text()
    assert "--chamfer 0.21" in text
    sharp, _, info = generate_room(1001, 0)  # the same draws without the cut corners differ
    assert sharp != text and "proof_profile" not in json.dumps(info)


def test_generate_renders_on_request(tmp_path):
    assert main(["worlds", "generate", "--seed", "1", "--out", str(tmp_path), "--count", "1", "--proof-minutes",
                 "0.05", "--render"]) == 0
    assert (tmp_path / "room-000.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_a_generated_room_is_proved_feasible_for_10_minutes(tmp_path):
    rooms = generate_suite(2, tmp_path, count=1, minutes=10.0)
    assert rooms[0]["proof"]["failures"] == 0 and rooms[0]["proof"]["steps_per_start_pose"] == 2000
    assert prove_world(tmp_path / "room-000.yaml", minutes=10.0).feasible  # proved again, from the file


@pytest.mark.parametrize("args, needles", [
    (["--seed", "-1"], ("--seed", "0 .. 2**32 - 1")),
    (["--seed", "1", "--count", "0"], ("--count", "found 0")),
    (["--seed", "1", "--proof-minutes", "0"], ("--proof-minutes", "> 0")),
    (["--seed", "1", "--proof-minutes", "nan"], ("--proof-minutes", "> 0")),
    (["--seed", "1", "--chamfer", "-0.1"], ("--chamfer", "[0, 0.5]")),
    (["--seed", "1", "--chamfer", "2"], ("--chamfer", "found 2.0")),
])
def test_bad_generate_arguments_are_one_line(tmp_path, capsys, args, needles):
    out = tmp_path / "suite"
    assert main(["worlds", "generate", "--out", str(out), *args]) == 2
    one_error_line(capsys, *needles)
    assert not out.exists()


def test_generate_refuses_a_folder_that_holds_files(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    assert main(["worlds", "generate", "--seed", "1", "--out", str(tmp_path), "--count", "1"]) == 2
    one_error_line(capsys, "not empty", "--overwrite")
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_bad_check_arguments_are_one_line(tmp_path, capsys):
    assert main(["worlds", "check", "atlantis"]) == 2
    one_error_line(capsys, "atlantis")
    assert main(["worlds", "check", "corridor", "--minutes", "-1"]) == 2
    one_error_line(capsys, "--minutes")


# ------------------------------------------------------------------------------ evaluate --worlds


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "ttd"
    train(load_config(RunConfig, "ttd", ["convergence.max_steps=300", "test.minutes=0.2"]), out)
    return out


def test_evaluate_over_a_folder_of_worlds_writes_one_table_and_one_figure(tmp_path, finished_run, capsys):
    worlds = tmp_path / "two"
    worlds.mkdir()
    shutil.copy(world_path("corridor"), worlds / "a-corridor.yaml")
    text, _, _ = generate_room(3, 0)
    (worlds / "b-room.yaml").write_text(text)
    assert main(["evaluate", "--run", str(finished_run), "--worlds", str(worlds), "--minutes", "0.1"]) == 0
    out = capsys.readouterr().out
    table = (finished_run / "eval_worlds_two.md").read_text()
    assert "| corridor |" in table and "| gen-3-000 |" in table and "| **all worlds** |" in table
    assert "failures per 10 min" in table and "wall followed in band" in table and table in out + "\n"
    assert (finished_run / "eval_worlds_two.png").read_bytes()[:4] == b"\x89PNG"
    report = json.loads((finished_run / "eval_worlds_two.json").read_text())
    rows = report["per_world"]
    assert [r["world"] for r in rows] == ["corridor", "gen-3-000"]
    poses = sum(r["start_poses"] for r in rows)
    assert report["overall"]["start_poses"] == poses
    assert report["overall"]["failures_per_10min"] == pytest.approx(
        sum(r["failures_per_10min"] * r["start_poses"] for r in rows) / poses)
    assert all("distinct_failure_sites" in r and "longest_clean_run_steps" in r for r in rows)


def test_bad_worlds_folders_are_one_line(tmp_path, finished_run, capsys):
    assert main(["evaluate", "--run", str(finished_run), "--worlds", str(tmp_path / "none")]) == 2
    one_error_line(capsys, "--worlds", "not a folder")
    (tmp_path / "empty").mkdir()
    assert main(["evaluate", "--run", str(finished_run), "--worlds", str(tmp_path / "empty")]) == 2
    one_error_line(capsys, "no world files")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x.yaml").write_text("name: x\nwalls: []\n")
    assert main(["evaluate", "--run", str(finished_run), "--worlds", str(bad)]) == 2
    one_error_line(capsys, "x.yaml", "no walls")
    assert main(["evaluate", "--worlds", str(bad)]) == 2
    one_error_line(capsys, "--worlds DIR needs --run")
    assert not list(finished_run.glob("eval_worlds_bad*"))
