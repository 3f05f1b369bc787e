"""What one call of an advice block costs (issue 31): the fuzzy support module's advice2 block on sonar
[B, 16], in eager mode and as the env calls it (``scripted_advice``: a TorchScript copy), at B = 1, 20, 160.

    python benchmarks/advice_cost.py [--calls 1000] [--repeats 5]

µs per call, best of ``--repeats`` in one process, one torch thread; the last column says whether the two
gave the same values bit for bit on every call timed. Run with ``PYTHONPATH`` on an older tree to time
its eager block (a tree without ``scripted_advice`` prints the eager column only).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch


def per_call(block, sonar: torch.Tensor, calls: int, repeats: int) -> float:
    for _ in range(20):  # (TorchScript profiles its first calls)
        block(sonar)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            block(sonar)
        best = min(best, (time.perf_counter() - t) / calls)
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    from torch_garl.rules import advice

    block = advice.make_advice((1.7,))[0]
    fast = advice.scripted_advice(block) if hasattr(advice, "scripted_advice") else None
    g = torch.Generator().manual_seed(0)
    print(f"# advice2 (alpha 1.7), best of {args.repeats} x {args.calls} calls; {platform.machine()}, Python "
          f"{platform.python_version()}, torch {torch.__version__}, load average {os.getloadavg()[0]:.1f}")
    print("| B | eager: µs a call | as the env calls it: µs a call | eager ÷ env's | the same values |")
    print("|---|---|---|---|---|")
    for B in (1, 20, 160):
        sonar = torch.round(torch.rand(B, 16, generator=g) * 3.5 / 0.0254) * 0.0254 + 0.1
        eager = per_call(block, sonar, args.calls, args.repeats)
        if fast is None:
            print(f"| {B} | {eager * 1e6:.0f} | | | |")
            continue
        env = per_call(fast, sonar, args.calls, args.repeats)
        same = all(torch.equal(fast(s), block(s)) for s in (sonar, sonar * 0.7, sonar.clamp(max=2.5)))
        print(f"| {B} | {eager * 1e6:.0f} | {env * 1e6:.0f} | {eager / env:.2f} | {'yes' if same else 'NO'} |")


if __name__ == "__main__":
    main()
