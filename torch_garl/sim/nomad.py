"""The Nomad 200's measures and the sonar profiles (protocol §1): the one place every layer takes them from.

Imports no torch: the command line's options and the config schema read these without loading it."""

from __future__ import annotations

import math

__all__ = ["ROBOT_RADIUS", "LINEAR_VELOCITY", "CONTROL_PERIOD", "DRIVE_LIMIT_DEG", "DRIVE_LIMIT", "ACTIONS_DEG",
           "SONARS", "SONAR_MOUNT_RADIUS", "SONAR_CONE_DEG", "SONAR_RAYS", "SONAR_MIN_RANGE", "SONAR_MAX_RANGE", "INCH",
           "SONAR_PROFILES", "DEFAULT_PROFILE", "RIGHT_SONARS", "FRONT_SONARS", "TARGET_DISTANCE", "steps_to_minutes",
           "minutes_to_steps"]

INCH = 0.0254
"""m: one inch (the noisy sonar's reading step; ``in`` of a ring description)."""

ROBOT_RADIUS = 0.265
"""m: the body circle (a 53 cm robot)."""

LINEAR_VELOCITY = 0.1524
"""m/s: the constant forward speed (6 inches per second; paper §5.1)."""

CONTROL_PERIOD = 0.3
"""s: one action per control period (paper §5.1); a step is 0.3 s of robot time."""

SONARS = 16
"""The transducers of the sonar ring, every 22.5°, sonar 0 straight ahead, numbered counter-clockwise."""

RIGHT_SONARS = (11, 12, 13)
"""The sonars on the right (-112.5, -90, -67.5°): ``d_right`` is the least of their readings (protocol §3)."""

FRONT_SONARS = (15, 0, 1)
"""The sonars ahead (-22.5, 0, +22.5°): ``d_front`` is the least of their readings (protocol §3)."""

SONAR_MOUNT_RADIUS = 0.2305
"""m: the sonar transducers from the robot's centre."""

SONAR_CONE_DEG = 25.0
"""°: the beam width of one transducer."""

SONAR_RAYS = 9
"""Rays cast across one beam (the simulator's sampling of the cone)."""

SONAR_MIN_RANGE = 0.15
"""m: the shortest reading."""

SONAR_MAX_RANGE = 6.5
"""m: the longest reading, also the reading when nothing echoes."""

DRIVE_LIMIT_DEG = 40.0
"""°/s: the largest angular velocity, the widest action of A."""

DRIVE_LIMIT = math.radians(DRIVE_LIMIT_DEG)
"""rad/s: :data:`DRIVE_LIMIT_DEG`; advice and the controllers are clamped to it."""

ACTIONS_DEG = tuple(DRIVE_LIMIT_DEG * k / 4 for k in range(-4, 5))
"""°/s: the default action set A, −40 … 40 in steps of 10 (up to :data:`DRIVE_LIMIT_DEG`), CCW positive."""

SONAR_PROFILES = ("ideal", "noisy")
"""``ideal``: exact ranges; ``noisy``: specular loss, Gaussian noise, 1-inch steps, outliers."""

DEFAULT_PROFILE = "noisy"
"""The sonar profile of every default: the configs, :func:`~torch_garl.perception.build.make_env`, the commands."""

TARGET_DISTANCE = 0.5
"""m: D*, the reading of the right-hand wall that wall following keeps: the target of the proof's
controllers, of the fuzzy advice and of the shaped reward, and the test's mean |d_right − D*|."""


def steps_to_minutes(steps, control_period: float):
    """Simulated minutes of ``steps`` control periods of ``control_period`` s (an int, a float or an array)."""
    return steps * control_period / 60.0


def minutes_to_steps(minutes: float, control_period: float) -> int:
    """The control periods of ``control_period`` s in ``minutes`` simulated minutes, rounded to the nearest."""
    return int(round(minutes * 60.0 / control_period))
