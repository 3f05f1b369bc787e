"""The project's own error types: every bad input ends in one of these, naming the file and the fault.

Imports no torch (the command line reports with these before loading any)."""

from __future__ import annotations

import contextlib
import errno
import warnings

__all__ = [
    "TorchGarlError",
    "WorldError",
    "ConfigError",
    "DatasetError",
    "CheckpointError",
    "ExportError",
    "RunDirError",
    "PoseError",
    "load_fault",
    "warnings_unless_it_fails",
]


class TorchGarlError(Exception):
    """Base class of every error torch_garl raises on purpose."""


class WorldError(TorchGarlError):
    """A world file (``envs/*.yaml`` or a user's) is malformed."""


class ConfigError(TorchGarlError):
    """A config file, a ``key=value`` override or a constructor option is wrong."""


class DatasetError(TorchGarlError):
    """A sonar dataset or a ring description is malformed."""


class CheckpointError(TorchGarlError):
    """A checkpoint or a saved SOM is missing, truncated or of another version."""


class ExportError(TorchGarlError):
    """An exported policy file is malformed, tampered with or of another version."""


class RunDirError(TorchGarlError):
    """A run directory is in use, missing or inconsistent."""


class PoseError(TorchGarlError, ValueError):
    """A pose given to ``reset(pose=...)`` (x, y in metres, heading in radians) is malformed or no place
    for the robot: outside the room, inside or against a wall."""


def load_fault(exc: BaseException) -> str:
    """Why ``torch.load`` (weights_only) or safetensors could not read a file, in a few words of ours.

    Never torch's own advice to load with ``weights_only=False``: that runs pickled code, and a
    torch_garl file never needs it. Errors from deep inside the unpickler (``KeyError: 101``) say
    nothing to a user either.
    """
    text = str(exc)
    if "weights_only" in text or "Weights only" in text or "Unpickl" in type(exc).__name__:
        return "not a torch file of tensors and plain values: damaged, or holding pickled objects"
    # a torch.save archive cut short: read by name, torch finds no zip directory at its end; read from
    # an open file, it seeks before the start (EINVAL, no file name)
    if ("PytorchStreamReader" in text and "central directory" in text) or (
            isinstance(exc, OSError) and exc.errno == errno.EINVAL and exc.filename is None):
        return "truncated: the file ends before its torch.save archive does"
    if "PytorchStreamReader" in text or "zip archive" in text:
        return "a damaged torch.save archive"
    if type(exc).__name__ == "SafetensorError" and "not fully covered" in text:
        return "truncated: the file ends before its safetensors data does"
    if type(exc).__name__ == "SafetensorError" and "invalid header length" in text:
        return "truncated or damaged: the safetensors header's length does not fit the file"
    if type(exc).__name__ == "SafetensorError":
        return f"not a valid safetensors file ({text[:120]})"
    if isinstance(exc, (KeyError, IndexError, EOFError, AttributeError, TypeError, ValueError)):
        return "damaged, truncated or not a torch file"
    return f"{type(exc).__name__}: {text[:200]}"


@contextlib.contextmanager
def warnings_unless_it_fails():
    """Hold back the warnings raised inside the block: issued when it ends, dropped when it raises.

    ``torch.load`` warns about what it reads before it fails on a damaged file (a random byte taken for
    a pickle protocol: "Detected pickle protocol 113 ..."); the error of ours that follows says what
    was wrong, in one line, and torch's warning would only add lines from inside torch."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for w in caught:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
