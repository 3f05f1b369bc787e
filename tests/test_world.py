"""Worlds: the shipped ones load by name and path; every fault in a world file is a clear WorldError."""

import math

import numpy as np
import pytest

from torch_garl import WorldError, available_worlds, load_world
from torch_garl.sim.world import point_segment_distance

GOOD = """\
name: box
walls:
  - points: [[0, 0], [6, 0], [6, 3], [0, 3]]
    closed: true
start_poses:
  - [1.0, 0.73, 0]
"""


def test_shipped_worlds_load_by_name():
    assert {"training", "testing", "corridor"} <= set(available_worlds())
    training, testing = load_world("training"), load_world("testing")
    assert training.name == "training" and testing.name == "testing"
    assert not np.array_equal(training.segments, testing.segments)
    assert len(testing.segments) > len(training.segments)  # curved wall and pillars
    assert any(w.solid for w in testing.walls) and not any(w.solid for w in training.walls)


def test_start_poses_have_a_wall_on_the_right():
    for name in ("training", "testing", "corridor"):
        world = load_world(name)
        d = point_segment_distance(world.start_poses[:, :2], world.segments).min(axis=1)
        assert (d > 0.5).all() and (d < 1.0).all(), name


def test_load_by_path(tmp_world):
    world = load_world(tmp_world(GOOD))
    assert world.name == "box"
    assert world.segments.shape == (4, 4)
    assert world.start_poses[0, 2] == 0.0


def test_heading_is_read_in_degrees(tmp_world):
    world = load_world(tmp_world(GOOD.replace("[1.0, 0.73, 0]", "{x: 5.27, y: 1.5, heading_deg: 90}")))
    assert world.start_poses[0, 2] == pytest.approx(math.pi / 2)


@pytest.mark.parametrize(
    "text, fault",
    [
        (GOOD.replace("closed: true", "closed: true\n    colour: red"), "unknown key 'colour'"),
        (GOOD.replace("[6, 0]", "[four, 0]"), "expected a number, found 'four'"),
        (GOOD.replace("[[0, 0], [6, 0], [6, 3], [0, 3]]\n    closed: true", "[[0, 0]]"), "at least 2 points, found 1"),
        (GOOD.replace("[1.0, 0.73, 0]", "[1.0, 0.2, 0]"), "within the robot's radius"),
        (GOOD.replace("walls:\n  - points: [[0, 0], [6, 0], [6, 3], [0, 3]]\n    closed: true\n", "walls: []\n"),
         "empty world"),
        ("", "empty world file"),
        (GOOD.replace("[1.0, 0.73, 0]", "[1.0, 0.73]"), "a start pose must be [x, y, heading_deg]"),
        (GOOD.replace("[6, 0]", "[6, .nan]"), "finite number"),
        (GOOD.replace("[6, 0]", "[0, 0]"), "zero-length segment"),
        (GOOD.replace("[1.0, 0.73, 0]", "[3.0, 1.5, 90]"), "no wall on its right"),
        (GOOD.replace("start_poses:\n  - [1.0, 0.73, 0]\n", "start_poses: []\n"), "no start poses"),
        ("name: x\nwalls: [\n", "not valid YAML"),
    ],
)
def test_bad_world_names_the_file_and_fault(tmp_world, text, fault):
    path = tmp_world(text)
    with pytest.raises(WorldError) as err:
        load_world(path)
    assert str(path) in str(err.value)
    assert fault in str(err.value)


def test_bad_world_names_the_line(tmp_world):
    path = tmp_world(GOOD.replace("[6, 0]", "[four, 0]"))
    with pytest.raises(WorldError, match=r"world\.yaml:3 \(walls\[0\]\.points\[1\]\)"):
        load_world(path)


def test_start_pose_inside_a_solid_wall(tmp_world):
    text = GOOD + "  - [2.0, 1.5, 0]\n" + ""
    text = text.replace("    closed: true\n", "    closed: true\n  - points: [[1.5, 1.0], [2.5, 1.0], [2.5, 2.0], [1.5, 2.0]]\n"
                        "    closed: true\n    solid: true\n", 1)
    with pytest.raises(WorldError, match=r"start_poses\[1\].*inside a solid wall"):
        load_world(tmp_world(text))


def test_unknown_world_name_lists_the_shipped_ones():
    with pytest.raises(WorldError, match="training"):
        load_world("no-such-world")


def test_worlds_ship_inside_the_package():
    """After a plain `pip install .` the worlds sit in torch_garl/envs (in a source checkout, in envs/)."""
    from pathlib import Path

    import torch_garl
    from torch_garl.sim.world import world_path

    package = Path(torch_garl.__file__).resolve().parent
    path = world_path("training").resolve()
    assert path.parent in (package / "envs", package.parent / "envs")
    assert path.parent.joinpath("testing.yaml").is_file()
