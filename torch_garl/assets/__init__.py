"""Small files shipped with torch_garl: the shipped SOMs (:data:`SHIPPED_SOMS`), and where a SOM
source's file is (:func:`som_path`). No torch here: the command line names and checks them without
loading it."""

from pathlib import Path

from ..errors import CheckpointError

__all__ = ["SHIPPED_SOMS", "shipped_som_path", "som_path"]

SHIPPED_SOMS = {"default": "default_som.pt", "general": "general_som.pt"}
"""The state mappers shipped with torch_garl, by name (``som: NAME`` in a config): ``default``, the
paper's 220 states (protocol §2); ``general``, ``configs/mappers/general.yaml`` (the nearest echo on
the right and the distance ahead, one map of 220 states; protocol §2, "A mapper that can express wall
following anywhere"). Both are trained on the same 20,000 readings of the training world and rebuilt
exactly by ``torch-garl som build-default [--name general] [--out FILE]``."""


def shipped_som_path(name: str = "default") -> Path:
    """The file of a SOM shipped with torch_garl (:data:`SHIPPED_SOMS`), inside the installed package."""
    return Path(__file__).resolve().parent / SHIPPED_SOMS[name]


def som_path(source) -> Path:
    """The file of a SOM source (a shipped name or a path); a :class:`CheckpointError` if there is none."""
    path = shipped_som_path(str(source)) if str(source) in SHIPPED_SOMS else Path(source)
    if not path.exists():
        raise CheckpointError(f"{path}: SOM file not found")
    return path
