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
