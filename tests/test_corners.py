"""Rooms with one concave corner of a given angle, and the diagnosis by corner angle (issue 30)."""

import json
import math

import numpy as np
import pytest

from torch_garl import ConfigError
from torch_garl.cli import main
from torch_garl.sim.world import load_world
from torch_garl.reports.sites import KINDS
from torch_garl.worlds.corners import corner_name, corner_room, corner_suite, parse_angles


def interior_angles(poly):
    prev, nxt = np.roll(poly, 1, 0) - poly, np.roll(poly, -1, 0) - poly
    cos = (prev * nxt).sum(1) / (np.linalg.norm(prev, axis=1) * np.linalg.norm(nxt, axis=1))
    return np.degrees(np.arccos(cos))


@pytest.mark.parametrize("angle", [45.0, 57.5, 70.0, 90.0])
def test_a_corner_room_has_the_angle_asked_for_at_the_origin_and_right_angles_at_its_arms(angle):
    room = corner_room(angle, arm=6.0)
    a, b, c, d = room.boundary
    assert a == pytest.approx([0, 0]) and np.linalg.norm(b - a) == pytest.approx(6.0)
    assert np.linalg.norm(d - a) == pytest.approx(6.0)
    assert interior_angles(room.boundary) == pytest.approx([angle, 90.0, 180.0 - angle, 90.0])
    assert len(room.start_poses) == 4


def test_angles_and_names_read_as_written():
    assert parse_angles("45:90:5") == [45.0 + 5 * k for k in range(10)]
    assert parse_angles("50, 60,70") == [50.0, 60.0, 70.0]
    assert [corner_name(a) for a in (45, 47.5, 90)] == ["corner-045", "corner-047_5", "corner-090"]
    for bad in ("40:90:5", "45:90:0", "abc", "", "50,95"):
        with pytest.raises(ConfigError, match="--angles"):
            parse_angles(bad)


def test_a_corner_suite_is_written_loaded_and_proved(tmp_path):
    """Two rooms, each a valid world whose start poses lie 0.73 m off a wall; the proof of each
    is in corners.json whatever it found."""
    rooms = corner_suite([60.0, 90.0], tmp_path, minutes=0.5, profile="ideal")
    index = json.loads((tmp_path / "corners.json").read_text())
    assert [r["angle_deg"] for r in index["rooms"]] == [60.0, 90.0] == [r["angle_deg"] for r in rooms]
    for r in rooms:
        world = load_world(tmp_path / r["file"])
        assert len(world.start_poses) == 4
        assert r["proof"]["noise_seeds"] == 1 and r["proof"]["profile"] == "ideal"
        assert r["proof"]["feasible"] == (r["proof"]["failures"] == 0)
    # the 60-degree corner's vertex is the origin, its walls 6 m
    pts = load_world(tmp_path / rooms[0]["file"]).walls[0].points
    assert pts[0] == pytest.approx([0, 0], abs=1e-3) and math.hypot(*pts[3]) == pytest.approx(6.0, abs=2e-3)


def test_worlds_corners_refuses_bad_input_in_one_line(tmp_path, capsys):
    assert main(["worlds", "corners", "--angles", "30:60:5", "--out", str(tmp_path / "c")]) == 2
    assert "--angles" in capsys.readouterr().err
    assert main(["worlds", "corners", "--arm", "1", "--out", str(tmp_path / "c")]) == 2
    assert "--arm" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
def test_experiment_corners_on_a_tiny_case(tmp_path, capsys):
    """Every row of the diagnosis on two angles and tiny budgets: the proof's controller, the clone,
    the trained config and learning in place, with the table, the JSON and the figure."""
    out = tmp_path / "corners"
    from torch_garl.experiments.corners import run_corners

    held = tmp_path / "held"
    corner_suite([75.0], held, minutes=0.2, profile="ideal")
    path = run_corners(out, configs=["ga_rl"], seeds=1, first_seed=7, angles="60,90", in_place_seeds=1,
                       in_place_angles="60", minutes=0.5, profile="ideal", proof_seeds=1, workers=1,
                       overrides=["convergence.max_steps=150", "logging.checkpoint_every=100000"],
                       clone_readings=600, proof_minutes=0.5, suites=[held], worlds=["corridor"],
                       in_place_suite=held)
    text = path.read_text()
    assert "| the proof's controller |" in text and "| the clone over default |" in text
    assert "| ga_rl, trained |" in text and "| 60° | ga_rl | 0/1 |" in text and "| held/corner-075 | ga_rl | 0/1 |" in text
    result = json.loads((out / "corners.json").read_text())
    assert set(result["policies"]) == {"the proof's controller", "the clone over default", "ga_rl, trained"}
    assert len(result["runs"]) == 1 and set(result["runs"][0]["per_angle"]) == {"60.0", "90.0"}
    assert set(result["runs"][0]["held_out"]) == {"held", "corridor"} and "| held | corridor |" in text
    sites = result["runs"][0]["held_out_sites"]["held"]  # the suite's failures by the wall feature they sit at
    assert list(sites) == list(KINDS) and "Where the held-out suites' failures sit" in text
    held_test = json.loads((out / "runs" / "trained" / "ga_rl-7" / "eval_worlds_held.json").read_text())
    assert sum(sites.values()) == sum(s["failures"] for r in held_test["per_world"] for s in r["failure_sites"])
    assert (out / "runs" / "trained" / "ga_rl-7" / "eval_corridor_0.5min.json").exists()
    assert result["in_place"][0]["angle_deg"] == 60.0 and result["in_place"][0]["minutes"] == pytest.approx(0.75)
    assert (out / "corners.png").stat().st_size > 10_000
    assert (out / "runs" / "in-place" / "corner-060" / "ga_rl-7" / "summary.json").exists()
    # each in-place run is tested in the room it learnt in afterwards
    in_room = json.loads((out / "runs" / "in-place" / "corner-060" / "ga_rl-7" / "eval_corner-060_0.5min.json").read_text())
    assert result["in_place"][0]["in_room_per_10min"] == in_room["failures_per_10min"]
    assert "in the room afterwards" in text
    # a second call reuses every run and test
    again = run_corners(out, configs=["ga_rl"], seeds=1, first_seed=7, angles="60,90", in_place_seeds=1,
                        in_place_angles="60", minutes=0.5, profile="ideal", proof_seeds=1, workers=1,
                        overrides=["convergence.max_steps=150", "logging.checkpoint_every=100000"],
                        clone_readings=600, proof_minutes=0.5, suites=[held], worlds=["corridor"],
                       in_place_suite=held)
    assert again.read_text().split("Wall")[0] == text.split("Wall")[0]
    with pytest.raises(ConfigError, match="holds corner rooms"):
        run_corners(out, configs=["ga_rl"], seeds=1, angles="55,90", profile="ideal", proof_seeds=1)


@pytest.mark.slow
def test_experiment_corners_learning_in_place_alone_in_a_suite(tmp_path):
    """``--seeds 0 --in-place-angles none --in-place-suite DIR``: no trained run and no kite to learn in,
    only the suite's rooms learnt in place (the kites are still made, proved and the proof's row drawn)."""
    from torch_garl.experiments.corners import run_corners

    held = tmp_path / "held"
    corner_suite([75.0], held, minutes=0.2, profile="ideal")
    path = run_corners(tmp_path / "c", configs=["ga_rl"], seeds=0, angles="90", in_place_seeds=1,
                       in_place_angles="none", minutes=0.5, profile="ideal", proof_seeds=1, workers=1,
                       overrides=["convergence.max_steps=150", "logging.checkpoint_every=100000"],
                       clone=False, proof_minutes=0.5, in_place_suite=held)
    result = json.loads((tmp_path / "c" / "corners.json").read_text())
    assert result["runs"] == [] and set(result["policies"]) == {"the proof's controller"}
    assert [r["room"] for r in result["in_place"]] == ["held/corner-075"]
    assert not (tmp_path / "c" / "runs" / "trained").exists()
    assert "No trained seeds" in path.read_text() and "| held/corner-075 | ga_rl | 0/1 |" in path.read_text()


def test_an_override_caught_by_suites_is_refused_with_where_it_goes(tmp_path, capsys):
    """``--suites DIR ... key=value``: argparse gives the override to --suites; the refusal says so."""
    assert main(["experiment", "corners", "--out", str(tmp_path / "c"), "--suites", str(tmp_path),
                 "ga.passes=2"]) == 2
    err = capsys.readouterr().err
    assert "--suites ga.passes=2: not a folder" in err and "overrides go before" in err
    assert not (tmp_path / "c").exists()
