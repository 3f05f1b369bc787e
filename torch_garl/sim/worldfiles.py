"""Where worlds are found, without torch: the shipped worlds' folder, a world name or path resolved to
its YAML file, the world files of a folder, and :func:`check_world_spec`, which the command line runs
before it loads the simulator (``train ... env.world=atlantis`` is refused at once).
:mod:`torch_garl.sim.world` reads the files these name.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import WorldError

__all__ = ["available_worlds", "world_path", "world_files", "check_world_spec"]


def _world_dirs() -> list[Path]:
    here = Path(__file__).resolve().parents[1]
    # installed: torch_garl/envs (the wheel maps envs/ there); source checkout: <repo>/envs
    return [d for d in (here / "envs", here.parent / "envs") if d.is_dir()]


def available_worlds() -> list[str]:
    """Names of the worlds shipped with torch_garl."""
    names = set()
    for d in _world_dirs():
        names.update(p.stem for p in d.glob("*.yaml"))
    return sorted(names)


def world_path(name_or_path: str | Path) -> Path:
    """Resolve a world name (``"training"``) or a path to a YAML file."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.exists():
            raise WorldError(f"{p}: file not found")
        return p
    for d in _world_dirs():
        cand = d / f"{name_or_path}.yaml"
        if cand.exists():
            return cand
    raise WorldError(f"unknown world {str(name_or_path)!r}; shipped worlds: {', '.join(available_worlds())}")


def world_files(folder: str | Path, what: str = "world folder") -> list[Path]:
    """The world files (``*.yaml``, ``*.yml``, not hidden) of ``folder``, sorted by name; a
    :class:`WorldError` naming ``what`` if it is not a folder or holds none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise WorldError(f"{what} {folder}: not a folder")
    files = sorted(p for p in folder.iterdir()
                   if p.suffix in (".yaml", ".yml") and p.is_file() and not p.name.startswith("."))
    if not files:
        raise WorldError(f"{what} {folder}: no world files (*.yaml) in it")
    return files


def check_world_spec(spec) -> None:
    """Raise the :class:`WorldError` that :func:`~torch_garl.sim.world.load_world` would raise for a
    world spec (a name, a YAML path, a folder of world files, or a list of those) that names no file;
    the files themselves are read and checked when the world is loaded."""
    if isinstance(spec, (list, tuple)):
        if not spec:
            raise WorldError("a world set needs at least one world, found []")
        for s in spec:
            check_world_spec(s)
    elif Path(spec).is_dir():
        world_files(spec)
    else:
        world_path(spec)
