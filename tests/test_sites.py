"""Failure sites named by the wall feature they lie at (torch_garl.reports.sites)."""

import numpy as np
import pytest

from torch_garl.reports.sites import KINDS, failures_by_kind, site_kind, wall_features
from torch_garl.sim.world import Wall, World
from torch_garl.worlds.corners import corner_room


def _world(boundary, pillars=()):
    walls = [Wall(np.asarray(boundary, float), closed=True, name="outer boundary")]
    walls += [Wall(np.asarray(p, float), closed=True, solid=True, name="pillar") for p in pillars]
    return World("crafted", tuple(walls), np.array([[1.0, 1.0, 0.0]]))


@pytest.mark.parametrize("angle", [55.0, 70.0, 80.0])
def test_a_kites_corner_is_acute_below_75_degrees_and_its_other_corners_are_concave(angle):
    room = corner_room(angle, arm=6.0)
    features = wall_features(_world(room.boundary))
    at_origin = min(features, key=lambda f: np.hypot(f.x, f.y))
    assert at_origin.angle_deg == pytest.approx(angle, abs=1e-6)
    assert at_origin.kind == ("acute corner" if angle < 75 else "concave corner")
    assert sorted(round(f.angle_deg, 6) for f in features) == sorted([angle, 90.0, 180.0 - angle, 90.0])


def test_the_free_sides_angle_does_not_depend_on_the_walls_winding():
    square = [(0, 0), (8, 0), (8, 6), (0, 6)]
    for boundary in (square, square[::-1]):
        assert [f.angle_deg for f in wall_features(_world(boundary))] == pytest.approx([90.0] * 4)


def test_a_notch_is_two_convex_and_two_concave_corners_and_a_chamfer_is_one_corner():
    # a 8 x 6 room, a 1 x 1 notch standing into it from the bottom wall, its left corner chamfered 0.2 m
    notch = [(0, 0), (3, 0), (3, 0.8), (3.2, 1), (4, 1), (4, 0), (8, 0), (8, 6), (0, 6)]
    features = wall_features(_world(notch))
    kinds = sorted((f.kind, round(f.angle_deg)) for f in features)
    assert kinds == sorted([("concave corner", 90)] * 6 + [("convex corner", 270)] * 2)
    chamfered = min(features, key=lambda f: np.hypot(f.x - 3.1, f.y - 0.9))
    assert chamfered.kind == "convex corner" and chamfered.angle_deg == pytest.approx(270.0)


def test_sites_are_named_by_the_nearest_feature_and_an_acute_corner_reaches_furthest():
    room = corner_room(60.0, arm=6.0)
    pillar = [(3.0, 1.0), (3.4, 1.0), (3.4, 1.4), (3.0, 1.4)]
    features = wall_features(_world(room.boundary, [pillar]))
    assert site_kind(features, 2.0, 0.4) == "acute corner"  # 2.04 m from the vertex, 1.0 m from the pillar
    assert site_kind(features, 3.6, 1.2) == "pillar"
    assert site_kind(features, 5.8, 0.2) == "concave corner"  # the kite's right angle at (6, 0)
    assert site_kind(features, 6.0 - 0.3, 3.3 / 2) == "wall"  # mid-way along a wall, far from any corner
    sites = [{"x": 0.5, "y": 0.2, "failures": 3}, {"x": 3.6, "y": 1.2, "failures": 2}]
    counts = failures_by_kind(_world(room.boundary, [pillar]), sites)
    assert list(counts) == list(KINDS) and counts["acute corner"] == 3 and counts["pillar"] == 2
    assert sum(counts.values()) == 5


def test_a_doorways_hooked_jamb_is_a_convex_corner_and_an_arc_is_a_curved_wall():
    # the bottom wall of a 9 x 6 room: a doorway into an alcove whose jambs are the chamfered ends of a
    # 0.28 m thick wall (as `worlds generate --chamfer 0.21` draws them), and an arc of 8 segments
    # bulging out of the top wall (a generated arc: its ends turn back as far as its middle turns)
    jambs = [(0, 0), (3.777, 0), (3.905, -0.128), (3.905, -0.156), (3.777, -0.284), (3.546, -0.284),
             (3.546, -2.152), (6.032, -2.152), (6.032, -0.284), (5.670, -0.284), (5.542, -0.156),
             (5.542, -0.128), (5.670, 0), (9, 0), (9, 6)]
    arc = [(6.0 - 1.5 + 1.5 * np.cos(a), 6 + 1.5 * np.sin(a)) for a in np.linspace(0, np.pi, 9)]
    features = wall_features(_world(jambs + arc + [(0, 6)]))
    kinds = [f.kind for f in features]
    assert kinds.count("curved wall") == 1
    curved = next(f for f in features if f.kind == "curved wall")
    assert curved.x == pytest.approx(4.5, abs=0.01) and curved.y > 6.5
    for x in (3.84, 5.61):  # each jamb's end: the wall turns 180° round it
        jamb = min(features, key=lambda f: np.hypot(f.x - x, f.y + 0.14))
        assert jamb.kind == "convex corner" and jamb.angle_deg == pytest.approx(360.0)
    assert site_kind(features, 4.77, 0.26) == "convex corner"  # in the doorway: at a jamb, not on a curve
    assert site_kind(features, 4.5, 6.9) == "curved wall"
