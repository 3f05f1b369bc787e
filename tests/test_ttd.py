"""TTD(λ, m) as specified by Table 1 and protocol §4: hand-computed windows, λ = 0, the flush, the two
ways in, ``forward`` (the learners' path), and learning a 5-state chain."""

import pytest
import torch
from tensordict import TensorDict

from torch_garl.rules.ttd import TTDLoss, sequential_update, truncated_returns, ttd_return, ttd_weights

GAMMA, LMBDA, BETA = 0.95, 0.8, 0.35


def test_table1_by_hand_m3():
    # window oldest -> newest: r = (0, -1, 0), u = (-0.5, -0.2, -0.8)
    # newest: z = 0 + 0.95 * -0.8                             = -0.76
    # middle: z = -1 + 0.95 * (0.8 * -0.76 + 0.2 * -0.2)       = -1.6156
    # oldest: z = 0 + 0.95 * (0.8 * -1.6156 + 0.2 * -0.5)      = -1.322856
    r = torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64)
    u = torch.tensor([-0.5, -0.2, -0.8], dtype=torch.float64)
    assert ttd_return(r, u, GAMMA, LMBDA).item() == pytest.approx(-1.322856, abs=1e-9)
    w_r, w_u = ttd_weights(GAMMA, LMBDA, 3)
    assert (w_r @ r + w_u @ u).item() == pytest.approx(-1.322856, abs=1e-9)
    # the loss updates only the oldest entry, once the window holds m = 3: Q += β (z − Q)
    loss = TTDLoss(4, 2, beta=BETA, lmbda=LMBDA, gamma=GAMMA, m=3)
    loss.q.data[:] = torch.tensor([[-0.3, -0.9], [-0.9, -0.5], [-0.9, -0.2], [-0.8, -0.9]])
    before = loss.q.detach().clone()
    # step 1: s0 a0 -> s1 (u = max Q(s1) = -0.5); step 2: s1 a1 -> s2 (u = -0.2); step 3: s2 a1 -> s3 (u = -0.8)
    loss.observe(0, 0, 0.0, 1, False)
    loss.observe(1, 1, -1.0, 2, False)
    assert torch.equal(loss.q.detach(), before)  # nothing updated before the window is full
    loss.observe(2, 1, 0.0, 3, False)
    expected = -0.3 + BETA * (-1.322856 - -0.3)
    assert loss.q[0, 0].item() == pytest.approx(expected, abs=1e-6)
    changed = (loss.q.detach() != before).nonzero().tolist()
    assert changed == [[0, 0]]


def test_lambda_zero_is_one_step_q_learning():
    r = torch.tensor([0.0, -1.0, 0.0, -1.0], dtype=torch.float64)
    u = torch.tensor([-0.5, -0.2, -0.8, -0.1], dtype=torch.float64)
    z = truncated_returns(r, u, GAMMA, 0.0, m=3)
    assert torch.allclose(z, r + GAMMA * u)


def test_flush_gives_progressively_shorter_returns():
    loss = TTDLoss(6, 1, beta=1.0, lmbda=LMBDA, gamma=GAMMA, m=30)  # β = 1: Q becomes z exactly
    loss.q.data.fill_(-0.5)
    r = [0.0, 0.0, -1.0, -1.0, -1.0]
    for t in range(5):
        loss.observe(t, 0, r[t], t + 1, terminated=(t == 4))  # a failure at the 5th step
    assert loss.window == 0
    # each entry's return runs to the end of the trajectory: length 5, 4, 3, 2, 1; u = 0 at the failure
    u = torch.tensor([-0.5, -0.5, -0.5, -0.5, 0.0], dtype=torch.float64)
    rr = torch.tensor(r, dtype=torch.float64)
    for t in range(5):
        assert loss.q[t, 0].item() == pytest.approx(ttd_return(rr[t:], u[t:], GAMMA, LMBDA).item(), abs=1e-6)
    assert loss.q[4, 0].item() == pytest.approx(-1.0, abs=1e-6)  # the failing step: r + γ·0


def trajectory(T=45, S=7, A=3, seed=0, fail=True):
    g = torch.Generator().manual_seed(seed)
    s = torch.randint(S, (T + 1,), generator=g)
    a = torch.randint(A, (T,), generator=g)
    r = -(torch.rand(T, generator=g) < 0.3).float()
    term = torch.zeros(T, dtype=torch.bool)
    term[-1] = fail
    return s, a, r, term


def test_online_and_batch_paths_agree_on_one_trajectory():
    s, a, r, term = trajectory()
    online = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(1))
    batch = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(1))
    us = [online.observe(int(s[t]), int(a[t]), float(r[t]), int(s[t + 1]), bool(term[t]), done=(t == len(a) - 1))
          for t in range(len(a))]
    td = TensorDict({"state": s[:-1], "action": a, "next_state_value": torch.tensor(us),
                     ("next", "reward"): r[:, None], ("next", "state"): s[1:], ("next", "terminated"): term[:, None]},
                    batch_size=[len(a)])
    batch.update(td[None])  # one trajectory, time last
    assert torch.allclose(online.q, batch.q, atol=1e-6)


def test_batch_without_recorded_u_agrees_when_the_trajectory_is_shorter_than_m():
    s, a, r, term = trajectory(T=8)
    online = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(2))
    batch = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(2))
    for t in range(len(a)):
        online.observe(int(s[t]), int(a[t]), float(r[t]), int(s[t + 1]), bool(term[t]))
    td = TensorDict({"state": s[:-1], "action": a, ("next", "reward"): r[:, None], ("next", "state"): s[1:],
                     ("next", "terminated"): term[:, None]}, batch_size=[len(a)])
    batch.update(td[None])
    assert torch.allclose(online.q, batch.q, atol=1e-6)


def test_sequential_update_handles_repeated_pairs_like_a_loop():
    q1 = torch.full((3, 2), -0.5)
    q2 = q1.clone()
    s = torch.tensor([0, 1, 0, 0, 2, 1])
    a = torch.tensor([1, 0, 1, 1, 0, 0])
    z = torch.tensor([-1.0, -0.2, -0.7, -0.1, -2.0, 0.0])
    sequential_update(q1, s, a, z, BETA)
    for i in range(len(s)):
        q2[s[i], a[i]] += BETA * (z[i] - q2[s[i], a[i]])
    assert torch.allclose(q1, q2, atol=1e-6)


def test_truncated_returns_match_torchrl_td_lambda_over_windows():
    from torchrl.objectives.value.functional import td_lambda_return_estimate

    g = torch.Generator().manual_seed(3)
    m, T = 5, 12
    r = -torch.rand(T, generator=g).double()
    u = -torch.rand(T, generator=g).double()
    ours = truncated_returns(r, u, GAMMA, LMBDA, m)
    for t in range(T - m + 1):
        done = torch.zeros(m, 1, dtype=torch.bool)
        done[-1] = True  # truncate the window: bootstrap from u at its end
        est = td_lambda_return_estimate(GAMMA, LMBDA, u[t:t + m, None], r[t:t + m, None], done,
                                        torch.zeros(m, 1, dtype=torch.bool), time_dim=-2)
        assert est[0, 0].item() == pytest.approx(ours[t].item(), abs=1e-9)


def steps_td(s, a, r, term, done=None):
    """Trajectory tensors as a TensorDict [T] in the env's layout (flags [T, 1])."""
    done = term if done is None else done
    return TensorDict({"state": s[:-1], "action": a, ("next", "reward"): r[:, None], ("next", "state"): s[1:],
                       ("next", "terminated"): term[:, None], ("next", "done"): done[:, None]}, batch_size=[len(a)])


def test_forward_on_single_steps_is_table_1_online_and_reports_its_updates():
    s, a, r, term = trajectory(T=30, seed=7)
    term[12] = True  # a failure inside: the window is flushed there
    via_forward = TTDLoss(7, 3, m=5, generator=torch.Generator().manual_seed(5))
    online = TTDLoss(7, 3, m=5, generator=torch.Generator().manual_seed(5))
    td = steps_td(s, a, r, term)
    counts = []
    for t in range(30):
        out = via_forward(td[t])
        online.observe(int(s[t]), int(a[t]), float(r[t]), int(s[t + 1]), bool(term[t]))
        counts.append(int(out["updates"]))
        assert via_forward.window == online.window
    assert torch.equal(via_forward.q, online.q)
    assert not via_forward.q.requires_grad or out["loss_ttd"].grad_fn is None  # a figure, not a graph
    assert counts[:4] == [0, 0, 0, 0] and counts[4] == 1  # the window fills, then one update a step
    assert counts[12] == 5  # the failure flushes the whole window
    assert sum(counts) == 30 - via_forward.window


def test_forward_loss_is_half_the_mean_squared_error_of_its_updates():
    # m = 1: each step is updated at once with z = r + γ u, u = max Q(s′) (0 at a failure)
    loss = TTDLoss(3, 2, beta=0.5, lmbda=LMBDA, gamma=GAMMA, m=1)
    loss.q.data = torch.tensor([[-1.0, -0.5], [-0.2, -0.4], [0.0, -1.0]])
    td = steps_td(torch.tensor([0, 1, 2]), torch.tensor([1, 0]), torch.tensor([-1.0, 0.0]),
                  torch.tensor([False, True]))[None]
    out = loss(td)
    d0 = -1.0 + GAMMA * -0.2 - (-0.5)  # Q(1, ·) max before any update: -0.2
    d1 = 0.0 - (-0.2)  # the failure: u = 0; Q(1, 0) was not changed by the first update
    assert int(out["updates"]) == 2
    assert float(out["loss_ttd"]) == pytest.approx(0.5 * (d0 ** 2 + d1 ** 2) / 2, abs=1e-6)
    assert loss.q[0, 1].item() == pytest.approx(-0.5 + 0.5 * d0, abs=1e-6)


def test_forward_on_trajectories_keeps_the_last_window_open_unless_it_is_done():
    s, a, r, term = trajectory(T=20, seed=8, fail=False)
    first = steps_td(*trajectory(T=15, seed=9, fail=True))
    batch = torch.stack([first[:15], steps_td(s, a, r, term)[:15]])  # [2, 15]; the second row has not ended
    batch.set("mask", torch.ones(2, 15, dtype=torch.bool))
    open_ = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(6))
    ref = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(6))
    open_(batch.clone())
    ref.update(batch.clone(), carry=True)
    assert open_.window == ref.window == 9 and torch.equal(open_.q, ref.q)
    closed = batch.clone()
    closed.get(("next", "done"))[1, -1] = True  # the robot is moved on after the last step
    shut = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(6))
    out = shut(closed)
    ref = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(6))
    ref.update(batch.clone(), carry=False)
    assert shut.window == 0 and torch.equal(shut.q, ref.q) and int(out["updates"]) == 30


def test_an_episode_end_inside_a_trajectory_flushes_the_window_there():
    s, a, r, term = trajectory(T=20, seed=10, fail=False)
    done = torch.zeros(20, dtype=torch.bool)
    done[7] = True  # truncated after step 7 (say max_episode_steps): the next step starts a new episode
    loss = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(7))
    ref = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(7))
    loss(steps_td(s, a, r, term, done)[None])
    for t in range(20):
        ref.observe(int(s[t]), int(a[t]), float(r[t]), int(s[t + 1]), False, done=bool(done[t]))
    assert loss.window == ref.window == 9 and torch.equal(loss.q, ref.q)


def test_ttd_learns_the_optimal_policy_of_a_five_state_chain():
    """States 0..4; action 1 moves right, action 0 left; every step costs r = -1 until state 4 is
    reached (r = 0, the episode ends). The optimal greedy policy goes right everywhere."""
    g = torch.Generator().manual_seed(0)
    loss = TTDLoss(5, 2, beta=0.35, lmbda=0.8, gamma=0.95, m=4, generator=torch.Generator().manual_seed(4))
    s = 0
    for _ in range(4000):
        a = int(torch.randint(2, (1,), generator=g))
        s2 = min(s + 1, 4) if a == 1 else max(s - 1, 0)
        goal = s2 == 4
        loss.observe(s, a, 0.0 if goal else -1.0, s2, terminated=goal)
        s = 0 if goal else s2
    greedy = loss.q.detach().argmax(-1)
    assert greedy[:4].tolist() == [1, 1, 1, 1]
    assert loss.q[3, 1].item() == pytest.approx(0.0, abs=0.05)  # one step from the goal: r = 0, u = 0


def test_batch_without_recorded_u_is_table_1_on_trajectories_longer_than_m():
    """u taken when each successor is met, after the updates before it: the batch path replays
    several trajectories in order exactly as the online path meets them one after another."""
    online = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(3))
    batch = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(3))
    trajs = [trajectory(T=45, seed=4), trajectory(T=45, seed=5, fail=False)]
    for s, a, r, term in trajs:
        for t in range(len(a)):
            online.observe(int(s[t]), int(a[t]), float(r[t]), int(s[t + 1]), bool(term[t]), done=bool(term[t]) or t == 44)
    td = torch.stack([TensorDict({"state": s[:-1], "action": a, ("next", "reward"): r[:, None],
                                  ("next", "state"): s[1:], ("next", "terminated"): term[:, None]}, batch_size=[45])
                      for s, a, r, term in trajs])
    assert batch.update(td) == 90
    assert torch.allclose(online.q, batch.q, atol=1e-6)
    assert batch.window == 0


def test_batch_update_can_leave_the_last_window_open():
    s, a, r, term = trajectory(T=45, seed=6, fail=False)
    online = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(4))
    batch = TTDLoss(7, 3, m=10, generator=torch.Generator().manual_seed(4))
    for t in range(len(a)):
        online.observe(int(s[t]), int(a[t]), float(r[t]), int(s[t + 1]), False)
    td = TensorDict({"state": s[:-1], "action": a, ("next", "reward"): r[:, None], ("next", "state"): s[1:],
                     ("next", "terminated"): term[:, None]}, batch_size=[45])
    batch.update(td[None], carry=True)
    assert batch.window == online.window == 9
    assert torch.allclose(online.q, batch.q, atol=1e-6)


def test_replay_moves_q_as_extra_passes_over_the_trajectory_and_keeps_the_online_window():
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(3)
    T, S, A = 12, 6, 3
    traj = TensorDict({"state": torch.randint(S, (1, T), generator=g), "action": torch.randint(A, (1, T), generator=g),
                       "next": {"reward": -(torch.rand(1, T, 1, generator=g) < 0.3).double(),
                                "state": torch.randint(S, (1, T), generator=g),
                                "terminated": torch.zeros(1, T, 1, dtype=torch.bool)}}, batch_size=[1, T])
    loss = TTDLoss(S, A, m=5, generator=torch.Generator().manual_seed(0))
    ref = TTDLoss(S, A, m=5, generator=torch.Generator().manual_seed(0))
    for l in (loss, ref):
        l.observe(1, 2, 0.0, 4, False)  # an open online window of two steps
        l.observe(4, 0, -1.0, 5, False)
    window = (list(loss._s), list(loss._a), list(loss._r), list(loss._u))
    assert loss.replay(traj, 3) == 3 * T
    other = TTDLoss(S, A, m=5)  # three plain passes with a window of their own, on ref's Q
    other.q = ref.q
    for _ in range(3):
        other.update(traj)
    assert torch.equal(loss.q, ref.q)
    assert (loss._s, loss._a, loss._r, loss._u) == window


def test_batch_update_with_recorded_u_honours_carry():
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(5)
    T, S, A, m = 9, 5, 3, 4
    td = TensorDict({"state": torch.randint(S, (2, T), generator=g), "action": torch.randint(A, (2, T), generator=g),
                     "next_state_value": -torch.rand(2, T, generator=g).double(),
                     "next": {"reward": -(torch.rand(2, T, 1, generator=g) < 0.3).double(),
                              "state": torch.randint(S, (2, T), generator=g),
                              "terminated": torch.zeros(2, T, 1, dtype=torch.bool)}}, batch_size=[2, T])
    closed = TTDLoss(S, A, m=m, generator=torch.Generator().manual_seed(0))
    carried = TTDLoss(S, A, m=m, generator=torch.Generator().manual_seed(0))
    closed.update(td)
    carried.update(td, carry=True)
    assert closed.window == 0 and carried.window == m - 1  # the last trajectory's window stays open
    assert not torch.equal(closed.q, carried.q)
    carried.flush()  # ... and flushing it later gives the same Q as closing it at once
    assert torch.allclose(closed.q, carried.q, atol=1e-6)


def test_end_value_zero_ends_a_failure_free_episode_with_u_0_as_cichosz():
    boot = TTDLoss(4, 2, m=3, generator=torch.Generator().manual_seed(0))
    zero = TTDLoss(4, 2, m=3, end_value="zero", generator=torch.Generator().manual_seed(0))
    for loss in (boot, zero):
        loss.observe(0, 1, 0.0, 1, False)
    u_boot = boot.observe(1, 0, 0.0, 2, False, done=True)  # episode truncated, not failed
    u_zero = zero.observe(1, 0, 0.0, 2, False, done=True)
    assert u_boot == pytest.approx(float(boot.q.detach()[2].max())) and u_zero == 0.0
    assert not torch.equal(boot.q, zero.q)


def test_the_online_window_is_part_of_the_state_dict():
    """A loss's state_dict holds Q and the open window, so a copy loaded from it continues the stream
    exactly (what a learner's checkpoint relies on); a window that cannot be this loss's is refused."""
    g = torch.Generator().manual_seed(4)
    S, A, m = 6, 3, 5
    steps = [(int(torch.randint(S, (), generator=g)), int(torch.randint(A, (), generator=g)),
              -float(torch.rand((), generator=g) < 0.3), int(torch.randint(S, (), generator=g))) for _ in range(40)]
    ref = TTDLoss(S, A, m=m, generator=torch.Generator().manual_seed(0))
    for s, a, r, s2 in steps[:23]:
        ref.observe(s, a, r, s2, False)
    state = ref.state_dict()
    assert set(state) == {"q", "_extra_state"} and ref.window == m - 1  # the m - 1 newest steps wait
    assert state["_extra_state"]["s"].tolist() == [x[0] for x in steps[19:23]]
    assert state["_extra_state"]["r"].dtype == torch.float64
    copy = TTDLoss(S, A, m=m)
    copy.load_state_dict(state)
    assert copy.window == m - 1
    for s, a, r, s2 in steps[23:]:
        ref.observe(s, a, r, s2, False)
        copy.observe(s, a, r, s2, False)
    assert torch.equal(copy.q, ref.q) and copy.window == ref.window
    bad = {**state["_extra_state"], "s": torch.tensor([0, 1, S, 2])}
    with pytest.raises(ValueError, match=r"window\.s\[2\] must be a whole number in \[0, 6\)"):
        TTDLoss(S, A, m=m).load_state_dict({"q": state["q"], "_extra_state": bad})
    long = {k: torch.zeros(m, dtype=v.dtype) for k, v in state["_extra_state"].items()}
    with pytest.raises(ValueError, match="at most 4"):
        TTDLoss(S, A, m=m).load_state_dict({"q": state["q"], "_extra_state": long})


def one_robot_td(s, s_next, r, term, done, u=None):
    """A trajectory [T] with every flag given (flags [T, 1]); ``u`` as ``next_state_value`` if given."""
    T = len(r)
    td = TensorDict({"state": torch.tensor(s), "action": torch.zeros(T, dtype=torch.long),
                     ("next", "reward"): torch.tensor(r, dtype=torch.float64)[:, None],
                     ("next", "state"): torch.tensor(s_next), ("next", "terminated"): torch.tensor(term)[:, None],
                     ("next", "done"): torch.tensor(done)[:, None]}, batch_size=[T])
    if u is not None:
        td.set("next_state_value", torch.tensor(u, dtype=torch.float64))
    return td


@pytest.mark.parametrize("recorded", [False, True])
def test_a_failure_inside_a_trajectory_cuts_the_window_there(recorded):
    """Two one-step failures in one trajectory (β = 1, λ = 1, m = 2): each window ends at its own
    failure, z = r + γ·0 = −1 for both; run on into the next episode, the first would be
    −1 + γ·(−1) = −1.95 (found against Cichosz's Java)."""
    loss = TTDLoss(2, 1, beta=1, lmbda=1, gamma=0.95, m=2, end_value="zero")
    loss.q.data.zero_()
    loss(one_robot_td([0, 1], [1, 0], [-1.0, -1.0], [True, True], [True, True], [0.0, 0.0] if recorded else None))
    assert loss.q.detach()[:, 0].tolist() == pytest.approx([-1.0, -1.0], abs=1e-6)
    assert loss.window == 0


def test_an_episode_end_inside_a_trajectory_with_recorded_u_cuts_the_window_there():
    """Truncated (done, not failed) after step 0, then two steps and the trajectory's end; β = 1, m = 3,
    Q = 0, u recorded as (2, 1, 3). end_value zero: u = 0 at both episode ends, so
    z0 = −1 + γ·0 = −1, z2 = 0 + γ·0 = 0, z1 = −1 + γ(λ·z2 + (1 − λ)·1) = −1 + 0.95·0.2 = −0.81.
    end_value bootstrap keeps u: z0 = −1 + 0.95·2 = 0.9, z2 = 0.95·3 = 2.85,
    z1 = −1 + 0.95·(0.8·2.85 + 0.2·1) = 1.356."""
    td = one_robot_td([0, 1, 2], [1, 2, 0], [-1.0, -1.0, 0.0], [False, False, False], [True, False, False],
                      [2.0, 1.0, 3.0])
    for end_value, q in (("zero", [-1.0, -0.81, 0.0]), ("bootstrap", [0.9, 1.356, 2.85])):
        loss = TTDLoss(3, 1, beta=1, lmbda=0.8, gamma=0.95, m=3, end_value=end_value)
        loss.q.data.zero_()
        loss.update(td[None])
        assert loss.q.detach()[:, 0].tolist() == pytest.approx(q, abs=1e-6), end_value


@pytest.mark.parametrize("end_value, q", [("zero", -1.0), ("bootstrap", -1.0 + 0.95 * 5)])
def test_carry_with_recorded_u_ends_a_truncated_episode_as_forward_does(end_value, q):
    """One truncated step (done, not failed), r = −1, recorded u = 5, β = 1: with end_value zero
    z = r + γ·0 = −1 whichever path takes it (the carried window used to keep u: −1 + 4.75);
    with bootstrap z = −1 + 0.95·5 = 3.75."""
    td = one_robot_td([0], [0], [-1.0], [False], [True], [5.0])[None]
    for carry in (False, True):
        loss = TTDLoss(1, 1, beta=1, lmbda=0.8, gamma=0.95, m=3, end_value=end_value)
        loss.q.data.zero_()
        loss.update(td.clone(), carry=carry)
        assert loss.q.item() == pytest.approx(q, abs=1e-6) and loss.window == 0, carry
    loss = TTDLoss(1, 1, beta=1, lmbda=0.8, gamma=0.95, m=3, end_value=end_value)
    loss.q.data.zero_()
    loss(td.clone())
    assert loss.q.item() == pytest.approx(q, abs=1e-6)


def test_a_failure_not_marked_done_ends_the_episode_on_every_path():
    """Step 0 fails (terminated) with done left False; then two steps, the last a failure. β = 1,
    λ = 0.8, m = 3, Q = 0. The failure ends the episode: z0 = −1 + γ·0 = −1; step 2: z2 = −1;
    step 1 (u = max Q(s2) = 0 when met): z1 = 0 + γ(λ·z2 + (1 − λ)·0) = −0.76. Carried on past
    the failure, step 0 would get −1 + γλ·(−0.76) = −1.5776."""
    td = one_robot_td([0, 1, 2], [1, 2, 0], [-1.0, 0.0, -1.0], [True, False, True], [False, False, True])
    expected = [-1.0, -0.76, -1.0]
    paths = {"single steps": lambda loss: [loss(td[t]) for t in range(3)],
             "batch": lambda loss: loss(td[None]),
             "batch, recorded u": lambda loss: loss(td.clone().set("next_state_value",
                                                                    torch.zeros(3, dtype=torch.float64))[None]),
             "observe": lambda loss: [loss.observe(t, 0, [-1.0, 0.0, -1.0][t], (t + 1) % 3, t != 1, done=t == 2)
                                      for t in range(3)]}
    for name, run in paths.items():
        loss = TTDLoss(3, 1, beta=1, lmbda=0.8, gamma=0.95, m=3)
        loss.q.data.zero_()
        run(loss)
        assert loss.q.detach()[:, 0].tolist() == pytest.approx(expected, abs=1e-6), name
        assert loss.window == 0, name


# ------------------------------------------------------------------ soft states (issue 22 item 3, ours)

def test_soft_states_move_the_neighbours_towards_the_same_return_by_their_weight():
    q0 = torch.tensor([[-0.2, -0.4], [-0.6, -0.8], [-0.1, -0.3]])
    h = torch.tensor([[1.0, 0.5, 0.0], [0.5, 1.0, 0.5], [0.0, 0.5, 1.0]])
    loss = TTDLoss(3, 2, beta=0.5, lmbda=0.8, gamma=0.95, m=1, neighbours=h)
    loss.q.data.copy_(q0)
    loss.observe(0, 0, -1.0, 1, terminated=True)  # a failure: z = r = -1
    expected = q0.clone()
    expected[0, 0] = -0.2 + 0.5 * (-1.0 + 0.2)  # the winner, as with hard states
    expected[1, 0] = -0.6 + 0.5 * 0.5 * (-1.0 + 0.6)  # its neighbour, at half the rate, towards the same z
    assert torch.allclose(loss.q.data, expected)  # state 2 (h = 0) and action 1 untouched


def test_soft_states_with_no_neighbour_are_bit_for_bit_hard_states():
    s, a, r, term = trajectory(T=120, S=7, A=3, seed=4)
    hard = TTDLoss(7, 3, m=5, generator=torch.Generator().manual_seed(1))
    soft = TTDLoss(7, 3, m=5, generator=torch.Generator().manual_seed(1), neighbours=torch.eye(7))
    for loss in (hard, soft):
        for t in range(len(s) - 1):
            loss.observe(int(s[t]), int(a[t]), float(r[t]), int(s[t + 1]), bool(term[t]))
    assert torch.equal(hard.q, soft.q)


def test_soft_states_refuse_a_batch_with_recorded_u_and_bad_weights():
    loss = TTDLoss(2, 1, m=2, neighbours=torch.tensor([[1.0, 0.3], [0.3, 1.0]]))
    td = TensorDict({"state": torch.tensor([[0, 1]]), "action": torch.tensor([[0, 0]]),
                     "next_state_value": torch.zeros(1, 2),
                     "next": {"reward": torch.zeros(1, 2, 1), "state": torch.tensor([[1, 0]]),
                              "terminated": torch.zeros(1, 2, 1, dtype=torch.bool),
                              "done": torch.zeros(1, 2, 1, dtype=torch.bool)}}, batch_size=[1, 2])
    with pytest.raises(ValueError, match="online path"):
        loss.update(td)
    with pytest.raises(ValueError, match="weights in"):
        TTDLoss(2, 1, neighbours=torch.tensor([[1.0, 2.0], [0.0, 1.0]]))


# ------------------------------------------------------------------ a window carried between calls (issue 32 item 11)

def java_chunks(recorded):
    """Cichosz's Java example in two calls of one step each (β = 1, λ = 1, γ = 0.95, m = 2, Q = 0,
    end_value zero): s 0 → 1, r = −1, not done (the window stays open); then s 1 → 0, r = −1, a failure.
    Java: z1 = −1 + γ·0 = −1, z0 = −1 + γ·z1 = −1.95."""
    u = [0.0] if recorded else None
    return (one_robot_td([0], [1], [-1.0], [False], [False], u), one_robot_td([1], [0], [-1.0], [True], [True], u))


CARRY_PATHS = {
    "single steps": lambda loss, td: loss(td[0]),
    "batch": lambda loss, td: loss(td[None]),
    "batch, recorded u": lambda loss, td: loss(td.clone().set("next_state_value", torch.zeros(len(td), dtype=torch.float64))[None]),
}


@pytest.mark.parametrize("second", list(CARRY_PATHS))
@pytest.mark.parametrize("first", list(CARRY_PATHS))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_a_window_carried_from_an_earlier_call_is_flushed_with_the_next_chunk(first, second, dtype):
    """Whichever path each call takes, the step left open by the first call is updated with the
    second's failure: Q = [−1.95, −1] as in Cichosz's Java, and nothing waits afterwards."""
    one, two = java_chunks(recorded=False)
    loss = TTDLoss(2, 1, beta=1, lmbda=1, gamma=0.95, m=2, end_value="zero")
    loss.q.data = torch.zeros(2, 1, dtype=dtype)
    CARRY_PATHS[first](loss, one)
    assert loss.window == 1 and loss.q.detach()[:, 0].tolist() == [0.0, 0.0]
    CARRY_PATHS[second](loss, two)
    assert loss.q.dtype == dtype
    assert loss.q.detach()[:, 0].tolist() == pytest.approx([-1.95, -1.0], abs=1e-6)
    assert loss.window == 0


def test_the_java_example_in_float64_is_exact_with_recorded_u():
    loss = TTDLoss(2, 1, beta=1, lmbda=1, gamma=0.95, m=2, end_value="zero")
    loss.q.data = torch.zeros(2, 1, dtype=torch.float64)
    for td in java_chunks(recorded=True):
        loss(td[None])
    assert loss.q.dtype == torch.float64
    assert loss.q.detach()[:, 0].tolist() == [-1.0 + 0.95 * -1.0, -1.0]
    assert loss.window == 0


def stream_td(T, seed, S=7, A=3, u=True):
    """A random stream [T] of one robot with failures and truncations inside, u recorded if asked."""
    g = torch.Generator().manual_seed(seed)
    s = torch.randint(S, (T + 1,), generator=g)
    term = torch.rand(T, generator=g) < 0.08
    done = term | (torch.rand(T, generator=g) < 0.05)
    td = one_robot_td(s[:-1].tolist(), s[1:].tolist(), (-(torch.rand(T, generator=g) < 0.3).double()).tolist(),
                      term.tolist(), done.tolist(), (-torch.rand(T, generator=g).double()).tolist() if u else None)
    td.set("action", torch.randint(A, (T,), generator=g))
    return td


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("cut", [3, 11, 17, 29])
def test_a_stream_cut_into_chunks_moves_q_as_the_whole_stream_on_every_path(cut, closed):
    """A stream of 40 steps (m = 5) given in two calls, cut at any step (inside an episode or not):
    Q and the window end as when it is given whole, with u recorded (the returns depend only on r
    and u) and without (each u taken from Q as it stands, as the single-step path does); the
    stream's last step ends its episode (``closed``) or leaves it open."""
    td = stream_td(40, seed=cut)
    td.get(("next", "done"))[-1] = closed
    whole = TTDLoss(7, 3, m=5, generator=torch.Generator().manual_seed(0))
    whole(td[None])
    split = TTDLoss(7, 3, m=5, generator=torch.Generator().manual_seed(0))
    split(td[:cut][None])
    split(td[cut:][None])
    assert torch.allclose(whole.q, split.q, atol=1e-6) and whole.window == split.window
    bare = td.exclude("next_state_value")
    steps = TTDLoss(7, 3, m=5, generator=torch.Generator().manual_seed(0))
    for t in range(40):
        steps(bare[t])
    for mixed in (False, True):  # both chunks as batches; the first one step at a time, the second a batch
        loss = TTDLoss(7, 3, m=5, generator=torch.Generator().manual_seed(0))
        if mixed:
            for t in range(cut):
                loss(bare[t])
        else:
            loss(bare[:cut][None])
        loss(bare[cut:][None])
        assert torch.equal(loss.q, steps.q) and loss.window == steps.window, mixed
