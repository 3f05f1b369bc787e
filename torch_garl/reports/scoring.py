"""The test's diagnostics (protocol §7, issue 13): pure functions of test trajectories that tell a trap
(one place the controller cannot pass) from a bad controller (failures everywhere).

Conventions: ``pose`` [K, T, 3] is the pose each step starts from, ``next_pose`` [K, T, 3] the pose
after it, where the step's reward and failure are read (:mod:`torch_garl.rules.task`); a failure restarts
the robot, so ``pose[:, t + 1]`` differs from ``next_pose[:, t]`` where step t failed.
"""

from __future__ import annotations

import math

import numpy as np

from ..sim.world import Wall, World, point_segment_distance

__all__ = ["failure_sites", "longest_clean_run", "wall_followed", "room_centre", "laps", "unvisited_share",
           "FOLLOW_CONE_DEG", "SITE_RADIUS"]

SITE_RADIUS = 1.0  # m: failures within this distance of a site's first failure belong to that site
FOLLOW_CONE_DEG = 45.0  # a wall point counts as on the robot's right within this angle of its right side
_CHUNK = 128  # in-band poses a pass of wall_followed takes (consecutive steps: a short stretch of path)


def failure_sites(xy: np.ndarray, radius: float = SITE_RADIUS) -> tuple[np.ndarray, np.ndarray]:
    """Greedy clustering of failure positions ``xy`` [N, 2] (in the order given): each position joins
    the nearest site whose centre (the site's first failure) lies within ``radius``, else it opens a new
    site there. Returns (site centres [C, 2], failures per site [C]), in the order the sites opened.
    C is the number of distinct failure sites: the centres are more than ``radius`` apart."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    centres: list[np.ndarray] = []
    counts: list[int] = []
    for p in xy:
        if centres:
            d = np.linalg.norm(np.asarray(centres) - p, axis=1)
            j = int(d.argmin())
            if d[j] <= radius:
                counts[j] += 1
                continue
        centres.append(p)
        counts.append(1)
    return np.asarray(centres, dtype=np.float64).reshape(-1, 2), np.asarray(counts, dtype=np.int64)


def longest_clean_run(failure: np.ndarray) -> np.ndarray:
    """[K] the longest stretch of consecutive steps without a failure of each robot (``failure`` [K, T]
    bool); the failing step ends a stretch and is not part of it. A robot that never fails: T."""
    failure = np.asarray(failure, dtype=bool).reshape(-1, np.shape(failure)[-1])
    out = np.zeros(len(failure), dtype=np.int64)
    for k, row in enumerate(failure):
        idx = np.flatnonzero(row)
        bounds = np.concatenate([[-1], idx, [len(row)]])
        out[k] = int((np.diff(bounds) - 1).max())
    return out


def _wall_samples(world: World, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points along every wall segment (the midpoints of pieces at most ``spacing`` long) [M, 2] and
    the length each stands for [M]."""
    pts, lengths = [], []
    for x1, y1, x2, y2 in world.segments:
        length = math.hypot(x2 - x1, y2 - y1)
        n = max(1, math.ceil(length / spacing))
        t = (np.arange(n) + 0.5) / n
        pts.append(np.stack([x1 + t * (x2 - x1), y1 + t * (y2 - y1)], axis=1))
        lengths.append(np.full(n, length / n))
    return np.concatenate(pts), np.concatenate(lengths)


def wall_followed(world: World, poses: np.ndarray, in_band: np.ndarray, reach: float, spacing: float = 0.1,
                  cone_deg: float = FOLLOW_CONE_DEG) -> tuple[float, np.ndarray, np.ndarray]:
    """The share of the world's wall length that the robot followed within the reward band.

    Rule: every wall segment is cut into pieces at most ``spacing`` (0.1 m) long, each represented by
    its midpoint p. A piece counts as *followed* if at some in-band step (``in_band``: r = 0 after the
    step) the robot's centre c, at its pose after that step (x, y, heading h), had p within ``reach``
    (the reward band's far edge seen from the centre: ``d_right_max`` + the sonar mount radius) and on
    its right: the direction from c to p lies within ``cone_deg`` (45°) of the robot's right-hand
    direction (h − 90°). Walls are not treated as occluding each other. The share is the followed
    pieces' length over the total wall length.

    Args:
        poses: [N, 3] poses after the steps (x, y, heading in radians).
        in_band: [N] bool, the step's reward was 0.

    Returns (share in [0, 1], sample points [M, 2], followed [M] bool).
    """
    samples, lengths = _wall_samples(world, spacing)
    followed = np.zeros(len(samples), dtype=bool)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)[np.asarray(in_band, dtype=bool).reshape(-1)]
    cos_cone = math.cos(math.radians(cone_deg))
    for chunk in np.array_split(poses, max(1, math.ceil(len(poses) / _CHUNK))):
        if not len(chunk):
            continue
        # only the pieces within reach of the chunk's box can be within reach of one of its centres: a
        # piece farther on one axis is farther than reach from each (|p - c| >= |p_x - c_x| in floats too)
        lo, hi = chunk[:, :2].min(0), chunk[:, :2].max(0)
        near = np.flatnonzero(~((samples - hi > reach) | (lo - samples > reach)).any(1))
        if not len(near):
            continue
        d = samples[None, near, :] - chunk[:, None, :2]  # [n, M', 2], each element as over every piece
        dist = np.linalg.norm(d, axis=-1)
        right = np.stack([np.sin(chunk[:, 2]), -np.cos(chunk[:, 2])], axis=1)  # [n, 2]
        cos = (d * right[:, None, :]).sum(-1) / np.maximum(dist, 1e-12)
        followed[near] |= ((dist <= reach) & (cos >= cos_cone)).any(0)
    total = float(lengths.sum())
    return (float(lengths[followed].sum()) / total if total > 0 else 0.0), samples, followed


def room_centre(world: World, spacing: float = 0.1) -> np.ndarray:
    """[2] the point laps are counted around: the most open point of the room, i.e. of the grid points
    (``spacing`` apart) inside every closed, not solid wall and outside every solid wall, the one
    farthest from all walls. A robot that goes round the room along its walls encircles it; one that
    loops at a corner, or round a pillar, does not."""
    xmin, ymin, xmax, ymax = world.bounds
    gx, gy = np.meshgrid(np.arange(xmin, xmax + spacing / 2, spacing), np.arange(ymin, ymax + spacing / 2, spacing))
    xy = np.stack([gx.ravel(), gy.ravel()], axis=1)
    keep = ~world.inside_solid(xy)
    for wall in world.walls:
        if wall.closed and not wall.solid:  # inside its polygon: the same even-odd test as for a solid wall
            inside = World(name="room", walls=(Wall(wall.points, closed=True, solid=True),),
                           start_poses=world.start_poses).inside_solid(xy)
            keep &= inside
    if not keep.any():
        keep[:] = True
    xy = xy[keep]
    clearance = point_segment_distance(xy, world.segments).min(1)
    return xy[int(clearance.argmax())]


def laps(pose: np.ndarray, next_pose: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """[K] how many times each robot went round ``centre`` (counter-clockwise positive: the direction
    a robot following the wall on its right goes round a room), the winding number of its path.

    The path is p_0 → p'_0 → p_1 → p'_1 → … (``pose`` p_t [K, T, 3] and ``next_pose`` p'_t): the
    steps, and the jumps back to a restart pose after a failure, so a robot that fails at one place
    again and again, going back a little each time, makes no laps. Each leg adds its angle seen from
    ``centre`` (wrapped to (−π, π]); the sum over 2π is the count."""
    pts = np.stack([pose[..., :2], next_pose[..., :2]], axis=-2).reshape(pose.shape[0], -1, 2)  # [K, 2T, 2]
    ang = np.arctan2(pts[..., 1] - centre[1], pts[..., 0] - centre[0])
    step = np.angle(np.exp(1j * np.diff(ang, axis=1)))
    return step.sum(1) / (2 * math.pi)


def unvisited_share(states: np.ndarray, visits: np.ndarray) -> tuple[float, int, int]:
    """The share of test steps taken in SOM states that training never visited (``visits`` [S] the
    learning steps per state; ``states`` [...] the state each test step chose its action in), the
    number of distinct states the test met, and how many of those training never visited."""
    states = np.asarray(states, dtype=np.int64).ravel()
    unseen = np.asarray(visits).reshape(-1)[states] == 0
    met = np.unique(states)
    return (float(unseen.mean()) if len(states) else 0.0), int(len(met)), int((np.asarray(visits)[met] == 0).sum())
