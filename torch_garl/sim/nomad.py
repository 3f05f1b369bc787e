"""The Nomad 200's measures and the sonar profiles (protocol §1): the one place every layer takes them from.

Imports no torch: the command line's options and the config schema read these without loading it."""

from __future__ import annotations

import math

__all__ = ["ROBOT_RADIUS", "SONARS", "SONAR_MOUNT_RADIUS", "DRIVE_LIMIT", "SONAR_PROFILES", "DEFAULT_PROFILE"]

ROBOT_RADIUS = 0.265
"""m: the body circle (a 53 cm robot)."""

SONARS = 16
"""The transducers of the sonar ring, every 22.5°, sonar 0 straight ahead, numbered counter-clockwise."""

SONAR_MOUNT_RADIUS = 0.2305
"""m: the sonar transducers from the robot's centre."""

DRIVE_LIMIT = math.radians(40.0)
"""rad/s: the largest angular velocity (40 °/s, the widest action of A); advice is clamped to it."""

SONAR_PROFILES = ("ideal", "noisy")
"""``ideal``: exact ranges; ``noisy``: specular loss, Gaussian noise, 1-inch steps, outliers."""

DEFAULT_PROFILE = "noisy"
"""The sonar profile of every default: the configs, :func:`~torch_garl.build.make_env`, the commands."""
