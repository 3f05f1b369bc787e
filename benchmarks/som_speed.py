"""State-mapping throughput and training time of the two-layer SOM.

    python benchmarks/som_speed.py [--threads 2]

Prints one table: sonar vectors/s mapped to states in batches of 1024 (and one at a time), and the
wall seconds to train the SOM (default config) on 50,000 simulator readings.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.perception.datasets import collect_sonar  # noqa: E402
from torch_garl.perception.som import SomConfig, TwoLayerSOM, load_som  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--train-samples", type=int, default=50000)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"# SOM speed: {args.threads} torch threads; {platform.machine()}, {os.cpu_count()} cores, "
          f"torch {torch.__version__}")
    som = load_som("default")
    sonar, _ = collect_sonar("training", args.train_samples, robots=64, perturb=0.2, profile="noisy", seed=1)
    data = torch.as_tensor(sonar)
    batch = data[:1024]
    som(batch)
    n = 300
    t = time.perf_counter()
    for _ in range(n):
        som(batch)
    batched = n * 1024 / (time.perf_counter() - t)
    one = data[:1]
    t = time.perf_counter()
    for _ in range(2000):
        som(one)
    single_us = (time.perf_counter() - t) / 2000 * 1e6
    t = time.perf_counter()
    TwoLayerSOM(SomConfig()).fit(data)
    train_s = time.perf_counter() - t
    print()
    print("| measure | value | target |")
    print("|---|---|---|")
    print(f"| state mapping, batches of 1024 | {batched:,.0f} vectors/s | >= 200,000 |")
    print(f"| state mapping, one vector | {single_us:.0f} us | |")
    print(f"| training on {len(data):,} vectors ({SomConfig().epochs} epochs x 3 maps) | {train_s:.1f} s | <= 20 s |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
