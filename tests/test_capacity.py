"""The capacity test of a state mapper (protocol §2): the proof's controller cloned onto its states."""

import json

import pytest
import torch
from torch import nn

from torch_garl.cli import main
from torch_garl.perception.som import load_som
from torch_garl.reports.capacity import capacity, clone_controller
from torch_garl.rules.controllers import NearestWallFollower, nearest_action
from torch_garl.sim.nomad import DRIVE_LIMIT


class ControllerActionMapper(nn.Module):
    """A "mapper" whose state is the action the proof's controller chooses on the reading: [N, 16] -> [N]."""

    def __init__(self):
        super().__init__()
        self.controller = NearestWallFollower(limit=DRIVE_LIMIT)
        self.register_buffer("action_values", torch.deg2rad(torch.arange(-40.0, 41.0, 10.0)))

    @property
    def n_states(self) -> int:
        return len(self.action_values)

    def forward(self, sonar):
        return nearest_action(self.controller(sonar), self.action_values)


@pytest.mark.slow  # (a longer check, moved to the slow command to keep the fast one within 3 min)
def test_a_mapper_whose_state_is_the_controllers_action_clones_it_exactly():
    mapper = ControllerActionMapper()
    clone = clone_controller(mapper, ["corridor"], steps=4000, seed=3)
    visited = clone.visits > 0
    assert visited.all(), "the data must show every action, so that the test meets no unvisited state"
    assert clone.majority_share == 1.0  # every state holds one action: its own
    assert torch.equal(clone.table[visited], torch.arange(mapper.n_states)[visited])
    report = capacity(mapper, ["corridor"], ["corridor"], minutes=1.0, steps=4000, seed=3)
    row = report["per_world"][0]
    assert row["agreement"] == 1.0  # the table drives as the controller does, step for step
    assert row["failures_per_10min"] == row["controller_failures_per_10min"]
    assert row["wall_followed"] == row["controller_wall_followed"]
    assert row["unvisited_state_share"] == 0.0


def test_clone_counts_every_reading_and_gives_unvisited_states_the_commonest_action():
    som = load_som("default")
    clone = clone_controller(som, ["corridor"], steps=320, robots=4, seed=0)
    assert clone.counts.shape == (220, 9) and clone.readings == 320
    assert clone.table.shape == (220,) and clone.table.dtype == torch.long
    unvisited = clone.visits == 0
    assert unvisited.any() and (clone.table[unvisited] == clone.fallback).all()
    assert clone.fallback == int(clone.counts.sum(0).argmax())
    visited = ~unvisited
    assert torch.equal(clone.table[visited], clone.counts[visited].argmax(-1))
    assert 0 < clone.majority_share <= 1 and clone.states_used == int(visited.sum())
    again = clone_controller(som, ["corridor"], steps=320, robots=4, seed=0)
    assert torch.equal(again.counts, clone.counts)  # one seed, one clone


def test_a_mapper_with_memory_is_cloned_on_the_turn_commanded_before_each_reading():
    from torch_garl.reports.capacity import clone_readings, controller_readings
    from torch_garl.perception.som import SomConfig, TwoLayerSOM, memory_slot

    sonar, label, omega = controller_readings(["corridor"], steps=320, robots=4, seed=0)
    assert sonar.shape == (320, 16) and omega.shape == (320, 1)
    first = omega.reshape(4, 80)[:, 0]  # robot by robot: each robot's first reading follows its reset
    assert (first == 0).all() and (omega != 0).any()  # 0 after the reset, then the commanded turns
    som = TwoLayerSOM(SomConfig(epochs=1, memory="turn")).fit(sonar)
    clone = clone_readings(som, sonar, label, 9, omega)
    assert clone.counts.shape == (660, 9) and clone.readings == 320
    slots = clone.visits.reshape(3, 220).sum(-1)  # readings per slot: right, straight, left
    assert torch.equal(slots, torch.bincount(memory_slot(omega, "turn"), minlength=3))
    report = capacity(som, ["corridor"], ["corridor"], minutes=0.5, readings=(sonar, label, omega))
    assert report["clone"]["states"] == 660 and max(report["clone"]["table"]) < 9


def test_capacity_command_on_a_tiny_case_writes_its_table_and_report(tmp_path, capsys):
    out = tmp_path / "cap"
    code = main(["som", "capacity", "--som", "default", "--worlds", "corridor", "--data-worlds", "corridor",
                 "--steps", "300", "--minutes", "0.5", "--out", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "| corridor |" in text and "**all worlds**" in text
    report = json.loads((out / "capacity.json").read_text())
    assert report["clone"]["readings"] == 300 and report["clone"]["states"] == 220
    assert report["overall"]["start_poses"] == 4
    assert report["overall"]["failures_per_10min"] >= report["overall"]["controller_failures_per_10min"] >= 0
    assert (out / "capacity.md").read_text().startswith("Capacity of default")


@pytest.mark.parametrize("argv, message", [
    (["--worlds", "nowhere-world"], "nowhere-world"),
    (["--worlds", "corridor", "--minutes", "0"], "--minutes"),
])
def test_capacity_command_refuses_bad_input_in_one_line(argv, message, capsys):
    assert main(["som", "capacity", "--som", "default", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_capacity_command_takes_only_a_sonar_profile(capsys):
    with pytest.raises(SystemExit) as exc:  # the parser's choices (issue 32 item 7), as every --profile
        main(["som", "capacity", "--som", "default", "--worlds", "corridor", "--profile", "loud"])
    assert exc.value.code == 2 and "argument --profile: invalid choice: 'loud'" in capsys.readouterr().err


def test_the_clone_takes_the_actions_of_the_env_config_it_is_given():
    from torch_garl.config import EnvConfig

    actions = [-40.0, -20.0, 0.0, 20.0, 40.0]
    clone = clone_controller(load_som("default"), ["corridor"], steps=320, robots=4, seed=0,
                             env=EnvConfig(actions_deg=actions))
    assert clone.counts.shape == (220, len(actions)) and int(clone.table.max()) < len(actions)
