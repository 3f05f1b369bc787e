"""Recorded rollouts: drive a policy in an env and keep every step as NumPy arrays in an ``.npz`` file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ..errors import DatasetError
from ..sim.nomad import SONARS
from .runs import atomic_write

__all__ = ["record", "save_trajectory", "load_trajectory", "check_trajectory_path", "TRAJECTORY_KEYS"]

# per-step arrays: [T, ...] for a single robot; [B, T, ...] for a batch
TRAJECTORY_KEYS = ("pose", "next_pose", "sonar", "action", "omega", "reward", "failure", "bumper")

# what each known array holds per step (beyond the [T] or [B, T] lead) and which dtype kinds it may have:
# b bool, i / u integers, f floats
_STEP_ARRAYS = {
    "pose": ((3,), "iuf"), "next_pose": ((3,), "iuf"), "sonar": ((SONARS,), "iuf"), "action": ((), "iu"),
    "omega": ((), "iuf"), "reward": ((), "iuf"), "failure": ((), "biu"), "bumper": ((), "biu"),
}
_MUST_BE_FINITE = ("pose", "next_pose", "reward")


def record(env, policy, steps: int) -> dict[str, np.ndarray]:
    """Run ``policy`` for ``steps`` steps from a plain reset (failures restart as the env says)."""
    with torch.no_grad():
        td = env.rollout(steps, policy, break_when_any_done=False)
    nxt = td.get("next")
    return {
        "pose": td.get("pose").numpy(),
        "next_pose": nxt.get("pose").numpy(),
        "sonar": td.get("sonar").numpy(),
        "action": td.get("action").numpy(),
        "omega": nxt.get("omega").squeeze(-1).numpy(),
        "reward": nxt.get("reward").squeeze(-1).numpy(),
        "failure": nxt.get("failure").squeeze(-1).numpy(),
        "bumper": nxt.get("bumper").squeeze(-1).numpy(),
    }


def check_trajectory_path(path: str | Path) -> Path:
    """``path`` if it names an ``.npz`` file (the one format a trajectory is written in), else a :class:`DatasetError`."""
    path = Path(path)
    if path.suffix != ".npz":
        raise DatasetError(f"{path}: a trajectory is written as an .npz archive; name the file *.npz "
                           f"(found the suffix {path.suffix or 'none'!r})")
    return path


def save_trajectory(path: str | Path, traj: dict[str, np.ndarray], meta: dict) -> Path:
    """Write ``traj`` and JSON ``meta`` (world, profile, seed, policy, ...) to ``path`` (.npz), atomically."""
    check_trajectory_path(path)
    text = json.dumps(meta)
    return atomic_write(Path(path), lambda fh: np.savez_compressed(fh, meta=np.array(text), **traj))


def _shape(a: np.ndarray) -> list[int]:
    return list(a.shape)


def _check_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Ranks, shapes and dtypes of a trajectory's arrays: ``pose`` [T, 3] or [B, T, 3] sets the lead
    ([T] or [B, T], at least one step); every other array starts with that lead."""
    pose = arrays["pose"]
    if pose.dtype.kind not in "iuf" or pose.ndim not in (2, 3) or pose.shape[-1] != 3:
        raise DatasetError(f"{path}: 'pose' must be numbers of shape [T, 3] or [B, T, 3], "
                           f"found {pose.dtype} {_shape(pose)}")
    lead = pose.shape[:-1]
    if 0 in lead:
        raise DatasetError(f"{path}: 'pose' {_shape(pose)} holds no steps")
    where = "[T" if len(lead) == 1 else "[B, T"
    for key, (tail, kinds) in _STEP_ARRAYS.items():
        if key not in arrays:
            continue
        a = arrays[key]
        want = lead + tail
        if a.shape != want or a.dtype.kind not in kinds:
            kind = {"iuf": "numbers", "iu": "integers", "biu": "flags (bool or integers)"}[kinds]
            dims = where + "".join(f", {n}" for n in tail) + "]"
            raise DatasetError(f"{path}: '{key}' must be {kind} of shape {dims} = {list(want)} "
                               f"(as 'pose' {_shape(pose)}), found {a.dtype} {_shape(a)}")
        if key in _MUST_BE_FINITE and a.dtype.kind == "f" and not np.isfinite(a).all():
            raise DatasetError(f"{path}: '{key}' holds NaN or infinite values")
    for key, a in arrays.items():  # other arrays: one entry per step too (a render splits them per robot)
        if key not in _STEP_ARRAYS and a.shape[:len(lead)] != lead:
            raise DatasetError(f"{path}: '{key}' {_shape(a)} does not start with the steps of 'pose' "
                               f"{list(lead)}")


def _read_meta(path: Path, meta: np.ndarray | None) -> dict:
    if meta is None:
        return {}
    if meta.ndim != 0 or meta.dtype.kind != "U":
        raise DatasetError(f"{path}: its metadata must be one JSON text, found {meta.dtype} {_shape(meta)}")
    try:
        doc = json.loads(str(meta))
    except (ValueError, RecursionError) as exc:  # ValueError: bad JSON, or an int beyond Python's digit limit
        raise DatasetError(f"{path}: its metadata is not valid JSON ({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{path}: its metadata must be a JSON object, found a {type(doc).__name__}")
    for key in ("world", "policy"):  # what a render reads: the world to load, the policy for the title
        if key in doc and not isinstance(doc[key], str):
            raise DatasetError(f"{path}: metadata '{key}' must be a string, found {str(doc[key])[:60]!r}")
    return doc


def load_trajectory(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """Read a trajectory written by :func:`save_trajectory`; returns (arrays, meta). Anything else --
    a damaged or foreign file, arrays of the wrong rank, shape or dtype, metadata that is not a JSON
    object -- is a :class:`DatasetError` naming the file and the fault."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: file not found")
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):  # a single .npy array
            raise ValueError(f"a single {data.dtype} array {_shape(data)}, not an .npz archive of named arrays")
        with data:
            arrays = {k: data[k] for k in data.files}
    except Exception as exc:  # numpy / zipfile / zlib fail in many ways on a damaged file
        raise DatasetError(f"{path}: not a trajectory .npz file ({type(exc).__name__}: {str(exc)[:200]})") from None
    missing = [k for k in ("pose", "next_pose", "reward") if k not in arrays]
    if missing:
        raise DatasetError(f"{path}: not a trajectory file: lacks {', '.join(missing)}")
    meta = _read_meta(path, arrays.pop("meta", None))
    _check_arrays(path, arrays)
    return arrays, meta
