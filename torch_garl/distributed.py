"""Seeds beyond one machine: the same jobs as the process backend, run as Ray tasks.

Install with ``pip install 'torch_garl[ray]'``; ``compare(..., backend="ray", address=ADDR)``
connects to an existing cluster (``ray://host:10001`` or ``auto``) or, with no address, starts a
local one. Each task runs :func:`torch_garl.experiments.run_one`, so a seed gives the same result
on either backend (runs are seeded and single-threaded; nothing depends on the worker). Run
directories are written by the workers: on a multi-machine cluster give ``--out`` a path on a
shared file system.
"""

from __future__ import annotations

from .errors import TorchGarlError

__all__ = ["run_jobs_ray"]


def run_jobs_ray(jobs: list[tuple], evaluate: bool, address: str | None = None, progress=None) -> list[dict]:
    """Run (config, seed, run_dir, overrides) jobs as Ray tasks (one CPU each); returns their summaries."""
    try:
        import ray
    except ImportError:
        raise TorchGarlError("--backend ray needs Ray: pip install 'torch_garl[ray]'") from None
    from .experiments import run_one

    started = False
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
        started = True
    try:
        task = ray.remote(num_cpus=1)(run_one)
        pending = {task.remote(c, s, path, list(ov), evaluate): (c, s) for c, s, path, ov in jobs}
        results = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                pending.pop(ref)
                results.append(ray.get(ref))
                if progress:
                    progress(results[-1])
        return results
    finally:
        if started:
            ray.shutdown()
