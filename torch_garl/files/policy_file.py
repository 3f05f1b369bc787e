"""Policy files: read, check and write the two policy formats, each as ``.pt`` (a ``torch.save`` dict
of tensors and strings) or safetensors, with one reader per file kind (:func:`read_payload` tells
them apart by content). ``save_policy`` writes a learned controller (both SOM layers, the
pre-processing constants, the greedy action table, the Q-table, the actions' angular velocities,
the advice parameters) with JSON metadata; :func:`torch_garl.files.export.load_policy` turns a file into
an ``nn.Module`` mapping sonar [*, 16] to rad/s.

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

A mapper other than the paper's layout (``TwoLayerSOM.is_paper_layout`` false: features, one layer,
three maps, no table) is stored whole instead of the first seven tensors: ``som.<name>`` for every
tensor of its ``state_dict`` and its :class:`~torch_garl.perception.som.SomConfig` as ``som_config`` in the
metadata (:func:`policy_mapper` rebuilds it); ``greedy``, ``q``, ``action_values`` and
``advice_alpha`` are as above.

A DQN run exports its Q-network instead (format ``torch_garl.dqn_policy``, as the run's own
``policy.pt``): ``clip`` [2], ``mlp.{2i}.weight`` / ``mlp.{2i}.bias`` of the ``nn.Linear`` layers
(ReLU between them; widths ``n_sonars``, ``hidden``…, ``n_actions`` in the metadata),
``action_values`` [A] and, with advice actions, ``advice_alpha`` [J] and the fuzzy rules in the
metadata; :class:`~torch_garl.files.export.ExportedDQNPolicy` runs it.

The writers take the format from the file's suffix (``.safetensors``; ``.pt`` / ``.pth``; else
``pt``) and refuse a format the suffix contradicts; the readers tell the formats apart by content.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import torch

from ..config import to_dict
from ..errors import ConfigError, ExportError, load_fault, warnings_unless_it_fails
from ..perception.som import som_from_state
from ..rules.advice import AdviceBlock, parse_fuzzy_dict
from ..version import __version__
from .runs import atomic_torch_save, atomic_write

__all__ = ["save_policy", "policy_tensors", "read_payload", "read_tensor_payload", "read_policy_file", "read_dqn_file",
           "check_policy", "check_dqn", "policy_mapper", "write_policy_file", "policy_file_format", "fuzzy_gains", "advice_metadata",
           "POLICY_FORMAT", "POLICY_VERSION", "POLICY_TENSORS", "DQN_POLICY_FORMAT", "DQN_POLICY_VERSION",
           "SUFFIX_FORMATS"]

POLICY_FORMAT = "torch_garl.policy"
POLICY_VERSION = 1
DQN_POLICY_FORMAT = "torch_garl.dqn_policy"
DQN_POLICY_VERSION = 1
POLICY_TENSORS = ("front_weight", "right_weight", "front_index", "right_index", "clip", "state_table", "layer2_weight",
             "greedy", "q", "action_values", "advice_alpha")


MAPPER_PREFIX = "som."
"""Prefix of a general mapper's tensors in a policy file (its ``state_dict`` names follow)."""


def policy_tensors(som, q: torch.Tensor, action_values: torch.Tensor, advice=()) -> dict[str, torch.Tensor]:
    """The tensors of a policy (see the module docstring)."""
    q = q.detach().float().contiguous()
    if not som.is_paper_layout:
        return {**{MAPPER_PREFIX + k: v.detach().clone().contiguous() for k, v in som.state_dict().items()},
                "greedy": q.argmax(-1), "q": q,
                "action_values": torch.as_tensor(action_values, dtype=torch.float32).clone(),
                "advice_alpha": fuzzy_gains(advice)}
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
        "advice_alpha": fuzzy_gains(advice),
    }


def _split_advice(advice) -> tuple[list, list]:
    """(fuzzy blocks, blocks you wrote) of an A*-ordered advice list; the fuzzy ones come first."""
    fuzzy = [b for b in advice if isinstance(b, AdviceBlock)]
    if any(not isinstance(b, AdviceBlock) for b in advice[: len(fuzzy)]):
        raise ExportError("advice blocks: the fuzzy blocks (advice.alphas) must come before the blocks you wrote "
                          "(advice.blocks), as a run orders them")
    return fuzzy, list(advice[len(fuzzy):])


def fuzzy_gains(advice) -> torch.Tensor:
    return torch.tensor([float(b.alpha) for b in _split_advice(advice)[0]], dtype=torch.float32)


def advice_metadata(advice, config) -> dict:
    """``advice_limit`` and ``fuzzy`` (the fuzzy blocks' clamp and rules) and ``advice_blocks`` (the
    import paths of the blocks you wrote, from ``config.advice.blocks``)."""
    fuzzy, custom = _split_advice(advice)
    specs = list(config.advice.blocks) if config is not None else []
    if len(specs) != len(custom):
        raise ExportError(f"{len(custom)} advice block(s) you wrote, but {len(specs)} import path(s) in the config's "
                          f"advice.blocks: a policy file names such blocks by import path")
    rules = None
    if fuzzy and hasattr(fuzzy[0].controller.config, "to_dict"):
        rules = fuzzy[0].controller.config.to_dict()
    return {"advice_limit": float(fuzzy[0].limit) if fuzzy else None, "fuzzy": rules, "advice_blocks": specs}


def _metadata(config, source: str | None, advice, som=None) -> dict:
    meta = {"format": POLICY_FORMAT, "version": POLICY_VERSION, "torch_garl": __version__,
            "source_run": source, "config": to_dict(config) if config is not None else None,
            **advice_metadata(advice, config)}
    if som is not None and not som.is_paper_layout:
        meta["som_config"] = dataclasses.asdict(som.config)
    return meta


def save_policy(path: str | Path, *, som, q: torch.Tensor, action_values: torch.Tensor, advice=(), config=None,
                source: str | None = None, fmt: str | None = None) -> Path:
    """Write a policy file atomically; ``fmt`` is ``"pt"`` or ``"safetensors"`` (default: by suffix).
    Advice blocks you wrote are recorded by their import paths, ``config.advice.blocks``."""
    return write_policy_file(path, policy_tensors(som, q, action_values, advice), _metadata(config, source, advice, som),
                             fmt)


SUFFIX_FORMATS = {".safetensors": "safetensors", ".pt": "pt", ".pth": "pt"}  # the format each suffix names


def policy_file_format(path: str | Path, fmt: str | None = None) -> str:
    """The format (``pt`` or ``safetensors``) to write ``path`` in: ``fmt``, or the one its suffix
    names (``.safetensors``; ``.pt`` / ``.pth``; anything else: ``pt``). An ``fmt`` that contradicts
    the suffix (``pt`` as ``x.safetensors``, ``safetensors`` as ``x.pt``) is an :class:`ExportError`."""
    path = Path(path)
    implied = SUFFIX_FORMATS.get(path.suffix.lower())
    if fmt is None:
        return implied or "pt"
    if fmt not in ("pt", "safetensors"):
        raise ExportError(f"{path}: unknown export format {fmt!r}; expected 'pt' or 'safetensors'")
    if implied is not None and implied != fmt:
        raise ExportError(f"{path}: format {fmt!r} does not match the file's suffix {path.suffix!r} (a {implied} "
                          f"file); name the file *{'.safetensors' if fmt == 'safetensors' else '.pt'} or leave "
                          f"the format out")
    return fmt


def _is_safetensors(path: Path) -> bool:
    """Whether ``path``'s content is a safetensors file (an 8-byte header length, then a JSON header)
    rather than a ``torch.save`` zip: readers go by content, not by suffix."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(9)
    except OSError as exc:
        raise ExportError(f"{path}: cannot read the file ({type(exc).__name__}: {exc.strerror or exc})") from None
    return len(head) == 9 and head[8:9] == b"{" and not head.startswith(b"PK")


def _load_pt(path: Path, versions: dict[str, int], what: str) -> tuple[str, object, dict]:
    """(format, tensors not yet checked, metadata) of a ``torch.save`` payload
    {format, version, metadata (JSON), tensors} whose format is one of ``versions``' keys."""
    try:
        with open(path, "rb") as fh:  # a file object: torch.load itself must not go by the suffix either
            payload = torch.load(fh, map_location="cpu", weights_only=True)
        fmt = payload.get("format") if isinstance(payload, dict) else None
        if not isinstance(fmt, str) or fmt not in versions:
            raise ExportError(f"{path}: not a torch_garl {what} file")
        version = versions[fmt]
        if type(payload.get("version")) is not int or payload["version"] != version:
            raise ExportError(f"{path}: {what} format version {payload.get('version')!r}; "
                              f"this torch_garl reads version {version}")
        meta = json.loads(payload.get("metadata") or "{}")
    except ExportError:
        raise
    except Exception as exc:  # truncated or foreign files fail in many ways
        named = "; named .safetensors, it has no safetensors header either" if path.suffix == ".safetensors" else ""
        raise ExportError(f"{path}: not a readable {what} file ({load_fault(exc)}{named})") from None
    if not isinstance(meta, dict):
        raise ExportError(f"{path}: the metadata is not a JSON object")
    return fmt, payload.get("tensors"), meta


@warnings_unless_it_fails()
def read_tensor_payload(path: str | Path, fmt: str, version: int, what: str) -> tuple[object, dict]:
    """Load a ``torch.save`` payload {format, version, metadata (JSON), tensors} with
    ``weights_only=True`` and check its format and version; returns (tensors, metadata) — the
    tensors not yet checked. ``what`` names the kind of file in errors."""
    path = Path(path)
    if not path.exists():
        raise ExportError(f"{path}: {what} file not found")
    _, tensors, meta = _load_pt(path, {fmt: version}, what)
    return tensors, meta


def _read_safetensors(path: Path, versions: dict[str, int], what: str) -> tuple[str, dict, dict]:
    try:
        from safetensors import safe_open

        with safe_open(str(path), framework="pt") as fh:
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}
            meta = json.loads((fh.metadata() or {}).get("torch_garl", "{}"))
    except ImportError:
        raise ExportError(f"{path}: reading a safetensors file needs the safetensors package: "
                          "pip install 'torch_garl[safetensors]'") from None
    except Exception as exc:  # truncated or foreign files fail in many ways
        raise ExportError(f"{path}: not a readable {what} file ({load_fault(exc)})") from None
    if not isinstance(meta, dict):
        raise ExportError(f"{path}: the metadata is not a JSON object")
    fmt = meta.get("format")
    if not isinstance(fmt, str) or fmt not in versions:
        raise ExportError(f"{path}: not a torch_garl {what} file (metadata format {fmt!r})")
    if type(meta.get("version")) is not int or meta["version"] != versions[fmt]:
        raise ExportError(f"{path}: {what} format version {meta.get('version')!r}; "
                          f"this torch_garl reads version {versions[fmt]}")
    return fmt, tensors, meta


@warnings_unless_it_fails()
def read_payload(path: str | Path, versions: dict[str, int], what: str = "policy") -> tuple[str, object, dict]:
    """(format, tensors not yet checked, metadata) of a ``pt`` or safetensors file, told apart by content."""
    path = Path(path)
    if not path.exists():
        raise ExportError(f"{path}: {what} file not found")
    if _is_safetensors(path):
        return _read_safetensors(path, versions, what)
    return _load_pt(path, versions, what)


def _n_custom(path: Path, meta: dict) -> int:
    """How many advice blocks you wrote the policy names (``advice_blocks``: import paths)."""
    specs = meta.get("advice_blocks") or []
    if not isinstance(specs, list) or not all(isinstance(s, str) for s in specs):
        raise ExportError(f"{path}: advice_blocks must be a list of import paths, found {specs!r}")
    return len(specs)


def _check_advice_meta(path: Path, meta: dict) -> None:
    _n_custom(path, meta)
    limit = meta.get("advice_limit")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, float))
                              or not 0 < limit <= sys.float_info.max):
        raise ExportError(f"{path}: advice_limit must be a positive number, found {limit!r}")
    if meta.get("fuzzy"):
        try:
            parse_fuzzy_dict(meta["fuzzy"], source=str(path))
        except ConfigError as exc:
            raise ExportError(f"the fuzzy controller in the metadata is malformed: {exc}") from None


def check_policy(path: Path, tensors, meta: dict) -> tuple[dict[str, torch.Tensor], dict]:
    if meta.get("format") != POLICY_FORMAT:
        raise ExportError(f"{path}: not a torch_garl policy file (metadata format {meta.get('format')!r})")
    if meta.get("version") != POLICY_VERSION:
        raise ExportError(f"{path}: policy format version {meta.get('version')!r}; this torch_garl reads {POLICY_VERSION}")
    if not isinstance(tensors, dict):
        raise ExportError(f"{path}: no tensors")
    if meta.get("som_config") is not None:  # a general mapper, stored whole
        _check_advice_meta(path, meta)
        som = policy_mapper(path, tensors, meta)
        _check_table(path, tensors, som.n_states, _n_custom(path, meta))
        return tensors, meta
    missing = [k for k in POLICY_TENSORS if k not in tensors]
    if missing:
        raise ExportError(f"{path}: missing tensor(s) {', '.join(missing)}")
    _check_advice_meta(path, meta)
    _check_shapes(path, tensors, _n_custom(path, meta))
    return tensors, meta


def policy_mapper(path: str | Path, tensors: dict, meta: dict):
    """The state mapper of a policy file that stores one whole (``som_config`` in the metadata, its
    tensors under ``som.``): a :class:`~torch_garl.perception.som.TwoLayerSOM`, checked as a SOM file is."""
    state = {k[len(MAPPER_PREFIX):]: v for k, v in tensors.items() if str(k).startswith(MAPPER_PREFIX)}
    try:
        return som_from_state(meta.get("som_config"), state)
    except ValueError as exc:
        raise ExportError(f"{path}: the policy's state mapper is damaged: {exc}") from None


@warnings_unless_it_fails()
def read_policy_file(path: str | Path) -> tuple[dict[str, torch.Tensor], dict]:
    """(tensors, metadata) of a (SOM + table) policy file, ``pt`` or safetensors (told apart by
    content, not suffix), checked: format, version, every tensor, their shapes."""
    path = Path(path)
    _, tensors, meta = read_payload(path, {POLICY_FORMAT: POLICY_VERSION})
    return check_policy(path, tensors, meta)


_DIMS = {"front_weight": 2, "right_weight": 2, "front_index": 1, "right_index": 1, "clip": 1, "state_table": 1,
         "layer2_weight": 2, "greedy": 1, "q": 2, "action_values": 1, "advice_alpha": 1}
_INT64 = ("front_index", "right_index", "state_table", "greedy")


def _check_shapes(path: Path, t: dict[str, torch.Tensor], n_custom: int = 0) -> None:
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
    if not all(torch.isfinite(t[k]).all() for k in ("front_weight", "right_weight", "layer2_weight", "clip")):
        raise bad("non-finite values in the weights or clip")
    S = t["layer2_weight"].shape[0]
    if t["state_table"].shape != (u_f * u_r,) or t["state_table"].dtype != torch.int64:
        raise bad(f"state_table must be int64 [{u_f * u_r}], found {t['state_table'].dtype} {tuple(t['state_table'].shape)}")
    if int(t["state_table"].min()) < 0 or int(t["state_table"].max()) >= S:
        raise bad(f"state_table holds states outside 0..{S - 1}")
    _check_table(path, t, S, n_custom)


def _check_table(path: Path, t: dict, S: int, n_custom: int) -> None:
    """``q`` [S, A*], ``greedy`` [S], ``action_values`` [A], ``advice_alpha`` [J]: dense, typed, consistent."""
    def bad(msg):
        return ExportError(f"{path}: {msg}")

    for k, dtype in (("greedy", torch.int64), ("q", torch.float32), ("action_values", torch.float32),
                     ("advice_alpha", torch.float32)):
        v = t.get(k)
        if not isinstance(v, torch.Tensor) or v.layout != torch.strided or v.dtype != dtype:
            raise bad(f"{k} must be a dense {dtype} tensor, found {type(v).__name__ if v is None else v.dtype}")
    q = t["q"]
    if q.dim() != 2 or q.shape[0] != S:
        raise bad(f"q must be [{S}, A*], found {tuple(q.shape)}")
    A, J = t["action_values"].shape[0], t["advice_alpha"].shape[0] + n_custom
    if q.shape[1] != A + J:
        raise bad(f"q has {q.shape[1]} actions but action_values + advice_alpha (+ advice_blocks) give {A} + {J}")
    if t["greedy"].shape != (S,) or int(t["greedy"].min()) < 0 or int(t["greedy"].max()) >= A + J:
        raise bad(f"greedy must be [{S}] indices into A* (0..{A + J - 1})")
    if not all(torch.isfinite(t[k]).all() for k in ("q", "action_values", "advice_alpha")):
        raise bad("non-finite values in Q, the action values or the advice gains")


def _positive_int(value) -> bool:
    return type(value) is int and value > 0


def check_dqn(path: Path, tensors, meta: dict) -> tuple[dict[str, torch.Tensor], dict]:
    """Check a DQN policy's tensors against its metadata; returns (tensors, metadata), ``advice_alpha`` filled in."""
    def bad(msg):
        return ExportError(f"{path}: {msg}")

    if meta.get("format") != DQN_POLICY_FORMAT or meta.get("version") != DQN_POLICY_VERSION:
        raise bad(f"not a torch_garl DQN policy file (metadata format {meta.get('format')!r}, "
                  f"version {meta.get('version')!r})")
    if not isinstance(tensors, dict):
        raise bad("no tensors")
    n_in, n_out, hidden = meta.get("n_sonars"), meta.get("n_actions"), meta.get("hidden")
    if not (_positive_int(n_in) and _positive_int(n_out) and isinstance(hidden, list)
            and all(_positive_int(h) for h in hidden) and len(hidden) <= 64):
        raise bad(f"the metadata must give n_sonars, n_actions (positive integers) and hidden (a list of them), "
                  f"found {n_in!r}, {n_out!r}, {hidden!r}")
    if meta.get("activation", "relu") != "relu":
        raise bad(f"activation {meta.get('activation')!r}; this torch_garl reads 'relu'")
    widths = [n_in, *hidden, n_out]
    expected = {"clip": (2,), "action_values": None}
    for i in range(len(widths) - 1):
        expected[f"mlp.{2 * i}.weight"] = (widths[i + 1], widths[i])
        expected[f"mlp.{2 * i}.bias"] = (widths[i + 1],)
    tensors = dict(tensors)
    tensors.setdefault("advice_alpha", torch.zeros(0))
    expected["advice_alpha"] = None
    missing = [k for k in expected if k not in tensors]
    if missing:
        raise bad(f"missing tensor(s) {', '.join(missing)}")
    extra = sorted(str(k) for k in tensors if k not in expected)
    if extra:
        raise bad(f"unexpected tensor(s) {', '.join(extra)} for hidden layers {hidden}")
    for k, shape in expected.items():
        v = tensors[k]
        if not isinstance(v, torch.Tensor) or v.layout != torch.strided or v.device.type != "cpu":
            raise bad(f"{k} is not a dense tensor, found {type(v).__name__}")
        if v.dtype != torch.float32 or (shape is not None and tuple(v.shape) != shape) or (shape is None and v.dim() != 1):
            raise bad(f"{k} must be a float32 tensor {list(shape) if shape else '[n]'}, found {v.dtype} {list(v.shape)}")
        if not torch.isfinite(v).all():
            raise bad(f"non-finite values in {k}")
    if not float(tensors["clip"][0]) < float(tensors["clip"][1]):
        raise bad("clip must be [low, high] with low < high")
    _check_advice_meta(path, meta)
    A, J = tensors["action_values"].shape[0], tensors["advice_alpha"].shape[0] + _n_custom(path, meta)
    if meta.get("n_base_actions", A) != A:
        raise bad(f"action_values has {A} actions, the metadata's n_base_actions is {meta.get('n_base_actions')!r}")
    if A == 0 or A + J != n_out:
        hint = (" (a DQN run with advice actions: `torch-garl export` adds the advice blocks from the run's config)"
                if 0 < A < n_out and J == 0 else "")
        raise bad(f"the network has {n_out} actions but action_values + advice_alpha give {A} + {J}{hint}")
    return tensors, meta


@warnings_unless_it_fails()
def read_dqn_file(path: str | Path) -> tuple[dict[str, torch.Tensor], dict]:
    """(tensors, metadata) of a DQN policy file (a DQN run's ``policy.pt`` or its export, ``pt`` or
    safetensors), checked: format, version, the layers' shapes against the metadata."""
    path = Path(path)
    _, tensors, meta = read_payload(path, {DQN_POLICY_FORMAT: DQN_POLICY_VERSION}, "DQN policy")
    return check_dqn(path, tensors, meta)


def write_policy_file(path: str | Path, tensors: dict[str, torch.Tensor], meta: dict, fmt: str | None = None) -> Path:
    """Write checked policy tensors and metadata atomically as ``pt`` or ``safetensors`` (default: by
    suffix; a format the suffix contradicts is refused, see :func:`policy_file_format`). The file's
    format name and version are ``meta``'s (a SOM policy's or a DQN policy's)."""
    path = Path(path)
    fmt = policy_file_format(path, fmt)
    name = meta.get("format", POLICY_FORMAT)
    versions = {POLICY_FORMAT: POLICY_VERSION, DQN_POLICY_FORMAT: DQN_POLICY_VERSION}
    if name not in versions:
        raise ExportError(f"{path}: cannot write a policy of format {name!r}")
    meta = {**meta, "format": name, "version": versions[name]}
    if fmt == "safetensors":
        try:
            from safetensors.torch import save
        except ImportError:
            raise ExportError("--format safetensors needs the safetensors package: "
                              "pip install 'torch_garl[safetensors]'") from None
        blob = save({k: v.contiguous() for k, v in tensors.items()}, metadata={"torch_garl": json.dumps(meta)})
        return atomic_write(path, lambda fh: fh.write(blob))
    return atomic_torch_save({"format": name, "version": meta["version"], "metadata": json.dumps(meta),
                              "tensors": tensors}, path)
