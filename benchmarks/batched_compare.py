"""A TTD config's seeds as one batch against one seed after another (issue 31, items 1-2), side by side.

    python benchmarks/batched_compare.py [--config ttd] [--seeds 8] [--steps 4000] [--out DIR] [override ...]

Runs ``torch-garl compare --configs CONFIG --seeds N --workers 1 convergence.max_steps=STEPS`` twice in
this process, ``--sequential`` first and then batched (``--batch`` N), each into its own folder under
``--out`` (a temporary one by default), and prints the wall time of each and their ratio, then checks
every seed's two runs file by file with ``same_runs.py`` (tensors ``torch.equal``, summaries equal but
for wall time). Exits 1 if any run differs.
"""

from __future__ import annotations

import argparse
import os
import runpy
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.experiments.compare import compare  # noqa: E402

compare_run = runpy.run_path(str(Path(__file__).with_name("same_runs.py")))["compare_run"]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="ttd")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--out", type=Path)
    ap.add_argument("overrides", nargs="*")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="batched_compare-"))
    overrides = [f"convergence.max_steps={args.steps}", *args.overrides]
    wall = {}
    for name, batch in (("sequential", None), ("batched", args.seeds)):
        t = time.perf_counter()
        compare([args.config], args.seeds, out / name, workers=1, overrides=overrides, batch=batch)
        wall[name] = time.perf_counter() - t
        print(f"{name}: {wall[name]:.1f} s", flush=True)
    print(f"\n| {args.config}, {args.seeds} seeds, {args.steps} steps | sequential | batched | ratio |\n|---|---|---|---|\n"
          f"| wall s | {wall['sequential']:.1f} | {wall['batched']:.1f} | {wall['sequential'] / wall['batched']:.2f} |")
    same = True
    for seed in range(args.seeds):
        run = f"runs/{Path(args.config).stem}-{seed}"
        faults = compare_run(out / "sequential" / run, out / "batched" / run)
        print(f"seed {seed}: {'identical' if not faults else 'DIFFERS: ' + ', '.join(faults[:8])}")
        same &= not faults
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
