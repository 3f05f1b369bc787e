"""World sets (issue #13, item 4): several rooms side by side in one world, a room drawn per episode,
SOM data from several rooms, convergence in every room, and multi-world runs that resume exactly."""

import collections

import numpy as np
import pytest
import torch

from torch_garl import ConfigError, WorldError
from torch_garl.config import RunConfig, apply_overrides, load_config
from torch_garl.learners import GARLLearner, TTDLearner
from torch_garl.learners.train import resume, train
from torch_garl.perception.build import make_env
from torch_garl.perception.datasets import collect_sonar
from torch_garl.sim.world import WORLD_GAP, load_world, world_label, world_path

SET = ["training", "corridor", "testing"]


def test_a_world_set_stands_its_rooms_apart_beyond_the_sonars_reach():
    parts = [load_world(w) for w in SET]
    world = load_world(SET)
    assert world.parts == tuple(p.name for p in parts) and world.n_parts == 3
    assert len(world.start_poses) == sum(len(p.start_poses) for p in parts)
    # each room keeps its shape and start poses, shifted along x only
    x_end = None
    for i, p in enumerate(parts):
        mine = world.start_parts == i
        shift = world.start_poses[mine] - p.start_poses
        assert np.allclose(shift[:, 1:], 0) and np.allclose(shift[:, 0], shift[0, 0])
        x0 = p.bounds[0] + shift[0, 0]
        if x_end is not None:
            assert x0 - x_end == pytest.approx(WORLD_GAP)
        x_end = p.bounds[2] + shift[0, 0]
        assert (world.part_of(world.start_poses[mine][:, :2]) == i).all()
    assert WORLD_GAP > RunConfig().env.sonar_max_range
    assert world_label(SET) == "training+corridor+testing" and world_label("envs/testing.yaml") == "testing"


def test_a_robot_in_a_world_set_senses_only_its_own_room():
    alone = make_env("corridor", profile="ideal", som=None)
    both = make_env(SET, profile="ideal", som=None)
    shift = both.world.start_poses[both.world.start_parts == 1][0] - alone.world.start_poses[0]
    for pose in alone.world.start_poses:
        a = alone.reset(pose=torch.tensor(pose))["sonar"]
        b = both.reset(pose=torch.tensor(pose + shift))["sonar"]
        assert torch.allclose(a, b)


def test_a_reset_draws_a_room_then_a_start_pose_and_failures_restart_in_the_same_room():
    env = make_env(SET, batch_size=(6,), som=None, seed=5)
    rooms = collections.Counter()
    for _ in range(200):
        env.reset()
        rooms.update(env.room().tolist())
    assert set(rooms) == {0, 1, 2}
    assert min(rooms.values()) > 0.25 * 1200  # uniform over rooms (testing has 4 start poses, training 6)
    td = env.reset()
    first = env.room().copy()
    out = env.rollout(300, break_when_any_done=False, auto_reset=False, tensordict=td)
    assert int(out.get(("next", "failure")).sum()) > 0  # random actions fail, and restart where they failed
    assert (env.room() == first).all()
    # the same seed draws the same rooms
    a, b = make_env(SET, batch_size=(6,), som=None, seed=9), make_env(SET, batch_size=(6,), som=None, seed=9)
    for _ in range(5):
        assert torch.equal(a.reset()["pose"], b.reset()["pose"])


def test_world_sets_from_a_list_a_folder_and_the_faults_they_report(tmp_path):
    for name in ("corridor", "testing"):
        (tmp_path / f"{name}.yaml").write_text(world_path(name).read_text())
    (tmp_path / ".hidden.yaml").write_text("not: a world\n")  # hidden files are not rooms
    folder = load_world(tmp_path)
    assert folder.parts == ("corridor", "testing") and folder.name == tmp_path.name
    assert load_world(["testing"]) is load_world("testing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(WorldError, match="no world files"):
        load_world(tmp_path / "empty")
    with pytest.raises(ConfigError, match=r"env\.world: expected a world or a list of worlds, found \[\]"):
        apply_overrides(RunConfig(), ["env.world=[]"])
    cfg = apply_overrides(RunConfig(), ["env.world=[training, corridor]"])
    assert cfg.env.world == ["training", "corridor"]
    with pytest.raises(ConfigError, match="env.sonar_max_range.*reaches across"):
        make_env(SET, som=None, sonar_max_range=12.0)
    with pytest.raises(ConfigError, match=r"convergence.every_world needs env.room_steps \(or env.max_episode_steps\) > 0"):
        TTDLearner(apply_overrides(cfg, ["convergence.every_world=100"]))
    with pytest.raises(ConfigError, match="convergence.every_world"):
        apply_overrides(RunConfig(), ["convergence.every_world=-1"])


def test_sonar_data_from_a_world_set_come_from_every_room():
    sonar, pose = collect_sonar(SET, 900, robots=9, seed=2)
    rooms = load_world(SET).part_of(pose[:, :2])
    assert sonar.shape == (900, 16) and set(rooms.tolist()) == {0, 1, 2}


@pytest.mark.parametrize("name", ["ttd", "ga_rl"])
def test_convergence_in_every_world_needs_clean_steps_in_each_room(name):
    cfg = load_config(RunConfig, name, ["env.world=[training, corridor]", "env.room_steps=100",
                                        "convergence.window=30", "convergence.every_world=20"])
    learner = (TTDLearner if name == "ttd" else GARLLearner)(cfg)
    base = learner.env.base_env

    def clean_steps(room: int, n: int) -> None:  # n steps of the greedy run without a failure in ``room``
        for _ in range(n):
            base._step_room[0] = room
            if name == "ttd":
                learner.in_trial = True
                learner.trial_step(False, "ttd")
            else:
                learner.greedy_steps += 1
                learner.clean_step()
                learner.converged = learner.greedy_steps >= cfg.convergence.window and learner.clean_everywhere()

    clean_steps(0, 40)  # the window, all in room 0: not yet
    assert not learner.converged and learner.clean_room_steps.tolist() == [40, 0]
    clean_steps(1, 19)
    assert not learner.converged
    clean_steps(1, 1)  # 20 clean steps in room 1 too
    assert learner.converged
    if name == "ttd":  # the trial that converged has ended; its room counts start again
        assert not learner.in_trial and learner.clean_room_steps.tolist() == [0, 0]
    # without every_world the window alone converges, as in the paper's protocol
    plain = (TTDLearner if name == "ttd" else GARLLearner)(apply_overrides(cfg, ["convergence.every_world=0"]))
    assert plain.clean_everywhere()


def test_a_failure_ends_the_clean_run_in_every_room():
    cfg = load_config(RunConfig, "ttd", ["env.world=[training, corridor]", "env.room_steps=100",
                                         "convergence.window=30", "convergence.every_world=20"])
    learner = TTDLearner(cfg)
    learner.in_trial = True
    learner.env.base_env._step_room[0] = 1
    for _ in range(25):
        learner.trial_step(False, "ttd")
    assert learner.clean_room_steps.tolist() == [0, 25]
    learner.trial_step(True, "ttd")
    assert not learner.converged and learner.clean_room_steps.tolist() == [0, 0]


@pytest.mark.slow
@pytest.mark.parametrize("name, steps, stop_at", [("ttd", 1500, 700), ("ga_rl", 5000, 3000)])
def test_a_multi_world_run_visits_every_room_and_resumes_exactly(tmp_path, name, steps, stop_at, stopped_run,
                                                                same_run):
    cfg = load_config(RunConfig, name, [f"convergence.max_steps={steps}", "logging.log_every=200",
                                        "logging.checkpoint_every=100000", "env.world=[training, corridor]",
                                        "env.room_steps=150", "convergence.every_world=500"])
    full = train(cfg, tmp_path / "full")
    rooms = set()
    part = stopped_run(TTDLearner if name == "ttd" else GARLLearner, cfg, tmp_path / "cut", stop_at,
                       watch=lambda learner: rooms.update(learner.env.base_env.room().tolist()))
    assert part["stopped"] and rooms == {0, 1}  # 150 steps a room: the robot has been in both
    rest = resume(tmp_path / "cut")
    same_run(rest, full, tmp_path / "cut", tmp_path / "full")


def test_room_time_is_added_through_the_env_and_its_counter_is_read_only():
    env = make_env(SET, batch_size=(2,), som=None, seed=5)
    env.reset()
    with pytest.raises(ValueError):  # the env's own array is not handed out for writing
        env.room_steps[0] = 5
    with pytest.raises(ValueError):
        env.step_room[0] = 1
    env.add_room_time(7, index=1)
    env.add_room_time(3)
    assert env.room_steps.tolist() == [3, 10]
    with pytest.raises(ValueError, match="add_room_time: expected a whole number of steps >= 0"):
        env.add_room_time(-1)
