"""The task of protocol §3: reinforcement, failure after k negatives or a contact, the restart pose."""

import numpy as np
import pytest

from torch_garl.rules.task import FailureMonitor, TaskConfig, reinforcement, wall_distances

CFG = TaskConfig()


@pytest.mark.parametrize(
    "d_right, d_front, r",
    [
        (0.50, 2.0, 0.0),
        (0.2499, 2.0, -1.0),  # too close to the right wall
        (0.25, 2.0, 0.0),
        (0.90, 2.0, 0.0),
        (0.9001, 2.0, -1.0),  # too far from it
        (0.50, 0.2999, -1.0),  # a wall ahead
        (0.50, 0.30, 0.0),
        (6.5, 0.15, -1.0),
    ],
)
def test_reinforcement_is_minus_one_exactly_in_the_spec_cases(d_right, d_front, r):
    assert reinforcement(np.array([d_right]), np.array([d_front]), CFG)[0] == r


def test_wall_distances_use_the_spec_sonars():
    sonar = np.full(16, 5.0)
    sonar[[11, 12, 13]] = [0.7, 0.6, 0.8]
    sonar[[15, 0, 1]] = [1.2, 1.1, 1.3]
    sonar[10] = sonar[14] = sonar[2] = 0.1  # neighbours do not count
    d_right, d_front = wall_distances(sonar)
    assert (d_right, d_front) == (0.6, 1.1)


def run(monitor, rewards, bumpers=None):
    failures, restarts = [], []
    for t, r in enumerate(rewards, start=1):
        bump = np.array([bool(bumpers and bumpers[t - 1])])
        f, p = monitor.update(np.array([r], dtype=float), bump, np.array([[float(t), 0.0, 0.0]]))
        failures.append(bool(f[0]))
        restarts.append(p[0, 0])
    return failures, restarts


def test_failure_after_k_consecutive_negatives():
    monitor = FailureMonitor(1, TaskConfig(k=3))
    monitor.restart([0], np.zeros((1, 3)))
    failures, _ = run(monitor, [0, -1, -1, 0, -1, -1, -1, -1, -1, 0])
    assert failures == [False] * 6 + [True] + [False] * 3  # the run restarts counting after a failure


def test_a_bumper_contact_is_a_failure_at_once():
    monitor = FailureMonitor(1, CFG)
    monitor.restart([0], np.zeros((1, 3)))
    failures, _ = run(monitor, [0, 0, 0], bumpers=[False, True, False])
    assert failures == [False, True, False]


def test_restart_pose_is_back_steps_before_the_failing_sequence():
    monitor = FailureMonitor(1, TaskConfig(k=3, back=10))
    monitor.restart([0], np.zeros((1, 3)))  # p_0 = 0; p_t has x = t
    rewards = [0.0] * 19 + [-1.0, -1.0, -1.0]  # negatives at steps 20, 21, 22
    failures, restarts = run(monitor, rewards)
    assert failures[-1] and not any(failures[:-1])
    assert restarts[-1] == 10.0  # the sequence began at p_20; 10 steps earlier is p_10


def test_restart_pose_falls_back_to_the_start_when_history_is_short():
    monitor = FailureMonitor(1, TaskConfig(k=3, back=10))
    monitor.restart([0], np.full((1, 3), -7.0))
    failures, restarts = run(monitor, [0.0, -1.0, -1.0, -1.0])
    assert failures[-1] and restarts[-1] == -7.0
