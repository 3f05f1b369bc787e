"""Hand-written controllers that map sonar to an angular velocity: the scripted right-wall follower
used for data collection and demos (``WallFollower``), and the follower of the nearest echo on the
right (``NearestWallFollower``) that proves worlds feasible (protocol §1, ``torch_garl.worlds.feasibility``).
(The fuzzy controller of the support module is in ``advice``.)
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..sim.nomad import DRIVE_LIMIT, SONAR_MOUNT_RADIUS, SONARS, TARGET_DISTANCE

__all__ = ["WallFollower", "NearestWallFollower", "nearest_action", "sonar_hit_points", "nearest_echo", "echo_constants",
           "echo_core"]


def sonar_hit_points(sonar: torch.Tensor, index: int, mount_radius: float = SONAR_MOUNT_RADIUS,
                     count: int = SONARS) -> torch.Tensor:
    """Echo points [..., 2] of sonar ``index`` in the robot frame (x forward, y left), for sonar [..., count]."""
    angle = 2 * math.pi * index / count
    r = sonar[..., index] + mount_radius
    return torch.stack([r * math.cos(angle), r * math.sin(angle)], -1)


def nearest_action(omega: torch.Tensor, action_values: torch.Tensor) -> torch.Tensor:
    """Index [...] of the action in ``action_values`` [n] closest to ``omega`` [...] (rad/s)."""
    return (omega[..., None] - action_values).abs().argmin(-1)


class WallFollower(nn.Module):
    """A scripted right-wall follower: sonar [..., 16] (m) -> angular velocity [...] (rad/s).

    Proportional on the lateral distance error (sonars 12 and 13, so that it turns as soon as the
    wall ahead-right ends) and on the wall angle (from the echo points of sonars 11 and 13), plus a
    left turn that grows as a wall ahead (sonars 15, 0) comes closer; where the wall ends ahead-right
    (sonar 13 sees past it) it turns right, at ``corner_rate`` once sonar 12 sees past it too:
    omega = k_dist (D* - d_lat) + k_angle angle + k_front max(0, front_zone - d_front), clamped.
    """

    def __init__(self, target: float = TARGET_DISTANCE, k_dist: float = 1.6, k_angle: float = 1.2, k_front: float = 1.5,
                 front_zone: float = 1.0, corner_rate: float = math.radians(22), limit: float = DRIVE_LIMIT):
        super().__init__()
        self.target, self.k_dist, self.k_angle = target, k_dist, k_angle
        self.k_front, self.front_zone, self.corner_rate, self.limit = k_front, front_zone, corner_rate, limit

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        d_lat = torch.minimum(sonar[..., 12], sonar[..., 13] * math.cos(math.pi / 8))
        d_front = sonar[..., [15, 0]].amin(-1)  # a wall ahead or ahead-right: a concave corner
        wall = sonar_hit_points(sonar, 13) - sonar_hit_points(sonar, 11)  # back-right to front-right echo
        angle = torch.atan2(wall[..., 1], wall[..., 0])  # > 0: heading towards the wall
        seen = (sonar[..., 11] < 1.5) & (sonar[..., 13] < 1.5)
        angle = torch.where(seen, angle, torch.zeros_like(angle))
        omega = self.k_dist * (self.target - d_lat) + self.k_angle * angle
        ending = sonar[..., 13] > 1.3  # the wall ends ahead-right: a convex corner
        corner = torch.where(sonar[..., 12] < 1.2, 0.6 * self.corner_rate, self.corner_rate)
        omega = torch.where(ending, -corner, omega)
        omega = omega + self.k_front * (self.front_zone - d_front).clamp(min=0.0)
        return omega.clamp(-self.limit, self.limit)


RIGHT_AND_FRONT = (9, 10, 11, 12, 13, 14, 15, 0)
"""Sonars from -157.5 to 0 deg: where :class:`NearestWallFollower` looks for the wall to follow."""


_ECHO_CONSTANTS: dict = {}  # (n, dtype, device, candidates, lookahead, ahead_deg) -> nearest_echo's constant tensors
_NEIGHBOURS = (-1, 0, 1)  # the winner's neighbours and itself, for the parabola


def echo_constants(n: int, dtype, device, candidates, lookahead: float, ahead_deg: float):
    """nearest_echo's constants, each made by the ops that made it per call before (so the same values):
    the sonar axes [n] (rad), the lookahead that walls ahead are counted nearer by [n] (m), the candidates'
    indices [k] and the neighbour offsets [3]. Cached per argument set; made afresh while torch.export
    or torch.compile traces (a traced graph makes its own constants)."""
    key = None
    if not (torch.compiler.is_compiling() or torch.compiler.is_exporting()) and isinstance(candidates, (tuple, list)):
        key = (n, dtype, device, tuple(candidates), lookahead, ahead_deg)  # (per step: nothing built but the key)
        cached = _ECHO_CONSTANTS.get(key)
        if cached is not None:
            return cached
    angle = torch.arange(n, dtype=dtype, device=device) * (2 * math.pi / n)  # [n]
    cos = torch.cos(angle)
    ahead = lookahead * torch.where(cos >= math.cos(math.radians(ahead_deg)) - 1e-6, cos, 0.0)  # walls ahead nearer
    constants = (angle, ahead, torch.as_tensor(candidates, device=device), torch.tensor(_NEIGHBOURS, device=device))
    if key is not None:
        _ECHO_CONSTANTS[key] = constants
    return constants


def nearest_echo(sonar: torch.Tensor, candidates=RIGHT_AND_FRONT, mount_radius: float = SONAR_MOUNT_RADIUS,
                 lookahead: float = 0.3, ahead_deg: float = 22.5) -> tuple[torch.Tensor, torch.Tensor]:
    """The nearest echo among sonars ``candidates``, from sonar [..., n] (m): ``(direction, rho)``, each [...].

    ``rho`` is the echo's distance from the robot centre (reading + ``mount_radius``); ``direction``
    (rad, robot frame, 0 ahead, CCW positive) is the winning sonar's axis, moved towards the nearer of
    its neighbours by a parabola through the three readings (half a sonar spacing at most). A wall
    ahead (sonars within ``ahead_deg`` of the heading: 15, 0, 1) counts as nearer by ``lookahead`` ·
    cos(angle) m, so the robot starts turning before it reaches a wall it must turn away from."""
    n = sonar.shape[-1]
    return echo_core(sonar, *echo_constants(n, sonar.dtype, sonar.device, candidates, lookahead, ahead_deg),
                     mount_radius, 2 * math.pi / n)


def echo_core(sonar: torch.Tensor, angle: torch.Tensor, ahead: torch.Tensor, index: torch.Tensor,
              neighbours: torch.Tensor, mount_radius: float, step: float) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`nearest_echo` on its constants (:func:`echo_constants`; ``step`` the sonar spacing, rad),
    written so that TorchScript compiles it: the derived features' per-step path runs it scripted
    (:func:`~torch_garl.perception.som.derived_features`), the same ATen kernels on the same tensors."""
    n = sonar.size(-1)
    rho = sonar + mount_radius
    seen = rho - ahead
    i = index[seen.index_select(-1, index).argmin(-1)]  # [...]
    three = seen.gather(-1, (i.unsqueeze(-1) + neighbours) % n)
    r_prev, r0, r_next = three[..., 0], three[..., 1], three[..., 2]
    curve = r_prev - 2 * r0 + r_next
    bent = curve.abs() > 1e-6
    shift = torch.where(bent, 0.5 * (r_prev - r_next) / curve.where(bent, 1.0), 0.0).clamp(-0.5, 0.5)
    direction = torch.remainder(angle[i] + shift * step + math.pi, 2 * math.pi) - math.pi
    return direction, rho.index_select(-1, index).amin(-1)


class NearestWallFollower(nn.Module):
    """A right-wall follower that keeps the nearest echo on its right: sonar [..., 16] (m) -> rad/s.

    The wall to follow is the nearest echo of sonars 9 .. 15 and 0 (:func:`nearest_echo`: from behind
    on the right to straight ahead; walls ahead look nearer by the lookahead, so concave corners are
    turned early): the robot turns so that this echo lies at -90 deg (its right) and at D* from the
    sonar ring, omega = k_heading · (direction + 90 deg) + k_dist · (D* + mount radius - rho), clamped
    to the drive limit. Round a convex corner the nearest echo is the corner itself, which the robot
    circles at D*; at an acute corner it cuts across at D* from both walls. With no echo within
    ``reach`` m it turns right at ``search`` rad/s to find the wall again. It sees nothing on its left,
    so a pillar there is passed, not followed. Unlike :class:`WallFollower` (the SOM data's
    follower), it is not used to collect data; it is the controller of the worlds' proof.
    """

    def __init__(self, target: float = TARGET_DISTANCE, k_heading: float = 1.5, k_dist: float = 2.0, lookahead: float = 0.3,
                 reach: float = 2.0, search: float = math.radians(20), mount_radius: float = SONAR_MOUNT_RADIUS,
                 limit: float = DRIVE_LIMIT):
        super().__init__()
        self.target, self.k_heading, self.k_dist, self.lookahead = target, k_heading, k_dist, lookahead
        self.reach, self.search, self.mount_radius, self.limit = reach, search, mount_radius, limit

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        direction, rho = nearest_echo(sonar, mount_radius=self.mount_radius, lookahead=self.lookahead)
        error = torch.remainder(direction + math.pi / 2 + math.pi, 2 * math.pi) - math.pi  # 0: the echo at -90 deg
        omega = self.k_heading * error + self.k_dist * (self.target + self.mount_radius - rho)
        omega = torch.where(rho - self.mount_radius < self.reach, omega, torch.full_like(omega, -self.search))
        return omega.clamp(-self.limit, self.limit)
