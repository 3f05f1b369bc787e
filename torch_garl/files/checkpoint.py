"""The checkpoint schema: the file's format and version, its reader, and the checks a learner runs on a
checkpoint's values before it loads any of them (each fault a :class:`CheckpointError` naming the key).

A checkpoint (``checkpoint.pt`` in a run directory, written by :meth:`~torch_garl.files.runs.RunDir.save_checkpoint`)
is a ``torch.save`` dict of tensors, numbers and strings, read with ``weights_only=True``: ``format``,
``version``, then the learner's :meth:`~torch_garl.learners.base.Learner.state_dict` -- the env snapshot and
generators, counters, and the learner's own part (a tabular learner's ``ttd``: the TTD loss's
``state_dict``, Q-table and online window; DQN's network, optimiser and replay buffer).

Versions: 2 (the TTD window inside the loss's ``state_dict``); 1 (before) is refused with a clear error.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from ..errors import CheckpointError, load_fault, warnings_unless_it_fails

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "load_checkpoint", "show", "is_finite", "is_count",
           "check_like", "check_finite", "MAX_INT"]

CHECKPOINT_FORMAT = "torch_garl.checkpoint"
CHECKPOINT_VERSION = 2


@warnings_unless_it_fails()
def load_checkpoint(path: Path) -> dict:
    """Read a checkpoint written by :meth:`RunDir.save_checkpoint`; faults are :class:`CheckpointError`."""
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no checkpoint") from None
    except Exception as exc:  # a truncated or foreign file fails in many ways inside torch.load
        raise CheckpointError(f"{path}: not a readable checkpoint ({load_fault(exc)})") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("format"), str) \
            or payload["format"] != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a torch_garl checkpoint")
    version = payload.get("version")  # an int: a tensor here would make `!=` ambiguous or fail
    if type(version) is int and version == 1:
        raise CheckpointError(f"{path}: a version 1 checkpoint, written by an earlier torch_garl (its TTD window "
                              f"was kept apart from the loss); this torch_garl reads version {CHECKPOINT_VERSION}: "
                              f"train the run again (train --overwrite)")
    if type(version) is not int or version != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: checkpoint version {payload.get('version')!r}, "
                              f"this torch_garl reads version {CHECKPOINT_VERSION}")
    return payload


def show(x) -> str:
    """A short description of a checkpoint value for an error message."""
    if isinstance(x, torch.Tensor):
        layout = "" if x.layout == torch.strided else f" {str(x.layout).removeprefix('torch.')}"
        device = "" if x.device.type == "cpu" else f" {x.device.type}"
        return f"a {str(x.dtype).removeprefix('torch.')}{layout}{device} tensor of shape {list(x.shape)}"
    if isinstance(x, (dict, list, tuple)):
        return f"a {type(x).__name__} of {len(x)}"
    text = repr(x)
    return text if len(text) <= 60 else text[:57] + "..."


MAX_INT = 2**53  # counters and step numbers beyond this are damage (and overflow float / int64 later)


def _is_real(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def is_finite(x) -> bool:
    """A number (not a bool) that is finite, and for an int, below ``MAX_INT`` in size."""
    if type(x) is int:
        return abs(x) < MAX_INT
    return isinstance(x, float) and math.isfinite(x)


def is_count(x) -> bool:
    return type(x) is int and 0 <= x < MAX_INT


def check_like(key: str, value, ref, fail) -> None:
    """``value`` has the structure of ``ref`` (a fresh state of this run): the same keys (more are
    allowed), tensors of the same dtype and, unless ``ref`` is empty (a size that grows), shape;
    Python scalars of the same kind. A ``None`` in ``ref`` (not yet set) allows anything."""
    if ref is None:
        return
    if isinstance(ref, torch.Tensor):
        if not isinstance(value, torch.Tensor) or value.layout != torch.strided or value.dtype != ref.dtype \
                or value.device != ref.device:
            fail(key, f"must be a tensor of dtype {str(ref.dtype).removeprefix('torch.')}, found {show(value)}")
        if ref.numel():
            if value.shape != ref.shape:
                fail(key, f"has shape {list(value.shape)}, this run needs {list(ref.shape)}")
        elif ref.dim() > 1 and (value.dim() != ref.dim() or value.shape[1:] != ref.shape[1:]):
            fail(key, f"has shape {list(value.shape)}, this run needs [N, {', '.join(map(str, ref.shape[1:]))}]")
        return
    if isinstance(ref, dict):
        if not isinstance(value, dict):
            fail(key, f"must be a mapping, found {show(value)}")
        for k, r in ref.items():
            if k not in value:
                fail(f"{key}.{k}", "is missing")
            check_like(f"{key}.{k}", value[k], r, fail)
        return
    if isinstance(ref, (list, tuple)):
        if not isinstance(value, (list, tuple)):
            fail(key, f"must be a list, found {show(value)}")
        if ref:
            if len(value) != len(ref):
                fail(key, f"holds {len(value)} entries, this run needs {len(ref)}")
            for i, (v, r) in enumerate(zip(value, ref)):
                check_like(f"{key}[{i}]", v, r, fail)
        return
    if isinstance(ref, bool):
        if not isinstance(value, bool):
            fail(key, f"must be true or false, found {show(value)}")
    elif isinstance(ref, int):
        if type(value) is not int or abs(value) >= MAX_INT:
            fail(key, f"must be a whole number below 2**53 in size, found {show(value)}")
    elif isinstance(ref, float):
        if not _is_real(value) or (type(value) is int and abs(value) >= MAX_INT):
            fail(key, f"must be a number, found {show(value)}")
    elif isinstance(ref, str) and not isinstance(value, str):
        fail(key, f"must be a string, found {show(value)}")


def check_finite(key: str, snapshot: dict, fail) -> None:
    """No NaN or infinity in the float tensors of an env snapshot (already checked by :func:`check_like`)."""
    for k, v in snapshot.items():
        if isinstance(v, torch.Tensor) and v.is_floating_point() and not bool(torch.isfinite(v).all()):
            fail(f"{key}.{k}", "holds NaN or infinite values")
