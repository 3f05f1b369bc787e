"""Wall time of the capacity test of a state mapper (``torch-garl som capacity``, protocol §2).

    python benchmarks/capacity_speed.py [--som default] [--worlds DIR] [--minutes 10]

Prints one table: the seconds to collect the clone's readings (20,000 in the training world), to test
the clone and the controller from every start pose, and in all, against issue 22's target (one SOM and
a 6-room suite: <= 2 minutes on the 2-core machine). Without ``--worlds`` the suite is the three
shipped worlds twice over (24 start poses, as six generated rooms of four each).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.perception.som import load_som  # noqa: E402
from torch_garl.reports.capacity import capacity, controller_readings  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--som", default="default")
    parser.add_argument("--worlds", nargs="+", default=["training", "testing", "corridor"] * 2)
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # as the command sets it
    som = load_som(args.som)
    print(f"# capacity speed: {args.som} SOM, {len(args.worlds)} worlds, {args.minutes:g} min per start pose; "
          f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}")
    t = time.perf_counter()
    readings = controller_readings(["training"])
    collect_s = time.perf_counter() - t
    t = time.perf_counter()
    report = capacity(som, args.worlds, ["training"], minutes=args.minutes, readings=readings)
    test_s = time.perf_counter() - t
    print()
    print("| measure | value | target |")
    print("|---|---|---|")
    print(f"| readings for the clone (20,000, training world) | {collect_s:.1f} s | |")
    print(f"| clone and controller tested from {report['overall']['start_poses']} start poses | {test_s:.1f} s | |")
    print(f"| `som capacity`, one SOM, {len(args.worlds)} worlds | {collect_s + test_s:.1f} s | <= 120 s |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
