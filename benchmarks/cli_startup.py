"""Wall seconds of the command line's quick answers against issue 24's target (<= 1 s each).

    python benchmarks/cli_startup.py [--repeats N] [--reference]

Each command runs N times (default 5) as a user runs it: a fresh process of the installed
``torch-garl`` script (``python -m torch_garl.cli`` where there is none), in a temporary folder that
holds one run (``run``). Rows: ``--version``, ``--help``, ``config show ga_rl``, an argument error,
the refusals of bad inputs (a typo in a config key, an unknown config, world or SOM file, a folder that holds no
run or a run already; issue 32 item 2), and the bare interpreter's start for scale; ``--reference`` adds
``import torch, torchrl`` (what every command paid before).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 1.0

COMMANDS = [
    ("torch-garl --version", ["--version"]),
    ("torch-garl --help", ["--help"]),
    ("torch-garl config show ga_rl", ["config", "show", "ga_rl"]),
    ("torch-garl train --no-such-option (argument error)", ["train", "--no-such-option"]),
    ("train: a typo in a config key (ttd.mm=5)", ["train", "--out", "new", "ttd.mm=5"]),
    ("train --config no_such_config", ["train", "--config", "no_such_config", "--out", "new"]),
    ("train --out run (holds a run already)", ["train", "--out", "run"]),
    ("train --resume no/such/run", ["train", "--resume", "no/such/run"]),
    ("train --from no/such/run", ["train", "--from", "no/such/run", "--out", "new"]),
    ("export --run no/such/run", ["export", "--run", "no/such/run", "--out", "p.pt"]),
    ("evaluate --run no/such/run", ["evaluate", "--run", "no/such/run"]),
    ("render --run no/such/run", ["render", "--run", "no/such/run", "--out", "r.png"]),
    ("plot --run no/such/run", ["plot", "--run", "no/such/run"]),
    ("compare: a typo in a config key", ["compare", "--configs", "ttd", "--out", "c", "ttd.mm=5"]),
    ("experiment paper: a typo in a config key", ["experiment", "paper", "--quick", "--out", "e", "ttd.mm=5"]),
    ("train: an unknown world (env.world=atlantis)", ["train", "--out", "new", "env.world=atlantis"]),
    ("drive --world atlantis", ["drive", "--world", "atlantis", "--out", "d.npz"]),
    ("evaluate --run run --world no/such/world.yaml", ["evaluate", "--run", "run", "--world", "no/such/world.yaml"]),
    ("train: a SOM file that is not there (som=no/such/som.pt)", ["train", "--out", "new", "som=no/such/som.pt"]),
    ("som eval --som no/such/som.pt", ["som", "eval", "--som", "no/such/som.pt", "--data", "d.npz"]),
]


def _cli() -> list[str]:
    script = os.path.join(os.path.dirname(sys.executable), "torch-garl")
    return [script] if os.path.exists(script) else [sys.executable, "-m", "torch_garl.cli"]


def _wall(argv: list[str], repeats: int, cwd: str | None = None) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False, cwd=cwd)
        out.append(time.perf_counter() - t)
    return out


def _folder_with_a_run() -> str:
    """A temporary folder holding one run's config (``run/config.yaml``), for the refusals."""
    import yaml

    from torch_garl.config import RunConfig, to_dict

    folder = tempfile.mkdtemp(prefix="cli_startup_")
    (Path(folder) / "run").mkdir()
    (Path(folder) / "run" / "config.yaml").write_text(yaml.safe_dump(to_dict(RunConfig()), sort_keys=False))
    return folder


def measure(repeats: int = 5, reference: bool = False) -> list[dict]:
    """One row per command: ``name``, ``median_s``, ``best_s``, ``target_s`` (None: not a target)."""
    rows = []
    folder = _folder_with_a_run()
    for name, args in COMMANDS:
        times = _wall([*_cli(), *args], repeats, cwd=folder)
        rows.append({"name": name, "median_s": statistics.median(times), "best_s": min(times), "target_s": TARGET_S})
    extra = [("python -c pass (the interpreter alone)", [sys.executable, "-c", "pass"])]
    if reference:
        extra.append(("python -c 'import torch, torchrl' (for scale)", [sys.executable, "-c", "import torch, torchrl"]))
    for name, argv in extra:
        times = _wall(argv, repeats)
        rows.append({"name": name, "median_s": statistics.median(times), "best_s": min(times), "target_s": None})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5, help="runs of each command (default 5)")
    parser.add_argument("--reference", action="store_true", help="also time `import torch, torchrl`")
    args = parser.parse_args(argv)
    rows = measure(args.repeats, args.reference)
    width = max(len(r["name"]) for r in rows)
    print(f"# CLI start-up: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}, {args.repeats} runs each")
    print(f"\n| {'command':<{width}} | median s | best s | target |\n|{'-' * (width + 2)}|---|---|---|")
    for r in rows:
        verdict = "–" if r["target_s"] is None else (
            f"<= {r['target_s']:g} s: {'met' if r['median_s'] <= r['target_s'] else 'NOT met'}")
        print(f"| {r['name']:<{width}} | {r['median_s']:.2f} | {r['best_s']:.2f} | {verdict} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
