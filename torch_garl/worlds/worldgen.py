"""Procedural rooms for a held-out world suite (``torch-garl worlds generate``).

A room is a convex polygon (four corners, one of them sometimes cut off: corners between 45 and 135
deg) whose edges carry the shapes the task meets: a doorway into an alcove, an alcove (a recess), a
notch (a block standing into the room: two convex and two concave corners), a curved wall (a
polyline arc, bulging out or in), and pillars (square or round, solid) standing off a wall. Each
room is checked by the world loader (:func:`~torch_garl.sim.world.parse_world`), by a clearance rule
(walls that are not neighbours along the boundary stay ``CLEARANCE`` m apart, so the robot can pass
between them) and by the proof of :mod:`torch_garl.worlds.feasibility`; a room that fails any of them is
drawn again (the next attempt of the same room).

Stable seeds: room ``i`` of seed ``N``, attempt ``a``, draws from ``numpy.random.default_rng([N, i, a])``
(PCG64 seeded by a SeedSequence: the same numbers on every machine), coordinates are written rounded
to the millimetre and headings to 0.1 deg by fixed-format printing, in a fixed key order, so one seed
gives byte-identical YAML files.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import TorchGarlError, WorldError
from ..reports.render import render_png
from ..sim.world import World, parse_world, point_segment_distance
from ..yamlio import read_yaml
from .feasibility import prove_world

__all__ = ["FEATURES", "CLEARANCE", "Room", "draw_room", "chamfer", "room_yaml", "generate_room", "generate_suite"]

FEATURES = ("doorway", "alcove", "notch", "arc", "pillar")
"""The shapes a room's edges carry (each room gets ``FEATURES[i % 5]`` for sure, then others at random)."""
CLEARANCE = 1.3  # m, between walls that are not neighbours along the boundary (the robot is 0.53 m wide)
NEAR_ALONG = 2.5  # m along the boundary: segments closer than this are neighbours (no clearance rule)
WALL_OFFSET = 0.73  # m, start poses: centre to wall (the sonar ring 0.5 m = D* from it)
MAX_ATTEMPTS = 40


@dataclass
class Room:
    """A drawn room: the outer boundary [N, 2] (counter-clockwise), pillars (each [M, 2]), start poses
    [K, 3] (x, y, heading rad) and the features placed, as words."""

    boundary: np.ndarray
    pillars: list[np.ndarray]
    start_poses: np.ndarray
    features: list[str]
    corners_deg: list[float]


def _u(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _interior_angles(poly: np.ndarray) -> np.ndarray:
    """[N] interior angles (deg) of a counter-clockwise convex polygon [N, 2]."""
    prev, nxt = np.roll(poly, 1, 0) - poly, np.roll(poly, -1, 0) - poly
    cos = (prev * nxt).sum(1) / (np.linalg.norm(prev, axis=1) * np.linalg.norm(nxt, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def _base_polygon(rng: np.random.Generator) -> np.ndarray:
    """A convex quadrilateral (sides 5-10 m, corners 45-135 deg), one corner cut off in half the rooms."""
    for _ in range(1000):
        w = rng.uniform(6.0, 10.0)
        a1, a2 = math.radians(rng.uniform(55.0, 125.0)), math.radians(rng.uniform(55.0, 125.0))
        l1, l2 = rng.uniform(5.0, 9.0), rng.uniform(5.0, 9.0)
        p0, p1 = np.zeros(2), np.array([w, 0.0])
        p2, p3 = p1 + l2 * _u(math.pi - a2), p0 + l1 * _u(a1)
        poly = np.stack([p0, p1, p2, p3])
        if rng.random() < 0.5:  # cut a corner: two obtuse corners in place of one
            k = int(rng.integers(4))
            a, b, c = poly[k - 1], poly[k], poly[(k + 1) % 4]
            f = rng.uniform(0.25, 0.4)
            cut = [b + f * (a - b), b + f * (c - b)]
            poly = np.vstack([poly[:k], cut, poly[k + 1:]])
        edges = np.linalg.norm(np.roll(poly, -1, 0) - poly, axis=1)
        e1, e2 = np.roll(poly, -1, 0) - poly, np.roll(poly, -2, 0) - np.roll(poly, -1, 0)
        cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]  # > 0 at every corner: convex, counter-clockwise
        angles = _interior_angles(poly)
        if (cross > 0).all() and edges.min() >= 2.0 and (angles >= 45.0).all() and (angles <= 135.0).all():
            return poly
    raise TorchGarlError("worldgen: no base polygon in 1000 draws")  # pragma: no cover


def _arc(a: np.ndarray, b: np.ndarray, sagitta: float, inward: np.ndarray, segments: int) -> list[np.ndarray]:
    """The ``segments - 1`` points strictly between a and b, in order, of the circular arc through them
    whose middle lies ``sagitta`` m off the chord along ``inward`` (negative: outwards; at most half
    the chord: no more than a half circle)."""
    chord = float(np.linalg.norm(b - a))
    s = abs(sagitta)
    radius = (chord ** 2 / 4 + s ** 2) / (2 * s)
    bulge = np.sign(sagitta) * inward  # from the chord's middle to the arc's middle
    centre = (a + b) / 2 - bulge * (radius - s)
    middle = math.atan2(bulge[1], bulge[0])
    half = math.atan2(chord / 2, radius - s)  # half the angle the arc spans at its centre
    side = 1.0 if np.linalg.norm(centre + radius * _u(middle + half) - a) < 1e-6 * max(1.0, chord) else -1.0
    ts = middle + side * half * (1 - 2 * np.arange(1, segments) / segments)
    return [centre + radius * _u(t) for t in ts]


SPAN = {"doorway": (1.6, 2.4), "alcove": (1.6, 2.6), "notch": (0.8, 2.0), "arc": (2.0, 4.0)}  # widths (m)
_EXTRA = {"doorway": 1.0}  # the alcove behind a doorway is wider than the door: up to 1 m each side
_GAP = 1.6  # m of straight wall between two features of one edge


def _needed(kind: str, width: float) -> float:
    return width + 2 * _EXTRA.get(kind, 0.0) + _GAP


def _edge_features(rng: np.random.Generator, a: np.ndarray, b: np.ndarray, margins: tuple[float, float],
                   kinds: list[tuple[str, float]]) -> tuple[list[np.ndarray], list[tuple], list[str]]:
    """The boundary points after ``a`` up to (not including) ``b`` with the features ``kinds`` ((kind,
    width) pairs that fit: :func:`_needed`) placed along edge a -> b, the free stretches of the edge
    (start, end, direction, inward normal), and the features as words."""
    length = float(np.linalg.norm(b - a))
    u = (b - a) / length
    n = np.array([-u[1], u[0]])  # inward (the room is on the left of a counter-clockwise edge)
    slack = length - margins[0] - margins[1] - sum(_needed(k, w) for k, w in kinds) + _GAP
    placed, t = [], margins[0]
    for kind, width in kinds:
        shift = rng.uniform(0.0, max(slack, 0.0))
        slack -= shift
        start = t + shift + _EXTRA.get(kind, 0.0)
        placed.append((kind, start, width))
        t = start + width + _EXTRA.get(kind, 0.0) + _GAP
    points, free, words, t_free = [], [], [], 0.0
    at = lambda s, h=0.0: a + u * s + n * h  # noqa: E731 - a point s m along the edge, h m into the room
    for kind, s, w in placed:
        free.append((t_free, s - _EXTRA.get(kind, 0.0)))
        if kind == "alcove":
            d = rng.uniform(0.6, 1.6)
            points += [at(s), at(s, -d), at(s + w, -d), at(s + w)]
            words.append(f"an alcove {w:.1f} m wide, {d:.1f} m deep")
        elif kind == "doorway":
            j, e1, e2 = rng.uniform(0.15, 0.3), rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0)
            d = j + rng.uniform(1.3, 2.2)
            points += [at(s), at(s, -j), at(s - e1, -j), at(s - e1, -d), at(s + w + e2, -d), at(s + w + e2, -j),
                       at(s + w, -j), at(s + w)]
            words.append(f"a doorway {w:.1f} m wide into an alcove {w + e1 + e2:.1f} x {d - j:.1f} m")
        elif kind == "notch":
            h = rng.uniform(0.5, 1.5)
            points += [at(s), at(s, h), at(s + w, h), at(s + w)]
            words.append(f"a notch {w:.1f} m wide standing {h:.1f} m into the room")
        else:  # arc
            sag = rng.uniform(0.3, w / 2) * (1 if rng.random() < 0.5 else -1)
            segs = int(rng.integers(8, 13))
            points += [at(s), *_arc(at(s), at(s + w), sag, n, segs), at(s + w)]
            radius = (w ** 2 / 4 + sag ** 2) / (2 * abs(sag))
            words.append(f"a curved wall (R = {radius:.1f} m, {segs} segments) bulging {'in' if sag > 0 else 'out'}")
        t_free = s + w + _EXTRA.get(kind, 0.0)
    free.append((t_free, length))
    return points, [(a + u * t0, a + u * t1, u, n) for t0, t1 in free], words


def _pillar(rng: np.random.Generator, anchor: np.ndarray, u: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, str]:
    """A solid pillar standing off the wall at ``anchor`` (direction u, inward n): square or round."""
    gap = rng.uniform(1.4, 2.2)
    if rng.random() < 0.5:
        side = rng.uniform(0.4, 0.8)
        c = anchor + n * (gap + side / 2)
        pts = [c + side / 2 * (sx * u + sy * n) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        return np.stack(pts), f"a square pillar ({side:.2f} m) {gap:.1f} m off a wall"
    radius = rng.uniform(0.25, 0.45)
    c = anchor + n * (gap + radius)
    return np.stack([c + radius * _u(2 * math.pi * k / 8 + math.pi / 8) for k in range(8)]), \
        f"a round pillar (R = {radius:.2f} m, 8 sides) {gap:.1f} m off a wall"


def chamfer(poly: np.ndarray, size: float, convex_turn: float, min_turn_deg: float = 60.0) -> np.ndarray:
    """The closed polyline ``poly`` [N, 2] with each corner where the robot's wall turns away from it
    cut off: the vertex is replaced by two points ``size`` m back along the edge before it and on along
    the edge after it (at most 0.45 of either edge). ``convex_turn`` is the sign of the turn (z of
    the cross product of the edges) at such a corner: -1 on a room's counter-clockwise boundary (a
    corner that juts into the room), +1 round a counter-clockwise pillar. Only turns of at least
    ``min_turn_deg`` are cut (a 90-degree corner becomes two 45-degree ones, as in the training world)."""
    out = []
    n = len(poly)
    for k in range(n):
        prev, v, nxt = poly[k - 1], poly[k], poly[(k + 1) % n]
        e_in, e_out = v - prev, nxt - v
        l_in, l_out = float(np.linalg.norm(e_in)), float(np.linalg.norm(e_out))
        cross = e_in[0] * e_out[1] - e_in[1] * e_out[0]
        turn = math.degrees(math.acos(float(np.clip(np.dot(e_in, e_out) / (l_in * l_out), -1.0, 1.0))))
        if np.sign(cross) == convex_turn and turn >= min_turn_deg:
            c = min(size, 0.45 * l_in, 0.45 * l_out)
            out += [v - e_in / l_in * c, v + e_out / l_out * c]
        else:
            out.append(v)
    return np.stack(out)


def draw_room(rng: np.random.Generator, required: str | None = None, poses: int = 4) -> Room:
    """Draw one room (not yet checked): a base polygon, features on its edges (``required`` among them),
    pillars, and up to ``poses`` start poses at the middle of the longest free stretches of wall."""
    poly = _base_polygon(rng)
    angles = _interior_angles(poly)
    n_edges = len(poly)
    kinds = [required] if required else []
    kinds += [str(k) for k in rng.choice(FEATURES, size=int(rng.integers(2, 5)))]
    margin = lambda deg: max(1.3, 1.1 / math.tan(math.radians(deg) / 2))  # noqa: E731 - acute corners need more
    margins = [(margin(angles[e]), margin(angles[(e + 1) % n_edges])) for e in range(n_edges)]
    room_left = [float(np.linalg.norm(poly[(e + 1) % n_edges] - poly[e])) - sum(margins[e]) + _GAP
                 for e in range(n_edges)]
    edge_kinds: list[list[tuple[str, float]]] = [[] for _ in range(n_edges)]
    pillars_wanted = 0
    for kind in kinds:
        if kind == "pillar":
            pillars_wanted += 1
            continue
        width = float(rng.uniform(*SPAN[kind]))
        first = int(rng.integers(n_edges))
        for e in [(first + k) % n_edges for k in range(n_edges)]:  # the drawn edge, else the next that has room
            if room_left[e] >= _needed(kind, width):
                edge_kinds[e].append((kind, width))
                room_left[e] -= _needed(kind, width)
                break
    boundary, stretches, words = [], [], []
    for e in range(n_edges):
        a, b = poly[e], poly[(e + 1) % n_edges]
        pts, free, w = _edge_features(rng, a, b, margins[e], edge_kinds[e])
        boundary += [a, *pts]
        stretches += free
        words += w
    pillars = []
    stretches.sort(key=lambda s: -float(np.linalg.norm(s[1] - s[0])))
    for p0, p1, u, n in stretches[:pillars_wanted]:
        if np.linalg.norm(p1 - p0) < 2.0:
            continue
        pts, w = _pillar(rng, (p0 + p1) / 2, u, n)
        pillars.append(pts)
        words.append(w)
    starts = []
    for p0, p1, u, n in stretches:
        if len(starts) == poses:
            break
        if np.linalg.norm(p1 - p0) >= 2.4:
            where = (p0 + p1) / 2 + n * WALL_OFFSET
            if all(np.linalg.norm(where - q[:2]) > 3.0 for q in starts):
                starts.append(np.array([*where, math.atan2(u[1], u[0])]))
    corners = [round(float(x), 1) for x in angles]
    words.insert(0, f"corners of {', '.join(f'{c:g}' for c in corners)} deg")
    return Room(np.stack(boundary), pillars, np.stack(starts) if starts else np.zeros((0, 3)), words, corners)


# ----------------------------------------------------------------------------------------- YAML


def _num(v: float) -> str:
    text = f"{round(float(v), 3) + 0.0:.3f}"
    return "0.000" if text == "-0.000" else text


def _points(pts: np.ndarray, indent: str) -> str:
    return "".join(f"{indent}- [{_num(x)}, {_num(y)}]\n" for x, y in pts)


def room_yaml(room: Room, name: str, description: str) -> str:
    """The world file of ``room``: fixed key order and number format (mm, 0.1 deg)."""
    text = f"name: {name}\ndescription: >\n  {description}\nwalls:\n"
    text += "  - name: outer boundary\n    closed: true\n    points:\n" + _points(room.boundary, "      ")
    for k, pillar in enumerate(room.pillars):
        text += f"  - name: pillar {k + 1}\n    closed: true\n    solid: true\n    points:\n" + _points(pillar, "      ")
    text += "start_poses:  # [x, y, heading_deg], 0.5 m (sonar reading) from the wall on the right\n"
    for x, y, h in room.start_poses:
        deg = f"{round(math.degrees(h), 1) + 0.0:.1f}"
        text += f"  - [{_num(x)}, {_num(y)}, {'0.0' if deg == '-0.0' else deg}]\n"
    return text


def _clearance_fault(world: World) -> str | None:
    """Where two walls that are not neighbours along the boundary (less than ``NEAR_ALONG`` m of wall
    between them) come closer than ``CLEARANCE``, or None."""
    segs, owner, lo, hi, per = [], [], [], [], []
    for w, wall in enumerate(world.walls):
        s = wall.segments
        lengths = np.linalg.norm(s[:, 2:] - s[:, :2], axis=1)
        ends = np.cumsum(lengths)
        segs.append(s)
        owner += [w] * len(s)
        lo.append(ends - lengths)
        hi.append(ends)
        per += [float(ends[-1])] * len(s)
    segs, owner = np.vstack(segs), np.array(owner)
    lo, hi, per = np.concatenate(lo), np.concatenate(hi), np.array(per)
    # wall between segments i and j along their closed wall, either way round
    gap = np.maximum(lo[None, :] - hi[:, None], lo[:, None] - hi[None, :]).clip(min=0.0)
    gap = np.minimum(gap, (per[:, None] - (np.maximum(hi[:, None], hi[None, :]) - np.minimum(lo[:, None], lo[None, :])))
                     .clip(min=0.0))
    near = (owner[:, None] == owner[None, :]) & (gap < NEAR_ALONG)
    # the distance of two segments that do not cross is that of an end point of one to the other
    d = np.minimum(point_segment_distance(segs[:, :2], segs), point_segment_distance(segs[:, 2:], segs))
    d = np.minimum(d, d.T)
    bad = (d < CLEARANCE) & ~near
    if bad.any():
        i, j = np.argwhere(bad)[0]
        return f"walls {segs[i].round(2).tolist()} and {segs[j].round(2).tolist()} are {d[i, j]:.2f} m apart"
    return None


def generate_room(seed: int, index: int, name: str | None = None,
                  prove: Callable[[str, int], bool] | None = None, poses: int = 4,
                  chamfer_m: float = 0.0) -> tuple[str, World, dict]:
    """Room ``index`` of ``seed``: (YAML text, its world, info) for the first attempt that the world loader,
    the clearance rule and ``prove`` ((YAML text, attempt) -> feasible; None: no proof) accept. With
    ``chamfer_m`` > 0 every corner that juts towards the robot (doorway jambs, notches, square pillars)
    is cut off by :func:`chamfer` (the same draws: only those corners differ)."""
    name = name or f"gen-{seed}-{index:03d}"
    required = FEATURES[index % len(FEATURES)]
    rejected: dict[str, int] = {}
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([seed, index, attempt])
        room = draw_room(rng, required=required, poses=poses)
        cut = ""
        if chamfer_m > 0:
            room.boundary = chamfer(room.boundary, chamfer_m, -1)
            room.pillars = [chamfer(p, chamfer_m, +1) for p in room.pillars]
            cut = f" --chamfer {chamfer_m:g}"
        description = (f"A procedural room (torch-garl worlds generate --seed {seed}{cut}, room {index}, attempt "
                       f"{attempt}): " + "; ".join(room.features) + ".")
        text = room_yaml(room, name, description)
        if len(room.start_poses) == 0:
            rejected["no start pose"] = rejected.get("no start pose", 0) + 1
            continue
        try:
            world = parse_world(read_yaml(f"{name}.yaml", WorldError, text=text))
        except WorldError:
            rejected["invalid"] = rejected.get("invalid", 0) + 1
            continue
        if _clearance_fault(world) is not None:
            rejected["clearance"] = rejected.get("clearance", 0) + 1
            continue
        if prove is not None and not prove(text, attempt):
            rejected["proof"] = rejected.get("proof", 0) + 1
            continue
        return text, world, {"name": name, "attempt": attempt, "rejected": rejected, "features": room.features,
                             "corners_deg": room.corners_deg}
    raise TorchGarlError(f"worlds generate: room {index} of seed {seed}: no valid, feasible room in {MAX_ATTEMPTS} "
                         f"attempts (rejected: {rejected})")


def generate_suite(seed: int, out: str | Path, count: int, render: bool = False, minutes: float = 10.0,
                   progress: Callable[[dict], None] | None = None, profile: str = "ideal",
                   chamfer_m: float = 0.0, proof_seeds: int = 1) -> list[dict]:
    """Write ``count`` rooms of ``seed`` to ``out``/room-NNN.yaml (and .png with ``render``), each proved
    feasible for ``minutes`` per start pose (:func:`torch_garl.worlds.feasibility.prove_world`, with ``profile``
    sonar: ideal by default; ``"noisy"`` keeps only rooms the proof's controller drives without a failure
    through the noisy sonar too, with seeds 0 .. ``proof_seeds`` - 1 of its noise: one seed by default,
    and a room one noise draw lets through may still trap the controller under another, so a suite
    meant to measure against the controller's own 0 failures wants several); ``chamfer_m`` > 0 cuts off
    the corners that jut towards the robot (:func:`generate_room`). ``out``/suite.json lists the rooms
    with their proofs. Returns the rooms' info."""
    if proof_seeds < 1:
        raise TorchGarlError(f"worlds generate: proof_seeds must be >= 1, found {proof_seeds}")
    seeds = range(proof_seeds if profile != "ideal" else 1)  # ideal sonar draws no noise: one proof says all

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rooms = []
    for i in range(count):
        path = out / f"room-{i:03d}.yaml"
        proofs = []

        def prove(text: str, attempt: int) -> bool:
            trial = out / f".room-{i:03d}-attempt-{attempt}.yaml"  # a path of its own: the loader caches by path
            trial.write_bytes(text.encode("utf-8"))
            try:
                for noise in seeds:  # stop at the first noise seed that fails
                    proofs.append(prove_world(trial, minutes=minutes, profile=profile, seed=noise))
                    if not proofs[-1].feasible:
                        break
            finally:
                trial.unlink()
            return proofs[-1].feasible

        text, world, info = generate_room(seed, i, prove=prove, chamfer_m=chamfer_m)
        path.write_bytes(text.encode("utf-8"))
        info["file"] = path.name
        p = proofs[-1]
        info["proof"] = {"controller": p.controller, "profile": p.profile, "minutes": p.minutes, "failures": p.failures,
                         "steps_per_start_pose": p.steps}
        if len(seeds) > 1:
            info["proof"]["noise_seeds"] = len(seeds)
        if render:

            render_png(out / f"room-{i:03d}.png", world, title=f"{world.name} ({len(world.start_poses)} start poses)")
        rooms.append(info)
        if progress is not None:
            progress(info)
    suite = {"seed": seed, "count": count, "proof_minutes": minutes, "rooms": rooms}
    if profile != "ideal":  # suites of the defaults keep the file they always had
        suite["proof_profile"] = profile
    if chamfer_m > 0:
        suite["chamfer_m"] = chamfer_m
    if len(seeds) > 1:
        suite["proof_seeds"] = len(seeds)
    (out / "suite.json").write_bytes((json.dumps(suite, indent=2, sort_keys=True) + "\n").encode("utf-8"))
    return rooms
