"""Kohonen maps and the two-layer state mapper: training quality, reproducibility, files, the transform."""

import math

import pytest
import torch
from torchrl.envs import check_env_specs

from torch_garl import CheckpointError, make_env
from torch_garl.perception.som import (KohonenMap, SomConfig, SonarToState, TwoLayerSOM, load_som, neighbourhood,
                                       save_som, som_step, winners)


def clustered(n=3000, centres=8, dim=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = torch.rand(centres, dim, generator=g)
    labels = torch.randint(centres, (n,), generator=g)
    return (c[labels] + 0.02 * torch.randn(n, dim, generator=g)).clamp(0, 1)


def test_training_lowers_quantisation_error_five_fold_and_keeps_topology():
    x = clustered()
    m = KohonenMap(6, 6, 3, generator=torch.Generator().manual_seed(1))
    before = m.quantisation_error(x)
    m.fit(x, epochs=10, generator=torch.Generator().manual_seed(2))
    assert m.quantisation_error(x) * 5 <= before
    assert m.topographic_error(x) < 0.1
    assert m.hits.sum() == len(x)


def test_training_repeats_exactly_with_a_seed():
    x = clustered()
    maps = [KohonenMap(5, 5, 3, generator=torch.Generator().manual_seed(0)).fit(x, epochs=3, generator=torch.Generator().manual_seed(9))
            for _ in range(2)]
    assert torch.equal(maps[0].weight, maps[1].weight)


def test_bare_kohonen_maps_repeat_with_their_seed_whatever_the_global_rng():
    x = clustered(n=600)
    fits = []
    for global_seed in (1, 2):  # a bare map draws from its own generator, never the global RNG
        torch.manual_seed(global_seed)
        fits.append(KohonenMap(4, 4, 3, seed=5).fit(x, epochs=2))
    assert torch.equal(fits[0].weight, fits[1].weight) and torch.equal(fits[0].hits, fits[1].hits)
    assert torch.equal(KohonenMap(4, 4, 3).weight, KohonenMap(4, 4, 3, seed=0).weight)  # seed defaults to 0
    assert not torch.equal(KohonenMap(4, 4, 3, seed=6).fit(x, epochs=2).weight, fits[0].weight)


def test_som_step_moves_the_winner_towards_the_sample():
    grid = torch.tensor([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]])
    w = torch.tensor([[0.0], [0.5], [1.0]])
    x = torch.tensor([[0.4]])
    assert winners(x, w).item() == 1
    h = neighbourhood(grid, winners(x, w), sigma=1.0)
    assert h[0, 1] == 1.0 and h[0, 0] == pytest.approx(math.exp(-0.5))
    new = som_step(w, grid, x, lr=0.5, sigma=0.1)
    assert new[1, 0] == pytest.approx(0.45, abs=1e-3)  # halfway to the sample
    assert new[0, 0] == pytest.approx(0.0, abs=1e-6)  # far outside the tiny neighbourhood


def fake_sonar(n=4000, seed=0):
    g = torch.Generator().manual_seed(seed)
    s = 0.15 + 2.5 * torch.rand(n, 16, generator=g)
    s[:, 10:14] = 0.3 + 0.7 * torch.rand(n, 4, generator=g)  # a wall on the right
    return s


def small_config(**kw):
    return SomConfig(layer2_rows=20, layer2_cols=11, epochs=2, **kw)


def test_two_layer_som_maps_to_220_states_and_table_equals_layer_two():
    som = TwoLayerSOM(small_config()).fit(fake_sonar())
    assert som.n_states == 220
    s = fake_sonar(500, seed=1)
    states = som(s)
    assert states.dtype == torch.long and states.shape == (500,)
    assert 0 <= int(states.min()) and int(states.max()) < 220
    assert torch.equal(states, som.state_direct(s))
    assert som(s.reshape(5, 100, 16)).shape == (5, 100)


def test_save_and_load_give_the_same_states(tmp_path):
    som = TwoLayerSOM(small_config(seed=3)).fit(fake_sonar())
    path = save_som(som, tmp_path / "som.pt")
    again = load_som(path)
    s = fake_sonar(300, seed=2)
    assert torch.equal(som(s), again(s))
    assert again.config == som.config


def test_two_layer_training_repeats_with_a_seed():
    a = TwoLayerSOM(small_config(seed=5)).fit(fake_sonar())
    b = TwoLayerSOM(small_config(seed=5)).fit(fake_sonar())
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


def test_loading_a_bad_som_file_is_a_checkpoint_error(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="not a readable SOM file"):
        load_som(bad)
    torch.save({"format": "torch_garl.som", "version": 99}, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        load_som(tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_som(tmp_path / "missing.pt")


def test_a_som_file_whose_tensors_would_be_cast_is_refused_naming_the_key(tmp_path, recwarn):
    """A weight saved complex (its imaginary part) or a state table saved float (its fractions) would be
    cast on load, dropping what they hold: refused in one line, with no torch warning before it."""
    som = TwoLayerSOM(small_config(seed=5)).fit(fake_sonar())
    path = save_som(som, tmp_path / "som.pt")
    payload = torch.load(path, weights_only=True)
    weight = next(k for k, v in payload["state_dict"].items() if v.is_floating_point())
    table = next(k for k, v in payload["state_dict"].items() if not v.is_floating_point())
    for key, value in ((weight, payload["state_dict"][weight].to(torch.complex64) * (1 + 1j)),
                       (table, payload["state_dict"][table].double() + 0.5)):
        bad = {**payload, "state_dict": {**payload["state_dict"], key: value}}
        torch.save(bad, tmp_path / "bad.pt")
        with pytest.raises(CheckpointError, match=f"bad.pt: SOM file is damaged: .*{key} must be a"):
            load_som(tmp_path / "bad.pt")
    assert not recwarn.list


@pytest.mark.parametrize("batch_size", [(), (6,)])
def test_transformed_env_passes_check_env_specs_with_states_in_range(batch_size):
    env = make_env("training", batch_size=batch_size, profile="noisy", som="default")
    check_env_specs(env)
    td = env.rollout(30, break_when_any_done=False)
    states = torch.cat([td["state"].reshape(-1), td["next", "state"].reshape(-1)])
    assert states.dtype == torch.long and 0 <= states.min() and states.max() <= 219
    assert env.observation_spec["state"].n == 220


def test_sonar_to_state_on_a_bare_env():
    from torchrl.envs import TransformedEnv

    som = load_som("default")
    env = TransformedEnv(make_env("corridor", profile="ideal", som=None), SonarToState(som))
    td = env.reset()
    assert td["state"].item() == som(td["sonar"]).item()


@pytest.mark.slow
def test_default_som_sees_many_states_along_a_scripted_wall_following_run():
    from torch_garl.rules.controllers import WallFollower
    from torch_garl.rules.policy import ControllerPolicy

    env = make_env("training", profile="noisy", seed=0)
    policy = ControllerPolicy(WallFollower(), env.action_values)
    td = env.rollout(2500, policy, break_when_any_done=False)
    assert td["next", "state"].unique().numel() >= 100


# ------------------------------------------------------------------ mapper options (issue 22): each a torch module

FEATURE_NAMES = ["right_distance", "right_direction", "front_distance"]
MAPPER_OPTIONS = {
    "paper, 880 states": dict(layer2_rows=40, layer2_cols=22),
    "features, one layer": dict(layers=1, features=FEATURE_NAMES, front_sonars=[], right_sonars=[]),
    "raw sonar, one layer": dict(layers=1),
    "raw sonar and features, two layers": dict(features=FEATURE_NAMES),
    "right group 9-13, clip 3 m": dict(right_sonars=[9, 10, 11, 12, 13], clip_max=3.0),
}


@pytest.mark.parametrize("option", MAPPER_OPTIONS, ids=list(MAPPER_OPTIONS))
def test_each_mapper_option_is_a_seeded_torch_module_that_saves_and_loads(option, tmp_path):
    cfg = SomConfig(epochs=2, seed=4, **{"layer2_rows": 10, "layer2_cols": 11, **MAPPER_OPTIONS[option]})
    som = TwoLayerSOM(cfg).fit(fake_sonar())
    assert isinstance(som, torch.nn.Module) and som.n_states == cfg.layer2_rows * cfg.layer2_cols
    s = fake_sonar(400, seed=1)
    states = som(s)
    assert states.dtype == torch.long and states.shape == (400,) and 0 <= states.min() and states.max() < som.n_states
    assert torch.equal(states, som.state_direct(s)) and som(s.reshape(4, 100, 16)).shape == (4, 100)
    assert len(som.maps) == (1 if cfg.layers == 1 else len(cfg.groups) + 1)
    twin = TwoLayerSOM(cfg).fit(fake_sonar())  # one seed, one mapper
    assert all(torch.equal(x, y) for x, y in zip(som.state_dict().values(), twin.state_dict().values()))
    again = load_som(save_som(som, tmp_path / "m.pt"))
    assert again.config == cfg and torch.equal(again(s), states)
    assert som.is_paper_layout == (option.startswith("paper") or option.startswith("right"))


def test_the_paper_config_draws_as_before_and_a_third_map_comes_after_right():
    paper, featured = TwoLayerSOM(SomConfig(seed=2)), TwoLayerSOM(SomConfig(seed=2, features=FEATURE_NAMES))
    assert torch.equal(paper.front.weight, featured.front.weight) and torch.equal(paper.right.weight, featured.right.weight)
    assert featured.feature_map.dim == 3 and featured.layer2.dim == 6 and featured.table.numel() == 64 ** 3
    assert paper.feature_map is None and paper.layer2.dim == 4 and paper.is_paper_layout


def test_derived_features_read_the_nearest_echo_on_the_right_and_the_wall_ahead():
    from torch_garl.perception.som import derived_features

    sonar = torch.full((1, 16), 6.5)
    sonar[0, 12] = 0.5  # a wall at 0.5 m straight to the right (-90 deg), nothing ahead
    f = derived_features(sonar, FEATURE_NAMES, (0.15, 2.0))[0]
    assert f[0] == pytest.approx((0.5 - 0.15) / 1.85, abs=1e-5)  # right_distance: the reading itself
    assert f[1] == pytest.approx(90.0 / 202.5, abs=1e-3)  # right_direction: -90 deg on [-180, 22.5]
    assert f[2] == 1.0  # front_distance: clipped at 2 m
    sonar[0, 0] = 0.3  # a wall ahead, nearer than the one on the right
    g = derived_features(sonar, FEATURE_NAMES, (0.15, 2.0))[0]
    assert g[1] > f[1] and g[2] == pytest.approx((0.3 - 0.15) / 1.85, abs=1e-5)


def test_derived_features_through_torchscript_are_eager_modes_bit_for_bit():
    """A mapper's per-step path (0-d tensor clip, CPU) runs feature_core as a TorchScript copy: the same
    values as the eager core on the same tensors, at B = 1, 20 and 160 and [3, 5], on readings quantised like
    the sonar's, flat rings (every curve zero) and ties; any subset of the features, in any order; an
    unknown name refused. The shipped general mapper's states (one map over the features, its unit
    through the scripted feature_units) are those of the map itself (state_direct, eager)."""
    from torch_garl.perception.som import _FRONT_INDEX, DIRECTION_RANGE, FEATURES, derived_features, feature_core
    from torch_garl.sim.nomad import SONAR_MOUNT_RADIUS
    from torch_garl.rules.controllers import RIGHT_AND_FRONT, echo_constants, nearest_echo

    g = torch.Generator().manual_seed(23)
    clip = (torch.tensor(0.15), torch.tensor(3.0))
    from torch_garl.assets import shipped_som_path

    general = load_som(shipped_som_path("general"))
    names_list = [FEATURE_NAMES, ["front_distance", "right_distance"], ["right_direction"], ["front_distance"]]
    for shape in ((1, 16), (20, 16), (160, 16), (3, 5, 16)):
        for k in range(6):
            sonar = torch.rand(shape, generator=g) * 3.6 + 0.1
            if k % 2:
                sonar = torch.round(sonar / 0.25) * 0.25  # ties between sonars
            if k == 4:
                sonar[..., :] = sonar[..., :1]  # a flat ring: no parabola
            for names in names_list:
                fast = derived_features(sonar, names, clip)
                which = [FEATURES.index(n) for n in names]
                eager = feature_core(sonar, *clip, which, *echo_constants(16, sonar.dtype, sonar.device, RIGHT_AND_FRONT, 0.3, 22.5),
                                     _FRONT_INDEX, SONAR_MOUNT_RADIUS, 2 * math.pi / 16, *DIRECTION_RANGE)
                assert fast.shape == (*shape[:-1], len(names)) and torch.equal(fast, eager)
            assert torch.equal(general.unit(sonar), general.state_direct(sonar.reshape(-1, 16)).reshape(shape[:-1]))
            direction, rho = nearest_echo(sonar)  # the constants cached: the values of constants made afresh
            fresh = torch.arange(16, dtype=torch.float32) * (2 * math.pi / 16)
            assert torch.equal(echo_constants(16, torch.float32, sonar.device, RIGHT_AND_FRONT, 0.3, 22.5)[0], fresh)
            assert torch.equal(rho, (sonar + SONAR_MOUNT_RADIUS)[..., list(RIGHT_AND_FRONT)].amin(-1))
    from torch_garl.perception import som as som_module
    assert all(isinstance(som_module._SCRIPTED[f], torch.jit.ScriptFunction)
               for f in (feature_core, som_module.feature_units))  # the paths taken above
    with pytest.raises(ValueError, match="left_distance"):
        derived_features(sonar, ["left_distance"], clip)


def test_derived_features_without_torchscript_run_eagerly(monkeypatch):
    """Where TorchScript cannot compile the features (no source, say), the mapper runs them in eager mode,
    the same values."""
    from torch_garl.assets import shipped_som_path
    from torch_garl.perception import som as som_module

    general = load_som(shipped_som_path("general"))
    sonar = torch.rand(7, 16, generator=torch.Generator().manual_seed(3)) * 3 + 0.2
    expected = general.unit(sonar)
    monkeypatch.setattr(som_module, "_SCRIPTED", {})

    def refuse(fn):
        raise RuntimeError("no TorchScript here")

    monkeypatch.setattr(torch.jit, "script", refuse)
    assert torch.equal(general.unit(sonar), expected)
    assert som_module._SCRIPTED[som_module.feature_units] is som_module.feature_units


@pytest.mark.parametrize("bad, message", [
    (dict(features=["left_distance"]), "som.features"),
    (dict(layers=3), "som.layers"),
    (dict(front_sonars=[], right_sonars=[]), "no inputs"),
    (dict(right_sonars=[10, 10]), "twice"),
])
def test_bad_mapper_options_are_config_errors(bad, message):
    from torch_garl import ConfigError

    with pytest.raises(ConfigError, match=message):
        SomConfig(**bad)


@pytest.mark.parametrize("option", ["features, one layer", "raw sonar and features, two layers"])
def test_env_with_a_general_mapper_passes_check_env_specs(option):
    som = TwoLayerSOM(SomConfig(epochs=1, **MAPPER_OPTIONS[option])).fit(fake_sonar())
    env = make_env("corridor", batch_size=(3,), som=som)
    check_env_specs(env)
    td = env.rollout(20, break_when_any_done=False)
    assert env.observation_spec["state"].n == 220 and td["next", "state"].max() < 220


def test_a_policy_over_a_general_mapper_exports_and_loads_as_the_table_drives(tmp_path):
    from torch_garl.files.export import ExportedMapperPolicy, load_policy
    from torch_garl.files.policy_file import save_policy

    som = TwoLayerSOM(SomConfig(epochs=1, **MAPPER_OPTIONS["features, one layer"])).fit(fake_sonar())
    q = -torch.rand(220, 9, generator=torch.Generator().manual_seed(0))
    values = torch.deg2rad(torch.arange(-40.0, 41.0, 10.0))
    policy = load_policy(save_policy(tmp_path / "p.pt", som=som, q=q, action_values=values))
    assert isinstance(policy, ExportedMapperPolicy)
    s = fake_sonar(200, seed=5)
    assert torch.equal(policy(s), values[q.argmax(-1)[som(s)]])


# ------------------------------------------------------------------ memory of the last turn (issue 22)


@pytest.mark.parametrize("memory, slots", [("turn", 3), ("action", 9)])
def test_a_mapper_with_memory_is_a_seeded_torch_module_of_units_times_slots(memory, slots, tmp_path):
    from torch_garl.perception.som import memory_slot

    cfg = SomConfig(epochs=2, seed=4, layer2_rows=10, layer2_cols=11, memory=memory)
    som = TwoLayerSOM(cfg).fit(fake_sonar())
    assert som.units == 110 and som.memory_slots == slots and som.n_states == 110 * slots
    s = fake_sonar(400, seed=1)
    omega = torch.deg2rad(torch.tensor([-40.0, -10.0, 0.0, 3.0, 10.0, 40.0])).repeat(67)[:400, None]
    states = som(s, omega)
    slot = memory_slot(omega, memory)
    assert torch.equal(states, slot * 110 + som.unit(s)) and states.max() < som.n_states
    if memory == "turn":  # right, straight, left
        assert slot[:6].tolist() == [0, 0, 1, 1, 2, 2]
    else:  # the nearest of the nine actions -40 ... 40 deg/s
        assert slot[:6].tolist() == [0, 3, 4, 4, 5, 8]
    assert som.is_paper_layout is False  # stored whole in a policy file: the fixed tensors hold no memory
    with pytest.raises(ValueError, match="omega"):
        som(s)
    twin = TwoLayerSOM(cfg).fit(fake_sonar())
    assert torch.equal(twin(s, omega), states)
    again = load_som(save_som(som, tmp_path / "m.pt"))
    assert again.config.memory == memory and torch.equal(again(s, omega), states)


def test_soft_states_of_a_mapper_with_memory_stay_in_their_slot():
    from torch_garl.perception.som import state_neighbourhood

    som = TwoLayerSOM(SomConfig(layer2_rows=4, layer2_cols=3, memory="turn"))
    h = state_neighbourhood(som, sigma=1.0)
    plain = state_neighbourhood(TwoLayerSOM(SomConfig(layer2_rows=4, layer2_cols=3)), sigma=1.0)
    assert h.shape == (36, 36) and torch.equal(h[12:24, 12:24], plain) and h[:12, 12:].abs().sum() == 0


def test_env_with_a_memory_mapper_reads_the_last_turn_and_passes_check_env_specs():
    from torch_garl.perception.som import memory_slot

    som = TwoLayerSOM(SomConfig(epochs=1, memory="turn")).fit(fake_sonar())
    env = make_env("corridor", batch_size=(3,), som=som)
    check_env_specs(env)
    assert env.observation_spec["state"].n == 660
    td = env.rollout(20, break_when_any_done=False)
    nxt = td["next"]
    assert torch.equal(nxt["state"], memory_slot(nxt["omega"], "turn") * 220 + som.unit(nxt["sonar"]))
    assert (td["state"][:, 0] // 220 == 1).all()  # after a reset: straight on (omega 0)


def test_a_policy_over_a_memory_mapper_exports_and_takes_the_last_turn(tmp_path):
    from torch_garl.files.export import ExportedMapperPolicy, load_policy
    from torch_garl.files.policy_file import save_policy

    som = TwoLayerSOM(SomConfig(epochs=1, memory="turn")).fit(fake_sonar())
    q = -torch.rand(660, 9, generator=torch.Generator().manual_seed(0))
    values = torch.deg2rad(torch.arange(-40.0, 41.0, 10.0))
    policy = load_policy(save_policy(tmp_path / "p.pt", som=som, q=q, action_values=values))
    assert isinstance(policy, ExportedMapperPolicy) and policy.mapper.config.memory == "turn"
    s, omega = fake_sonar(200, seed=5), values[torch.arange(200) % 9][:, None]
    assert torch.equal(policy(s, omega), values[q.argmax(-1)[som(s, omega)]])
    assert torch.equal(policy.action(s, omega), q.argmax(-1)[som(s, omega)])


# ------------------------------------------------------------------ a config value the mapper would misread (issue 32)


@pytest.mark.parametrize("som_options, override, key", [
    (dict(memory="action"), dict(actions_deg=[-20.0, 0.0, 20.0]), "env.actions_deg"),
    (dict(memory="turn"), dict(actions_deg=[-40.0, -4.0, 0.0, 4.0, 40.0]), "env.actions_deg"),
    (dict(features=["right_distance"]), dict(sonar_mount_radius=0.25), "env.sonar_mount_radius"),
    (dict(features=["right_direction"]), dict(sonar_mount_radius=0.25), "env.sonar_mount_radius"),
])
def test_an_env_config_the_mapper_would_misread_is_refused_with_its_key(som_options, override, key):
    from torch_garl.config import ConfigError, RunConfig
    from torch_garl.perception.build import make_learner_env

    som = TwoLayerSOM(SomConfig(layer2_rows=3, layer2_cols=3, **som_options))
    with pytest.raises(ConfigError, match=key):
        make_env(som=som, **override)
    cfg = RunConfig()
    for name, value in override.items():
        setattr(cfg.env, name, value)
    with pytest.raises(ConfigError, match=key):
        make_learner_env(cfg, som, [])


def test_an_env_config_the_mapper_reads_alike_is_accepted():
    ok = [(dict(memory="turn"), dict(actions_deg=[-20.0, 0.0, 20.0])),  # signs alone: any action set above 5 deg/s
          (dict(features=["front_distance"]), dict(sonar_mount_radius=0.25)),  # raw readings: no ring geometry
          (dict(memory="none"), dict(actions_deg=[-20.0, 0.0, 20.0], sonar_mount_radius=0.25))]
    for som_options, override in ok:
        make_env(som=TwoLayerSOM(SomConfig(layer2_rows=3, layer2_cols=3, **som_options)), **override)


def test_train_refuses_a_misread_env_config_before_it_makes_the_run_directory(tmp_path):
    from torch_garl.config import ConfigError, RunConfig, apply_overrides
    from torch_garl.learners.train import train

    path = save_som(TwoLayerSOM(SomConfig(layer2_rows=3, layer2_cols=3, memory="action")), tmp_path / "m.pt")
    cfg = apply_overrides(RunConfig(), [f"som={path}", "env.actions_deg=[-20, 0, 20]"])
    with pytest.raises(ConfigError, match="env.actions_deg"):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()
