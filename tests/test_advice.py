"""The support module's fuzzy controller and advice blocks (protocol §6, paper §5.3)."""

import math

import numpy as np
import pytest
import torch

from torch_garl import make_env
from torch_garl.errors import ConfigError
from torch_garl.rules.advice import (INPUTS, AdviceBlock, FuzzyController, estimate_inputs, load_fuzzy_config,
                                     make_advice, trapezoid, triangle, wall_estimate)
from torch_garl.rules.controllers import sonar_hit_points
from torch_garl.rules.policy import ConstantPolicy
from torch_garl.sim import Simulator
from torch_garl.sim.world import Wall, World

MOUNT = 0.2305
D_STAR = 0.5


@pytest.fixture(scope="module")
def wall_sim():
    """One robot (ideal sonar) beside a straight 40 m wall along y = 0."""
    wall = Wall(np.array([[-20.0, 0.0], [20.0, 0.0]]))
    world = World(name="w", walls=(wall,), start_poses=np.array([[0.0, 1.0, 0.0]]))
    return Simulator(world, batch=1)


@pytest.fixture(scope="module")
def controller():
    return FuzzyController()


def beside_wall(sim, d_centre: float, angle_deg: float) -> torch.Tensor:
    """Sonar [16] of a robot whose centre is d_centre from the wall on its right, heading angle_deg
    towards it (> 0: towards)."""
    return torch.tensor(sim.place([0], np.array([[0.0, d_centre, math.radians(-angle_deg)]]))[0], dtype=torch.float32)


def crafted(sim, incr: float, angle_deg: float, front: float) -> torch.Tensor:
    """Sonar [16] with INCR_THRESHOLD = incr, ANGLE = angle_deg and DIST_FRONT = front (sonars 15, 0, 1 set)."""
    sonar = beside_wall(sim, incr + D_STAR + MOUNT, angle_deg)
    sonar[[15, 0, 1]] = front
    return sonar


# ------------------------------------------------------------------------------ membership


def test_trapezoid_and_triangle_shapes():
    x = torch.tensor([-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0])
    assert trapezoid(x, 0.0, 1.0, 2.0, 3.0).tolist() == [0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0]
    assert triangle(x, 0.0, 1.0, 3.0).tolist() == [0.0, 0.0, 0.5, 1.0, 0.75, 0.5, 0.25, 0.0, 0.0]
    # vertical edges: a == b is a left shoulder, c == d a right one
    assert trapezoid(x, -10.0, -10.0, 1.0, 2.0).tolist() == [1.0, 1.0, 1.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0]
    assert trapezoid(x, 1.0, 1.0, 2.0, 2.0).tolist() == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
    # broadcast breakpoints: [5, 1] x [3] -> [5, 3]
    bp = torch.tensor([[0.0, 1.0, 2.0, 3.0]] * 3)
    out = trapezoid(x[:5, None], bp[:, 0], bp[:, 1], bp[:, 2], bp[:, 3])
    assert out.shape == (5, 3)


def test_the_controller_computes_what_the_functions_compute_and_follows_a_loaded_state():
    """The controller's constants made once (the trapezoids' edges, the echo axes) give, bit for bit,
    what trapezoid() over its breakpoints and estimate_inputs() give; after load_state_dict of another
    controller's breakpoints they are made again from those."""
    c = FuzzyController()
    sonar = torch.rand(50, 16, generator=torch.Generator().manual_seed(4)) * 3.4 + 0.1
    inputs = estimate_inputs(sonar, target=c.target, cone_deg=c.cone_deg, no_echo=c.no_echo, mount_radius=c.mount_radius)
    assert all(torch.equal(x, y) for x, y in zip(c.inputs(sonar), inputs))
    for v, x in zip(INPUTS, inputs):
        bp = getattr(c, f"breakpoints_{v}")
        assert torch.equal(c.memberships(sonar)[v], trapezoid(x[:, None], bp[:, 0], bp[:, 1], bp[:, 2], bp[:, 3]))
    other = FuzzyController()
    state = {k: v * 0.5 if k.startswith("breakpoints_") else v for k, v in c.state_dict().items()}
    assert not any(k.startswith(("edges_", "slopes_", "echo_")) for k in state)  # made, not saved
    other.load_state_dict(state)
    for v, x in zip(INPUTS, inputs):
        bp = state[f"breakpoints_{v}"]
        assert torch.equal(other.memberships(sonar)[v], trapezoid(x[:, None], bp[:, 0], bp[:, 1], bp[:, 2], bp[:, 3]))
    assert not torch.equal(other(sonar), c(sonar))
    import pickle

    again = pickle.loads(pickle.dumps(other))  # its post-load hook is no lambda: it pickles
    assert torch.equal(again(sonar), other(sonar))


def test_an_env_advises_through_torchscript_the_values_of_eager_mode_bit_for_bit():
    """scripted_advice: the shipped blocks as TorchScript copies give what the blocks give, at B = 1, 20 and
    160, on readings quantised like the sonar's and on ones with no echo; one copy a block, made again once
    its alpha changes; a block of another kind is called as it is."""
    from torch_garl.rules.advice import scripted_advice

    g = torch.Generator().manual_seed(11)
    blocks = make_advice((1.0, 1.7))
    for block in blocks:
        fast = scripted_advice(block)
        assert isinstance(fast, torch.jit.ScriptModule) and scripted_advice(block) is fast
        for B in (1, 20, 160):
            for k in range(6):
                sonar = torch.rand(B, 16, generator=g, dtype=torch.float64) * 3.6 + 0.1
                if k % 2:
                    sonar = torch.round(sonar / 0.0254) * 0.0254
                if k % 3 == 0:
                    sonar[: B // 2 + 1, 11] = 2.5
                sonar = sonar.float()
                assert torch.equal(fast(sonar), block(sonar))
    block = blocks[0]
    before = scripted_advice(block)
    block.alpha = 1.3
    after = scripted_advice(block)
    assert after is not before and after.alpha == 1.3
    sonar = torch.rand(5, 16, generator=g) * 3
    assert torch.equal(after(sonar), block(sonar))
    block.controller.load_state_dict({k: v * 0.9 if k.startswith("breakpoints_") else v
                                      for k, v in block.controller.state_dict().items()})
    loaded = scripted_advice(block)
    assert loaded is not after and torch.equal(loaded(sonar), block(sonar))
    other = AdviceBlock(lambda x: x[..., 0] * 0.1)
    assert scripted_advice(other) is other


# ------------------------------------------------------------------------------ inputs


@pytest.mark.parametrize("d_centre", [0.55, 0.73, 0.95, 1.2])
def test_estimates_match_a_straight_wall(wall_sim, d_centre):
    """On the simulator's 25-degree cones, ANGLE within 3 deg and INCR_THRESHOLD within 2 cm for headings
    -30..30 deg relative to the wall."""
    angles = np.arange(-30, 31, 5)
    sonar = torch.stack([beside_wall(wall_sim, d_centre, a) for a in angles])  # [13, 16]
    incr, angle, front = estimate_inputs(sonar)
    d_lat, _ = wall_estimate(sonar)
    assert incr.shape == angle.shape == front.shape == (len(angles),)
    np.testing.assert_allclose(np.degrees(angle.numpy()), angles, atol=3.0)
    np.testing.assert_allclose(incr.numpy(), d_centre - MOUNT - D_STAR, atol=0.02)
    np.testing.assert_allclose(d_lat.numpy(), d_centre, atol=0.02)
    # the centre-referenced variant of INCR_THRESHOLD
    np.testing.assert_allclose(estimate_inputs(sonar, offset=0.0)[0].numpy(), d_centre - D_STAR, atol=0.02)
    assert torch.equal(front, sonar[:, [15, 0, 1]].amin(-1))


def test_axis_points_fit_a_point_sonar_exactly():
    """With cone_deg=0 the line runs through the axis echo points of sonar_hit_points, so readings of an
    ideal point sonar (computed analytically for the wall line) give the wall exactly."""
    d, phis = 0.8, np.radians(np.arange(-30, 31, 10))
    rows = []
    for phi in phis:
        normal = np.array([math.sin(phi), -math.cos(phi)])  # towards the wall, robot frame
        sonar = np.full(16, 6.5)
        for i in (11, 12, 13):
            a = 2 * math.pi * i / 16
            ray = np.array([math.cos(a), math.sin(a)])
            sonar[i] = (d - MOUNT * ray @ normal) / (ray @ normal)
        rows.append(sonar)
    sonar = torch.tensor(np.array(rows))
    d_lat, angle = wall_estimate(sonar, cone_deg=0.0)
    np.testing.assert_allclose(angle.numpy(), phis, atol=1e-9)
    np.testing.assert_allclose(d_lat.numpy(), d, atol=1e-9)
    wall = sonar_hit_points(sonar, 13) - sonar_hit_points(sonar, 11)
    np.testing.assert_allclose(angle.numpy(), torch.atan2(wall[:, 1], wall[:, 0]).numpy(), atol=1e-12)


def test_no_echo_falls_back_to_the_nearest_right_echo(wall_sim):
    sonar = beside_wall(wall_sim, 0.8, 10.0)
    lost = sonar.clone()
    lost[13] = 6.5
    incr, angle, _ = estimate_inputs(lost)
    assert angle.item() == 0.0
    assert incr.item() == pytest.approx(lost[[11, 12, 13]].min().item() - D_STAR, abs=1e-6)
    # nothing on the right: far from the wall
    empty = torch.full((16,), 6.5)
    incr, angle, front = estimate_inputs(empty)
    assert angle.item() == 0.0 and incr.item() == pytest.approx(6.0) and front.item() == 6.5


# ------------------------------------------------------------------------------ rules

# a value in the core (membership 1) of each term of the shipped config
CORE = {"incr_threshold": {"close": -0.25, "ok": 0.0, "far": 0.3},
        "angle": {"away": -25.0, "parallel": 0.0, "towards": 25.0},
        "dist_front": {"near": 0.35, "free": 2.5}}
DEFAULT = {"incr_threshold": "ok", "angle": "parallel", "dist_front": "free"}


def test_shipped_config_is_a_small_rule_base():
    cfg = load_fuzzy_config()
    assert 10 <= len(cfg.rules) <= 20
    assert set(cfg.inputs) == set(INPUTS)
    for var, terms in CORE.items():
        assert set(terms) == set(cfg.inputs[var])
    assert {r.then for r in cfg.rules} <= set(cfg.outputs)


@pytest.mark.parametrize("k", range(len(load_fuzzy_config().rules)))
def test_each_rule_fires_as_written(wall_sim, controller, k):
    rule = controller.rules[k]
    terms = {**DEFAULT, **rule.conditions}
    sonar = crafted(wall_sim, CORE["incr_threshold"][terms["incr_threshold"]], CORE["angle"][terms["angle"]],
                    CORE["dist_front"][terms["dist_front"]])
    mu = controller.memberships(sonar)
    for var in INPUTS:  # the crafted inputs sit in the cores of the intended terms
        names = controller.term_names[var]
        assert mu[var][names.index(terms[var])].item() == pytest.approx(1.0, abs=5e-3), var
    w = controller.rule_strengths(sonar)
    assert w.shape == (controller.n_rules,)
    assert w[k].item() == pytest.approx(1.0, abs=5e-3)
    assert w.sum().item() == pytest.approx(1.0, abs=5e-3)  # the others are silent
    expected = math.radians(controller.config.outputs[rule.then])
    assert controller(sonar).item() == pytest.approx(expected, abs=1e-3)


def test_turn_directions(wall_sim, controller):
    """Left when too close or a wall is ahead, right when too far or heading away, straight when aligned."""
    omega = lambda incr, ang, front: controller(crafted(wall_sim, incr, ang, front)).item()  # noqa: E731
    assert omega(0.0, 0.0, 3.0) == pytest.approx(0.0, abs=1e-6)
    assert omega(-0.2, 0.0, 3.0) > math.radians(5)
    assert omega(0.25, 0.0, 3.0) < -math.radians(5)
    assert omega(0.0, -20.0, 3.0) < -math.radians(5)
    assert omega(0.0, 20.0, 3.0) > math.radians(5)
    assert omega(0.25, -20.0, 3.0) < omega(0.25, 0.0, 3.0)
    assert omega(0.0, 0.0, 0.4) > math.radians(20)  # a wall ahead
    assert omega(0.0, 0.0, 0.4) > omega(0.0, 0.0, 0.8) > omega(0.0, 0.0, 3.0)  # the closer, the harder


def test_batched_shapes(wall_sim, controller):
    sonar = torch.stack([beside_wall(wall_sim, 0.7 + 0.05 * i, 5.0 * i - 10) for i in range(6)]).reshape(2, 3, 16)
    w = controller.rule_strengths(sonar)
    out = controller(sonar)
    assert w.shape == (2, 3, controller.n_rules) and out.shape == (2, 3)
    assert torch.allclose(out.reshape(-1), controller(sonar.reshape(6, 16)))
    assert ((w >= 0) & (w <= 1)).all() and (w.sum(-1) > 0).all()


# ------------------------------------------------------------------------------ config loader

GOOD = """\
inputs:
  incr_threshold: {close: [-10, -10, -0.1, 0], far: [0, 0.1, 10, 10]}
  angle: {away: [-180, -180, -10, 0], towards: [0, 10, 180, 180]}
  dist_front: {near: [0, 0, 0.5, 1.0], free: [0.5, 1.0, 10, 10]}
output: {left: 20, right: -20}
rules:
  - {if: {dist_front: near}, then: left}
  - {if: {incr_threshold: close}, then: left}
  - {if: {incr_threshold: far, angle: away}, then: right}
"""


def write(tmp_path, text):
    path = tmp_path / "fz.yaml"
    path.write_text(text)
    return path


def test_loader_reads_a_minimal_config(tmp_path):
    cfg = load_fuzzy_config(write(tmp_path, GOOD))
    assert len(cfg.rules) == 3 and cfg.outputs == {"left": 20.0, "right": -20.0}
    assert cfg.inputs["incr_threshold"]["close"] == (-10.0, -10.0, -0.1, 0.0)
    fc = FuzzyController(cfg)
    assert fc.n_rules == 3 and fc(torch.full((4, 16), 6.5)).shape == (4,)


@pytest.mark.parametrize("old, new, words", [
    ("output:", "colour: red\noutput:", ["colour", "unknown key"]),
    ("  dist_front: {", "  speed: {slow: [0, 1, 2]}\n  dist_front: {", ["inputs.speed", "unknown input variable"]),
    ("then: right", "then: sharp_right", ["rules[2].then", "sharp_right"]),
    ("{incr_threshold: close}", "{incr_threshold: very_close}", ["rules[1].if.incr_threshold", "very_close"]),
    ("{dist_front: near}", "{distance: near}", ["rules[0].if.distance", "unknown input variable"]),
    ("[0, 0, 0.5, 1.0]", "[0, 0, half, 1.0]", ["inputs.dist_front.near[2]", "number"]),
    ("[0, 0, 0.5, 1.0]", "[0, 0, 1.5, 1.0]", ["inputs.dist_front.near", "decrease"]),
    ("[0, 0, 0.5, 1.0]", "[0, 1.0]", ["inputs.dist_front.near", "trapezoid"]),
    ("left: 20", "left: fast", ["output.left", "number"]),
    ("then: left}\n  - {if: {incr", "then: left, else: right}\n  - {if: {incr", ["rules[0].else", "unknown key"]),
    ("  - {if: {dist_front: near}, then: left}\n", "  - {if: {dist_front: near}}\n", ["rules[0]", "then"]),
    ("  angle: {away: [-180, -180, -10, 0], towards: [0, 10, 180, 180]}\n", "",
     ["inputs", "missing input variable", "angle"]),
])
def test_loader_errors_name_file_and_key(tmp_path, old, new, words):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_fuzzy_config(path)
    msg = str(err.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, msg


def test_loader_errors_on_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_fuzzy_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="rules"):
        load_fuzzy_config(write(tmp_path, GOOD.split("rules:")[0]))
    with pytest.raises(ConfigError, match="YAML"):
        load_fuzzy_config(write(tmp_path, "inputs: [unclosed"))


# ------------------------------------------------------------------------------ advice blocks


class Fixed(torch.nn.Module):
    def __init__(self, values):
        super().__init__()
        self.values = torch.tensor(values)

    def forward(self, sonar):
        return self.values


def test_advice_block_scales_and_clamps():
    ctrl = Fixed([0.1, -0.3, 0.5, -2.0])
    block = AdviceBlock(ctrl, alpha=1.7, limit=math.radians(40), name="advice2")
    out = block(torch.zeros(4, 16))
    lim = math.radians(40)
    np.testing.assert_allclose(out.numpy(), [0.17, -0.51, lim, -lim], atol=1e-6)
    assert AdviceBlock(ctrl, alpha=1.0)(torch.zeros(4, 16))[3].item() == pytest.approx(-lim)
    with pytest.raises(ConfigError):
        AdviceBlock(ctrl, limit=0.0)


def test_make_advice_names_and_alphas(wall_sim):
    blocks = make_advice()
    assert [b.name for b in blocks] == ["advice1", "advice2"]
    assert [b.alpha for b in blocks] == [1.0, 1.7]
    assert blocks[0].controller is blocks[1].controller
    sonar = crafted(wall_sim, -0.2, 10.0, 3.0)[None]
    a1, a2 = blocks[0](sonar), blocks[1](sonar)
    assert a1.shape == (1,) and a2.item() == pytest.approx(min(1.7 * a1.item(), math.radians(40)), abs=1e-6)
    assert [b.name for b in make_advice((1.0, 2.0, 3.0))] == ["advice1", "advice2", "advice3"]


@pytest.mark.slow
def test_fuzzy_controller_alone_follows_the_corridor():
    """advice1 drives the robot round the corridor world (four concave corners a lap) for 1500 steps."""
    block = make_advice((1.0,))[0]
    env = make_env("corridor", profile="ideal", seed=0, som=None, advice=[block])
    assert env.n_actions == env.n_base_actions + 1
    td = env.rollout(1500, ConstantPolicy(env.n_base_actions), break_when_any_done=False)
    assert int(td["next", "failure"].sum()) <= 2
    assert float((td["next", "reward"] == 0).float().mean()) > 0.95
    xy = td["next", "pose"][:, :2]
    # round the block: all four sides of the 8 m x 5 m room are visited
    assert xy[:, 0].min() < 1.5 and xy[:, 0].max() > 6.5 and xy[:, 1].min() < 1.5 and xy[:, 1].max() > 3.5
    assert float((xy[1:] - xy[:-1]).norm(dim=-1).sum()) > 60.0  # 1500 x 0.3 s x 0.1524 m/s = 68.6 m
    omega = td["next", "omega"].squeeze(-1)
    assert omega.abs().max() <= math.radians(40) + 1e-6 and omega.max() > math.radians(15)


def test_an_advice_action_executes_the_blocks_angular_velocity():
    import math as _math

    from torch_garl import make_env
    from torch_garl.rules.advice import AdviceBlock, FuzzyController

    block = AdviceBlock(FuzzyController(), alpha=1.7)
    env = make_env("training", profile="ideal", som=None, advice=[block])
    assert env.n_actions == 10 and env.n_base_actions == 9
    td = env.reset(pose=torch.tensor([2.0, 1.05, 0.2]))  # too far from the wall, heading away: advice turns right
    advised = float(block(td["sonar"][None])[0])
    td["action"] = torch.tensor(9)
    nxt = env.step(td)["next"]
    assert nxt["omega"].item() == pytest.approx(max(-_math.radians(40), min(_math.radians(40), advised)), abs=1e-6)
    assert advised < 0
    turned = _math.remainder(nxt["pose"][2].item() - 0.2, 2 * _math.pi)
    assert turned == pytest.approx(0.3 * nxt["omega"].item(), abs=1e-5)


@pytest.mark.slow
def test_the_fuzzy_controller_alone_does_not_converge_in_the_training_world():
    """Paper §5.3: the fuzzy controller cannot do the task alone at the robot's speed."""
    from torch_garl import make_env
    from torch_garl.rules.advice import make_advice
    from torch_garl.rules.policy import ConstantPolicy

    for alpha in (1.0, 1.7):
        env = make_env("training", profile="noisy", seed=0, som=None, advice=make_advice((alpha,)))
        td = env.rollout(4000, ConstantPolicy(env.n_base_actions), break_when_any_done=False)
        failures = td["next", "failure"].reshape(-1).nonzero().flatten().tolist()
        gaps = [b - a for a, b in zip([-1] + failures, failures + [4000])]
        assert failures and max(gaps) < 2000, (alpha, len(failures), max(gaps))  # never 10 min without a failure


BLOCK_MODULE = '''
import torch


def turn_left():
    """A block you write: a hard left turn (2 rad/s, over the drive limit: the env clamps it)."""
    return lambda sonar: torch.full(sonar.shape[:-1], 2.0)
'''


def test_a_block_you_write_enters_a_run_by_import_path_and_its_export(tmp_path, monkeypatch):
    from torch_garl.config import RunConfig, load_config
    from torch_garl.files.export import export_run, load_policy
    from torch_garl.learners.train import train
    from torch_garl.perception.build import make_advice_blocks
    from torch_garl.reports.evaluate import evaluate_run

    (tmp_path / "my_blocks.py").write_text(BLOCK_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = load_config(RunConfig, "ga_rl_advice2", ["advice.blocks=[my_blocks:turn_left]", "convergence.max_steps=600"])
    blocks = make_advice_blocks(cfg)
    assert len(blocks) == 2 and blocks[0].alpha == pytest.approx(1.7)  # fuzzy first, then yours
    out = tmp_path / "run"
    train(cfg, out)
    evaluate_run(out, minutes=0.2)  # the test runs with the block you wrote in A*
    path, meta = export_run(out, tmp_path / "p.pt")
    assert meta["advice_blocks"] == ["my_blocks:turn_left"]
    policy = load_policy(path)
    assert policy.q.shape[1] == 9 + 2
    policy.greedy.fill_(10)  # make "do what my block advises" greedy everywhere
    assert torch.allclose(policy(torch.full((5, 16), 1.0)), torch.full((5,), math.radians(40)))  # clamped as the env does


def test_a_block_path_that_does_not_import_is_a_config_error(tmp_path):
    from torch_garl.config import RunConfig, load_config
    from torch_garl.perception.build import make_advice_blocks

    with pytest.raises(ConfigError, match="advice.blocks"):
        load_config(RunConfig, "ga_rl", ["advice.blocks=[not an import path]"])
    cfg = load_config(RunConfig, "ga_rl", ["advice.blocks=[no_such_module_here:make]"])
    with pytest.raises(ConfigError, match="no_such_module_here:make.*cannot import"):
        make_advice_blocks(cfg)
