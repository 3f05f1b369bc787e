"""Inference speed of an exported policy (SOM state + greedy table lookup + action velocity).

    python benchmarks/policy_inference.py

Exports a policy from the default SOM and a random Q-table, loads it with ``load_policy``, and times
one sonar vector at a time and batches of 1024 on one torch thread.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from torch_garl.files.export import load_policy, save_policy  # noqa: E402
from torch_garl.perception.som import load_som  # noqa: E402


def measure(n_single: int = 3000, n_batches: int = 300) -> dict:
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "policy.pt")
        save_policy(path, som=load_som("default"), q=-torch.rand(220, 9, generator=torch.Generator().manual_seed(0)),
                    action_values=torch.linspace(-0.698, 0.698, 9))
        policy = load_policy(path)
    g = torch.Generator().manual_seed(1)
    sonar = 0.15 + 3.0 * torch.rand(1024, 16, generator=g)
    one = sonar[:1]
    with torch.no_grad():
        for _ in range(50):
            policy(one)
        t = time.perf_counter()
        for _ in range(n_single):
            policy(one)
        single_us = (time.perf_counter() - t) / n_single * 1e6
        policy(sonar)
        t = time.perf_counter()
        for _ in range(n_batches):
            policy(sonar)
        batched = n_batches * 1024 / (time.perf_counter() - t)
    return {"single_us": single_us, "batched": batched}


def main() -> int:
    r = measure()
    print("| measure | value | target |\n|---|---|---|")
    print(f"| one sonar vector | {r['single_us']:.0f} us | <= 100 us |")
    print(f"| batches of 1024 | {r['batched']:,.0f} vectors/s | >= 100,000 |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
