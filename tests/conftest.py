"""Shared fixtures. Tests run on one torch thread: they must stay green on a loaded 2-core machine."""

import os

import pytest
import torch

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")
torch.set_num_threads(1)

SHARED = os.path.join(os.path.dirname(__file__), "..", "..", "shared")


@pytest.fixture
def tmp_world(tmp_path):
    """Write a world YAML text to a file and return its path."""

    def write(text: str, name: str = "world.yaml"):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


@pytest.fixture
def stopped_run():
    """``run(cls, cfg, out, stop_at, watch=None)``: what `train` does into the new run directory ``out``,
    with a stop request once ``stop_at`` steps are done (as Ctrl-C / SIGTERM); returns the learner's
    summary. ``watch(learner)`` is called at every progress report."""
    from torch_garl.files.runs import RunDir
    from torch_garl.perception.som import load_som, save_som

    def run(cls, cfg, out, stop_at: int, watch=None) -> dict:
        rd = RunDir(out)
        with rd:
            rd.write_config(cfg)
            save_som(load_som(cfg.som), rd.path / "som.pt")
            learner = cls(cfg, rd)

            def stop(steps_done, figures):
                if watch is not None:
                    watch(learner)
                if steps_done >= stop_at:
                    learner.stop()

            learner.progress = stop
            return learner.run()

    return run


@pytest.fixture
def same_run():
    """``check(summary_a, summary_b, dir_a, dir_b)``: two runs of a tabular learner ended alike: the same
    summary (wall time aside) and the same final Q-table."""

    def check(a: dict, b: dict, dir_a, dir_b) -> None:
        keep = lambda s: {k: v for k, v in s.items() if k not in ("wall_s", "steps_per_s")}  # noqa: E731
        assert keep(a) == keep(b)
        q = [torch.load(d / "policy.pt", weights_only=True)["tensors"]["q"] for d in (dir_a, dir_b)]
        assert torch.equal(*q)

    return check


@pytest.fixture
def stopping_batch():
    """``make(batch_class, at)``: a subclass of a batch (``TTDBatch``, ``DQNBatch``) that stops its runs,
    as Ctrl-C does, once its first run has taken ``at`` steps."""

    def make(batch_class, at: int):
        class StoppingBatch(batch_class):
            def step(self, t0):
                super().step(t0)
                if self.members[0].steps == at:
                    self.stop()

        return StoppingBatch

    return make
