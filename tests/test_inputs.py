"""Inputs that used to crash or be taken silently (issue 15): each bad input is one line on stderr
naming the input and the fault, exit code 2, and nothing written; the library raises the project's
own errors. The property tests at the end feed random worlds and random poses to the world loader and
to ``reset``: a clean ``TorchGarlError`` or a valid world / pose, never another exception."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from torch_garl import cli
from torch_garl.cli import main
from torch_garl.config import RunConfig, load_config
from torch_garl.errors import (CheckpointError, ConfigError, DatasetError, ExportError, PoseError, RunDirError,
                               TorchGarlError, warnings_unless_it_fails)
from torch_garl.files.export import load_policy
from torch_garl.files.runs import RunDir, load_checkpoint
from torch_garl.learners.train import resume, train
from torch_garl.perception.build import make_env
from torch_garl.perception.datasets import RingSpec, load_ring, map_ring
from torch_garl.perception.som import SomConfig, TwoLayerSOM, load_som
from torch_garl.rules.env import Nomad200Env
from torch_garl.rules.policy import ControllerPolicy
from torch_garl.sim.world import ROBOT_RADIUS, available_worlds, load_world, point_segment_distance

ROOT = Path(__file__).resolve().parents[1]
UCI_RING = ROOT / "configs" / "rings" / "scitos-g5-uci.yaml"
_names = itertools.count()


def one_error_line(capsys, *needles: str) -> str:
    """The captured stderr: exactly one line, naming each of ``needles``."""
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    assert "Traceback" not in err and "weights_only" not in err
    return err


def tiny_cfg(**over) -> RunConfig:
    return load_config(RunConfig, "ttd", [f"{k}={v}" for k, v in {"convergence.max_steps": 300, "test.minutes": 0.2,
                                                                  **over}.items()])


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished TTD run of 300 steps (its standard test: 0.2 min per start pose)."""
    out = tmp_path_factory.mktemp("runs") / "ttd"
    train(tiny_cfg(), out)
    return out


def copy_run(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def listing(path: Path) -> dict:
    return {str(p.relative_to(path)): p.stat().st_mtime_ns for p in sorted(path.rglob("*"))}


# ------------------------------------------------------------------------------------ 1. seeds


@pytest.mark.parametrize("seed", ["-1", "4294967296", "1.5"])
def test_a_bad_seed_override_is_one_line_and_makes_no_run_directory(tmp_path, capsys, seed):
    out = tmp_path / "run"
    assert main(["train", "--config", "ttd", "--out", str(out), "--no-progress", f"seed={seed}"]) == 2
    one_error_line(capsys, "seed")
    assert not out.exists()


def test_a_bad_seed_in_a_config_file_names_its_line_and_the_range(tmp_path, capsys):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("learner: ttd\nseed: -1\n")
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 2
    one_error_line(capsys, "bad.yaml:2 (seed)", "0 .. 2**32 - 1", "found -1")
    assert not out.exists()
    with pytest.raises(ConfigError, match="seed"):
        RunConfig(seed=2**32)
    assert RunConfig(seed=2**32 - 1).seed == 2**32 - 1  # the largest seed NumPy takes


@pytest.mark.parametrize("text", ["", "\n\n", "# every default, said nowhere\n", "~\n"])
def test_an_empty_config_file_is_refused_in_one_line_naming_it(tmp_path, capsys, text):
    cfg = tmp_path / "empty.yaml"
    cfg.write_text(text)
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 2
    one_error_line(capsys, "empty.yaml", "empty", "learner: ttd")
    assert not out.exists()
    with pytest.raises(ConfigError, match="empty.yaml: the config file is empty"):
        load_config(RunConfig, cfg)


@pytest.mark.parametrize("command", [["drive", "--out", "d.npz"], ["collect-sonar", "--out", "c.npz"],
                                     ["som", "build-default", "--out", "s.pt"]])
def test_a_bad_seed_option_is_one_line(tmp_path, capsys, command):
    command[-1] = str(tmp_path / command[-1])
    assert main([*command, "--steps", "5", "--seed", "-1"]) == 2
    one_error_line(capsys, "--seed", "0 .. 2**32 - 1")
    assert list(tmp_path.iterdir()) == []


def test_a_world_the_run_cannot_load_leaves_no_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--config", "ttd", "--out", str(out), "--no-progress", "test.world=atlantis"]) == 2
    one_error_line(capsys, "atlantis")
    assert not out.exists()


# ------------------------------------------------------------------------------------ 2. evaluate --minutes


@pytest.mark.parametrize("minutes", ["-1", "0", "nan", "inf"])
def test_evaluate_minutes_must_be_positive(tmp_path, capsys, finished_run, minutes):
    run = copy_run(finished_run, tmp_path / "r")
    before = listing(run)
    assert main(["evaluate", "--run", str(run), "--minutes", minutes]) == 2
    one_error_line(capsys, "--minutes", "> 0")
    assert listing(run) == before


def test_evaluate_with_other_minutes_keeps_the_standard_results(tmp_path, capsys, finished_run):
    run = copy_run(finished_run, tmp_path / "r")
    assert main(["evaluate", "--run", str(run)]) == 0
    standard = (run / "eval_testing.json").read_text()
    assert json.loads(standard)["minutes_per_start"] == 0.2
    assert main(["evaluate", "--run", str(run), "--minutes", "0.1"]) == 0
    assert "eval_testing_0.1min.json" in capsys.readouterr().out
    assert (run / "eval_testing.json").read_text() == standard
    assert json.loads((run / "eval_testing_0.1min.json").read_text())["minutes_per_start"] == 0.1
    assert (run / "eval_testing_0.1min.npz").exists()
    assert RunDir(run).read_eval()["minutes_per_start"] == 0.2


# ------------------------------------------------------------------------------------ 5. drive, collect-sonar, som train


@pytest.mark.parametrize("perturb", ["2", "-0.1", "nan"])
def test_drive_perturb_is_a_probability(tmp_path, capsys, perturb):
    out = tmp_path / "d.npz"
    assert main(["drive", "--steps", "5", "--perturb", perturb, "--out", str(out)]) == 2
    one_error_line(capsys, "--perturb", "[0, 1]")
    assert not out.exists()
    with pytest.raises(ConfigError, match=r"perturb.*\[0, 1\]"):
        ControllerPolicy(torch.nn.Identity(), torch.zeros(3), perturb=float(perturb))


def test_drive_and_collect_refuse_an_unknown_suffix(tmp_path, capsys):
    assert main(["drive", "--steps", "5", "--out", str(tmp_path / "x.txt")]) == 2
    one_error_line(capsys, "x.txt", ".npz")
    assert main(["collect-sonar", "--steps", "5", "--robots", "1", "--out", str(tmp_path / "y.txt")]) == 2
    one_error_line(capsys, "y.txt", ".npz or .csv")
    assert main(["collect-sonar", "--steps", "5", "--perturb", "1.5", "--out", str(tmp_path / "y.npz")]) == 2
    one_error_line(capsys, "--perturb")
    assert list(tmp_path.iterdir()) == []


def test_a_som_needs_enough_readings_and_never_reports_negative_bits(tmp_path, capsys):
    data = tmp_path / "one.csv"
    data.write_text(",".join(["1.0"] * 16) + "\n")
    out = tmp_path / "som.pt"
    assert main(["som", "train", "--data", str(data), "--out", str(out)]) == 2
    one_error_line(capsys, "one.csv", "1 reading", "at least 220")
    assert not out.exists()
    with pytest.raises(DatasetError, match="at least 220"):
        TwoLayerSOM(SomConfig()).fit(torch.ones(219, 16))
    assert main(["som", "eval", "--som", "default", "--data", str(data)]) == 0
    printed = capsys.readouterr().out
    assert "0.000 bits" in printed and "-0.000" not in printed


# ------------------------------------------------------------------------------------ 6. resume


class _StopAt:
    """A stand-in for the CLI's progress bar that stops the run (as Ctrl-C does) after 60 steps."""

    def __init__(self, cfg):
        self.sent = False

    def __call__(self, steps, figures):
        if steps >= 60 and not self.sent:  # the learner's own SIGINT handler turns it into a stop request
            self.sent = True
            os.kill(os.getpid(), signal.SIGINT)

    def close(self):
        pass


def test_a_stopped_run_names_itself_and_its_missing_checkpoint(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    monkeypatch.setattr(cli, "_Bar", _StopAt)
    assert main(["train", "--config", "ttd", "--out", str(out), "convergence.max_steps=2000"]) == 130
    assert f"resume with torch-garl train --resume {out}" in capsys.readouterr().out  # not a literal RUN
    (out / "checkpoint.pt").unlink()
    before = listing(out)
    assert main(["train", "--resume", str(out), "--no-progress"]) == 2
    one_error_line(capsys, "checkpoint.pt", "missing")
    assert listing(out) == before  # did not start again from zero


def test_resuming_a_finished_run_says_so_and_reports_a_damaged_checkpoint(tmp_path, capsys, finished_run):
    run = copy_run(finished_run, tmp_path / "r")
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert "finished already" in capsys.readouterr().out
    (run / "checkpoint.pt").write_bytes(os.urandom(300))
    assert main(["train", "--resume", str(run), "--no-progress"]) == 2
    captured = capsys.readouterr()
    assert "finished already" in captured.out
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "checkpoint.pt" in err and "weights_only" not in err


def test_resume_of_a_directory_that_is_no_run_creates_nothing(tmp_path, capsys):
    out = tmp_path / "typo"
    assert main(["train", "--resume", str(out), "--no-progress"]) == 2
    one_error_line(capsys, "typo")
    with pytest.raises(RunDirError, match="not a run directory"):
        resume(out)
    assert not out.exists()


# ------------------------------------------------------------------------------------ 7. damaged files


@pytest.mark.parametrize("loader, error", [(load_policy, ExportError), (load_checkpoint, CheckpointError),
                                           (load_som, CheckpointError)])
@pytest.mark.parametrize("content, suffix", [(b"hello, this is a text file\n" * 4, ".safetensors"),
                                             (bytes(range(256)) * 2, ".pt"), (b"", ".pt"),
                                             (b"\x80\x71" + bytes(range(64)), ".pt")],  # "pickle protocol 113"
                         ids=["text", "bytes", "empty", "protocol-113"])
def test_damaged_files_are_named_in_our_words(tmp_path, recwarn, loader, error, content, suffix):
    """Our one line, and none of torch's: no advice to load pickled code, no unpickler internals, no
    warning torch raised on the way to failing (the last file makes it warn of a pickle protocol)."""
    path = tmp_path / f"f{suffix}"
    path.write_bytes(content)
    with pytest.raises(error) as exc:
        loader(path)
    text = str(exc.value)
    assert path.name in text
    for foreign in ("weights_only", "KeyError", "Weights only", "101"):
        assert foreign not in text, text
    assert not recwarn.list, [str(w.message) for w in recwarn.list]


def test_a_loads_warnings_are_issued_when_it_succeeds_and_dropped_when_it_fails():
    with pytest.warns(UserWarning, match="kept"), warnings_unless_it_fails():
        warnings.warn("kept", UserWarning)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(ValueError), warnings_unless_it_fails():
            warnings.warn("dropped", UserWarning)
            raise ValueError("a damaged file")
    assert not caught


# ------------------------------------------------------------------------------------ 8. a closed stdout


def test_a_closed_stdout_ends_quietly(tmp_path, capsys, monkeypatch):
    data = tmp_path / "d.csv"
    data.write_text("\n".join(",".join(["1.0"] * 16) for _ in range(5)) + "\n")
    read, write = os.pipe()
    os.close(read)  # as `| head` does once it has read enough
    with os.fdopen(write, "w") as closed_pipe:
        monkeypatch.setattr(sys, "stdout", closed_pipe)
        assert main(["som", "eval", "--som", "default", "--data", str(data)]) == 141  # no BrokenPipeError
        monkeypatch.undo()
    assert capsys.readouterr().err == ""


# ------------------------------------------------------------------------------------ 9. ring ties


def test_the_same_ring_described_two_ways_gives_the_same_map(tmp_path):
    x = np.random.default_rng(0).uniform(0.2, 5.0, (7, 24))
    forward = load_ring(UCI_RING)  # US1 at -180 deg, CCW, mirrored: column k sits at 180 - 15k deg
    # the same sensors, the columns in reverse order: column k holds US(24 - k), at -165 + 15k deg
    reversed_ccw = RingSpec(count=24, first_angle_deg=-165, direction="ccw", mirror=False)
    reversed_mirrored = RingSpec(count=24, first_angle_deg=165, direction="cw", mirror=True)
    for spec in (reversed_ccw, reversed_mirrored):
        assert np.allclose(np.mod(spec.angles_deg(), 360), np.mod(forward.angles_deg()[::-1], 360))
        assert np.array_equal(map_ring(x[:, ::-1], spec), map_ring(x, forward))
    # the rule on the angle: Nomad sonar 1 (22.5 deg), halfway between the sensors at 15 and 30 deg, takes 30
    at = {a % 360: k for k, a in enumerate(forward.angles_deg())}
    assert map_ring(x, forward)[0, 1] == x[0, at[30.0]]


# ------------------------------------------------------------------------------------ 3. worlds

BOX = {"name": "box", "walls": [{"points": [[0, 0], [6, 0], [6, 3], [0, 3]], "closed": True}],
       "start_poses": [[1.0, 0.73, 0]]}


def world_file(tmp_path: Path, doc) -> Path:
    path = tmp_path / f"w{next(_names)}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def with_(**changes) -> dict:
    doc = json.loads(json.dumps(BOX))
    doc.update(changes)
    return doc


@pytest.mark.parametrize("doc, fault", [
    (with_(walls=[{"points": [[0, 0], [6, 0], [0, 3], [6, 3]], "closed": True}]), "crosses itself"),  # a bow tie
    (with_(walls=[{"points": [[0, 0], [6, 0], [6, 3], [6, 1], [6, 3], [0, 3]], "closed": True}]), "crosses itself"),
    (with_(walls=[{"points": [[0, 0], [6, 0], [6, 3], [3, 0], [0, 3]], "closed": True}]), "crosses itself"),  # touch
    (with_(walls=[{"points": [[0, 0], [1, 0], [2, 0]], "closed": True}]), "crosses itself"),  # flat polygon
    (with_(walls=BOX["walls"] + [{"name": "pillar", "points": [[3, 1], [4, 2], [4, 1], [3, 2]], "closed": True,
                                  "solid": True}]), "wall 'pillar' crosses itself"),
    (with_(start_poses=[[1.0, 0.73, 0], [2.0, -0.73, 180]]), "start_poses[1]): start pose (2, -0.73) is outside the room"),
    (with_(start_poses=[[10.0, 1.5, 90]]), "outside the room"),
    (with_(walls=[{"points": [[0, 0], [6, 0], [6, 3]]}], start_poses=[[5.0, 1.0, 90]]), "outside the room"),  # open
    (with_(start_poses=[[0.2, 1.5, 90]]), "within the robot's radius"),
    (with_(walls=[{"points": [[0, 0], [6e5, 0], [6e5, 3], [0, 3]], "closed": True}]), "beyond 100000 m"),
])
def test_a_bad_world_names_its_file_line_and_fault(tmp_path, doc, fault):
    path = world_file(tmp_path, doc)
    with pytest.raises(TorchGarlError) as exc:
        load_world(path)
    assert f"{path.name}:" in str(exc.value) and fault in str(exc.value), str(exc.value)


def test_shipped_worlds_still_load_and_a_corner_ray_is_no_gap(tmp_path):
    for name in available_worlds():
        world = load_world(name)
        assert world.enclosed(world.start_poses[:, :2]).all()
    world = load_world(world_file(tmp_path, with_(start_poses=[[1.0, 1.0, 0], [1.0, 0.73, 0]])))  # 225 deg: a corner
    assert len(world.start_poses) == 2


def test_a_bad_world_in_the_cli_is_one_line(tmp_path, capsys):
    path = world_file(tmp_path, with_(walls=[{"points": [[0, 0], [6, 0], [0, 3], [6, 3]], "closed": True}]))
    assert main(["drive", "--world", str(path), "--steps", "5", "--out", str(tmp_path / "d.npz")]) == 2
    one_error_line(capsys, path.name, "crosses itself")
    assert not (tmp_path / "d.npz").exists()


# ------------------------------------------------------------------------------------ 4. reset(pose=...)


@pytest.fixture(scope="module")
def env():
    return make_env("testing", profile="ideal", som=None)


@pytest.mark.parametrize("pose, fault", [
    ([math.nan, 1.0, 0.0], "not finite"),
    ([2.0, 0.73, math.inf], "not finite"),
    ([2.0, 0.73, 1e300], "heading 1e+300 rad is beyond"),
    ([20.0, 3.0, 0.0], "outside the room"),
    ([2.75, 1.65, 0.0], "inside a solid wall"),  # the square pillar
    ([2.0, 0.1, 0.0], "within the robot's radius"),
    ([2.0, 0.73], "expected [3] or [1, 3]"),
    ("north", "expected numbers"),
])
def test_reset_refuses_a_bad_pose_and_says_the_units(env, pose, fault):
    with pytest.raises(PoseError) as exc:
        env.reset(pose=pose)
    assert fault in str(exc.value) and "heading in radians" in str(exc.value), str(exc.value)
    assert isinstance(exc.value, ValueError)  # as the shape error was before


def test_reset_takes_a_good_pose_in_radians(env):
    td = env.reset(pose=torch.tensor([2.0, 0.73, math.pi / 2]))
    assert torch.allclose(td["pose"], torch.tensor([2.0, 0.73, math.pi / 2]))
    assert "radians" in Nomad200Env.__doc__ and "heading_deg" in Nomad200Env.__doc__


# ------------------------------------------------------------------------------------ 10. property tests

PROPERTY = settings(max_examples=60, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
coords = st.one_of(st.integers(-2, 10), st.floats(-2, 10, allow_nan=False),
                   st.sampled_from([math.nan, math.inf, -math.inf, 1e6, -1e300, 0.265, 2.0 ** 0.5]))
points = st.lists(st.lists(coords, min_size=2, max_size=2), min_size=2, max_size=7)
walls = st.lists(st.fixed_dictionaries({"points": points}, optional={"closed": st.booleans(), "solid": st.booleans()}),
                 min_size=1, max_size=3)
poses = st.lists(st.one_of(coords, st.floats(-720, 720)), min_size=3, max_size=3)


def _never_crosses_itself(world) -> bool:
    """Brute force, independent of the loader: no two non-neighbouring segments of a wall are within 1e-7."""
    for wall in world.walls:
        seg = wall.segments
        n = len(seg)
        for i in range(n):
            for j in range(i + 2, n):
                if wall.closed and i == 0 and j == n - 1:
                    continue
                ends = np.vstack([seg[j, :2], seg[j, 2:], seg[i, :2], seg[i, 2:]])
                d = min(point_segment_distance(ends[:2], seg[i:i + 1]).min(), point_segment_distance(ends[2:], seg[j:j + 1]).min())
                a, b, c, e = seg[i, :2], seg[i, 2:], seg[j, :2], seg[j, 2:]
                cross = lambda u, v: u[0] * v[1] - u[1] * v[0]  # noqa: E731
                proper = (cross(b - a, c - a) * cross(b - a, e - a) < 0) and (cross(e - c, a - c) * cross(e - c, b - c) < 0)
                if d <= 1e-12 or proper:
                    return False
    return True


@pytest.mark.filterwarnings("error::RuntimeWarning")  # no overflow or NaN arithmetic on the way either
@PROPERTY
@given(walls=walls, starts=st.lists(poses, min_size=1, max_size=3), boxed=st.booleans())
@example(walls=[{"points": [[0, 0], [4, 5e-324], [4, 4], [0, 4]], "closed": True}], starts=[[1, 1, 0]],
         boxed=False)  # a wall of subnormal slope: 1 / (d × s) overflows where the ray is parallel to it
def test_random_worlds_load_cleanly_or_not_at_all(tmp_path, walls, starts, boxed):
    doc = {"name": "random", "walls": (BOX["walls"] if boxed else []) + walls, "start_poses": starts}
    path = world_file(tmp_path, doc)
    try:
        world = load_world(path)
    except TorchGarlError as exc:
        assert path.name in str(exc)
        return
    assert _never_crosses_itself(world)
    assert world.enclosed(world.start_poses[:, :2]).all() and not world.inside_solid(world.start_poses[:, :2]).any()
    assert (point_segment_distance(world.start_poses[:, :2], world.segments).min(axis=1) > ROBOT_RADIUS).all()


@pytest.mark.filterwarnings("error::RuntimeWarning")
@PROPERTY
@given(pose=poses)
@example(pose=[1, 1, 2.2250738585072014e-308])  # found by this test: a subnormal d × s, whose 1 / x overflows
def test_random_poses_reset_cleanly_or_not_at_all(env, pose):
    try:
        td = env.reset(pose=torch.tensor(pose, dtype=torch.float64))
    except PoseError as exc:
        assert "reset(pose=...)" in str(exc)
        return
    world = env.world
    xy = np.asarray(pose[:2])[None]
    assert world.enclosed(xy).all() and not world.inside_solid(xy).any()
    assert point_segment_distance(xy, world.segments).min() > ROBOT_RADIUS
    assert torch.allclose(td["pose"][:2].double(), torch.tensor(pose[:2], dtype=torch.float64), atol=1e-4)
    assert torch.isfinite(td["sonar"]).all()
