"""Exported policies as ``nn.Module``: :func:`load_policy` reads a policy file (see
:mod:`torch_garl.files.policy_file` for the formats and their tensors) and returns an :class:`ExportedPolicy`
(SOM + table) or an :class:`ExportedDQNPolicy` (Q-network), each mapping sonar [*, 16] to rad/s in
tensor code only; :func:`export_run` copies a run's final policy to a file of either format.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from ..errors import ConfigError, ExportError, RunDirError, warnings_unless_it_fails
from ..perception.build import make_advice_blocks
from ..rules.advice import AdviceBlock, FuzzyController, load_advice_block, parse_fuzzy_dict
from ..sim.nomad import DRIVE_LIMIT
from .policy_file import (DQN_POLICY_FORMAT, DQN_POLICY_VERSION, POLICY_FORMAT, POLICY_TENSORS, POLICY_VERSION,
                          advice_metadata, check_dqn, check_policy, fuzzy_gains, policy_file_format, policy_mapper,
                          read_dqn_file,
                          SUFFIX_FORMATS, read_payload, read_policy_file, save_policy, write_policy_file)
from .runs import RunDir
from ..perception.som import mapper_states

__all__ = ["load_policy", "export_run", "ExportedPolicy", "ExportedMapperPolicy", "ExportedDQNPolicy",
           # re-exported from torch_garl.files.policy_file, where they live:
           "save_policy", "read_policy_file", "read_dqn_file", "write_policy_file", "policy_file_format",
           "POLICY_FORMAT", "POLICY_VERSION", "DQN_POLICY_FORMAT", "DQN_POLICY_VERSION"]


class ExportedPolicy(nn.Module):
    """sonar [*, 16] (m) -> angular velocity [*] (rad/s): SOM state, greedy action, its velocity.

    Tensor code only, advice blocks included (their fuzzy rules are the controller's buffers
    ``rule_terms`` / ``rule_outputs`` / ``breakpoints_*``): ``torch.jit.script`` and ``torch.export``
    both work, with or without advice actions.
    """

    def __init__(self, tensors: dict[str, torch.Tensor], advice: nn.ModuleList | None = None):
        super().__init__()
        for k in POLICY_TENSORS:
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
        return self.velocity(self.state(sonar), sonar)

    def velocity(self, state: torch.Tensor, sonar: torch.Tensor) -> torch.Tensor:
        """Angular velocity [*] (rad/s) of the greedy action of ``state`` [*] (its advice block's on ``sonar``)."""
        omega = self.state_omega[state]
        if len(self.advice) == 0:
            return omega
        a = self.greedy[state]
        j = 0
        for block in self.advice:
            omega = torch.where(a == self.n_base + j, block(sonar).to(omega.dtype), omega)
            j += 1
        return omega


class ExportedMapperPolicy(ExportedPolicy):
    """sonar [*, 16] (m) -> angular velocity [*] (rad/s) of a policy whose state mapper is stored whole
    (features, one layer or three maps: ``som_config`` in the metadata): the mapper's state, the
    greedy action, its velocity (or its advice block's), as :class:`ExportedPolicy`. The mapper is a
    :class:`~torch_garl.perception.som.TwoLayerSOM` with Python control flow: ``torch.export`` takes it
    (with a dynamic batch dimension; a mapper with memory as ``(sonar, omega)``), ``torch.jit.script`` does not."""

    def __init__(self, mapper: nn.Module, tensors: dict[str, torch.Tensor], advice: nn.ModuleList | None = None):
        nn.Module.__init__(self)  # not ExportedPolicy's: no fixed two-map tensors to fold
        self.mapper = mapper
        for k in ("greedy", "q", "action_values", "advice_alpha"):
            self.register_buffer(k, tensors[k].clone())
        self.n_base = int(tensors["action_values"].shape[0])
        self.advice = advice if advice is not None else nn.ModuleList()
        self.register_buffer("state_omega", self.action_values[self.greedy.clamp(max=self.n_base - 1)])

    def state(self, sonar: torch.Tensor, omega: torch.Tensor | None = None) -> torch.Tensor:
        """The mapper's state [*]; a mapper with memory (``som.memory``) also takes ``omega`` [*, 1], the
        angular velocity commanded on the step before (this policy's last output; 0 after a reset)."""
        return mapper_states(self.mapper, sonar, omega)

    def action(self, sonar: torch.Tensor, omega: torch.Tensor | None = None) -> torch.Tensor:
        return self.greedy[self.state(sonar, omega)]

    def forward(self, sonar: torch.Tensor, omega: torch.Tensor | None = None) -> torch.Tensor:
        return self.velocity(self.state(sonar, omega), sonar)


class ExportedDQNPolicy(nn.Module):
    """sonar [*, n_sonars] (m) -> angular velocity [*] (rad/s) of a DQN run: the Q-network on the
    clipped, scaled sonar (as :class:`~torch_garl.learners.dqn.SonarQNet`, in plain ``nn.Linear`` /
    ``nn.ReLU``), its argmax, that action's velocity (or its advice block's). Scripts with
    ``torch.jit.script`` and ``torch.export``."""

    def __init__(self, tensors: dict[str, torch.Tensor], n_layers: int, advice: nn.ModuleList | None = None):
        super().__init__()
        self.register_buffer("clip", tensors["clip"].clone())
        self.register_buffer("action_values", tensors["action_values"].clone())
        self.n_base = int(tensors["action_values"].shape[0])
        layers: list[nn.Module] = []
        for i in range(n_layers):
            w, b = tensors[f"mlp.{2 * i}.weight"], tensors[f"mlp.{2 * i}.bias"]
            linear = torch.nn.utils.skip_init(nn.Linear, w.shape[1], w.shape[0])  # no init: the RNG is untouched
            linear.weight = nn.Parameter(w.clone(), requires_grad=False)
            linear.bias = nn.Parameter(b.clone(), requires_grad=False)
            layers += [linear, nn.ReLU()]
        self.mlp = nn.Sequential(*layers[:-1])  # the keys of the run's policy.pt: mlp.0.weight, mlp.2.weight, ...
        self.advice = advice if advice is not None else nn.ModuleList()

    def q_values(self, sonar: torch.Tensor) -> torch.Tensor:
        """Q [*, A*] of sonar [*, n_sonars]."""
        low, high = self.clip[0], self.clip[1]
        return self.mlp(((sonar.float() - low) / (high - low)).clamp(0.0, 1.0))

    def action(self, sonar: torch.Tensor) -> torch.Tensor:
        """The greedy action [*] in A*."""
        return self.q_values(sonar).argmax(-1)

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        a = self.action(sonar)
        omega = self.action_values[a.clamp(max=self.n_base - 1)]
        j = 0
        for block in self.advice:
            omega = torch.where(a == self.n_base + j, block(sonar).to(omega.dtype), omega)
            j += 1
        return omega


def export_run(run: str | Path, out: str | Path, fmt: str | None = None) -> tuple[Path, dict]:
    """Copy run ``run``'s final policy to ``out`` as ``fmt`` (``pt`` or ``safetensors``; default:
    by ``out``'s suffix, see :func:`policy_file_format`), checked on the way; returns (path, metadata).

    A tabular run (TTD, GA + RL) gives a SOM + table policy file; a DQN run its Q-network (format
    ``torch_garl.dqn_policy``), with the advice blocks' gains and fuzzy rules where it had advice
    actions. :func:`load_policy` reads either.

    ``out`` must be named ``*.pt``, ``*.pth`` or ``*.safetensors``: any other suffix (``p.txt``, none)
    is an :class:`ExportError`, so an export is never written under a name that hides what it is."""
    out = Path(out)
    if out.suffix.lower() not in SUFFIX_FORMATS:
        raise ExportError(f"{out}: unknown suffix {out.suffix or '(none)'!r} for an exported policy; "
                          f"name the file {' or '.join('*' + x for x in SUFFIX_FORMATS)}")
    rd = RunDir(run)
    fmt = policy_file_format(out, fmt)  # a mismatch is refused before anything is read
    cfg = rd.read_config()  # not a run directory (no config.yaml): a RunDirError that says so
    if not rd.policy_file.exists():
        raise RunDirError(f"{rd.path}: no final policy (policy.pt); has the run finished?")
    if cfg.learner == "dqn":
        _, tensors, meta = read_payload(rd.policy_file, {DQN_POLICY_FORMAT: DQN_POLICY_VERSION}, "DQN policy")
        if (cfg.advice.alphas or cfg.advice.blocks) and isinstance(tensors, dict) and "advice_alpha" not in tensors:
            # the run's policy.pt holds the network only; the advice blocks come from the run's config
            advice = make_advice_blocks(cfg)
            tensors = {**tensors, "advice_alpha": fuzzy_gains(advice)}
            meta = {**meta, **advice_metadata(advice, cfg)}
        tensors, meta = check_dqn(rd.policy_file, tensors, meta)
    else:
        tensors, meta = read_policy_file(rd.policy_file)
    meta = {**meta, "source_run": str(rd.path), "learner": cfg.learner}
    return write_policy_file(out, tensors, meta, fmt), meta


def _advice_blocks(path: Path, alphas: torch.Tensor, meta: dict, limit: float) -> nn.ModuleList | None:
    """The policy's advice blocks in A* order: the fuzzy ones (gains ``alphas``, rules in the
    metadata), then the blocks you wrote, imported by path and clamped to ``limit`` as the env does."""
    specs = meta.get("advice_blocks") or []
    if not alphas.numel() and not specs:
        return None
    blocks = []
    if alphas.numel():
        if not meta.get("fuzzy"):
            raise ExportError(f"{path}: advice actions without the fuzzy controller's rules in the metadata")
        controller = FuzzyController(parse_fuzzy_dict(meta["fuzzy"], source=str(path)))
        blocks += [AdviceBlock(controller, alpha=float(a), limit=float(meta.get("advice_limit") or DRIVE_LIMIT))
                   for a in alphas.tolist()]
    for spec in specs:
        try:
            blocks.append(_Clamped(load_advice_block(spec), limit))
        except ConfigError as exc:
            raise ExportError(f"{path}: this policy's advice block must be importable here: {exc}") from None
    return nn.ModuleList(blocks)


class _Clamped(nn.Module):
    """An advice block you wrote, clamped to the drive limit (as the env clamps it)."""

    def __init__(self, block: nn.Module, limit: float):
        super().__init__()
        self.block = block
        self.limit = float(limit)

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        return self.block(sonar).clamp(-self.limit, self.limit)


@warnings_unless_it_fails()
def load_policy(path: str | Path) -> ExportedPolicy | ExportedMapperPolicy | ExportedDQNPolicy:
    """The policy in a file, as an ``nn.Module``: sonar [*, 16] (m) -> angular velocity [*] (rad/s).

    A SOM + table policy gives an :class:`ExportedPolicy` (the paper's mapper) or an
    :class:`ExportedMapperPolicy` (a mapper stored whole), a DQN run's Q-network an
    :class:`ExportedDQNPolicy`. All are tensor code only, advice actions included (the fuzzy rules
    become tensors of the module), so ``torch.export.export(policy, (sonar,))`` works for every
    policy (``(sonar, omega)`` over a mapper with memory), and an exported copy
    (``torch.export.save``) runs with plain torch, without torch_garl; ``torch.jit.script`` takes
    the first and the last, not a mapper stored whole. The README's plain-torch loader reads a file
    over the paper's mapper without advice actions and refuses the others in words. The file's
    metadata (learner, config, source run, ...) is ``policy.metadata``.

    Args:
        path (str or Path): an exported file (``torch-garl export``, ``pt`` or safetensors, told apart
            by content) or a run's ``policy.pt``.

    Raises:
        ExportError: a file that is not a policy file, or whose tensors or metadata do not fit.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> import torch
        >>> from torch_garl.files.export import load_policy
        >>> from torch_garl.files.policy_file import save_policy
        >>> from torch_garl.perception.som import load_som
        >>> som = load_som("default")
        >>> q = torch.zeros(som.n_states, 9)
        >>> q[:, 4] = 1.0  # every state's best action: 0 deg/s
        >>> path = Path(tempfile.mkdtemp()) / "policy.pt"
        >>> _ = save_policy(path, som=som, q=q, action_values=torch.deg2rad(torch.arange(-40.0, 41.0, 10.0)))
        >>> policy = load_policy(path)
        >>> type(policy).__name__, policy(torch.full((2, 16), 1.0))
        ('ExportedPolicy', tensor([0., 0.]))
    """
    path = Path(path)
    fmt, tensors, meta = read_payload(path, {POLICY_FORMAT: POLICY_VERSION, DQN_POLICY_FORMAT: DQN_POLICY_VERSION})
    check = check_dqn if fmt == DQN_POLICY_FORMAT else check_policy
    tensors, meta = check(path, tensors, meta)
    limit = float(tensors["action_values"].abs().max())  # the drive limit: the env clamps advice to it
    if fmt == DQN_POLICY_FORMAT:
        policy = ExportedDQNPolicy(tensors, len(meta["hidden"]) + 1, _advice_blocks(path, tensors["advice_alpha"], meta, limit))
    elif meta.get("som_config") is not None:
        policy = ExportedMapperPolicy(policy_mapper(path, tensors, meta), tensors,
                                      _advice_blocks(path, tensors["advice_alpha"], meta, limit))
    else:
        policy = ExportedPolicy(tensors, _advice_blocks(path, tensors["advice_alpha"], meta, limit))
    policy.metadata = meta
    return policy
