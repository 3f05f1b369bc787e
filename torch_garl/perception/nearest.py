"""The state mapper's per-step path: a two-layer SOM's winner searches in float64 NumPy, with the
torch path where float rounding could tell the two apart, so the state is always the one torch gives.

Torch finds a map's winner as the argmin of d_u = |w_u|² − 2 x·w_u in float32
(:func:`~torch_garl.perception.som.winners`). The same search in float64 picks the same unit whenever
the two nearest units' d lie farther apart than twice :func:`rounding_bound`, the most that float32
rounding (and the float32 inputs) can move a d. A row where they do not is mapped again by the
torch path (:meth:`NearestUnits.__call__`): the fast path never gives another state, only the same
state sooner (a handful of NumPy operations, where torch spends about fifteen small tensor operations
per step at B = 1).
"""

from __future__ import annotations

import numpy as np
import torch

from ..sim.nomad import SONARS

__all__ = ["UNIT_ROUNDOFF", "INPUT_ERROR", "rounding_bound", "nearest_units", "NearestUnits", "FeatureUnits"]

UNIT_ROUNDOFF = 2.0 ** -24
"""u of float32: a rounded operation's relative error is at most this."""
INPUT_ERROR = 4.0 * UNIT_ROUNDOFF
"""How far torch's float32 inputs (readings clipped and scaled to [0, 1]) lie at most from float64 ones."""


def rounding_bound(weight: np.ndarray, input_error: float = 0.0) -> float:
    """The most by which torch's float32 d_u = |w_u|² − 2 x·w_u can differ from the exact d_u of the
    float64 inputs, for any unit u of ``weight`` [U, D] and any input x in [0, 1]^D (every map's
    inputs lie there: clipped readings, derived features, normalised grid coordinates).

    A dot product of D terms rounds by at most D·u·Σ|terms|; |w|², x·w and their sum are three such
    (D + 2 roundings), and ``input_error`` (per component, absolute) is how far torch's own float32
    inputs may lie from the float64 ones, which moves d_u by at most 2·input_error·Σ|w_u|. Doubled, to
    leave room for the float64 search's own (far smaller) rounding."""
    w = np.abs(np.asarray(weight, dtype=np.float64))
    sq, l1 = float((w * w).sum(1).max()), float(w.sum(1).max())
    return 2.0 * ((w.shape[1] + 2) * UNIT_ROUNDOFF * (sq + 2.0 * l1) + 2.0 * input_error * l1)


def nearest_units(d: np.ndarray, bound: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Winners [N, G] of G maps from their d [N, G, U] (float64, d_u = |w_u|² − 2 x·w_u) and [N] bool:
    whether every map's winner is sure to be torch's, its d below every other unit's by more than
    2·``bound`` [G] (:func:`rounding_bound`). A map of one unit is always sure."""
    best = d.argmin(-1)
    if d.shape[-1] == 1:
        return best, np.ones(len(d), dtype=bool)
    two = np.partition(d, 1, axis=-1)  # the two smallest d of each map
    return best, ((two[..., 1] - two[..., 0]) > 2.0 * bound).all(-1)


class _Search:
    """G Kohonen maps of U units each, searched in one product: map g reads the input columns
    ``columns[g]`` of x [N, C]; its weights become column block g of W [C, G·U]."""

    def __init__(self, weights: list[torch.Tensor], columns: list[np.ndarray], n_inputs: int, input_error: float):
        w = [m.detach().double().numpy() for m in weights]
        self.units = w[0].shape[0]
        self.weight = np.zeros((n_inputs, len(w) * self.units))
        for g, (wg, cols) in enumerate(zip(w, columns)):
            self.weight[cols, g * self.units:(g + 1) * self.units] = wg.T
        self.sq_norm = np.concatenate([(wg * wg).sum(1) for wg in w])  # [G·U]
        self.bound = np.array([rounding_bound(wg, input_error) for wg in w])  # [G]

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Winners [N, G] of inputs x [N, C], and [N] whether all are sure (:func:`nearest_units`)."""
        d = self.sq_norm - 2.0 * (x @ self.weight)
        return nearest_units(d.reshape(len(x), len(self.bound), self.units), self.bound)


class NearestUnits:
    """``som.unit(sonar)`` (the state map's winner, without memory) of a
    :class:`~torch_garl.perception.som.TwoLayerSOM` over sonar groups only (no derived features:
    :attr:`applies`), searched in float64 NumPy; rows the search cannot be sure of go through
    ``som.unit`` itself. A snapshot of the SOM's weights when it is made: the SOM makes a new one
    whenever its table would be rebuilt (``refresh``, ``load_state_dict``).

    The readings are clipped and scaled here in float64; torch's float32 inputs lie within 4u of them
    (one rounding each for the difference, the range and the quotient), which the bound allows for.
    """

    def __init__(self, som):
        self.som = som
        cfg = som.config
        self.lo, self.hi = (float(v) for v in som.clip)
        columns = [np.asarray(cfg.front_sonars if g == "front" else cfg.right_sonars, dtype=np.int64)
                   for g in som.groups if g != "features"]
        if cfg.layers == 1:
            self.layer1 = None
            self.layer2 = _Search([som.layer2.weight], [np.concatenate(columns)], SONARS, INPUT_ERROR)
            return
        self.layer1 = _Search([m.weight for m in som.layer1_maps], columns, SONARS, INPUT_ERROR)
        self.strides = np.cumprod([1] + [m.units for m in som.layer1_maps[:0:-1]])[::-1].copy()  # [G] table index
        self.table = som.table.numpy().copy() if som.tabulated else None
        if self.table is None:  # layer 2 over the layer-1 winners' grid coordinates: torch's own float32 values
            self.coords = [m.normalised_coordinates(torch.arange(m.units)).double().numpy() for m in som.layer1_maps]
            self.layer2 = _Search([som.layer2.weight], [np.arange(2 * len(self.coords))], 2 * len(self.coords), 0.0)

    @staticmethod
    def applies(som) -> bool:
        """Whether ``som``'s inputs are readings only: derived features (``nearest_echo``) stay in torch."""
        return "features" not in som.groups

    def inputs(self, sonar: torch.Tensor) -> np.ndarray:
        """x [N, 16] in [0, 1], float64: every reading clipped and scaled; each map reads its group's."""
        s = sonar.numpy().reshape(-1, sonar.shape[-1]).astype(np.float64)
        return (np.minimum(np.maximum(s, self.lo), self.hi) - self.lo) / (self.hi - self.lo)  # (np.clip, without its wrapper)

    def __call__(self, sonar: torch.Tensor, alone: bool = False, group: int | None = None) -> torch.Tensor:
        """The state map's winners [...] (long) of sonar [..., 16] (metres, float32). With ``alone``,
        the rows torch decides go through ``som.unit`` one at a time, as each would alone (a batch of
        rows is one float32 product, whose rounding may depend on the rows beside); with ``group``,
        those of each block of ``group`` rows together, as that block alone sends them."""
        x = self.inputs(sonar)
        if self.layer1 is None:
            unit, sure = self.layer2(x)
            unit = unit[:, 0]
        else:
            winners, sure = self.layer1(x)
            if self.table is not None:
                unit = self.table[winners @ self.strides]
            else:
                z = np.concatenate([c[u] for c, u in zip(self.coords, winners.T)], 1)
                unit, sure2 = self.layer2(z)
                unit, sure = unit[:, 0], sure & sure2
        return _decide(self.som, sonar, torch.from_numpy(unit), sure, alone, group)


def _decide(som, sonar: torch.Tensor, out: torch.Tensor, sure: np.ndarray, alone: bool,
            group: int | None = None) -> torch.Tensor:
    """``out`` [N] with the rows that are not ``sure`` [N] mapped by torch's own search (``som.unit``):
    all in one call, or, ``alone``, one row at a time, or, with ``group``, one call a block of ``group``
    rows; reshaped as ``sonar`` [..., 16] less its last axis."""
    if not sure.all():  # a near tie: torch's own search decides
        flat = sonar.reshape(-1, sonar.shape[-1])
        unsure = np.flatnonzero(~sure)
        if alone:
            for r in unsure:
                out[r] = som.unit(flat[r:r + 1])[0]
        else:
            blocks = [unsure] if group is None else np.split(unsure, np.flatnonzero(np.diff(unsure // group)) + 1)
            for block in blocks:
                rows = torch.from_numpy(block)
                out[rows] = som.unit(flat[rows])
    return out.reshape(sonar.shape[:-1])


class FeatureUnits:
    """``som.unit(sonar)`` of a one-layer :class:`~torch_garl.perception.som.TwoLayerSOM` over derived
    features (:attr:`applies`), row by row as each row would map alone: torch computes the features of
    every row at once (element-wise and per-row operations: the rows of a batch are those of one row
    alone, ``tests/test_batch.py``), the state map is searched in float64 NumPy on torch's own float32
    inputs, and a near tie goes through ``som.unit`` alone."""

    def __init__(self, som):
        self.som = som
        dim = som.layer2.weight.shape[1]
        self.search = _Search([som.layer2.weight], [np.arange(dim)], dim, 0.0)

    @staticmethod
    def applies(som) -> bool:
        """Whether ``som`` is one layer over its inputs (features among them), searched without a table."""
        return som.config.layers == 1 and not som.tabulated

    def __call__(self, sonar: torch.Tensor) -> torch.Tensor:
        """The state map's winners [...] (long) of sonar [..., 16] (metres, float32), each as alone."""
        x = self.som.state_input(sonar.reshape(-1, sonar.shape[-1])).double().numpy()
        unit, sure = self.search(x)
        return _decide(self.som, sonar, torch.from_numpy(unit[:, 0]), sure, alone=True)
