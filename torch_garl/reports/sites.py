"""Where a test's failures sit: each failure site named by the wall feature of its world it lies at.

A test (:func:`~torch_garl.reports.evaluate.evaluate_worlds`) reports failure sites, points with a
count of failures; a room's walls say what is there. :func:`wall_features` reads the features from a
:class:`~torch_garl.sim.world.World`'s walls:

| kind | what |
|---|---|
| ``acute corner`` | a concave corner of the free space sharper than ``ACUTE_DEG`` (issue 30's hard case) |
| ``concave corner`` | any other concave corner (a room's corner, the inner end of an alcove) |
| ``convex corner`` | a corner that juts into the free space (a notch, a doorway jamb, an alcove's mouth) |
| ``pillar`` | a solid wall standing in the room |
| ``curved wall`` | a run of short segments that bend the same way by small turns (a generated arc) |

A chamfered corner (two vertices joined by an edge shorter than ``MERGE_EDGE``) is one corner whose
angle is the sum of its turns. An arc is found first: at least ``ARC_VERTICES`` vertices in a row
that each turn the same way by less than ``ARC_TURN_DEG``, over edges shorter than ``ARC_EDGE``. The
other vertices joined by short edges make one corner per stretch of turns of one sign: the hooked,
chamfered end of a thin wall at a doorway (four 45° turns one way, then 90° back into the alcove) is
a convex corner with a concave one beside it, not an arc. (Until the second session of 2026-12-23
every run of more than three short edges was taken for an arc: the doorways' jambs and chamfered
notches were counted as curved walls, and the generated arcs, whose ends turn back as far as their
middle turns, not at all.)

:func:`site_kind` names a point: ``acute corner`` within
``CORNER_RADIUS`` of one (the radius of :mod:`torch_garl.experiments.corners`: a robot turns up to 1.9 m
from the vertex of a 45° corner), else the nearest feature within ``NEAR`` of it, else ``wall``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..sim.world import World, point_segment_distance

__all__ = ["ACUTE_DEG", "ARC_EDGE", "ARC_TURN_DEG", "ARC_VERTICES", "CORNER_RADIUS", "KINDS", "MERGE_EDGE", "NEAR", "Feature", "failures_by_kind",
           "site_kind", "wall_features"]

ACUTE_DEG = 75.0
"""deg: a concave corner sharper than this is acute (the proof's controller takes them from about 52°;
the training world's are all 90°)."""
CORNER_RADIUS = 2.5  # m: a site this near an acute corner's vertex is at that corner
NEAR = 1.5  # m: a site this near another feature is at it
MERGE_EDGE = 0.45  # m: vertices joined by an edge this short are one corner (a chamfer) or one arc
MIN_TURN_DEG = 20.0  # deg: a vertex that turns less is a bend in a wall, not a corner
ARC_TURN_DEG = 30.0  # deg: an arc's vertices turn less than this each (a generated arc: at most 180° / 8 segments)
ARC_VERTICES = 3  # an arc has at least this many such turns, all of one sign
ARC_EDGE = 1.0  # m: ... joined by edges shorter than this (the testing world's arc: 0.52 m segments)
KINDS = ("acute corner", "concave corner", "convex corner", "pillar", "curved wall", "wall")
"""Every kind :func:`site_kind` returns, in the order reports list them."""


@dataclass(frozen=True)
class Feature:
    """One wall feature: its ``kind`` (of :data:`KINDS`), a point of it, and the corner's angle on the
    free side in degrees (``None`` for a pillar or a curved wall)."""

    kind: str
    x: float
    y: float
    angle_deg: float | None = None
    segments: np.ndarray | None = None  # [K, 4] a pillar's or an arc's own segments (distance to it)


def _turns(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed turn (deg, left positive) at each vertex of a closed polygon [N, 2], and the length of the
    edge that ends at each vertex [N]."""
    before = points - np.roll(points, 1, axis=0)
    after = np.roll(points, -1, axis=0) - points
    a = np.arctan2(before[:, 1], before[:, 0])
    b = np.arctan2(after[:, 1], after[:, 0])
    turn = np.degrees((b - a + math.pi) % (2 * math.pi) - math.pi)
    return turn, np.linalg.norm(before, axis=1)


def _groups(edge_in: np.ndarray) -> list[list[int]]:
    """Runs of consecutive vertices joined by short edges (a vertex whose incoming edge is short joins
    the run before it), wrapping round the polygon."""
    n = len(edge_in)
    starts = [i for i in range(n) if edge_in[i] >= MERGE_EDGE]
    if not starts:
        return [list(range(n))]
    runs = []
    for k, s in enumerate(starts):
        end = starts[(k + 1) % len(starts)]
        runs.append([(s + j) % n for j in range((end - s) % n or n)])
    return runs


def _segments(points: np.ndarray, idx: list[int]) -> np.ndarray:
    """The segments [K - 1, 4] joining the vertices ``idx`` (K > 1) of a polygon, in order."""
    pts = points[idx]
    return np.concatenate([pts[:-1], pts[1:]], axis=1)


def wall_features(world: World) -> list[Feature]:
    """The corners, pillars and arcs of ``world``'s closed walls (an open wall's vertices are left out:
    the free space lies on both sides of it)."""
    features: list[Feature] = []
    for wall in world.walls:
        if not wall.closed:
            continue
        points = np.asarray(wall.points, dtype=float)
        if wall.solid:
            c = points.mean(axis=0)
            features.append(Feature("pillar", float(c[0]), float(c[1]), None, wall.segments))
            continue
        x, y = points[:, 0], points[:, 1]
        ccw = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) > 0
        turn, edge_in = _turns(points)
        arcs = _arcs(turn, edge_in)
        on_arc = {i for arc in arcs for i in arc}
        for arc in arcs:
            at = points[arc].mean(axis=0)
            features.append(Feature("curved wall", float(at[0]), float(at[1]), None, _segments(points, arc)))
        for idx in _groups(edge_in):
            for corner in _same_sign(idx, turn, on_arc):
                total = float(turn[corner].sum())
                if abs(total) < MIN_TURN_DEG:
                    continue
                at = points[corner].mean(axis=0)
                interior = 180.0 - total if ccw else 180.0 + total  # the free space's angle (the robot is inside)
                kind = "convex corner" if interior > 180.0 else "acute corner" if interior < ACUTE_DEG else "concave corner"
                features.append(Feature(kind, float(at[0]), float(at[1]), interior))
    return features


def _gentle(turn: float) -> bool:
    return MIN_TURN_DEG / 4 < abs(turn) < ARC_TURN_DEG


def _arcs(turn: np.ndarray, edge_in: np.ndarray) -> list[list[int]]:
    """The arcs of a closed polygon: runs of at least :data:`ARC_VERTICES` consecutive vertices that each
    turn gently (:data:`MIN_TURN_DEG` / 4 to :data:`ARC_TURN_DEG`) the same way, joined by edges shorter
    than :data:`ARC_EDGE`; each arc [vertex indices] in order."""
    n = len(turn)
    ok = [_gentle(float(t)) for t in turn]
    if all(ok):
        return [list(range(n))] if len(set(np.sign(turn))) == 1 else []
    first = next(i for i in range(n) if not ok[i])  # start the scan at a vertex that is not on an arc
    arcs, run = [], []
    for k in range(1, n + 1):
        i = (first + k) % n
        joins = ok[i] and run and edge_in[i] < ARC_EDGE and np.sign(turn[i]) == np.sign(turn[run[-1]])
        if joins:
            run.append(i)
            continue
        if len(run) >= ARC_VERTICES:
            arcs.append(run)
        run = [i] if ok[i] else []
    return arcs


def _same_sign(idx: list[int], turns: np.ndarray, skip: set) -> list[list[int]]:
    """The vertices ``idx`` (in order, those in ``skip`` left out) split into stretches of consecutive
    vertices whose turns share a sign."""
    runs: list[list[int]] = []
    last = None
    for i in idx:
        if i in skip:
            last = None
            continue
        s = float(np.sign(turns[i]))
        if runs and last is not None and s == last:
            runs[-1].append(i)
        else:
            runs.append([i])
        last = s
    return runs


def _distance(f: Feature, xy: np.ndarray) -> float:
    if f.segments is not None:
        return float(point_segment_distance(xy[None, :], f.segments).min())
    return float(np.hypot(*(xy - (f.x, f.y))))


def site_kind(features: list[Feature], x: float, y: float) -> str:
    """The kind of wall feature the point (``x``, ``y``) lies at (one of :data:`KINDS`)."""
    xy = np.array([x, y], dtype=float)
    acute = [_distance(f, xy) for f in features if f.kind == "acute corner"]
    if acute and min(acute) <= CORNER_RADIUS:
        return "acute corner"
    near = [(d, f.kind) for f in features if f.kind != "acute corner" and (d := _distance(f, xy)) <= NEAR]
    return min(near)[1] if near else "wall"


def failures_by_kind(world: World, failure_sites: list[dict]) -> dict[str, int]:
    """Failures per kind of wall feature ({kind: count} over :data:`KINDS`) of one world's
    ``failure_sites`` (dicts with ``x``, ``y``, ``failures``, as a test reports them)."""
    features = wall_features(world)
    counts = dict.fromkeys(KINDS, 0)
    for s in failure_sites:
        counts[site_kind(features, s["x"], s["y"])] += int(s["failures"])
    return counts
