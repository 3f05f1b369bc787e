"""Truncated temporal differences, TTD(λ, m) (Cichosz; paper Table 1), as a TorchRL ``LossModule``.

The maths are pure functions on tensors: :func:`ttd_weights`, :func:`ttd_return` (one window, the
recursion of Table 1), :func:`truncated_returns` (every step of a trajectory, windows shortened at
its end: the flush) and :func:`sequential_update` (Q(s, a) += β (z − Q(s, a)) applied in order, so
that a pair met twice is updated twice, as one robot would). :class:`TTDLoss` holds the Q-table and
takes its data the TorchRL way, ``loss(tensordict)``: one step (batch size ()) or a batch of
trajectories with time last; :meth:`TTDLoss.observe` and :meth:`TTDLoss.update` are the two paths
``forward`` takes.

Windows are ordered oldest first here; Table 1 indexes them newest first (k = 0 is the newest).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

__all__ = ["TTDLoss", "ttd_weights", "ttd_return", "truncated_returns", "sequential_update"]


def ttd_weights(gamma: float, lmbda: float, n: int, dtype=torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    """Weights (w_r [n], w_u [n]) with z = w_r · r + w_u · u for a window of n entries, oldest first.

    Unrolling z_newest = r + γu, z = r + γ(λ z_next + (1 − λ) u):
    w_r[i] = (γλ)^i, w_u[i] = γ(1 − λ)(γλ)^i for i < n − 1 and w_u[n − 1] = γ (γλ)^(n − 1).
    """
    gl = (gamma * lmbda) ** torch.arange(n, dtype=dtype)
    w_u = gamma * (1 - lmbda) * gl
    w_u[-1] = gamma * gl[-1]
    return gl, w_u


def ttd_return(r: torch.Tensor, u: torch.Tensor, gamma: float, lmbda: float) -> torch.Tensor:
    """The TTD return z [...] of windows r, u [..., n] (oldest first), by Table 1's recursion."""
    z = r[..., -1] + gamma * u[..., -1]
    for k in range(r.shape[-1] - 2, -1, -1):
        z = r[..., k] + gamma * (lmbda * z + (1 - lmbda) * u[..., k])
    return z


def truncated_returns(r: torch.Tensor, u: torch.Tensor, gamma: float, lmbda: float, m: int) -> torch.Tensor:
    """z [..., T]: for each step t the TTD return over steps t .. min(t + m, T) − 1.

    r, u [..., T] (time last). Near the end the windows are shorter, as when the window is flushed
    at the end of a trajectory; put u = 0 at a failing last step.
    """
    T = r.shape[-1]
    out = torch.empty(r.shape, dtype=torch.float64)
    rf, uf = r.double(), u.double()
    full = max(T - m + 1, 0)
    if full:
        w_r, w_u = ttd_weights(gamma, lmbda, m)
        out[..., :full] = rf.unfold(-1, m, 1) @ w_r + uf.unfold(-1, m, 1) @ w_u
    for t in range(full, T):  # the flush: at most m - 1 shortened windows
        w_r, w_u = ttd_weights(gamma, lmbda, T - t)
        out[..., t] = rf[..., t:] @ w_r + uf[..., t:] @ w_u
    return out.to(r.dtype if r.is_floating_point() else torch.float32)


@torch.no_grad()
def sequential_update(q: torch.Tensor, state: torch.Tensor, action: torch.Tensor, z: torch.Tensor,
                      beta: float) -> torch.Tensor:
    """Apply Q(s_i, a_i) += β (z_i − Q(s_i, a_i)) for i = 0, 1, ... in order, in place; returns q.

    Exact for repeated pairs without a Python loop: a pair updated k times with targets z_1..z_k ends
    at (1 − β)^k Q + Σ_j β (1 − β)^(k − j) z_j.
    """
    S, A = q.shape
    pair = state.reshape(-1).long() * A + action.reshape(-1).long()
    z = z.reshape(-1).double()
    if pair.numel() == 0:
        return q
    order = torch.sort(pair, stable=True).indices
    sp, sz = pair[order], z[order]
    first = torch.ones_like(sp, dtype=torch.bool)
    first[1:] = sp[1:] != sp[:-1]
    group = torch.cumsum(first.long(), 0) - 1
    starts = torch.nonzero(first).flatten()
    counts = torch.bincount(group)
    rank = torch.arange(len(sp)) - starts[group]  # 0 .. k - 1 within the pair's updates
    keep = 1.0 - beta
    weight = beta * keep ** (counts[group] - 1 - rank).double()
    flat = q.view(-1)
    pairs = sp[starts]
    acc = torch.zeros(len(pairs), dtype=torch.float64).index_add_(0, group, weight * sz)
    flat[pairs] = (keep ** counts.double() * flat[pairs].double() + acc).to(q.dtype)
    return q


def _spread(neighbours: torch.Tensor, n_states: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per state s: (the other states v with h(s, v) > 0 [k] int64, their weights h [k] float64) of
    ``neighbours`` [S, S]."""
    h = torch.as_tensor(neighbours, dtype=torch.float64)
    if h.shape != (n_states, n_states) or not bool(torch.isfinite(h).all()) or bool(((h < 0) | (h > 1)).any()):
        raise ValueError(f"TTD neighbours: expected [{n_states}, {n_states}] weights in [0, 1], found "
                         f"{list(h.shape)}")
    h = h.clone()
    h.fill_diagonal_(0.0)
    out = []
    for row in h.numpy():
        near = np.flatnonzero(row > 0)
        out.append((near, row[near].copy()))
    return out


class TTDLoss(LossModule):
    """TTD(λ, m) over a tabular Q [S, |A*|]: the paper's Table 1 as a TorchRL loss module.

    Q (``loss.q``, a parameter) is initialised uniformly in [q_low, q_high). Two ways in, both Table 1:

    * online, one step at a time: :meth:`observe` keeps the last m (s, a, r, u) with u taken when
      the successor was observed, updates the oldest entry once the window holds m, and flushes the
      window (shortened returns, u = 0 at a failing step) when an episode ends;
    * a batch of trajectories [P, T] (time last; step validity in ``mask``): :meth:`update`
      processes trajectory 0, 1, ... in order through the online path (u from Q as it is when each
      successor is met), or, with u recorded in ``next_state_value``, each trajectory's returns at
      once by :func:`truncated_returns` and the updates by :func:`sequential_update`.

    ``forward`` (``loss(tensordict)``) is the path the learners take: it applies Table 1 in place
    (a step through :meth:`observe`, trajectories through :meth:`update`) and returns the figures of
    the updates it made, ``loss_ttd`` = ½ mean δ² (δ = z − Q(s, a) as Q stood at each update) and
    ``updates``. Q is not stepped by an optimiser: Table 1 is a sequential rule (each u is taken from Q
    as it stands when the successor is met, after the updates before it), which no gradient step on
    a batch reproduces, so ``loss_ttd`` is a figure to log, not a tensor to back-propagate.

    With ``neighbours`` (soft states), each update of Q(s, a) towards its return z also moves Q(v, a)
    of every neighbour v of s towards the same z, by β h(s, v) (z − Q(v, a)): a solution found in one
    state reaches the states noise sends the robot through at the same place. Q is read at the winner
    alone, as without them; without ``neighbours`` the updates are bit for bit those of hard states.
    Soft states take the online path only (a batch with ``next_state_value`` is refused).

    State: ``state_dict()`` holds ``q`` and the online window (``_extra_state``: s, a [n] int64,
    r, u [n] float64, oldest first, n < m; see :meth:`get_extra_state`), so a checkpoint of the
    loss is its ``state_dict`` and ``load_state_dict`` continues the stream exactly. The tensordict
    keys it reads are in ``loss.tensor_keys`` (rename them with ``set_keys``).

    Args:
        n_states (int): S, the RL states (those of the state mapper).
        n_actions (int): |A*|, the actions (A, then one per advice block).

    Keyword Args:
        beta (float, optional): the learning rate β, in (0, 1]. Defaults to ``0.35``.
        lmbda (float, optional): λ, in [0, 1]. Defaults to ``0.8``.
        gamma (float, optional): the discount γ, in (0, 1]. Defaults to ``0.95``.
        m (int, optional): the window, the steps each return looks ahead (≥ 1). Defaults to ``30``.
        q_low (float, optional): the low end of Q's initial range. Defaults to ``-1.0``.
        q_high (float, optional): the high end of Q's initial range. Defaults to ``0.0``.
        end_value (str, optional): u at the last step of an episode that ends without a failure (a
            truncated episode, a chromosome that reached ``solve_steps``, the robot moved elsewhere):
            ``"bootstrap"`` keeps u = max_a Q(s′, a), as if the episode went on; ``"zero"`` puts
            u = 0 there. Defaults to ``"bootstrap"``.
        generator (torch.Generator, optional): draws Q's initial values. Defaults to torch's global
            generator.
        neighbours (torch.Tensor, optional): [S, S] weights h(s, v) in [0, 1] of the soft states (e.g.
            the state map's Kohonen neighbourhood, :func:`~torch_garl.perception.som.state_neighbourhood`).
            Defaults to ``None``: hard states.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torch_garl.rules.ttd import TTDLoss
        >>> loss = TTDLoss(3, 2, beta=1.0, lmbda=1.0, gamma=0.95, m=2, q_low=0.0, q_high=0.0)
        >>> def step(s, a, r, s_next, failed):
        ...     flag = torch.tensor([failed])
        ...     return TensorDict({"state": torch.tensor(s), "action": torch.tensor(a),
        ...                        "next": {"state": torch.tensor(s_next), "reward": torch.tensor([r]),
        ...                                 "terminated": flag, "done": flag}}, [])
        >>> loss(step(0, 1, 0.0, 1, False))["updates"].item(), loss.window  # waits in the window
        (0, 1)
        >>> out = loss(step(1, 0, -1.0, 2, True))  # a failure: the window is flushed, u = 0 after it
        >>> out["updates"].item(), loss.window
        (2, 0)
        >>> loss.q.data  # Q(1, 0) = -1; Q(0, 1) = 0 + 0.95 * (-1)
        tensor([[ 0.0000, -0.9500],
                [-1.0000,  0.0000],
                [ 0.0000,  0.0000]])
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys; rename with ``set_keys``.

        Attributes:
            state: the RL state of each step. Defaults to ``"state"``.
            action: the action taken. Defaults to ``"action"``.
            reward: the reinforcement. Defaults to ``("next", "reward")``.
            next_state: the successor state. Defaults to ``("next", "state")``.
            terminated: the step failed (u = 0; the episode ends). Defaults to ``("next", "terminated")``.
            done: the episode ended after the step (the window is flushed). Defaults to ``("next", "done")``.
            next_state_value: u recorded at collection (optional). Defaults to ``"next_state_value"``.
            mask: valid steps of a padded batch (optional). Defaults to ``"mask"``.
        """

        state: NestedKey = "state"
        action: NestedKey = "action"
        reward: NestedKey = ("next", "reward")
        next_state: NestedKey = ("next", "state")
        terminated: NestedKey = ("next", "terminated")
        done: NestedKey = ("next", "done")
        next_state_value: NestedKey = "next_state_value"
        mask: NestedKey = "mask"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_ttd", "updates"]

    def __init__(self, n_states: int, n_actions: int, *, beta: float = 0.35, lmbda: float = 0.8,
                 gamma: float = 0.95, m: int = 30, q_low: float = -1.0, q_high: float = 0.0,
                 end_value: str = "bootstrap", generator: torch.Generator | None = None,
                 neighbours: torch.Tensor | None = None):
        super().__init__()
        if end_value not in ("bootstrap", "zero"):
            raise ValueError(f"TTD end_value: expected 'bootstrap' or 'zero', found {end_value!r}")
        self.end_value = end_value
        if not (0 < beta <= 1 and 0 <= lmbda <= 1 and 0 < gamma <= 1 and m >= 1):
            raise ValueError(f"TTD needs 0 < beta <= 1, 0 <= lmbda <= 1, 0 < gamma <= 1, m >= 1; "
                             f"found beta={beta}, lmbda={lmbda}, gamma={gamma}, m={m}")
        self.beta, self.lmbda, self.gamma, self.m = float(beta), float(lmbda), float(gamma), int(m)
        q = q_low + (q_high - q_low) * torch.rand(n_states, n_actions, generator=generator)
        self.q = nn.Parameter(q)
        self._q_view: tuple[int, np.ndarray | None] = (0, None)  # (Q's data pointer, the view of it)
        w = [ttd_weights(self.gamma, self.lmbda, n) for n in range(1, self.m + 1)]
        self._w_r = [x[0].numpy() for x in w]
        self._w_u = [x[1].numpy() for x in w]
        self._spread = None if neighbours is None else _spread(neighbours, n_states)
        self.clear()

    @property
    def _q_np(self) -> np.ndarray:
        """Q as a NumPy array sharing its memory: the online path works on it (the view is made again
        only when Q's storage changes, e.g. ``loss.q.data = ...``)."""
        (ptr, view), q = self._q_view, self.q
        if view is None or ptr != q.data_ptr() or view.shape != q.shape:
            view = q.data.numpy()
            self.__dict__["_q_view"] = (q.data_ptr(), view)  # a plain attribute, past nn.Module's slow __setattr__
        return view

    @property
    def in_keys(self):
        k = self.tensor_keys
        return [k.state, k.action, k.reward, k.next_state, k.terminated, k.done]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    # ------------------------------------------------------------------ online

    def clear(self) -> None:
        """Drop the window (without updating)."""
        self._s: list[int] = []
        self._a: list[int] = []
        self._r: list[float] = []
        self._u: list[float] = []
        self._stats = [0.0, 0]  # δ² summed, and the number of updates, since forward began (a list: no Module setattr per step)

    @property
    def window(self) -> int:
        """Entries waiting in the online window."""
        return len(self._s)

    # ------------------------------------------------------------------ state

    def get_extra_state(self) -> dict[str, torch.Tensor]:
        """The online window, oldest first, for ``state_dict()`` (beside ``q``): s, a [n] int64 and
        r, u [n] float64, n < m. ``load_state_dict`` puts it back (:meth:`set_extra_state`), so a
        loss's ``state_dict`` is all a checkpoint needs to continue its stream exactly."""
        return {"s": torch.tensor(self._s, dtype=torch.int64), "a": torch.tensor(self._a, dtype=torch.int64),
                "r": torch.tensor(self._r, dtype=torch.float64), "u": torch.tensor(self._u, dtype=torch.float64)}

    def set_extra_state(self, state) -> None:
        fault = self.window_fault(state)
        if fault is not None:
            raise ValueError(f"TTD window: {'.'.join(filter(None, ('window', fault[0])))} {fault[1]}")
        self._s, self._a = state["s"].tolist(), state["a"].tolist()
        self._r, self._u = state["r"].tolist(), state["u"].tolist()

    def window_fault(self, state) -> tuple[str, str] | None:
        """Why ``state`` cannot be this loss's online window (:meth:`get_extra_state`'s layout):
        (the key at fault, e.g. ``"s[3]"`` or ``""`` for the whole, what is wrong), or None if it fits:
        s, a, r, u 1-D tensors of one length below m; s in [0, S), a in [0, |A*|); r, u finite."""
        if not isinstance(state, dict):
            return "", f"must be a mapping of tensors s, a, r, u, found a {type(state).__name__}"
        dtypes = {"s": torch.int64, "a": torch.int64, "r": torch.float64, "u": torch.float64}
        for k, dtype in dtypes.items():
            x = state.get(k)
            if x is None:
                return k, "is missing"
            if not isinstance(x, torch.Tensor) or x.layout != torch.strided or x.device.type != "cpu" \
                    or x.dtype != dtype or x.dim() != 1:
                found = (f"a {str(x.dtype).removeprefix('torch.')} tensor of shape {list(x.shape)}"
                         if isinstance(x, torch.Tensor) else f"a {type(x).__name__}")
                return k, f"must be a 1-D {str(dtype).removeprefix('torch.')} tensor on the CPU, found {found}"
        lengths = {k: len(state[k]) for k in dtypes}
        if len(set(lengths.values())) != 1:
            return "", (f"holds s, a, r, u of different lengths ({', '.join(f'{k}: {n}' for k, n in lengths.items())}); "
                        f"they hold one entry per step")
        if lengths["s"] >= self.m:
            return "", f"holds {lengths['s']} steps; a TTD window of m = {self.m} holds at most {self.m - 1}"
        for k, n in (("s", self.q.shape[0]), ("a", self.q.shape[1])):
            bad = torch.nonzero((state[k] < 0) | (state[k] >= n)).flatten()
            if len(bad):
                i = int(bad[0])
                return f"{k}[{i}]", f"must be a whole number in [0, {n}), found {int(state[k][i])}"
        for k in ("r", "u"):
            bad = torch.nonzero(~torch.isfinite(state[k])).flatten()
            if len(bad):
                i = int(bad[0])
                return f"{k}[{i}]", f"must be a finite number, found {float(state[k][i])}"
        return None

    def _update_oldest(self) -> None:
        n = len(self._s)
        z = float(np.dot(self._w_r[n - 1], self._r) + np.dot(self._w_u[n - 1], self._u))
        s, a = self._s.pop(0), self._a.pop(0)
        self._r.pop(0)
        self._u.pop(0)
        q = self._q_np
        delta = z - q[s, a]
        q[s, a] += self.beta * delta
        if self._spread is not None:  # soft states: the neighbours of s move towards the same return
            near, h = self._spread[s]
            q[near, a] += self.beta * h * (z - q[near, a])
        stats = self._stats
        stats[0] += delta * delta
        stats[1] += 1

    def observe(self, state: int, action: int, reward: float, next_state: int, terminated: bool,
                done: bool | None = None) -> float:
        """One step of Table 1; returns the u it stored. At ``done`` the window is flushed with
        progressively shorter returns and cleared; a failure (``terminated``) always ends the episode,
        whatever ``done`` says (as in a batch, where done is taken as ``done | terminated``)."""
        done = terminated or bool(done)
        zero = terminated or (done and self.end_value == "zero")
        u = 0.0 if zero else float(self._q_np[next_state].max())
        self._push(state, action, reward, u)
        if done:
            self.flush()
        return u

    def _push(self, state: int, action: int, reward: float, u: float) -> None:
        """Append one (s, a, r, u) to the window; update its oldest entry once it holds m."""
        self._s.append(int(state))
        self._a.append(int(action))
        self._r.append(float(reward))
        self._u.append(float(u))
        if len(self._s) == self.m:
            self._update_oldest()

    def flush(self) -> None:
        """Update every waiting entry, oldest first, each with the return over what follows it."""
        while self._s:
            self._update_oldest()

    def observe_td(self, td: TensorDictBase) -> float:
        """:meth:`observe` on a single-step tensordict (batch size ())."""
        k = self.tensor_keys
        nxt_done = td.get(k.done, None)
        return self.observe(int(td.get(k.state)), int(td.get(k.action)), float(td.get(k.reward)),
                            int(td.get(k.next_state)), bool(td.get(k.terminated)),
                            nxt_done is not None and bool(nxt_done))

    # ------------------------------------------------------------------ batch

    def _batch_inputs(self, td: TensorDictBase):
        k = self.tensor_keys
        s = td.get(k.state)
        lead = s.shape
        a = td.get(k.action).reshape(lead)
        r = td.get(k.reward).reshape(lead).double()
        term = td.get(k.terminated).reshape(lead)
        done = td.get(k.done, None)
        done = term if done is None else done.reshape(lead) | term
        mask = td.get(k.mask, None)
        mask = torch.ones(lead, dtype=torch.bool) if mask is None else mask.reshape(lead).bool()
        u = td.get(k.next_state_value, None)
        return s, a, r, term, done, mask, (None if u is None else u.reshape(lead).double()), td.get(k.next_state).reshape(lead)

    @torch.no_grad()
    def update(self, td: TensorDictBase, carry: bool = False) -> int:
        """Apply Table 1 to a batch of trajectories [..., T] (time last), trajectory by trajectory in
        order, as one robot would have met them one after another; a trajectory's valid steps are a
        prefix (``mask``). The window is flushed at every step that ends an episode (``done``; a
        failure, u = 0) and at the end of every trajectory (the robot is moved to the next one's
        start), except the last one when ``carry`` is true: its window stays open for the steps that
        follow it. Returns the number of steps taken in.

        Without ``next_state_value`` every step goes through :meth:`observe`, so u is taken from Q
        as it stands when the successor is met, after the updates of the steps before it (Table 1
        exactly). With ``next_state_value`` (u recorded at collection) the returns are computed at
        once by :func:`truncated_returns`, each window cut at the episode ends inside the trajectory,
        and applied by :func:`sequential_update`, except the last trajectory when ``carry`` is true
        (it goes through the online window) and the steps that continue a window left open by an
        earlier call, up to their episode's end (they join it, and it is flushed there). Either way the given u is replaced by 0 where Table 1 puts
        0: at a failure, and with ``end_value: zero`` at every other episode end."""
        s, a, r, term, done, mask, u_given, s_next = self._batch_inputs(td)
        T = s.shape[-1]
        s, a, r, term, done, mask, s_next = (x.reshape(-1, T) for x in (s, a, r, term, done, mask, s_next))
        lengths = mask.sum(-1).tolist()
        rows = [i for i, n in enumerate(lengths) if n]
        if u_given is None:
            s, a, r, term, done, s_next = (x.tolist() for x in (s, a, r, term, done, s_next))
            for i in rows:
                n, keep = lengths[i], carry and i == rows[-1]
                for t in range(n):
                    self.observe(s[i][t], a[i][t], r[i][t], s_next[i][t], term[i][t],
                                 done=done[i][t] or (t == n - 1 and not keep))
            return int(sum(lengths))
        if self._spread is not None:
            raise ValueError("TTD with soft states (neighbours) takes the online path: leave next_state_value out")
        u_given = u_given.reshape(-1, T)
        for i in rows:
            n, keep = lengths[i], carry and i == rows[-1]
            ends = done[i, :n].clone()  # the steps after which an episode ends (failures included)
            if not keep:  # the robot is moved on after the trajectory
                ends[n - 1] = True
            zero = term[i, :n] | (ends if self.end_value == "zero" else torch.zeros_like(ends))
            u = torch.where(zero, torch.zeros_like(u_given[i, :n]), u_given[i, :n])
            if keep:  # the robot carries on from this one: keep its window open
                for t in range(n):
                    self._push(int(s[i, t]), int(a[i, t]), float(r[i, t]), float(u[t]))
                    if bool(ends[t]):
                        self.flush()
                continue
            cuts = [0, *(torch.nonzero(ends).flatten() + 1).tolist()]  # one window stream per episode
            if self._s:  # a window carried from an earlier call: its episode goes on to the first end here
                for t in range(cuts[1]):
                    self._push(int(s[i, t]), int(a[i, t]), float(r[i, t]), float(u[t]))
                self.flush()
                cuts.pop(0)
            b0 = cuts[0]
            if b0 == n:
                continue
            z = torch.cat([truncated_returns(r[i, b:e], u[b:e], self.gamma, self.lmbda, self.m)
                           for b, e in zip(cuts, cuts[1:])])
            delta = z - self.q.data[s[i, b0:n], a[i, b0:n]].double()  # against Q before these episodes
            self._stats[0] += float((delta * delta).sum())
            self._stats[1] += n - b0
            sequential_update(self.q.data, s[i, b0:n], a[i, b0:n], z, self.beta)
        return int(sum(lengths))

    @torch.no_grad()
    def replay(self, td: TensorDictBase, times: int) -> int:
        """Off-line replay: pass trajectories [..., T] through :meth:`update` ``times`` more times, each
        pass with a window of its own that is flushed at the trajectory's end. The online window (a
        trajectory the robot carries on from) is set aside meanwhile and put back unchanged, so the
        replays move Q exactly as ``times`` extra passes over ``td`` would and leave the robot's own
        stream as it was. Returns the number of updates."""
        window = (self._s, self._a, self._r, self._u)
        n = 0
        try:
            for _ in range(times):
                self.clear()
                n += self.update(td)
        finally:
            self._s, self._a, self._r, self._u = window
        return n

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Table 1 on ``tensordict``, in place; the path the learners take.

        Batch size (): one step of the robot's stream (:meth:`observe`; the window is flushed when
        ``done``). A batch [..., T], time last: trajectories in order (:meth:`update`), the last one's
        window left open unless its last valid step ends the episode (``done``): a trajectory that has
        not ended goes on in the next call, as a TorchRL collector's batches do. To close it (the
        robot is moved elsewhere), set ``done`` (and ``truncated``) at its last step.

        Returns ``loss_ttd`` = ½ mean δ² over the Q updates this call made (δ = z − Q(s, a) as Q stood
        at each update; with ``next_state_value``, as Q stood before the trajectory) and ``updates``,
        their number (0 while the window fills)."""
        stats = self._stats
        stats[0], stats[1] = 0.0, 0
        if tensordict.batch_dims == 0:
            self.observe_td(tensordict)
        else:
            _, _, _, _, done, mask, _, _ = self._batch_inputs(tensordict)
            T = done.shape[-1]
            done, mask = done.reshape(-1, T), mask.reshape(-1, T)
            lengths = mask.sum(-1)
            rows = torch.nonzero(lengths).flatten()
            carry = len(rows) > 0 and not bool(done[rows[-1], lengths[rows[-1]] - 1])
            self.update(tensordict, carry=carry)
        sq, n = stats
        return TensorDict({"loss_ttd": torch.tensor(0.5 * sq / n if n else 0.0), "updates": torch.tensor(n)},
                          batch_size=[])
