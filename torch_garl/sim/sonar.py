"""Batched sonar: a ring of transducers, each a cone of rays, cast against wall segments at once.

All rays of all robots are intersected with all segments in one NumPy computation built on three
matrix products (:class:`RayCaster`); :func:`cast_rays_pymunk` is the one-query-per-ray reference
it is checked and benchmarked against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np
import torch

from .nomad import SONAR_CONE_DEG, SONAR_MAX_RANGE, SONAR_MIN_RANGE, SONAR_MOUNT_RADIUS, SONAR_RAYS, SONARS

__all__ = ["SonarModel", "RayCaster", "NOISE_BOUND", "cast_rays_pymunk"]

NOISE_BOUND = 10.0
"""The most |n| of a standard normal draw of the sonar noise can reach, with room to spare: torch's
float64 ``randn`` takes Box-Muller on uniforms of 53 bits, so |n| <= sqrt(-2 ln 2^-53) = 8.57."""


@dataclass(frozen=True)
class SonarModel:
    """The Nomad 200 sonar ring (protocol §1). Angles are relative to the heading, CCW positive.

    ``specular_deg``, ``noise_sigma``, ``quantum`` and ``outlier_prob`` are the ``noisy`` profile's
    realism; 0 switches each off (the ``ideal`` profile has all four off).
    """

    count: int = SONARS
    mount_radius: float = SONAR_MOUNT_RADIUS
    cone_deg: float = SONAR_CONE_DEG
    rays: int = SONAR_RAYS
    min_range: float = SONAR_MIN_RANGE
    max_range: float = SONAR_MAX_RANGE
    specular_deg: float = 0.0
    noise_sigma: float = 0.0
    quantum: float = 0.0
    outlier_prob: float = 0.0

    @cached_property
    def sensor_angles(self) -> np.ndarray:
        """[count] mounting angles in radians; sonar 0 at the front, numbered CCW."""
        return np.arange(self.count) * (2 * math.pi / self.count)

    @cached_property
    def ray_offsets(self) -> np.ndarray:
        """[rays] angles of the rays within one cone, relative to its axis."""
        if self.rays == 1:
            return np.zeros(1)
        return np.radians(np.linspace(-self.cone_deg / 2, self.cone_deg / 2, self.rays))

    def geometry(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Transducer origins [B, count, 2] and absolute ray angles [B, count, rays] for poses [B, 3]."""
        axis = poses[:, 2:3] + self.sensor_angles[None, :]  # [B, count]
        origins = poses[:, None, :2] + self.mount_radius * np.stack([np.cos(axis), np.sin(axis)], -1)
        angles = axis[..., None] + self.ray_offsets[None, None, :]
        return origins, angles

    @property
    def reach(self) -> float:
        """m: a first hit farther than this reads ``max_range`` whatever the noise draws (a Gaussian
        factor of at least 1 - NOISE_BOUND·noise_sigma, a quantisation step, a 1 % margin),
        as no hit does; inf where the noise could bring any hit within range."""
        shrink = 1.0 - self.noise_sigma * NOISE_BOUND
        return 1.01 * (self.max_range + self.quantum) / shrink if shrink > 0 else math.inf

    def caster(self, segments: np.ndarray, dtype=np.float32, rooms: Sequence[np.ndarray] = ()) -> "RayCaster":
        """A :class:`RayCaster` for this ring among ``segments`` [S, 4] (``dtype``: see :class:`RayCaster`).
        ``rooms``: the segment rows of each room of a world set (see :class:`RayCaster`'s ``rooms``);
        a robot in a room then casts only against the walls within :attr:`reach` of it."""
        axis = self.sensor_angles
        origins = self.mount_radius * np.stack([np.cos(axis), np.sin(axis)], -1)
        return RayCaster(origins, axis[:, None] + self.ray_offsets[None, :], segments, dtype=dtype,
                         rooms=rooms, reach=self.reach + self.mount_radius)

    def read(self, poses: np.ndarray, caster: "RayCaster",
             generator: torch.Generator | Sequence[torch.Generator] | None = None,
             cast: np.ndarray | None = None) -> np.ndarray:
        """Readings [B, count] in metres for poses [B, 3], casting with ``caster`` (see :meth:`caster`).

        A reading is the nearest valid ray hit of the cone, clamped to [min_range, max_range];
        no valid hit reads max_range. With realism on, a ray meeting its first surface at more than
        ``specular_deg`` from the normal is lost, then Gaussian noise (sigma = noise_sigma x range),
        quantisation to ``quantum`` and outliers at max range are applied, drawing from ``generator``:
        one generator for every row, or a sequence of one per group of rows (one per row, or G for G equal
        groups: group g draws from ``generator[g]`` what a read of its rows alone would draw from it).

        ``cast`` ([B] bool, default every row): the rows whose rays are cast. The others read as no echo
        would (readings for the caller to drop) but draw their noise all the same, so that each cast row
        reads what it reads in a read of every row: its own cast, in the dtype of a cast of all B rows,
        and its own draws of the same streams.
        """
        cos_min = math.cos(math.radians(self.specular_deg)) if self.specular_deg > 0 else None
        if cast is None:
            reading = caster.cast(poses, cos_min).min(axis=-1).astype(np.float64)  # inf: no echo
        else:
            reading = np.full((poses.shape[0], self.count), np.inf)
            if cast.any():
                reading[cast] = caster.cast(poses[cast], cos_min, rows=poses.shape[0]).min(axis=-1)
        if self.noise_sigma > 0:
            noise = _draw(torch.randn, reading.shape, generator)
            reading *= 1.0 + self.noise_sigma * noise
        if self.quantum > 0:
            reading = np.rint(reading * (1.0 / self.quantum)) * self.quantum
        reading = np.minimum(np.maximum(reading, self.min_range), self.max_range)
        if self.outlier_prob > 0:
            lost = _draw(torch.rand, reading.shape, generator) < self.outlier_prob
            np.putmask(reading, lost, self.max_range)
        return reading


def _draw(sample, shape: tuple[int, int], generator) -> np.ndarray:
    """[B, K] float64 draws of ``sample`` (``torch.randn``, ``torch.rand``) from one generator, or, from a
    sequence of G generators (G dividing B), rows g·B/G .. (g + 1)·B/G - 1 from ``generator[g]`` as one
    [B/G, K] draw (each group of rows as a B/G-row read draws from its own)."""
    if generator is None or isinstance(generator, torch.Generator):
        return sample(shape, generator=generator, dtype=torch.float64).numpy()
    if not len(generator) or shape[0] % len(generator):
        if not len(generator) and not shape[0]:
            return np.empty(shape)
        raise ValueError(f"sonar noise: {len(generator)} generators for {shape[0]} rows")
    rows = (shape[0] // len(generator), shape[1])
    if len(generator) == 1:  # (one group: its draw, without a concatenation)
        return sample(rows, generator=generator[0], dtype=torch.float64).numpy()
    return torch.cat([sample(rows, generator=g, dtype=torch.float64) for g in generator]).numpy()


class RayCaster:
    """First hits of a fixed fan of rays, carried by B robots, on fixed wall segments.

    The rays are given in the robot frame: origins [K, 2] and angles [K, R] (R rays per origin).
    :meth:`cast` moves the *segments* into each robot's frame instead of moving the rays, so that
    everything per ray is a constant and all B × S × K·R intersections come from three matrix
    products and a few element-wise operations, reduced over the segment axis. With ray p + t·d and
    segment q + u·s: t = (q − p) × s / (d × s), u = (q − p) × d / (d × s); a hit needs t > 0 and
    0 ≤ u ≤ 1. Computed in float32 (errors of a few µm); :func:`cast_rays_pymunk` is the reference.

    With ``rooms`` (the segment rows of each room of a world set, its rooms far apart) and ``reach``, a
    robot whose centre lies within a room's walls' bounding box casts only against the segments whose
    bounding boxes come within ``reach`` of that box (its own room's): a hit beyond ``reach`` of the
    robot's centre reads what no hit reads (:attr:`SonarModel.reach`, to which the transducers'
    mounting radius is added), so the readings are the same, and a step in a world set of W rooms
    casts against about one room's walls instead of W rooms'. The distances of the segments kept are
    those of the whole cast (the same element-wise operations and products, of the same batch
    dtype); a robot outside every room's box casts against every segment.
    """

    _J = np.array([[0.0, 1.0], [-1.0, 0.0]])  # xy @ _J = (-y, x), the perpendicular
    LARGE_BATCH = 16  # a float32 caster computes in float32 from this batch size on, below in float64
    PASS_BYTES = 368 * 1024
    """The most bytes of one [robots, S, K·R] temporary of a pass of the cast (:meth:`passes`): on the
    project's machine a pass of 392-460 KB or more costs three to four times as much a robot (float32
    from about 392 KB, float64 from about 450 KB; benchmarks/README.md, thirteenth session), and up
    to it one pass costs less than two; 368 KB keeps a margin below the first cliff, and a batch of 19
    runs (float64, the training world) in one pass. In large batches one pass over every robot costs
    several times as much (benchmarks/cast_passes.py)."""

    def __init__(self, origins: np.ndarray, angles: np.ndarray, segments: np.ndarray, dtype=np.float32,
                 rooms: Sequence[np.ndarray] = (), reach: float = math.inf):
        # float32 halves the memory traffic of large batches; float64 spares small ones the casts
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        q, s = seg[:, 0:2], seg[:, 2:4] - seg[:, 0:2]
        self.segments = seg
        self.s_perp = np.column_stack([s[:, 1], -s[:, 0]])  # [S, 2]: s_perp @ v = v × s
        self.q_perp = np.column_stack([-q[:, 1], q[:, 0]])  # [S, 2]: q_perp @ v = q × v
        self.q_cross_s = (q[:, 0] * s[:, 1] - q[:, 1] * s[:, 0])[:, None]  # [S, 1]
        angles = np.asarray(angles, dtype=np.float64)
        self.K, self.R = angles.shape
        p = np.repeat(np.asarray(origins, dtype=np.float64), self.R, axis=0)  # [K·R, 2]
        d = np.stack([np.cos(angles), np.sin(angles)], -1).reshape(-1, 2)  # [K·R, 2]
        ray = {
            "origins_t": np.asarray(origins, dtype=np.float64).T,  # [2, K]
            "directions_t": d.T,  # [2, K·R]
            "p_cross_d": p[:, 0] * d[:, 1] - p[:, 1] * d[:, 0],  # [K·R]
            "length": np.linalg.norm(s, axis=1)[None, :, None],  # [1, S, 1]
        }
        self._rays = {dt: {k: np.ascontiguousarray(v, dtype=dt) for k, v in ray.items()} for dt in (np.float32, np.float64)}
        self._passes = {dt: max(1, self.PASS_BYTES // (len(seg) * self.K * self.R * np.dtype(dt).itemsize))
                        for dt in (np.float32, np.float64)}  # (see passes)
        self.large_batch = self.LARGE_BATCH if dtype == np.float32 else 1 << 62  # from this batch size on, compute in ``dtype``
        self.dtype = dtype
        self.boxes, self.near = _room_reach(seg, rooms, reach)
        self.room_casters = [RayCaster(origins, angles, seg[rows], dtype=dtype) for rows in self.near]

    def room_of(self, xy: np.ndarray) -> np.ndarray:
        """[B] int64: the room whose walls' bounding box holds each centre xy [B, 2] (the first, if
        several), -1 where none does (or the caster has no rooms)."""
        if not len(self.boxes):
            return np.full(len(xy), -1, dtype=np.int64)
        b = self.boxes
        inside = ((xy[:, None, 0] >= b[None, :, 0]) & (xy[:, None, 0] <= b[None, :, 2])
                  & (xy[:, None, 1] >= b[None, :, 1]) & (xy[:, None, 1] <= b[None, :, 3]))  # [B, W]
        return np.where(inside.any(1), inside.argmax(1), -1)

    def cast(self, poses: np.ndarray, cos_min: float | None = None, rows: int | None = None) -> np.ndarray:
        """Distances [B, K, R] along each ray to its first hit (inf: none) for poses [B, 3].

        With ``cos_min``, a ray whose first hit meets the surface with cos(incidence) < cos_min is
        lost (specular reflection) and reads inf. ``rows`` (default B): the batch this cast is part of,
        whose size picks the dtype (a read that casts only some of its rows: :meth:`SonarModel.read`).
        """
        dt = self.dtype if (poses.shape[0] if rows is None else rows) >= self.large_batch else np.float64
        if not self.room_casters:
            return self._cast(poses, cos_min, dt)
        room = self.room_of(poses[:, :2])
        out = np.empty((poses.shape[0], self.K, self.R), dtype=dt)
        for r in np.unique(room).tolist():
            rows = np.flatnonzero(room == r)
            caster = self if r < 0 else self.room_casters[r]
            out[rows] = caster._cast(poses[rows], cos_min, dt)
        return out

    def passes(self, dt) -> int:
        """Robots a pass of the cast takes in ``dt``: as many as keep a pass's [robots, S, K·R] temporaries
        within :attr:`PASS_BYTES` (at least one): 38 robots in float32 and 19 in float64 among the
        training world's 17 segments, 16 and 8 among the testing world's 40."""
        return self._passes[dt]

    def _cast(self, poses: np.ndarray, cos_min: float | None, dt) -> np.ndarray:
        """:meth:`cast` against every segment of this caster, computed in ``dt``, :meth:`passes` robots a
        pass: each robot's distances are the same whatever robots it goes with (every operation is
        element-wise or per robot), and a pass's temporaries stay in the CPU's cache."""
        B, chunk = poses.shape[0], self._passes[dt]
        if B <= chunk:
            return self._cast_rows(poses, cos_min, dt)
        out = np.empty((B, self.K, self.R), dtype=dt)
        for i in range(0, B, chunk):
            out[i:i + chunk] = self._cast_rows(poses[i:i + chunk], cos_min, dt)
        return out

    def _cast_rows(self, poses: np.ndarray, cos_min: float | None, dt) -> np.ndarray:
        """:meth:`_cast` of one pass."""
        B, K, R = poses.shape[0], self.K, self.R
        ray = self._rays[dt]
        c, sn = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        rot = np.empty((B, 2, 2))  # v_world @ rot = v_robot
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = c, -sn, sn, c
        xy = poses[:, :2]
        s_perp = (self.s_perp @ rot).astype(dt, copy=False)  # [B, S, 2], robot frame
        q_perp = ((self.q_perp - (xy @ self._J)[:, None, :]) @ rot).astype(dt, copy=False)  # [B, S, 2]
        # q × s - p × s per robot and segment, element-wise: a product over the batch (B columns) rounds one
        # robot's row otherwise alone (B = 1) than beside others, and each row must be the row alone
        sp = self.s_perp
        p_cross_s = sp[None, :, 0] * xy[:, 0, None] + sp[None, :, 1] * xy[:, 1, None]  # [B, S]
        q_cross_s = (self.q_cross_s[None, :, 0] - p_cross_s)[:, :, None].astype(dt, copy=False)  # [B, S, 1]
        den = s_perp @ ray["directions_t"]  # [B, S, K·R]   d × s
        num_t = q_cross_s - s_perp @ ray["origins_t"]  # [B, S, K]   (q - p) × s
        num_u = q_perp @ ray["directions_t"] - ray["p_cross_d"]  # [B, S, K·R]   (q - p) × d
        S = den.shape[1]
        # (below, temporaries are overwritten in place: the same operations, fewer passes over memory;
        # a ray parallel to a segment has d × s = 0, or a subnormal whose 1 / x overflows: t = ±inf, no hit)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = np.divide(1.0, den)
            t = np.multiply(num_t[..., None], inv.reshape(B, S, K, R)).reshape(B, S, K * R)
            u = np.multiply(num_u, inv, out=num_u)
            off = np.greater(np.abs(np.subtract(u, 0.5, out=u), out=u), 0.5)  # |u - 0.5| > 0.5
            hit = np.greater(np.greater(t, 0), off, out=off)  # t > 0 and not |u - 0.5| > 0.5
        # the nearest hit of each ray (inf: none), a minimum over the hits alone: no pass that writes inf
        # over the others first (the same minimum)
        first = np.minimum.reduce(t, axis=1, where=hit, initial=np.inf)  # [B, K·R]
        if cos_min is not None:  # lost if the nearest hit is a grazing one: |d × s| / |s| = cos(incidence)
            steep = np.greater_equal(np.abs(den, out=den), cos_min * ray["length"])
            grazing = np.greater(hit, steep, out=steep)  # a hit, and not |d × s| >= cos_min |s|
            first = np.where(np.minimum.reduce(t, axis=1, where=grazing, initial=np.inf) <= first, np.inf, first)
        return first.reshape(B, K, R)


def _room_reach(segments: np.ndarray, rooms: Sequence[np.ndarray], reach: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """For each room (its segment rows): the bounding box [4] of its segments (xmin, ymin, xmax,
    ymax) and the rows of the segments whose bounding boxes come within ``reach`` of it. No rooms
    (or ``reach`` inf): none."""
    if len(rooms) < 2 or not math.isfinite(reach):
        return np.zeros((0, 4)), []
    lo = np.minimum(segments[:, :2], segments[:, 2:])  # [S, 2] each segment's box
    hi = np.maximum(segments[:, :2], segments[:, 2:])
    boxes = np.array([np.concatenate([lo[rows].min(0), hi[rows].max(0)]) for rows in rooms])  # [W, 4]
    near = []
    for box in boxes:
        gap = np.maximum(np.maximum(box[None, :2] - hi, lo - box[None, 2:]), 0.0)  # [S, 2] box-to-box distance per axis
        rows = np.flatnonzero(np.hypot(gap[:, 0], gap[:, 1]) <= reach)
        near.append(rows if len(rows) > 1 else np.arange(len(segments)))  # (a product of one row rounds otherwise)
    return boxes, near


def cast_rays_pymunk(space, origins: np.ndarray, angles: np.ndarray, max_range: float, shape_filter,
                     incidence: bool = False):
    """Reference: one ``Space.segment_query_first`` per ray. origins [..., K, 2], angles [..., K, R].

    Returns distances [..., K, R] (inf: no hit within ``max_range``); with ``incidence`` also the
    cosine of the incidence angle at each hit (0 where none). ``shape_filter`` must exclude the
    robots' own shapes (pymunk 7 queries see every shape).
    """
    out = np.full(angles.shape, np.inf)
    cos = np.zeros(angles.shape)
    flat_o = origins.reshape(-1, 2)
    flat_a = angles.reshape(-1, angles.shape[-1])
    flat_out, flat_cos = out.reshape(-1, angles.shape[-1]), cos.reshape(-1, angles.shape[-1])
    for i in range(flat_a.shape[0]):
        ox, oy = float(flat_o[i, 0]), float(flat_o[i, 1])
        for j in range(flat_a.shape[1]):
            dx, dy = math.cos(flat_a[i, j]), math.sin(flat_a[i, j])
            hit = space.segment_query_first((ox, oy), (ox + max_range * dx, oy + max_range * dy), 0.0, shape_filter)
            if hit is not None:
                flat_out[i, j] = hit.alpha * max_range
                flat_cos[i, j] = abs(hit.normal.x * dx + hit.normal.y * dy)
    return (out, cos) if incidence else out
