"""Worlds: walls as polylines in metres and start poses, read from YAML and validated.

Schema (``envs/README.md`` has the long form)::

    name: training                 # required, a string
    description: ...               # optional, a string
    walls:                         # required, at least one
      - points: [[x, y], ...]      # >= 2 points in metres (>= 3 when closed)
        closed: false              # optional: join the last point to the first
        solid: false               # optional, closed walls only: the inside is solid
        name: partition            # optional label
    start_poses:                   # required, at least one
      - [x, y, heading_deg]        # or {x: .., y: .., heading_deg: ..}; 0 deg = +x, CCW positive

No wall may cross itself (two of its segments meet, other than neighbours at their shared point, or
neighbours fold back on each other), and coordinates stay within ``MAX_COORD`` m of the origin.
Every start pose must lie inside the room (walls in every direction round it), be clear of every
wall by more than the robot's radius, outside every solid wall, and have a wall on its right
(within ``RIGHT_WALL_MAX`` m of the robot's centre).

A **world set** (``load_world`` of a list of worlds, or of a folder of world files) is one
:class:`World` whose rooms stand side by side along x, ``WORLD_GAP`` m apart: beyond the sonar's
reach, so a robot in one room never senses another. Its ``parts`` name the rooms; a reset draws a
room first, then one of that room's start poses (:class:`~torch_garl.rules.env.Nomad200Env`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import WorldError
from ..yamlio import YamlDoc, read_yaml
from .nomad import ROBOT_RADIUS
from .sonar import RayCaster
from .worldfiles import available_worlds, world_files, world_path  # where worlds are found (no torch there)

__all__ = [
    "Wall",
    "World",
    "load_world",
    "parse_world",
    "available_worlds",
    "world_path",
    "point_segment_distance",
    "ROBOT_RADIUS",
    "RIGHT_WALL_MAX",
    "MAX_COORD",
    "WORLD_GAP",
    "compose_worlds",
    "world_files",
    "world_label",
]

RIGHT_WALL_MAX = 2.0  # m, a start pose must see a wall this close on its right
MAX_COORD = 1e5  # m, the largest |x| or |y| of a wall point or a pose (beyond it float32 sonar loses mm)
WORLD_GAP = 10.0  # m between the rooms of a world set (more than the sonar's 6.5 m reach)
_ENCLOSURE_RAYS = 72  # directions probed round a pose: it is in the room when a wall lies in each
_TOP_KEYS = {"name", "description", "walls", "start_poses"}
_WALL_KEYS = {"points", "closed", "solid", "name"}
_POSE_KEYS = {"x", "y", "heading_deg"}


@dataclass(frozen=True)
class Wall:
    """One polyline wall. ``points`` [N, 2] in metres."""

    points: np.ndarray
    closed: bool = False
    solid: bool = False
    name: str | None = None

    @property
    def segments(self) -> np.ndarray:
        """[N - 1 (+1 if closed), 4] rows (x1, y1, x2, y2)."""
        pts = self.points
        if self.closed:
            pts = np.vstack([pts, pts[:1]])
        return np.hstack([pts[:-1], pts[1:]])


@dataclass(frozen=True)
class World:
    """A validated world. ``start_poses`` [K, 3] rows (x, y, heading in radians)."""

    name: str
    walls: tuple[Wall, ...]
    start_poses: np.ndarray
    description: str = ""
    source: str = "<memory>"
    parts: tuple[str, ...] = ()  # a world set: the names of its rooms, left to right (else empty)
    part_edges: np.ndarray | None = field(default=None, repr=False)  # [W - 1] x where room i + 1 begins
    start_parts: np.ndarray | None = field(default=None, repr=False)  # [K] the room of each start pose
    segments: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "segments", np.vstack([w.segments for w in self.walls]).astype(np.float64))

    @property
    def n_parts(self) -> int:
        """How many rooms: 1 for a plain world, W for a world set."""
        return max(1, len(self.parts))

    def part_of(self, xy: np.ndarray) -> np.ndarray:
        """[N] int64: the room (0 .. W - 1) each point [N, 2] is in; all 0 in a plain world."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.part_edges is None:
            return np.zeros(len(xy), dtype=np.int64)
        return np.searchsorted(self.part_edges, xy[:, 0], side="right").astype(np.int64)

    def room_segments(self) -> list[np.ndarray]:
        """The rows of :attr:`segments` in each room of a world set (by their midpoints), in room
        order; [] for a plain world."""
        if self.part_edges is None:
            return []
        room = self.part_of((self.segments[:, :2] + self.segments[:, 2:]) / 2)
        return [np.flatnonzero(room == i) for i in range(self.n_parts)]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of all walls."""
        pts = np.vstack([w.points for w in self.walls])
        return float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max())

    def inside_solid(self, xy: np.ndarray) -> np.ndarray:
        """[N] bool: which points [N, 2] lie inside a solid wall."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        inside = np.zeros(len(xy), dtype=bool)
        for wall in self.walls:
            if wall.solid:
                inside |= _point_in_polygon(xy, wall.points)
        return inside

    def enclosed(self, xy: np.ndarray) -> np.ndarray:
        """[N] bool: which points [N, 2] are in the room: a ray in each of 72 directions meets a wall."""
        return ~_escape_directions(np.atleast_2d(np.asarray(xy, dtype=np.float64)), self.segments).any(axis=1)

    def pose_fault(self, poses: np.ndarray, robot_radius: float = ROBOT_RADIUS) -> tuple[int, str] | None:
        """(row, what is wrong) of the first pose [N, 3] (x, y in metres, heading in radians) where the
        robot cannot stand, or None: a NaN or infinite value, |x|, |y| or |heading| beyond ``MAX_COORD``
        (m, rad), outside the room, inside a solid wall, or its body (radius ``robot_radius``) within
        reach of a wall."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        for i, pose in enumerate(poses):
            if not np.isfinite(pose).all():
                return i, f"pose ({pose[0]:g}, {pose[1]:g}, {pose[2]:g}) is not finite"
            if np.abs(pose[:2]).max() > MAX_COORD:
                return i, f"pose {_show(pose)} lies beyond {MAX_COORD:g} m of the origin"
            if abs(pose[2]) > MAX_COORD:
                return i, f"pose {_show(pose)}: heading {pose[2]:g} rad is beyond ±{MAX_COORD:g} rad"
        xy = poses[:, :2]
        escape = _escape_directions(xy, self.segments)
        inside = self.inside_solid(xy)
        dist = point_segment_distance(xy, self.segments).min(axis=1)
        for i, pose in enumerate(poses):
            if escape[i].any():
                angle = math.degrees(2 * math.pi * int(np.argmax(escape[i])) / _ENCLOSURE_RAYS)
                return i, (f"pose {_show(pose)} is outside the room: no wall in the direction {angle:g} deg "
                           f"(x: {_span(self.bounds[0], self.bounds[2])}, y: {_span(self.bounds[1], self.bounds[3])})")
            if inside[i]:
                return i, f"pose {_show(pose)} is inside a solid wall"
            if dist[i] <= robot_radius:
                return i, (f"pose {_show(pose)} is {dist[i]:.3f} m from a wall, within the robot's radius "
                           f"{robot_radius} m")
        return None


def _show(pose: np.ndarray) -> str:
    return f"({pose[0]:g}, {pose[1]:g})"


def _span(lo: float, hi: float) -> str:
    return f"{lo:g} .. {hi:g} m"


def _escape_directions(xy: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """[N, R] bool: for points [N, 2], the directions 2·pi·k / R (R = ``_ENCLOSURE_RAYS``) whose ray
    meets no segment [S, 4] at all (a hit at a segment's end point counts, within 1e-9)."""
    theta = 2 * math.pi * np.arange(_ENCLOSURE_RAYS) / _ENCLOSURE_RAYS
    d = np.stack([np.cos(theta), np.sin(theta)], -1)  # [R, 2]
    q, s = segments[:, 0:2], segments[:, 2:4] - segments[:, 0:2]  # [S, 2]
    qp = q[None, :, :] - xy[:, None, :]  # [N, S, 2]
    den = d[:, 0][None, None, :] * s[None, :, 1, None] - d[:, 1][None, None, :] * s[None, :, 0, None]  # [1, S, R]
    num_t = qp[..., 0:1] * s[None, :, 1, None] - qp[..., 1:2] * s[None, :, 0, None]  # [N, S, 1]
    num_u = qp[..., 0:1] * d[None, None, :, 1] - qp[..., 1:2] * d[None, None, :, 0]  # [N, S, R]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # den 0 or subnormal: parallel, no hit
        t, u = num_t / den, num_u / den
        hit = (den != 0) & (t > 0) & (u >= -1e-9) & (u <= 1 + 1e-9)
    return ~hit.any(axis=1)


def _first_crossing(seg: np.ndarray, closed: bool) -> tuple[int, int] | None:
    """(i, j), i < j, of the first two segments [N, 4] of one wall that meet where they should not:
    any two that touch, except neighbours at their shared point; neighbours that fold back."""
    n = len(seg)
    p, r = seg[:, 0:2], seg[:, 2:4] - seg[:, 0:2]
    length = np.linalg.norm(r, axis=1)

    def side(v, w):  # -1, 0, 1: on which side of directions v [M, 2] offsets w [M, 2] lie (0: on the line)
        v = np.broadcast_to(v, w.shape)
        x = v[:, 0] * w[:, 1] - v[:, 1] * w[:, 0]
        return np.where(np.abs(x) <= 1e-9 * np.linalg.norm(v, axis=1) * np.linalg.norm(w, axis=1), 0.0, np.sign(x))

    for i in range(n - 1):
        j = np.arange(i + 1, n)
        adjacent = (j == i + 1) | (closed & (i == 0) & (j == n - 1))
        a, b, c, e = p[i], p[i] + r[i], p[j], p[j] + r[j]  # segment i: a -> b; segments j: c -> e
        o1, o2, o3, o4 = side(r[i], c - a), side(r[i], e - a), side(r[j], a - c), side(r[j], b - c)
        meet = (o1 * o2 <= 0) & (o3 * o4 <= 0)
        collinear = (o1 == 0) & (o2 == 0)
        # collinear segments meet where their extents along segment i overlap (neighbours: by more than a point)
        t_c, t_e = (c - a) @ r[i] / length[i] ** 2, (e - a) @ r[i] / length[i] ** 2
        lo, hi = np.minimum(t_c, t_e), np.maximum(t_c, t_e)
        touch = (hi >= -1e-9) & (lo <= 1 + 1e-9)
        overlap = np.minimum(hi, 1.0) - np.maximum(lo, 0.0) > 1e-9
        bad = np.where(collinear, np.where(adjacent, overlap, touch), meet & ~adjacent)
        if bad.any():
            return i, int(j[np.argmax(bad)])
    return None


def point_segment_distance(xy: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance [N, S] from points [N, 2] to segments [S, 4]."""
    xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
    a = segments[None, :, 0:2]
    ab = segments[None, :, 2:4] - a
    ap = xy[:, None, :] - a
    denom = np.maximum((ab * ab).sum(-1), 1e-18)
    t = np.clip((ap * ab).sum(-1) / denom, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(xy[:, None, :] - closest, axis=-1)


def _point_in_polygon(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule: [N] bool for points [N, 2] inside polygon [M, 2]."""
    x, y = xy[:, 0:1], xy[:, 1:2]
    x1, y1 = poly[None, :, 0], poly[None, :, 1]
    x2, y2 = np.roll(poly, -1, axis=0)[None, :, 0], np.roll(poly, -1, axis=0)[None, :, 1]
    crosses = (y1 > y) != (y2 > y)
    # a level edge divides by 0, a nearly level one may overflow: only where the point's row misses it (crosses false)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        xint = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    return (crosses & (x < xint)).sum(axis=1) % 2 == 1


# ----------------------------------------------------------------------------------------- parsing


def _number(doc: YamlDoc, value, key) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WorldError(f"{doc.where(key)}: expected a number, found {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond the float range
        number = math.inf
    if not math.isfinite(number):
        raise WorldError(f"{doc.where(key)}: expected a finite number, found {value!r}")
    return number


def _flag(doc: YamlDoc, value, key) -> bool:
    if not isinstance(value, bool):
        raise WorldError(f"{doc.where(key)}: expected true or false, found {value!r}")
    return value


def _check_keys(doc: YamlDoc, mapping: dict, allowed: set, key) -> None:
    unknown = sorted(str(k) for k in mapping if k not in allowed)
    if unknown:
        where = doc.where(key + (unknown[0],)) if key or unknown else doc.where()
        raise WorldError(f"{where}: unknown key {unknown[0]!r}; allowed keys: {', '.join(sorted(allowed))}")


def _parse_wall(doc: YamlDoc, raw, i: int) -> Wall:
    key = ("walls", i)
    if not isinstance(raw, dict):
        raise WorldError(f"{doc.where(key)}: a wall must be a mapping with 'points', found {type(raw).__name__}")
    _check_keys(doc, raw, _WALL_KEYS, key)
    if "points" not in raw:
        raise WorldError(f"{doc.where(key)}: wall has no 'points'")
    pts_raw = raw["points"]
    if not isinstance(pts_raw, list):
        raise WorldError(f"{doc.where(key + ('points',))}: expected a list of [x, y] points, found {pts_raw!r}")
    closed = _flag(doc, raw.get("closed", False), key + ("closed",))
    solid = _flag(doc, raw.get("solid", False), key + ("solid",))
    name = raw.get("name")
    if name is not None and not isinstance(name, str):
        raise WorldError(f"{doc.where(key + ('name',))}: expected a string, found {name!r}")
    need = 3 if closed else 2
    if len(pts_raw) < need:
        kind = "a closed polyline" if closed else "a polyline"
        raise WorldError(
            f"{doc.where(key + ('points',))}: {kind} needs at least {need} points, found {len(pts_raw)}"
        )
    pts = []
    for j, p in enumerate(pts_raw):
        pkey = key + ("points", j)
        if not isinstance(p, list) or len(p) != 2:
            raise WorldError(f"{doc.where(pkey)}: a point must be [x, y], found {p!r}")
        pts.append([_number(doc, p[0], pkey), _number(doc, p[1], pkey)])
    arr = np.asarray(pts, dtype=np.float64)
    far = np.abs(arr).max(axis=1) > MAX_COORD
    if far.any():
        j = int(np.argmax(far))
        raise WorldError(f"{doc.where(key + ('points', j))}: point {pts[j]} lies beyond {MAX_COORD:g} m of the origin")
    seg_pts = np.vstack([arr, arr[:1]]) if closed else arr
    lengths = np.linalg.norm(np.diff(seg_pts, axis=0), axis=1)
    if (lengths < 1e-6).any():
        j = int(np.argmax(lengths < 1e-6))
        raise WorldError(f"{doc.where(key + ('points', j))}: zero-length segment (repeated point {pts[j]})")
    if solid and not closed:
        raise WorldError(f"{doc.where(key + ('solid',))}: only a closed wall can be solid")
    wall = Wall(points=arr, closed=closed, solid=solid, name=name)
    crossing = _first_crossing(wall.segments, closed)
    if crossing is not None:
        i, j = crossing
        n = len(pts)
        label = f"wall {name!r}" if name else "the wall"
        raise WorldError(f"{doc.where(key + ('points', j))}: {label} crosses itself: its segment {pts[j]} -> "
                         f"{pts[(j + 1) % n]} meets its segment {pts[i]} -> {pts[(i + 1) % n]}")
    return wall


def _parse_pose(doc: YamlDoc, raw, i: int) -> np.ndarray:
    key = ("start_poses", i)
    if isinstance(raw, dict):
        _check_keys(doc, raw, _POSE_KEYS, key)
        missing = sorted(_POSE_KEYS - set(raw))
        if missing:
            raise WorldError(f"{doc.where(key)}: start pose lacks {', '.join(missing)}")
        vals = [raw["x"], raw["y"], raw["heading_deg"]]
        keys = [key + (k,) for k in ("x", "y", "heading_deg")]
    elif isinstance(raw, list) and len(raw) == 3:
        vals, keys = raw, [key + (j,) for j in range(3)]
    else:
        raise WorldError(f"{doc.where(key)}: a start pose must be [x, y, heading_deg], found {raw!r}")
    x, y, h = (_number(doc, v, k) for v, k in zip(vals, keys))
    return np.array([x, y, math.radians(h)])


def parse_world(doc: YamlDoc, robot_radius: float = ROBOT_RADIUS) -> World:
    """Validate parsed YAML into a :class:`World`; every fault raises :class:`WorldError`."""
    data = doc.data
    if data is None:
        raise WorldError(f"{doc.source}: empty world file")
    if not isinstance(data, dict):
        raise WorldError(f"{doc.where()}: a world must be a mapping, found {type(data).__name__}")
    _check_keys(doc, data, _TOP_KEYS, ())
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise WorldError(f"{doc.where(('name',))}: expected a non-empty string 'name', found {name!r}")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise WorldError(f"{doc.where(('description',))}: expected a string, found {desc!r}")
    walls_raw = data.get("walls")
    if walls_raw is None or walls_raw == []:
        raise WorldError(f"{doc.where(('walls',))}: empty world: no walls")
    if not isinstance(walls_raw, list):
        raise WorldError(f"{doc.where(('walls',))}: expected a list of walls, found {walls_raw!r}")
    walls = tuple(_parse_wall(doc, w, i) for i, w in enumerate(walls_raw))
    poses_raw = data.get("start_poses")
    if not poses_raw:
        raise WorldError(f"{doc.where(('start_poses',))}: no start poses")
    if not isinstance(poses_raw, list):
        raise WorldError(f"{doc.where(('start_poses',))}: expected a list of poses, found {poses_raw!r}")
    poses = np.stack([_parse_pose(doc, p, i) for i, p in enumerate(poses_raw)])
    world = World(name=name, walls=walls, start_poses=poses, description=desc.strip(), source=doc.source)
    fault = world.pose_fault(poses, robot_radius)
    if fault is not None:
        raise WorldError(f"{doc.where(('start_poses', fault[0]))}: start {fault[1]}")
    right_hits = RayCaster(np.zeros((1, 2)), np.array([[-math.pi / 2]]), world.segments).cast(poses).reshape(-1)
    for i, pose in enumerate(poses):
        where = doc.where(("start_poses", i))
        right = right_hits[i]
        if right > RIGHT_WALL_MAX:
            raise WorldError(
                f"{where}: start pose ({pose[0]:g}, {pose[1]:g}, {math.degrees(pose[2]):g} deg) has no wall on "
                f"its right within {RIGHT_WALL_MAX} m (the robot follows the wall on its right)"
            )
    return world


# ----------------------------------------------------------------------------------------- lookup


_CACHE: dict[tuple, World] = {}


def world_label(spec) -> str:
    """A short name of a world spec: the stem of a world name or file, a folder's name, or the
    stems of a list joined by ``+``."""
    if isinstance(spec, World):
        return spec.name
    if isinstance(spec, (list, tuple)):
        return "+".join(world_label(s) for s in spec)
    p = Path(spec)
    return p.name if p.is_dir() else p.stem


def compose_worlds(worlds: list[World], name: str | None = None, source: str | None = None) -> World:
    """One world set of ``worlds`` [W >= 2]: room i is shifted along x so that it begins ``WORLD_GAP`` m
    after room i - 1 ends (y unchanged); walls keep their names, prefixed with their room's."""
    walls, poses, parts, edges, x_end = [], [], [], [], None
    for i, w in enumerate(worlds):
        x0, _, x1, _ = w.bounds
        shift = 0.0 if x_end is None else x_end + WORLD_GAP - x0
        if x_end is not None:
            edges.append(x_end + WORLD_GAP / 2)
        for wall in w.walls:
            label = f"{w.name}: {wall.name}" if wall.name else w.name
            walls.append(Wall(points=wall.points + np.array([shift, 0.0]), closed=wall.closed, solid=wall.solid,
                              name=label))
        poses.append(w.start_poses + np.array([shift, 0.0, 0.0]))
        parts.append(np.full(len(w.start_poses), i, dtype=np.int64))
        x_end = x1 + shift
    if x_end > MAX_COORD:
        raise WorldError(f"world set of {len(worlds)} worlds: {x_end:g} m wide, beyond MAX_COORD = {MAX_COORD:g} m")
    return World(name=name or "+".join(w.name for w in worlds), walls=tuple(walls), start_poses=np.vstack(poses),
                 description=f"a world set of {len(worlds)} rooms: {', '.join(w.name for w in worlds)}",
                 source=source or ", ".join(w.source for w in worlds), parts=tuple(w.name for w in worlds),
                 part_edges=np.asarray(edges, dtype=np.float64), start_parts=np.concatenate(parts))


def load_world(name_or_path, robot_radius: float = ROBOT_RADIUS) -> World:
    """Load and validate a world by name or path (a :class:`World` passes through); a list of names /
    paths, or a folder of world files, is a world set (:func:`compose_worlds`, rooms in the list's
    order or by file name)."""
    if isinstance(name_or_path, World):
        return name_or_path
    folder = not isinstance(name_or_path, (list, tuple)) and Path(name_or_path).is_dir()
    if folder or isinstance(name_or_path, (list, tuple)):
        specs = world_files(name_or_path) if folder else list(name_or_path)
        if not specs:
            raise WorldError("a world set needs at least one world, found []")
        worlds = [load_world(w, robot_radius) for w in specs]
        if len(worlds) == 1:
            return worlds[0]
        name = Path(name_or_path).resolve().name if folder else None
        key = ("set", name, tuple(id(w) for w in worlds))  # its rooms are cached, so their ids stay theirs
        if key not in _CACHE:
            _CACHE[key] = compose_worlds(worlds, name=name, source=str(name_or_path) if folder else None)
        return _CACHE[key]
    path = world_path(name_or_path)
    key = (str(path.resolve()), path.stat().st_mtime, robot_radius)
    if key not in _CACHE:
        _CACHE[key] = parse_world(read_yaml(path, WorldError), robot_radius=robot_radius)
    return _CACHE[key]
