"""A run directory's layout without torch: the names of its files, and the checks the command line
makes before it loads torch (a folder that holds no run, one that holds a run already).

:class:`~torch_garl.files.runs.RunDir` builds on these names; this module imports only the schema,
so that ``torch-garl export --run runs/typo`` is refused at once.
"""

from __future__ import annotations

from pathlib import Path

from ..config import RunConfig, from_dict
from ..errors import ConfigError, RunDirError
from ..yamlio import read_yaml

__all__ = ["CONFIG_FILE", "CHECKPOINT_FILE", "SUMMARY_FILE", "POLICY_FILE", "LOCK_FILE", "CURVES_FILE",
           "holds_run", "read_run_config", "already_a_run"]

CONFIG_FILE = "config.yaml"  # the resolved config; a folder holds a run once it exists
CHECKPOINT_FILE = "checkpoint.pt"
SUMMARY_FILE = "summary.json"
POLICY_FILE = "policy.pt"
LOCK_FILE = "run.lock"
CURVES_FILE = "learning_curve.png"  # where `torch-garl plot --run RUN` draws by default


def holds_run(path: str | Path) -> bool:
    """Whether folder ``path`` holds a run (its ``config.yaml``)."""
    return (Path(path) / CONFIG_FILE).exists()


def read_run_config(path: str | Path) -> RunConfig:
    """The resolved config of the run in ``path``; a folder that holds no run is a :class:`RunDirError`
    that says so, a damaged config a :class:`ConfigError` naming the file, line and key."""
    path = Path(path)
    if not holds_run(path):
        raise RunDirError(f"{path}: not a run directory (no {CONFIG_FILE})")
    file = path / CONFIG_FILE
    doc = read_yaml(file, ConfigError)
    return from_dict(RunConfig, doc.data, doc)


def already_a_run(path: str | Path) -> RunDirError:
    """The refusal of a new run into ``path``, which holds one already."""
    path = Path(path)
    return RunDirError(f"{path}: already holds a run; resume it with --resume {path}, replace it with "
                       f"--overwrite, or choose another --out")
