"""Recorded rollouts: drive a policy in an env and keep every step as NumPy arrays in an ``.npz`` file."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import torch

from .errors import DatasetError

__all__ = ["record", "save_trajectory", "load_trajectory", "TRAJECTORY_KEYS"]

# per-step arrays: [T, ...] for a single robot; [B, T, ...] for a batch
TRAJECTORY_KEYS = ("pose", "next_pose", "sonar", "action", "omega", "reward", "failure", "bumper")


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


def save_trajectory(path: str | Path, traj: dict[str, np.ndarray], meta: dict) -> Path:
    """Write ``traj`` and JSON ``meta`` (world, profile, seed, policy, ...) to ``path`` (.npz)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, meta=np.array(json.dumps(meta)), **traj)
    tmp.replace(path)
    return path


def load_trajectory(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """Read a trajectory written by :func:`save_trajectory`; returns (arrays, meta)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise DatasetError(f"{path}: file not found") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DatasetError(f"{path}: not a trajectory .npz file ({exc})") from None
    missing = [k for k in ("pose", "next_pose", "reward") if k not in arrays]
    if missing:
        raise DatasetError(f"{path}: not a trajectory file: lacks {', '.join(missing)}")
    try:
        meta = json.loads(str(arrays.pop("meta"))) if "meta" in arrays else {}
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: its metadata is not valid JSON ({exc})") from None
    return arrays, meta
