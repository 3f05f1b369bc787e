"""Plots people would rather look at than read: SOM U-matrices and hit maps (matplotlib, lazily)."""

from __future__ import annotations

from pathlib import Path

import torch

__all__ = ["plot_som", "pyplot", "save_figure"]


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Lay out, write (creating the folder) and close a figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def plot_som(som, out: str | Path, sonar: torch.Tensor | None = None) -> Path:
    """Each layer's U-matrix (top row) and hit map (bottom row): hits on ``sonar`` [N, 16] when
    given, else the training hits stored in the SOM."""
    plt = pyplot()
    layers = som.maps  # [(name, KohonenMap)], layer 1 first, the state map last
    hits = {}
    if sonar is not None:
        hits = {name: units for (name, _), units in zip(layers, som.layer1(sonar))}
        hits[layers[-1][0]] = som(sonar)
    fig, axes = plt.subplots(2, len(layers), figsize=(4.4 * len(layers), 7.5), squeeze=False)
    for col, (name, m) in enumerate(layers):
        im = axes[0, col].imshow(m.u_matrix().numpy(), cmap="viridis")
        axes[0, col].set_title(f"{name}: U-matrix ({m.rows}x{m.cols})")
        fig.colorbar(im, ax=axes[0, col], shrink=0.8)
        h = torch.bincount(hits[name], minlength=m.units) if name in hits else m.hits
        im = axes[1, col].imshow(h.reshape(m.rows, m.cols).float().numpy(), cmap="magma")
        dead = int((h == 0).sum())
        axes[1, col].set_title(f"{name}: hits ({dead} dead units)")
        fig.colorbar(im, ax=axes[1, col], shrink=0.8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    return save_figure(fig, out, dpi=100)
