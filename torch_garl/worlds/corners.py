"""Rooms with one concave corner of a given angle (``torch-garl worlds corners``): the diagnosis of
where a right-wall follower fails by corner angle (issue 30).

A corner room is a kite: the corner ``A`` of the angle asked for at the origin, its two walls ``arm``
m long, each ending in a right angle (``B`` and ``D``, as the training world's corners), closed by
two walls that meet at ``C`` in an obtuse angle (180 deg - angle). At 90 deg it is an ``arm`` x
``arm`` square. The robot follows the wall on its right going counter-clockwise, so it meets ``A``
coming along ``DA`` with the wall ``AB`` ahead and must turn left by 180 deg - angle: the sharper
the corner, the earlier the turn must begin. Every other corner is one the training world has, or
an easier one, so a failure at ``A`` is a failure at the angle. Start poses lie at the middle of
each wall, 0.73 m from it (as the generated rooms' and the training world's).

Each room is checked by the world loader and by the proof (:mod:`torch_garl.worlds.feasibility`),
like a generated room; a room whose proof fails is written all the same, with its proof in
``corners.json``: whether the proof's controller takes a corner is the first row of the diagnosis.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError
from ..sim.world import parse_world
from ..yamlio import read_yaml
from .feasibility import prove_world
from .worldgen import WALL_OFFSET, Room, room_yaml

__all__ = ["ARM", "corner_room", "corner_name", "corner_suite", "parse_angles"]

ARM = 6.0
"""m, the length of each wall of the corner (a loop of the room is about 4 x ARM of wall)."""
ANGLES = (45.0, 90.0)  # deg: the range of corner angles a room may have (sharper: the robot cannot turn in it)


def corner_room(angle_deg: float, arm: float = ARM) -> Room:
    """The kite room whose corner ``A`` = (0, 0) has ``angle_deg``: A -> B = (arm, 0) -> C -> D =
    arm (cos, sin)(angle) counter-clockwise, right angles at B and D; a start pose mid-wall on each wall."""
    if not (ANGLES[0] <= angle_deg <= ANGLES[1]):
        raise ConfigError(f"corner angle: expected degrees in [{ANGLES[0]:g}, {ANGLES[1]:g}], found {angle_deg:g}")
    t = math.radians(angle_deg)
    a, b = np.zeros(2), np.array([arm, 0.0])
    c = np.array([arm, arm * math.tan(t / 2)])
    d = arm * np.array([math.cos(t), math.sin(t)])
    boundary = np.stack([a, b, c, d])
    poses = []
    for p, q in zip(boundary, np.roll(boundary, -1, 0)):
        u = (q - p) / np.linalg.norm(q - p)
        n = np.array([-u[1], u[0]])  # into the room: left of a counter-clockwise wall
        poses.append([*((p + q) / 2 + n * WALL_OFFSET), math.atan2(u[1], u[0])])
    return Room(boundary, [], np.array(poses), [f"one concave corner of {angle_deg:g} deg"],
                [round(angle_deg, 1), 90.0, round(180.0 - angle_deg, 1), 90.0])


def corner_name(angle_deg: float) -> str:
    """``corner-045`` for 45 deg, ``corner-047_5`` for 47.5."""
    whole, frac = f"{angle_deg:06.2f}".rstrip("0").rstrip(".").partition(".")[::2]
    return f"corner-{whole[-3:]}" + (f"_{frac}" if frac else "")


def parse_angles(text: str) -> list[float]:
    """``"45:90:5"`` (first:last:step, both ends in) or ``"50,60,70"`` -> angles in degrees."""
    try:
        if ":" in text:
            lo, hi, step = (float(v) for v in text.split(":"))
            if not step > 0 or hi < lo:
                raise ValueError
            angles = [lo + k * step for k in range(int(math.floor((hi - lo) / step + 1e-9)) + 1)]
        else:
            angles = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--angles: expected FIRST:LAST:STEP (e.g. 45:90:5) or a list (50,60,70) of degrees, "
                          f"found {text!r}") from None
    if not angles:
        raise ConfigError(f"--angles: no angle in {text!r}")
    for x in angles:
        if not (math.isfinite(x) and ANGLES[0] <= x <= ANGLES[1]):
            raise ConfigError(f"--angles: expected degrees in [{ANGLES[0]:g}, {ANGLES[1]:g}], found {x:g}")
    return angles


def corner_suite(angles: list[float], out: str | Path, arm: float = ARM, minutes: float = 10.0,
                 profile: str = "noisy", proof_seeds: int = 1,
                 progress: Callable[[dict], None] | None = None) -> list[dict]:
    """Write ``out``/corner-DDD.yaml (DDD: the angle in degrees, ``corner-045.yaml``) for each angle,
    prove each with the proof's controller through ``profile`` sonar and noise seeds 0 .. ``proof_seeds``
    - 1 (all of them, so the proof's failures per angle are a row of the diagnosis), and write
    ``out``/corners.json: per room its angle, file and proofs. Returns the rooms' info."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rooms = []
    for angle in angles:
        name = corner_name(angle)
        room = corner_room(angle, arm)
        text = room_yaml(room, name, f"A kite room whose only hard feature is one concave corner of {angle:g} deg "
                                     f"at (0, 0), walls {arm:g} m (torch-garl worlds corners).")
        parse_world(read_yaml(f"{name}.yaml", ConfigError, text=text))  # as every world is checked
        path = out / f"{name}.yaml"
        path.write_bytes(text.encode("utf-8"))
        proofs = [prove_world(path, minutes=minutes, profile=profile, seed=s)
                  for s in range(proof_seeds if profile != "ideal" else 1)]
        info = {"name": name, "file": path.name, "angle_deg": angle, "arm_m": arm, "corner": [0.0, 0.0],
                "proof": {"controller": proofs[0].controller, "profile": profile, "minutes": minutes,
                          "noise_seeds": len(proofs), "failures": sum(p.failures for p in proofs),
                          "failures_per_10min": float(np.mean([p.failures_per_10min for p in proofs])),
                          "feasible": all(p.feasible for p in proofs)}}
        rooms.append(info)
        if progress is not None:
            progress(info)
    (out / "corners.json").write_bytes((json.dumps({"arm_m": arm, "rooms": rooms}, indent=2, sort_keys=True)
                                        + "\n").encode("utf-8"))
    return rooms
