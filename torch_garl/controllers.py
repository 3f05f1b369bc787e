"""Hand-written controllers that map sonar to an angular velocity: the scripted right-wall follower
used for data collection and demos. (The fuzzy controller of the support module is in ``advice``.)
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .sim.nomad import DRIVE_LIMIT, SONAR_MOUNT_RADIUS

__all__ = ["WallFollower", "nearest_action", "sonar_hit_points"]


def sonar_hit_points(sonar: torch.Tensor, index: int, mount_radius: float = SONAR_MOUNT_RADIUS, count: int = 16) -> torch.Tensor:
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

    def __init__(self, target: float = 0.5, k_dist: float = 1.6, k_angle: float = 1.2, k_front: float = 1.5,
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
