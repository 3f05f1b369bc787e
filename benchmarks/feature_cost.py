"""What the general mapper's state costs a step (issue 31): the shipped ``general`` SOM (one map over the
derived features of ``torch_garl.perception.som.FEATURES``) on sonar [B, 16], at B = 1, 20, 160.

    python benchmarks/feature_cost.py [--calls 1000] [--repeats 5]

Three rows a B: ``derived_features`` with the mapper's own clip (0-d tensors, as its per-step path passes
it), the state as a run's ``SonarToState`` takes it (``som.fast_unit``, the whole mapping) and as a
batch of runs takes it (``fast_unit(alone=True)``: each robot's state as it would be alone). µs per call,
best of ``--repeats`` in one process, one torch thread. The last column is a digest of the values of
every call timed, so that a run with ``PYTHONPATH`` on an older tree shows whether the two trees give
the same values bit for bit (the same digest) as well as what each costs.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform

import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")

from advice_cost import per_call  # noqa: E402  (benchmarks/: the same timing loop)
from torch_garl.assets import shipped_som_path  # noqa: E402
from torch_garl.perception.som import derived_features, load_som  # noqa: E402


def digest(fn, inputs) -> str:
    h = hashlib.sha256()
    for sonar in inputs:
        h.update(fn(sonar).numpy().tobytes())
    return h.hexdigest()[:12]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    som = load_som(shipped_som_path("general"))
    clip = (som.clip[0], som.clip[1])
    rows = {
        "derived_features": lambda s: derived_features(s, som.config.features, clip),
        "the state (som.fast_unit)": lambda s: som.fast_unit(s),
        "the states of a batch of runs (fast_unit(alone=True))": lambda s: som.fast_unit(s, alone=True),
    }
    g = torch.Generator().manual_seed(0)
    print(f"# the general mapper, best of {args.repeats} x {args.calls} calls; {platform.machine()}, Python "
          f"{platform.python_version()}, torch {torch.__version__}, load average {os.getloadavg()[0]:.1f}")
    print("| B | what | µs a call | digest of the values |")
    print("|---|---|---|---|")
    for B in (1, 20, 160):
        sonar = torch.round(torch.rand(B, 16, generator=g) * 3.5 / 0.0254) * 0.0254 + 0.1  # quantised like the sonar's
        inputs = [sonar, sonar * 0.7, sonar.clamp(max=1.0), sonar.flip(-1)]
        for name, fn in rows.items():
            print(f"| {B} | {name} | {per_call(fn, sonar, args.calls, args.repeats) * 1e6:.0f} | {digest(fn, inputs)} |")


if __name__ == "__main__":
    main()
