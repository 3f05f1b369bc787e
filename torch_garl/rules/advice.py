"""The support module's prior knowledge (protocol §6, paper §5.3): a small fuzzy wall-following
controller, read from ``configs/fuzzy.yaml``, and the advice blocks built on it.

* :func:`estimate_inputs` turns sonar [..., 16] into the controller's three inputs: INCR_THRESHOLD
  (lateral distance to the right wall minus D*), ANGLE (wall direction relative to the heading,
  from the echoes of sonars 11 and 13) and DIST_FRONT (min of sonars 15, 0, 1).
* :func:`trapezoid` / :func:`triangle` are the membership functions.
* :class:`FuzzyController` is a zero-order Sugeno controller: each rule's firing strength is the
  minimum of its antecedents' memberships, and ANG_SPEED is the strength-weighted average of the
  rules' output angular velocities.
* :class:`AdviceBlock` is one block B_j of the support module: ``clamp(alpha * theta_fuzzy)``;
  :func:`make_advice` builds advice1 (alpha 1.0) and advice2 (alpha 1.7), the two of paper §5.3.

The controller is deliberately modest (paper §5.3: it "is not able to make the robot move properly
at the required velocity"): its gains are moderate and the front rule is averaged with the
wall-keeping rules, so it turns late and slowly at concave corners and drifts at convex ones.
"""

from __future__ import annotations

import importlib
import math
import warnings
import weakref
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from ..errors import ConfigError
from ..sim.nomad import DRIVE_LIMIT, FRONT_SONARS, RIGHT_SONARS, SONAR_CONE_DEG, SONAR_MOUNT_RADIUS, SONARS, TARGET_DISTANCE
from ..yamlio import YamlDoc, read_yaml
from .controllers import sonar_hit_points

__all__ = [
    "INPUTS",
    "FuzzyConfig",
    "FuzzyRule",
    "FuzzyController",
    "AdviceBlock",
    "default_fuzzy_config_path",
    "estimate_inputs",
    "load_fuzzy_config",
    "make_advice",
    "parse_fuzzy_config",
    "parse_fuzzy_dict",
    "scripted_advice",
    "trapezoid",
    "triangle",
    "wall_estimate",
]

INPUTS = ("incr_threshold", "angle", "dist_front")
"""The input linguistic variables, in the order :func:`estimate_inputs` returns them."""

# TorchScript reads no global ints and no list index after `...`: the scripted functions below write the sonar
# groups out as numbers and slices (right 11, 12, 13 as 11:14; front 15, 0, 1 as 15:16 and 0:2), checked here
if RIGHT_SONARS != tuple(range(11, 14)) or FRONT_SONARS != (15, *range(0, 2)):
    raise ImportError(f"rules/advice.py: its slices read sonars 11:14 and 15, 0:2, not {RIGHT_SONARS}, {FRONT_SONARS}")


# ----------------------------------------------------------------------------------- geometry


def _unit(angle: torch.Tensor) -> torch.Tensor:
    return torch.stack([torch.cos(angle), torch.sin(angle)], -1)


def wall_estimate(sonar: torch.Tensor, cone_deg: float = SONAR_CONE_DEG, no_echo: float = 2.5,
                  mount_radius: float = SONAR_MOUNT_RADIUS, iterations: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """The right wall as a line, from the echoes of sonars 11 and 13: ``(d_lat, angle)``, each [...].

    Args:
        sonar: readings [..., 16] in metres, from the transducers.
        cone_deg: beam width. A reading is the nearest echo inside the cone, which for a flat wall
            comes from the ray of the cone closest to the wall's normal, not from the beam axis.
            The echo point of each sonar is placed along that ray (the normal estimated from the
            current line, clamped to the cone), starting from the axis points of
            :func:`~torch_garl.rules.controllers.sonar_hit_points` and refined ``iterations`` times.
            With ``cone_deg=0`` the line is the one through the axis points. (The axis points alone
            are off by up to 11 deg and 6 cm for the simulator's 25 deg beams.)
        no_echo: a reading of sonar 11 or 13 at or beyond this (m) gives no line.

    Returns:
        ``d_lat`` [...]: perpendicular distance (m) from the robot *centre* to the line through the
        two echo points; ``angle`` [...]: direction (rad) of the vector from the echo of sonar 11
        to that of sonar 13 relative to the heading: 0 when parallel, > 0 when heading towards the
        wall. Where sonar 11 or 13 has no echo (>= ``no_echo``) the fallback is
        ``d_lat = min(sonar 11, 12, 13) + mount_radius`` (the nearest right-hand echo, as if the
        wall were parallel) and ``angle = 0``.
    """
    sonar = torch.as_tensor(sonar)
    angles, origins = _echo_axes(sonar.shape[-1], mount_radius, sonar.dtype, sonar.device)
    return _wall_line(sonar, angles, origins, cone_deg, no_echo, mount_radius, iterations)


def _echo_axes(count: int, mount_radius: float, dtype: torch.dtype,
               device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """The axis angles [2] of sonars 11 and 13 of ``count`` and their mounting points [2, 2] (robot frame):
    constants of :func:`wall_estimate`, which a :class:`FuzzyController` computes once."""
    angles = torch.tensor([2 * math.pi * 11 / count, 2 * math.pi * 13 / count], dtype=dtype, device=device)  # [2]
    return angles, mount_radius * _unit(angles)


def _wall_line(sonar: torch.Tensor, angles: torch.Tensor, origins: torch.Tensor, cone_deg: float, no_echo: float,
               mount_radius: float, iterations: int) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`wall_estimate` with its constants given (:func:`_echo_axes` of the sonar's count)."""
    # sonars 11, 12, 13 (RIGHT_SONARS) written out as numbers and slices, for TorchScript (see above)
    count = sonar.shape[-1]
    r = sonar[..., 11:14:2]  # [..., 2]: sonars 11, 13
    points = torch.stack([sonar_hit_points(sonar, 11, mount_radius, count),
                          sonar_hit_points(sonar, 13, mount_radius, count)], -2)  # [..., 2, 2]
    half = math.radians(cone_deg) / 2
    reach = r[..., None]  # [..., 2, 1]
    for _ in range(iterations if half > 0 else 0):
        wall = points[..., 1, :] - points[..., 0, :]
        normal = torch.atan2(wall[..., 1], wall[..., 0]) - math.pi / 2  # [...], towards the wall on the right
        off = torch.remainder(normal[..., None] - angles + math.pi, 2 * math.pi) - math.pi  # [..., 2]
        points = origins + reach * _unit(angles + off.clamp(-half, half))
    wall = points[..., 1, :] - points[..., 0, :]  # [..., 2]
    angle = torch.atan2(wall[..., 1], wall[..., 0])
    cross = points[..., 0, 0] * wall[..., 1] - points[..., 0, 1] * wall[..., 0]
    d_lat = cross.abs() / torch.linalg.vector_norm(wall, 2.0, -1).clamp_min(1e-6)  # = wall.norm(dim=-1)
    seen = (r < no_echo).all(-1)
    nearest = sonar[..., 11:14].amin(-1) + mount_radius
    return torch.where(seen, d_lat, nearest), torch.where(seen, angle, torch.zeros_like(angle))


def estimate_inputs(sonar: torch.Tensor, target: float = TARGET_DISTANCE, cone_deg: float = SONAR_CONE_DEG,
                    no_echo: float = 2.5, mount_radius: float = SONAR_MOUNT_RADIUS,
                    offset: float | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The fuzzy controller's inputs from sonar [..., 16] (m): ``(incr_threshold, angle, dist_front)``, each [...].

    * ``incr_threshold`` (m) = ``d_lat - offset - target``, with ``d_lat`` the distance from the
      robot centre to the right wall (:func:`wall_estimate`) and ``target`` = D*. ``offset``
      defaults to ``mount_radius``: D* is then measured from the sonar ring, like the reward's
      ``d_right`` (on a parallel wall ``d_lat - mount_radius`` is sonar 12's reading), so that
      INCR_THRESHOLD = 0 sits inside the reward's band [0.25, 0.90] m rather than 2 cm from its
      lower edge. ``offset=0`` measures D* from the centre.
    * ``angle`` (rad): the wall direction relative to the heading, > 0 heading towards the wall.
    * ``dist_front`` (m): min(sonar 15, 0, 1).
    Fallback without an echo of sonar 11 or 13: see :func:`wall_estimate`.
    """
    sonar = torch.as_tensor(sonar)
    d_lat, angle = wall_estimate(sonar, cone_deg=cone_deg, no_echo=no_echo, mount_radius=mount_radius)
    return _controller_inputs(sonar, d_lat, angle, target, mount_radius if offset is None else offset)


def _controller_inputs(sonar: torch.Tensor, d_lat: torch.Tensor, angle: torch.Tensor, target: float,
                       shift: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    dist_front = torch.cat([sonar[..., 15:16], sonar[..., 0:2]], -1).amin(-1)  # FRONT_SONARS (see above)
    return d_lat - shift - target, angle, dist_front


# ----------------------------------------------------------------------------------- membership


def trapezoid(x: torch.Tensor, a, b, c, d) -> torch.Tensor:
    """Trapezoidal membership of x [...]: 0 below a, rising to 1 on [b, c], falling to 0 at d.

    Breakpoints are floats or tensors broadcastable with x (a <= b <= c <= d); a == b (or c == d)
    makes a vertical edge, so ``trapezoid(x, lo, lo, c, d)`` with lo below the range is a left shoulder.
    """
    x = torch.as_tensor(x)
    a, b, c, d = (torch.as_tensor(v, dtype=x.dtype, device=x.device) for v in (a, b, c, d))
    rise = torch.where(b > a, (x - a) / (b - a).clamp_min(1e-12), (x >= a).to(x.dtype))
    fall = torch.where(d > c, (d - x) / (d - c).clamp_min(1e-12), (x <= d).to(x.dtype))
    return torch.minimum(rise, fall).clamp(0.0, 1.0)


def triangle(x: torch.Tensor, a, b, c) -> torch.Tensor:
    """Triangular membership of x [...]: 0 at a, 1 at b, 0 at c (a <= b <= c)."""
    return trapezoid(x, a, b, b, c)


# ----------------------------------------------------------------------------------- config


@dataclass(frozen=True)
class FuzzyRule:
    """``if`` all of ``conditions`` (variable -> term) ``then`` the output term ``then``."""

    conditions: dict[str, str]
    then: str

    def __str__(self) -> str:
        cond = " and ".join(f"{v} is {t}" for v, t in self.conditions.items())
        return f"if {cond} then {self.then}"


@dataclass(frozen=True)
class FuzzyConfig:
    """A validated fuzzy controller description (see ``configs/fuzzy.yaml``).

    ``inputs[var][term]`` = (a, b, c, d) trapezoid breakpoints in the variable's unit (m for
    ``incr_threshold`` and ``dist_front``, degrees for ``angle``); ``outputs[term]`` = angular
    velocity in deg/s (CCW positive).
    """

    inputs: dict[str, dict[str, tuple[float, float, float, float]]]
    outputs: dict[str, float]
    rules: tuple[FuzzyRule, ...]
    target: float = TARGET_DISTANCE
    no_echo: float = 2.5
    cone_deg: float = SONAR_CONE_DEG
    source: str = "<memory>"

    def to_dict(self) -> dict:
        """The YAML form (as :func:`parse_fuzzy_dict` reads it back), e.g. for export metadata."""
        return {"target": self.target, "no_echo": self.no_echo, "cone_deg": self.cone_deg,
                "inputs": {v: {t: list(bp) for t, bp in terms.items()} for v, terms in self.inputs.items()},
                "output": dict(self.outputs),
                "rules": [{"if": dict(r.conditions), "then": r.then} for r in self.rules]}


_TOP_KEYS = {"description", "target", "no_echo", "cone_deg", "inputs", "output", "rules"}
_RULE_KEYS = {"if", "then"}


def default_fuzzy_config_path() -> Path:
    """The shipped ``fuzzy.yaml``: ``torch_garl/configs/`` when installed, ``<repo>/configs/`` in a checkout."""
    package = Path(__file__).resolve().parents[1]  # torch_garl/
    candidates = (package / "configs" / "fuzzy.yaml", package.parent / "configs" / "fuzzy.yaml")
    for path in candidates:
        if path.is_file():
            return path
    raise ConfigError(f"fuzzy.yaml: the shipped fuzzy config is missing (looked in {', '.join(map(str, candidates))})")


def _number(doc: YamlDoc, value, key) -> float:
    try:
        number = float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan
    except OverflowError:  # an integer beyond the float range
        number = math.inf
    if not math.isfinite(number):
        raise ConfigError(f"{doc.where(key)}: expected a finite number, found {value!r}")
    return number


def _mapping(doc: YamlDoc, value, key, what: str) -> dict:
    if not isinstance(value, dict) or not value:
        raise ConfigError(f"{doc.where(key)}: expected a non-empty mapping of {what}, found {value!r}")
    for name in value:
        if not isinstance(name, str):
            raise ConfigError(f"{doc.where(key)}: names must be strings, found {name!r}")
    return value


def _breakpoints(doc: YamlDoc, value, key) -> tuple[float, float, float, float]:
    if not isinstance(value, list) or len(value) not in (3, 4):
        raise ConfigError(f"{doc.where(key)}: expected [a, b, c] (triangle) or [a, b, c, d] (trapezoid), "
                          f"found {value!r}")
    pts = [_number(doc, v, key + (i,)) for i, v in enumerate(value)]
    if any(p > q for p, q in zip(pts, pts[1:])):
        raise ConfigError(f"{doc.where(key)}: breakpoints must not decrease, found {value!r}")
    if len(pts) == 3:
        pts.insert(2, pts[1])
    return tuple(pts)  # type: ignore[return-value]


def parse_fuzzy_config(doc: YamlDoc) -> FuzzyConfig:
    """Validate a parsed fuzzy YAML document; every fault is a :class:`ConfigError` naming file, line and key."""
    data = doc.data
    if not isinstance(data, dict):
        raise ConfigError(f"{doc.where()}: expected a mapping with keys {', '.join(sorted(_TOP_KEYS))}")
    unknown = sorted(str(k) for k in data if k not in _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{doc.where((unknown[0],))}: unknown key {unknown[0]!r}; "
                          f"allowed: {', '.join(sorted(_TOP_KEYS))}")
    for k in ("inputs", "output", "rules"):
        if k not in data:
            raise ConfigError(f"{doc.where()}: missing key {k!r}")
    scalars = {}
    for k in ("target", "no_echo", "cone_deg"):
        if k in data:
            scalars[k] = _number(doc, data[k], (k,))
            if scalars[k] < 0 or (scalars[k] == 0 and k != "cone_deg"):
                raise ConfigError(f"{doc.where((k,))}: must be {'>= 0' if k == 'cone_deg' else 'positive'}, "
                                  f"found {data[k]!r}")

    inputs: dict[str, dict[str, tuple]] = {}
    raw_inputs = _mapping(doc, data["inputs"], ("inputs",), "input variables")
    for var, terms in raw_inputs.items():
        if var not in INPUTS:
            raise ConfigError(f"{doc.where(('inputs', var))}: unknown input variable {var!r}; "
                              f"known: {', '.join(INPUTS)}")
        terms = _mapping(doc, terms, ("inputs", var), "terms to breakpoints")
        inputs[var] = {t: _breakpoints(doc, bp, ("inputs", var, t)) for t, bp in terms.items()}
    missing = [v for v in INPUTS if v not in inputs]
    if missing:
        raise ConfigError(f"{doc.where(('inputs',))}: missing input variable {missing[0]!r}")

    raw_out = _mapping(doc, data["output"], ("output",), "output terms to deg/s")
    outputs = {t: _number(doc, v, ("output", t)) for t, v in raw_out.items()}

    raw_rules = data["rules"]
    if not isinstance(raw_rules, list) or not raw_rules:
        raise ConfigError(f"{doc.where(('rules',))}: expected a non-empty list of rules, found {raw_rules!r}")
    rules = []
    for i, raw in enumerate(raw_rules):
        key = ("rules", i)
        if not isinstance(raw, dict):
            raise ConfigError(f"{doc.where(key)}: expected {{if: {{variable: term, ...}}, then: term}}, found {raw!r}")
        extra = sorted(str(k) for k in raw if k not in _RULE_KEYS)
        if extra:
            raise ConfigError(f"{doc.where(key + (extra[0],))}: unknown key {extra[0]!r}; allowed: if, then")
        for k in ("if", "then"):
            if k not in raw:
                raise ConfigError(f"{doc.where(key)}: missing key {k!r}")
        cond = _mapping(doc, raw["if"], key + ("if",), "variables to terms")
        for var, term in cond.items():
            if var not in inputs:
                raise ConfigError(f"{doc.where(key + ('if', var))}: unknown input variable {var!r}; "
                                  f"known: {', '.join(INPUTS)}")
            if not isinstance(term, str) or term not in inputs[var]:
                raise ConfigError(f"{doc.where(key + ('if', var))}: unknown term {term!r} of {var}; "
                                  f"known: {', '.join(inputs[var])}")
        then = raw["then"]
        if not isinstance(then, str) or then not in outputs:
            raise ConfigError(f"{doc.where(key + ('then',))}: unknown output term {then!r}; "
                              f"known: {', '.join(outputs)}")
        rules.append(FuzzyRule(dict(cond), then))
    return FuzzyConfig(inputs=inputs, outputs=outputs, rules=tuple(rules), source=doc.source, **scalars)


def parse_fuzzy_dict(data: dict, source: str = "<memory>") -> FuzzyConfig:
    """Validate a fuzzy controller given as a dict (the form of :meth:`FuzzyConfig.to_dict`)."""
    return parse_fuzzy_config(YamlDoc(data, {}, source))


def load_fuzzy_config(path: str | Path | None = None) -> FuzzyConfig:
    """Read and validate a fuzzy controller YAML (default: the shipped ``configs/fuzzy.yaml``)."""
    path = default_fuzzy_config_path() if path is None else Path(path)
    return parse_fuzzy_config(read_yaml(path, ConfigError))


# ----------------------------------------------------------------------------------- controller


def _trapezoid_edges(bp: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """What :func:`trapezoid` derives from its breakpoints bp [n_terms, 4] alone: [4, n_terms] (a, the
    rise's width, d, the fall's width, each width clamped as there) and [2, n_terms] bool (whether the
    rise and the fall are slopes, not vertical edges)."""
    a, b, c, d = bp.unbind(1)
    return (torch.stack([a, (b - a).clamp_min(1e-12), d, (d - c).clamp_min(1e-12)]),
            torch.stack([b > a, d > c]))


def _membership_from(x: torch.Tensor, edges: torch.Tensor, slopes: torch.Tensor) -> torch.Tensor:
    """Membership [..., n_terms] of x [...] in the trapezoids of :func:`_trapezoid_edges`: what
    :func:`trapezoid` of x[..., None] and the breakpoints computes, the same operations on x."""
    x = x[..., None]
    a, d = edges[0], edges[2]
    rise = torch.where(slopes[0], (x - a) / edges[1], (x >= a).to(x.dtype))
    fall = torch.where(slopes[1], (d - x) / edges[3], (x <= d).to(x.dtype))
    return torch.minimum(rise, fall).clamp(0.0, 1.0)


def _antecedent(mu: torch.Tensor, terms: torch.Tensor) -> torch.Tensor:
    """Each rule's membership [..., n_rules] in one variable: mu [..., n_terms] at ``terms`` [n_rules],
    1 where a rule does not name the variable (``terms`` = n_terms)."""
    m = torch.cat([mu, torch.ones_like(mu[..., :1])], -1)  # [..., n_terms + 1]
    return m.index_select(-1, terms)  # = m[..., terms]


def _derive_again(module: "FuzzyController", incompatible_keys) -> None:
    """``load_state_dict``'s post-hook of a :class:`FuzzyController`: its constants from the loaded breakpoints."""
    module._derive()


class FuzzyController(nn.Module):
    """Zero-order Sugeno fuzzy wall follower: sonar [..., 16] (m) -> ANG_SPEED theta_fuzzy [...] (rad/s).

    Inputs INCR_THRESHOLD, ANGLE, DIST_FRONT come from :func:`estimate_inputs`; each term is a
    trapezoid. A rule's firing strength is the minimum of the memberships it names (variables it
    does not name count as 1); the output is sum_k w_k omega_k / sum_k w_k over the rules' output
    velocities omega_k (0 where no rule fires).

    Args:
        config: a :class:`FuzzyConfig`, a path to a fuzzy YAML, or None for the shipped one.
        mount_radius: transducer mounting radius (m).
    """

    rowwise = True
    """Each row's output is what that row gives alone (element-wise and per-row operations only;
    ``tests/test_batch.py``): an env of several runs' robots advises them all in one call."""

    # TorchScript: ``forward`` reads only tensors and floats (the rules are the buffers
    # ``rule_terms`` / ``rule_outputs``); ``config`` and ``rules`` stay Python-only.
    __jit_unused_properties__ = ("n_rules",)

    def __init__(self, config: FuzzyConfig | str | Path | None = None, mount_radius: float = SONAR_MOUNT_RADIUS):
        super().__init__()
        if not isinstance(config, FuzzyConfig):
            config = load_fuzzy_config(config)
        self.config = config
        self.mount_radius = float(mount_radius)
        self.target, self.cone_deg, self.no_echo = float(config.target), float(config.cone_deg), float(config.no_echo)
        self.rules = config.rules
        scale = {"incr_threshold": 1.0, "angle": math.pi / 180, "dist_front": 1.0}
        self.term_names = {v: list(config.inputs[v]) for v in INPUTS}
        for v in INPUTS:
            bp = torch.tensor([config.inputs[v][t] for t in self.term_names[v]], dtype=torch.float32) * scale[v]
            self.register_buffer(f"breakpoints_{v}", bp)  # [n_terms, 4]
        self._derive()
        self.register_load_state_dict_post_hook(_derive_again)  # (a module-level function: the module still pickles)
        # rule antecedents: term index per variable, n_terms (an extra column of ones) where not named
        index = [[self.term_names[v].index(r.conditions[v]) if v in r.conditions else len(self.term_names[v])
                  for v in INPUTS] for r in config.rules]
        self.register_buffer("rule_terms", torch.tensor(index, dtype=torch.int64))  # [n_rules, 3]
        self.register_buffer("rule_outputs", torch.tensor(
            [math.radians(config.outputs[r.then]) for r in config.rules], dtype=torch.float32))  # [n_rules]

    @property
    def n_rules(self) -> int:
        return len(self.rules)

    def _derive(self) -> None:
        """The constants the controller computes once from its breakpoints and geometry (buffers left
        out of the state dict; made again after ``load_state_dict``): per input, the trapezoids'
        :func:`_trapezoid_edges`, and the axes of sonars 11 and 13 (:func:`_echo_axes`)."""
        for v in INPUTS:
            edges, slopes = _trapezoid_edges(getattr(self, f"breakpoints_{v}"))
            self.register_buffer(f"edges_{v}", edges, persistent=False)
            self.register_buffer(f"slopes_{v}", slopes, persistent=False)
        angles, origins = _echo_axes(SONARS, self.mount_radius, torch.float32, self.breakpoints_angle.device)
        self.register_buffer("echo_angles", angles, persistent=False)
        self.register_buffer("echo_origins", origins, persistent=False)

    def inputs(self, sonar: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(incr_threshold, angle, dist_front)`` [...] for sonar [..., 16] (:func:`estimate_inputs`)."""
        sonar = torch.as_tensor(sonar)
        if sonar.shape[-1] != 16 or sonar.dtype != self.echo_angles.dtype:  # (16: SONARS, for TorchScript)
            return estimate_inputs(sonar, target=self.target, cone_deg=self.cone_deg, no_echo=self.no_echo,
                                   mount_radius=self.mount_radius)  # another ring or dtype: its own axes
        d_lat, angle = _wall_line(sonar, self.echo_angles, self.echo_origins, self.cone_deg, self.no_echo,
                                  self.mount_radius, 3)  # (3: wall_estimate's iterations)
        return _controller_inputs(sonar, d_lat, angle, self.target, self.mount_radius)

    def memberships(self, sonar: torch.Tensor) -> dict[str, torch.Tensor]:
        """Membership of each input in each of its terms: variable -> [..., n_terms] (keys in :data:`INPUTS` order)."""
        incr, angle, front = self.inputs(torch.as_tensor(sonar, dtype=torch.float32))
        return {"incr_threshold": _membership_from(incr, self.edges_incr_threshold, self.slopes_incr_threshold),
                "angle": _membership_from(angle, self.edges_angle, self.slopes_angle),
                "dist_front": _membership_from(front, self.edges_dist_front, self.slopes_dist_front)}

    def rule_strengths(self, sonar: torch.Tensor) -> torch.Tensor:
        """Firing strength [..., n_rules] in [0, 1] of each rule, in the config's order, for sonar [..., 16]."""
        mu = self.memberships(sonar)
        strength = _antecedent(mu["incr_threshold"], self.rule_terms[:, 0])
        strength = torch.minimum(strength, _antecedent(mu["angle"], self.rule_terms[:, 1]))
        return torch.minimum(strength, _antecedent(mu["dist_front"], self.rule_terms[:, 2]))

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        """theta_fuzzy [...] rad/s (CCW positive) for sonar [..., 16] (m)."""
        w = self.rule_strengths(sonar)
        total = w.sum(-1)
        omega = (w * self.rule_outputs).sum(-1) / total.clamp_min(1e-6)
        return torch.where(total > 0, omega, torch.zeros_like(omega))

    def extra_repr(self) -> str:
        return f"rules={self.n_rules}, source={self.config.source}"


# ----------------------------------------------------------------------------------- advice


class AdviceBlock(nn.Module):
    """Advice block B_j (paper §3.2, §5.3): sonar [B, 16] (m) -> clamp(alpha * controller(sonar)) [B] rad/s."""

    def __init__(self, controller: nn.Module, alpha: float = 1.0, limit: float = DRIVE_LIMIT,
                 name: str = "advice1"):
        super().__init__()
        if not math.isfinite(alpha):
            raise ConfigError(f"{name}: alpha must be a finite number, found {alpha!r}")
        if not limit > 0:
            raise ConfigError(f"{name}: limit must be positive, found {limit!r}")
        self.controller = controller
        self.alpha = float(alpha)
        self.limit = float(limit)
        self.name = str(name)

    @property
    def rowwise(self) -> bool:
        """Whether each row's advice is what that row gets alone (its controller's ``rowwise``)."""
        return bool(getattr(self.controller, "rowwise", False))

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        return (self.alpha * self.controller(sonar)).clamp(-self.limit, self.limit)

    def extra_repr(self) -> str:
        return f"name={self.name!r}, alpha={self.alpha}, limit={math.degrees(self.limit):.1f} deg/s"


_SCRIPTED: "weakref.WeakKeyDictionary[AdviceBlock, tuple]" = weakref.WeakKeyDictionary()


def scripted_advice(block):
    """``block`` as an env's step calls it: an :class:`AdviceBlock` over the shipped :class:`FuzzyController`
    (the exact classes) as a TorchScript copy, which runs the same ATen kernels on the same tensors
    (its buffers are the block's; TorchScript fuses no CPU kernels unless told to), so the same values
    bit for bit (``tests/test_advice.py``), at about half the per-call cost of eager mode (0.4 against
    0.8 ms a call at B = 1 on the project's VM, ``benchmarks/advice_cost.py``). Made once per block, and
    again when the block's floats or the controller's buffers have been replaced (``alpha``,
    ``load_state_dict``, ``.to(device)``). Any other block, or one TorchScript cannot compile, is
    returned as it is."""
    if type(block) is not AdviceBlock or type(block.controller) is not FuzzyController:
        return block
    c = block.controller
    key = (block.alpha, block.limit, c.target, c.cone_deg, c.no_echo, c.mount_radius,
           tuple(b.data_ptr() for b in c._buffers.values()))  # (its own buffers: it has no submodules)
    made = _SCRIPTED.get(block)
    if made is None or made[0] != key:
        try:
            with warnings.catch_warnings():  # torch 2.13 deprecates torch.jit.script (it still runs)
                warnings.simplefilter("ignore")
                made = (key, torch.jit.script(block))
        except Exception:  # an edited controller TorchScript cannot compile: eager mode
            made = (key, block)
        _SCRIPTED[block] = made
    return made[1]


def load_advice_block(spec: str) -> nn.Module:
    """An advice block you write, from its import path ``"package.module:factory"``.

    ``factory`` (a class or a function) is called with no arguments and returns the block: any
    callable from sonar [B, 16] (metres, float32) to an angular velocity [B] (rad/s); the env clamps
    it to the drive limit. A plain callable is wrapped in an ``nn.Module``. Such blocks enter a run
    through ``advice.blocks`` in its config (after the fuzzy blocks of ``advice.alphas``) and an
    exported policy by the same import path. Faults are :class:`ConfigError` naming ``spec``.
    """
    module, _, attr = str(spec).partition(":")
    try:
        obj = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except Exception as exc:  # ImportError, AttributeError, or whatever the module raises on import
        raise ConfigError(f"advice block {spec!r}: cannot import it ({type(exc).__name__}: {exc})") from None
    try:
        block = obj()
    except Exception as exc:
        raise ConfigError(f"advice block {spec!r}: {attr}() failed ({type(exc).__name__}: {exc})") from None
    if not callable(block):
        raise ConfigError(f"advice block {spec!r}: {attr}() gave a {type(block).__name__}, not a callable")
    return block if isinstance(block, nn.Module) else _CallableBlock(block, str(spec))


class _CallableBlock(nn.Module):
    """A plain callable advice block as an ``nn.Module``."""

    def __init__(self, fn, name: str):
        super().__init__()
        self.fn = fn
        self.name = name

    def forward(self, sonar: torch.Tensor) -> torch.Tensor:
        return self.fn(sonar)


def make_advice(alphas=(1.0, 1.7), config: FuzzyConfig | str | Path | None = None,
                limit: float = DRIVE_LIMIT) -> list[AdviceBlock]:
    """Advice blocks advice1, advice2, ... = alpha_j * theta_fuzzy (paper §5.3: alpha 1.0 and 1.7).

    All blocks share one :class:`FuzzyController` built from ``config`` (None: the shipped file).
    """
    controller = FuzzyController(config)
    return [AdviceBlock(controller, alpha=float(a), limit=limit, name=f"advice{j + 1}") for j, a in enumerate(alphas)]
