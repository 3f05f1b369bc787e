"""Short reference runs, to check that a change to the step leaves every run as it was (issue 31, item 3).

    python benchmarks/same_runs.py --out DIR [--configs ttd ga_rl ...] [--seeds 0 1 2] [--steps 3000]
    python benchmarks/same_runs.py --compare REF NEW [--outs REF_OUT NEW_OUT]

The first form trains each config on each seed for ``--steps`` steps (``convergence.max_steps``) into
``DIR/CONFIG-SEED``. Run it once with the code before a change (``PYTHONPATH=<a copy of the old tree>``)
and once after, then ``--compare`` the two folders file by file: every tensor of every ``.pt`` file
``torch.equal`` (same dtype and shape), ``summary.json`` equal apart from ``wall_s`` and ``steps_per_s``,
every other file equal byte for byte, except the metrics of wall-clock time (``time/…``), the
checkpoint's ``wall_s``, the run's own directory in the policy file (``source_run``) and the rows of a
DQN replay buffer's storage not yet written (memory never read); a path inside
the run's own directory (a committee's members) counts as the same in both, and so, with ``--outs``,
does a path inside each study's ``--out`` (two studies made into two directories: the world files,
sources and test files they name; text files, ``.npz`` arrays and ``.pt`` strings compared so, and
every ``.json`` as ``summary.json``, a test's wall time aside). Prints
one line per run; exits 1 if any differs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.config import RunConfig, load_config  # noqa: E402
from torch_garl.learners.train import train  # noqa: E402

CONFIGS = ("ttd", "ga_rl", "ga_rl_advice1", "ga_rl_advice2", "ga_rl_general")
WALL_CLOCK = {"wall_s", "steps_per_s"}  # the summary's figures of wall time


def make_runs(out: Path, configs, seeds, steps: int) -> None:
    torch.set_num_threads(1)
    for name in configs:
        for seed in seeds:
            t = time.perf_counter()
            cfg = load_config(RunConfig, name, [f"seed={seed}", f"convergence.max_steps={steps}"])
            summary = train(cfg, out / f"{name}-{seed}", overwrite=True)
            print(f"{name}-{seed}: {summary['steps']} steps, converged {summary['converged']}, "
                  f"{time.perf_counter() - t:.1f} s", flush=True)


def _comparable(obj):
    """``obj`` without what differs between two runs of the same steps: wall-clock figures (``wall_s``,
    ``steps_per_s``) and the run's own directory (``source_run`` in a policy file's metadata)."""
    if isinstance(obj, dict) and isinstance(obj.get("_len"), int) and isinstance(obj.get("_storage"), dict):
        n = obj["_len"]  # a TorchRL replay buffer's storage: only its rows written so far (the rest is never read)
        obj = {**obj, "_storage": _written(obj["_storage"], n)}
    if isinstance(obj, dict):
        return {k: _comparable(v) for k, v in obj.items() if k not in WALL_CLOCK | {"source_run"}}
    if isinstance(obj, str) and obj.startswith("{"):
        try:
            return _comparable(json.loads(obj))
        except ValueError:
            return obj
    return obj


def _written(storage: dict, n: int) -> dict:
    """A replay buffer's storage tensors (nested), each cut to its first ``n`` rows."""
    return {k: _written(v, n) if isinstance(v, dict) else v[:n] if isinstance(v, torch.Tensor) else v
            for k, v in storage.items()}


def _same(a, b, where: str, faults: list[str], roots: tuple[str, str] = ("", "")) -> None:
    """Append to ``faults`` every place where the loaded objects ``a`` and ``b`` differ; a path inside
    each run's own directory (``roots``: a committee's members) counts as the same path."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        if not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.dtype == b.dtype
                and a.shape == b.shape and torch.equal(a, b)):
            faults.append(where)
    elif isinstance(a, dict) and isinstance(b, dict):
        if a.keys() != b.keys():
            faults.append(f"{where} (keys {sorted(set(a) ^ set(b))})")
        for k in a.keys() & b.keys():
            _same(a[k], b[k], f"{where}.{k}", faults, roots)
    elif isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            faults.append(f"{where} (length)")
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]", faults, roots)
    elif isinstance(a, str) and isinstance(b, str) and all(roots):
        if _rooted(a, roots[0::2]) != _rooted(b, roots[1::2]):
            faults.append(where)
    elif a != b:
        faults.append(where)


def _rooted(text: str, roots) -> str:
    """``text`` with each of ``roots`` (the run's own directory, then its study's ``--out``) named alike."""
    for root, name in zip(roots, ("<run>", "<out>")):
        text = text.replace(root, name)
    return text


def _same_npz(a: Path, b: Path, where: str, faults: list[str], roots) -> None:
    """Two ``.npz`` files alike: the same arrays, a string array's paths as :func:`_same` takes them."""
    with np.load(a) as x, np.load(b) as y:
        if sorted(x.files) != sorted(y.files):
            faults.append(f"{where} (arrays {sorted(set(x.files) ^ set(y.files))})")
            return
        for k in x.files:
            u, v = x[k], y[k]
            if u.dtype.kind in "US" and v.dtype.kind in "US" and u.shape == v.shape:
                if [_rooted(str(t), roots[0::2]) for t in u.ravel()] != [_rooted(str(t), roots[1::2]) for t in v.ravel()]:
                    faults.append(f"{where}.{k}")
            elif not (u.dtype == v.dtype and u.shape == v.shape and np.array_equal(u, v, equal_nan=u.dtype.kind == "f")):
                faults.append(f"{where}.{k}")


def compare_run(ref: Path, new: Path, outs: tuple[Path, Path] | None = None) -> list[str]:
    """Where run directory ``new`` differs from ``ref`` (empty: the same run). ``outs``: the two runs'
    studies' ``--out`` directories, a path inside each counting as the same path (the rooms and sources
    of an ``experiment adaptation`` made into two ``--out``)."""
    names = {p.relative_to(ref) for p in ref.rglob("*") if p.is_file()}
    other = {p.relative_to(new) for p in new.rglob("*") if p.is_file()}
    faults = [f"{p}: only in one" for p in sorted(names ^ other) if not p.name.endswith(".lock")]
    roots = (str(ref), str(new), *((str(outs[0]), str(outs[1])) if outs else ()))
    for rel in sorted(names & other):
        a, b = ref / rel, new / rel
        if rel.suffix == ".pt":
            _same(*(_comparable(torch.load(p, weights_only=True)) for p in (a, b)), str(rel), faults, roots)
        elif rel.name == "summary.json" or (outs and rel.suffix == ".json"):  # (a test's too: its wall_s)
            _same(*(_comparable(json.loads(p.read_text())) for p in (a, b)), str(rel), faults, roots)
        elif "time" in rel.parts or rel.name.startswith("time"):
            continue  # wall-clock metrics
        elif outs and rel.suffix == ".npz":
            _same_npz(a, b, str(rel), faults, roots)
        elif outs and rel.suffix in (".yaml", ".csv", ".md", ".txt"):
            if _rooted(a.read_text(), roots[0::2]) != _rooted(b.read_text(), roots[1::2]):
                faults.append(str(rel))
        elif a.read_bytes() != b.read_bytes():
            faults.append(str(rel))
    return faults


def compare(ref: Path, new: Path, outs: tuple[Path, Path] | None = None) -> bool:
    runs = sorted(p.name for p in ref.iterdir() if p.is_dir())
    same = True
    for run in runs:
        if not (new / run).is_dir():
            print(f"{run}: missing from {new}")
            same = False
            continue
        faults = compare_run(ref / run, new / run, outs)
        print(f"{run}: {'identical' if not faults else 'DIFFERS: ' + ', '.join(faults[:8])}")
        same &= not faults
    return same


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("REF", "NEW"))
    ap.add_argument("--outs", nargs=2, type=Path, metavar=("REF_OUT", "NEW_OUT"),
                    help="with --compare: the two studies' --out, a path inside each counting as the same")
    args = ap.parse_args(argv)
    if args.compare:
        sys.exit(0 if compare(*args.compare, outs=args.outs) else 1)
    if args.out is None:
        ap.error("give --out DIR (to make runs) or --compare REF NEW")
    make_runs(args.out, args.configs, args.seeds, args.steps)


if __name__ == "__main__":
    main()
