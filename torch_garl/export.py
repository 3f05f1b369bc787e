"""Policies as tensors: ``save_policy`` writes a learned controller (both SOM layers, the
pre-processing constants, the greedy action table, the Q-table, the actions' angular velocities,
the advice parameters) with JSON metadata, as a plain ``torch.save`` dict of tensors and strings or
as safetensors; ``load_policy`` returns an ``nn.Module`` mapping sonar [*, 16] to rad/s.

Nothing in the file is a pickled object: ``torch.load(path, weights_only=True)`` reads it with
torch alone. Tensor names (all float32 unless said):

| name | shape | meaning |
|---|---|---|
| ``front_weight``, ``right_weight`` | [U1, 5], [U1, 4] | layer-1 SOM weights (front, right groups) |
| ``front_index``, ``right_index`` | [5], [4] (int64) | which sonars feed each group |
| ``clip`` | [2] | readings are clipped to [clip[0], clip[1]] and scaled to [0, 1] |
| ``state_table`` | [U1 · U1] (int64) | layer-2 state of each pair of layer-1 winners (front · U1 + right) |
| ``layer2_weight`` | [S, 4] | layer-2 SOM weights (the table is derived from them) |
| ``greedy`` | [S] (int64) | argmax_a Q(s, a): the action index in A* of each state |
| ``q`` | [S, A*] | the Q-table |
| ``action_values`` | [A] | angular velocity (rad/s) of each base action |
| ``advice_alpha`` | [J] | gain of each advice block (J = A* − A); the fuzzy rules are in the metadata |
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch
from torch import nn

from .errors import ExportError

__all__ = ["save_policy", "load_policy", "read_policy_file", "write_policy_file", "export_run", "ExportedPolicy",
           "POLICY_FORMAT", "POLICY_VERSION"]

POLICY_FORMAT = "torch_garl.policy"
POLICY_VERSION = 1
_REQUIRED = ("front_weight", "right_weight", "front_index", "right_index", "clip", "state_table", "layer2_weight",
             "greedy", "q", "action_values", "advice_alpha")


def policy_tensors(som, q: torch.Tensor, action_values: torch.Tensor, advice=()) -> dict[str, torch.Tensor]:
    """The tensors of a policy (see the module docstring)."""
    q = q.detach().float().contiguous()
    return {
        "front_weight": som.front.weight.detach().float().contiguous(),
        "right_weight": som.right.weight.detach().float().contiguous(),
        "front_index": som.front_index.clone(),
        "right_index": som.right_index.clone(),
        "clip": som.clip.clone(),
        "state_table": som.table.clone(),
        "layer2_weight": som.layer2.weight.detach().float().contiguous(),
        "greedy": q.argmax(-1),
        "q": q,
        "action_values": torch.as_tensor(action_values, dtype=torch.float32).clone(),
        "advice_alpha": torch.tensor([float(b.alpha) for b in advice], dtype=torch.float32),
    }


def _metadata(config, source: str | None, advice) -> dict:
    from . import __version__
    from .config import to_dict

    fuzzy = None
    if advice:
        fuzzy = advice[0].controller.config.to_dict() if hasattr(advice[0].controller.config, "to_dict") else None
    return {"format": POLICY_FORMAT, "version": POLICY_VERSION, "torch_garl": __version__,
            "source_run": source, "config": to_dict(config) if config is not None else None,
            "advice_limit": float(advice[0].limit) if advice else None, "fuzzy": fuzzy}


def save_policy(path: str | Path, *, som, q: torch.Tensor, action_values: torch.Tensor, advice=(), config=None,
                source: str | None = None, fmt: str | None = None) -> Path:
    """Write a policy file atomically; ``fmt`` is ``"pt"`` or ``"safetensors"`` (default: by suffix)."""
    return write_policy_file(path, policy_tensors(som, q, action_values, advice), _metadata(config, source, advice), fmt)


def read_tensor_payload(path: str | Path, fmt: str, version: int, what: str) -> tuple[object, dict]:
    """Load a ``torch.save`` payload {format, version, metadata (JSON), tensors} with
    ``weights_only=True`` and check its format and version; returns (tensors, metadata) — the
    tensors not yet checked. ``what`` names the kind of file in errors."""
    path = Path(path)
    if not path.exists():
        raise ExportError(f"{path}: {what} file not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(payload, dict) or payload.get("format") != fmt:
            raise ExportError(f"{path}: not a torch_garl {what} file")
        if type(payload.get("version")) is not int or payload["version"] != version:
            raise ExportError(f"{path}: {what} format version {payload.get('version')!r}; "
                              f"this torch_garl reads version {version}")
        meta = json.loads(payload.get("metadata") or "{}")
    except ExportError:
        raise
    except Exception as exc:  # truncated or foreign files fail in many ways
        raise ExportError(f"{path}: not a readable {what} file ({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(meta, dict):
        raise ExportError(f"{path}: the metadata is not a JSON object")
    return payload.get("tensors"), meta


def read_policy_file(path: str | Path) -> tuple[dict[str, torch.Tensor], dict]:
    """(tensors, metadata) of a policy file, checked: format, version, every tensor, their shapes."""
    path = Path(path)
    if path.suffix != ".safetensors":
        tensors, meta = read_tensor_payload(path, POLICY_FORMAT, POLICY_VERSION, "policy")
    else:
        if not path.exists():
            raise ExportError(f"{path}: policy file not found")
        try:
            from safetensors import safe_open

            with safe_open(str(path), framework="pt") as fh:
                tensors = {k: fh.get_tensor(k) for k in fh.keys()}
                meta = json.loads((fh.metadata() or {}).get("torch_garl", "{}"))
        except Exception as exc:  # truncated or foreign files fail in many ways
            raise ExportError(f"{path}: not a readable policy file ({type(exc).__name__}: {str(exc)[:200]})") from None
        if not isinstance(meta, dict):
            raise ExportError(f"{path}: the metadata is not a JSON object")
    if meta.get("format") != POLICY_FORMAT:
        raise ExportError(f"{path}: not a torch_garl policy file (metadata format {meta.get('format')!r})")
    if meta.get("version") != POLICY_VERSION:
        raise ExportError(f"{path}: policy format version {meta.get('version')!r}; this torch_garl reads {POLICY_VERSION}")
    if not isinstance(tensors, dict):
        raise ExportError(f"{path}: no tensors")
    missing = [k for k in _REQUIRED if k not in tensors]
    if missing:
        raise ExportError(f"{path}: missing tensor(s) {', '.join(missing)}")
    _check_shapes(path, tensors)
    limit = meta.get("advice_limit")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, float))
                              or not 0 < limit <= sys.float_info.max):
        raise ExportError(f"{path}: advice_limit must be a positive number, found {limit!r}")
    if meta.get("fuzzy"):
        from .advice import parse_fuzzy_dict
        from .errors import ConfigError

        try:
            parse_fuzzy_dict(meta["fuzzy"], source=str(path))
        except ConfigError as exc:
            raise ExportError(f"the fuzzy controller in the metadata is malformed: {exc}") from None
    return tensors, meta


_DIMS = {"front_weight": 2, "right_weight": 2, "front_index": 1, "right_index": 1, "clip": 1, "state_table": 1,
         "layer2_weight": 2, "greedy": 1, "q": 2, "action_values": 1, "advice_alpha": 1}
_INT64 = ("front_index", "right_index", "state_table", "greedy")


def _check_shapes(path: Path, t: dict[str, torch.Tensor]) -> None:
    def bad(msg):
        return ExportError(f"{path}: {msg}")

    for k, dim in _DIMS.items():
        v, dtype = t[k], torch.int64 if k in _INT64 else torch.float32
        if not isinstance(v, torch.Tensor) or v.layout != torch.strided or v.device.type != "cpu":
            raise bad(f"{k} is not a dense tensor, found {type(v).__name__}")
        if v.dtype != dtype or v.dim() != dim:
            raise bad(f"{k} must be a {dim}-D {dtype} tensor, found {v.dim()}-D {v.dtype}")
        if k != "advice_alpha" and v.numel() == 0:
            raise bad(f"{k} is empty")
    if t["layer2_weight"].shape[1] != 4:
        raise bad(f"layer2_weight must be [S, 4], found {tuple(t['layer2_weight'].shape)}")
    if any(int(t[k].min()) < 0 or int(t[k].max()) > 15 for k in ("front_index", "right_index")):
        raise bad("front_index / right_index hold sonars outside 0..15")
    u_f, d_f = t["front_weight"].shape if t["front_weight"].dim() == 2 else (None, None)
    u_r, d_r = t["right_weight"].shape if t["right_weight"].dim() == 2 else (None, None)
    if u_f is None or u_r is None:
        raise bad("front_weight and right_weight must be 2-D")
    if t["front_index"].shape != (d_f,) or t["right_index"].shape != (d_r,):
        raise bad(f"front_index / right_index shapes {tuple(t['front_index'].shape)} / {tuple(t['right_index'].shape)} "
                  f"do not match the weights' {d_f} / {d_r} inputs")
    if t["clip"].shape != (2,) or not float(t["clip"][0]) < float(t["clip"][1]):
        raise bad("clip must be [low, high] with low < high")
    S = t["layer2_weight"].shape[0]
    if t["state_table"].shape != (u_f * u_r,) or t["state_table"].dtype != torch.int64:
        raise bad(f"state_table must be int64 [{u_f * u_r}], found {t['state_table'].dtype} {tuple(t['state_table'].shape)}")
    if int(t["state_table"].min()) < 0 or int(t["state_table"].max()) >= S:
        raise bad(f"state_table holds states outside 0..{S - 1}")
    q = t["q"]
    if q.dim() != 2 or q.shape[0] != S:
        raise bad(f"q must be [{S}, A*], found {tuple(q.shape)}")
    A, J = t["action_values"].shape[0], t["advice_alpha"].shape[0]
    if q.shape[1] != A + J:
        raise bad(f"q has {q.shape[1]} actions but action_values + advice_alpha give {A} + {J}")
    if t["greedy"].shape != (S,) or int(t["greedy"].min()) < 0 or int(t["greedy"].max()) >= A + J:
        raise bad(f"greedy must be [{S}] indices into A* (0..{A + J - 1})")
    finite = ("front_weight", "right_weight", "layer2_weight", "q", "action_values", "clip", "advice_alpha")
    if not all(torch.isfinite(t[k]).all() for k in finite):
        raise bad("non-finite values in the weights, clip, Q, action values or advice gains")


class ExportedPolicy(nn.Module):
    """sonar [*, 16] (m) -> angular velocity [*] (rad/s): SOM state, greedy action, its velocity.

    Without advice blocks it is plain tensor code (``torch.jit.script`` and ``torch.export`` work).
    """

    def __init__(self, tensors: dict[str, torch.Tensor], advice: nn.ModuleList | None = None):
        super().__init__()
        for k in _REQUIRED:
            self.register_buffer(k, tensors[k].clone())
        self.n_right = int(tensors["right_weight"].shape[0])
        self.n_base = int(tensors["action_values"].shape[0])
        self.advice = advice if advice is not None else nn.ModuleList()
        # the scaling x = (clip(sonar) - lo) / (hi - lo) folded into each map's ranking
        # |w|^2 - 2 x.w = (|w|^2 + 2 lo/d sum(w)) - (2/d) clip(sonar).w, d = hi - lo
        lo, d = float(self.clip[0]), float(self.clip[1] - self.clip[0])
        self.alpha = -2.0 / d
        for name in ("front", "right"):
            w = getattr(self, f"{name}_weight")
            self.register_buffer(f"{name}_bias", ((w ** 2).sum(-1) + 2.0 * lo / d * w.sum(-1))[None, :])
            self.register_buffer(f"{name}_weight_t", w.t().contiguous())
        self.register_buffer("sensors", torch.cat([self.front_index, self.right_index]))
        self.n_front_in = int(self.front_index.shape[0])
        self.register_buffer("state_omega", self.action_values[self.greedy.clamp(max=self.n_base - 1)])

    def state(self, sonar: torch.Tensor) -> torch.Tensor:
        """SOM state [*] of sonar [*, 16]: nearest units by |w|² − 2 x·w, as ``TwoLayerSOM`` ranks them."""
        lead = sonar.shape[:-1]
        x = sonar.float().clamp(self.clip[0], self.clip[1]).index_select(-1, self.sensors).reshape(-1, self.sensors.shape[0])
        wf = torch.addmm(self.front_bias, x[:, : self.n_front_in], self.front_weight_t, alpha=self.alpha).argmin(-1)
        wr = torch.addmm(self.right_bias, x[:, self.n_front_in:], self.right_weight_t, alpha=self.alpha).argmin(-1)
        return self.state_table[wf * self.n_right + wr].reshape(lead)

    def action(self, sonar: torch.Tensor) -> torch.Tensor:
        return self.greedy[self.state(sonar)]

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        state = self.state(sonar)
        omega = self.state_omega[state]
        if len(self.advice) == 0:
            return omega
        a = self.greedy[state]
        j = 0
        for block in self.advice:
            omega = torch.where(a == self.n_base + j, block(sonar).to(omega.dtype), omega)
            j += 1
        return omega


def export_run(run: str | Path, out: str | Path, fmt: str = "pt") -> tuple[Path, dict]:
    """Copy run ``run``'s final policy to ``out`` as ``fmt`` (``pt`` or ``safetensors``), checked on
    the way; returns (path, metadata)."""
    from .errors import RunDirError
    from .runs import RunDir

    rd = RunDir(run)
    if not rd.policy_file.exists():
        raise RunDirError(f"{rd.path}: no final policy (policy.pt); has the run finished?")
    cfg = rd.read_config()
    if cfg.learner == "dqn":
        raise ExportError(f"{rd.path}: a DQN run's policy is a network, not a state table; its policy.pt is already "
                          f"tensors only (torch_garl.baselines.load_dqn_policy reads it)")
    tensors, meta = read_policy_file(rd.policy_file)
    meta = {**meta, "source_run": str(rd.path), "learner": cfg.learner}
    return write_policy_file(out, tensors, meta, fmt), meta


def write_policy_file(path: str | Path, tensors: dict[str, torch.Tensor], meta: dict, fmt: str | None = None) -> Path:
    """Write checked policy tensors and metadata atomically as ``pt`` or ``safetensors``."""
    from .runs import atomic_torch_save

    path = Path(path)
    fmt = fmt or ("safetensors" if path.suffix == ".safetensors" else "pt")
    if fmt == "safetensors":
        try:
            from safetensors.torch import save_file
        except ImportError:
            raise ExportError("--format safetensors needs the safetensors package: "
                              "pip install 'torch_garl[safetensors]'") from None
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp), metadata={"torch_garl": json.dumps(meta)})
        tmp.replace(path)
        return path
    if fmt != "pt":
        raise ExportError(f"unknown export format {fmt!r}; expected 'pt' or 'safetensors'")
    return atomic_torch_save({"format": POLICY_FORMAT, "version": POLICY_VERSION, "metadata": json.dumps(meta),
                              "tensors": tensors}, path)


def load_policy(path: str | Path) -> ExportedPolicy:
    """The policy in ``path`` as an ``nn.Module`` (sonar [*, 16] -> rad/s); faults are :class:`ExportError`."""
    tensors, meta = read_policy_file(path)
    advice = None
    if tensors["advice_alpha"].numel():
        from .advice import AdviceBlock, FuzzyController, parse_fuzzy_dict

        if not meta.get("fuzzy"):
            raise ExportError(f"{path}: advice actions without the fuzzy controller's rules in the metadata")
        controller = FuzzyController(parse_fuzzy_dict(meta["fuzzy"], source=str(path)))
        advice = nn.ModuleList([AdviceBlock(controller, alpha=float(a), limit=float(meta.get("advice_limit") or 0.698))
                                for a in tensors["advice_alpha"].tolist()])
    policy = ExportedPolicy(tensors, advice)
    policy.metadata = meta
    return policy
