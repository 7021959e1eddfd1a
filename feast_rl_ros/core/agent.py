"""The proposed agent: clustering layers feeding the actor-critic layer (paper Fig. 6).

:class:`Agent` composes the two stages of :mod:`feast_rl_ros.core.stages` in the order a lock-step
ROS pipeline runs them (cluster, actor-critic, TD modulation, end of episode), so an in-process
run and a three-process run compute the same numbers.  With one or two clustering layers a whole
step is one compiled call, :func:`fused_step`, over the stages' own arrays, which then live in
three flat buffers (an :class:`Arena` per element type, fields named by :class:`FloatField`,
:class:`IntField` and :class:`BoolField`) and with the settings record both stages fill
(:mod:`feast_rl_ros.core.hyper`).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from ._jit import kernel
from .actor_critic import ActorCriticConfig, ActorCriticState, ac_step
from .clustering import ClusteringConfig, LayerState, layer_step, multi_hot
from .modulation import td_modulate
from .schedules import ETA, ETA_TD, ETA_TH, THETA_OPEN, advance_clocks, fill_epsilon, fill_rates
from .stages import ActorCriticStage, ClusteringStage, StateError

__all__ = ["ActorCriticStage", "Agent", "Arena", "ClusteringStage", "StateError", "fused_step"]


class FloatField(IntEnum):
    """The float arena's arrays: layer 0 and 1 state (``LayerState`` fields), inputs, the
    actor-critic's weights and traces, bounds, scheduled rates, epsilon, TD error."""

    w0 = 0
    theta0 = 1
    trace0 = 2
    x_trace0 = 3
    trace_prev0 = 4
    x_trace_prev0 = 5
    w1 = 6
    theta1 = 7
    trace1 = 8
    x_trace1 = 9
    trace_prev1 = 10
    x_trace_prev1 = 11
    x0 = 12
    x1 = 13
    w_v = 14
    c_c = 15
    w_a = 16
    c_a = 17
    low = 18
    high = 19
    rates = 20
    eps = 21
    delta = 22


class IntField(IntEnum):
    """The int arena's arrays."""

    wins0 = 0
    winner0 = 1
    wins1 = 2
    winner1 = 3
    prev_j = 4
    prev_a = 5
    n_actions = 6
    action = 7
    winner = 8
    episode_c = 9
    episode_a = 10
    live = 11
    n_live = 12
    slot = 13
    steps_c = 14
    steps_a = 15
    episode_steps_a = 16


class BoolField(IntEnum):
    """The bool arena's arrays."""

    eligible0 = 0
    eligible1 = 1
    has_prev = 2
    active = 3
    ended = 4


class Arena:
    """A flat buffer of one element type holding named arrays (the members of ``fields``), with a
    (fields, 5) layout table of ``offset, d0, d1, d2, d3`` (unused trailing dims are 1), so the
    compiled step receives three buffers and three tables instead of forty arrays (numba's
    per-argument cost would otherwise exceed the learning work itself)."""

    def __init__(self, arrays: dict[str, np.ndarray], fields: type[IntEnum], dtype: type) -> None:
        order = [f.name for f in sorted(fields)]
        sizes = [int(np.prod(arrays[n].shape)) for n in order]
        self.buf = np.zeros(max(1, sum(sizes)), dtype=dtype)
        self.layout = np.ones((len(order), 5), dtype=np.int64)
        self.views: dict[str, np.ndarray] = {}
        off = 0
        for row, (name, size) in enumerate(zip(order, sizes, strict=True)):
            arr = arrays[name]
            view = self.buf[off:off + size].reshape(arr.shape)
            view[...] = arr
            self.views[name] = view
            self.layout[row, 0] = off
            self.layout[row, 1:1 + arr.ndim] = arr.shape
            off += size


@kernel
def _f1(buf, lay, i):
    o = lay[i, 0]
    return buf[o:o + lay[i, 1]]


@kernel
def _f2(buf, lay, i):
    o = lay[i, 0]
    return buf[o:o + lay[i, 1] * lay[i, 2]].reshape((lay[i, 1], lay[i, 2]))


@kernel
def _f3(buf, lay, i):
    o = lay[i, 0]
    return buf[o:o + lay[i, 1] * lay[i, 2] * lay[i, 3]].reshape((lay[i, 1], lay[i, 2], lay[i, 3]))


@kernel
def _f4(buf, lay, i):
    o = lay[i, 0]
    n = lay[i, 1] * lay[i, 2] * lay[i, 3] * lay[i, 4]
    return buf[o:o + n].reshape((lay[i, 1], lay[i, 2], lay[i, 3], lay[i, 4]))


@kernel
def fused_step(obs: np.ndarray, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
               u: np.ndarray, fb: np.ndarray, fl: np.ndarray, ib: np.ndarray, il: np.ndarray,
               bb: np.ndarray, bl: np.ndarray, hp: np.ndarray) -> int:
    """:meth:`Agent.step` in one compiled call: the same kernels as the stages
    (:func:`layer_step`, :func:`ac_step`, :func:`td_modulate`) in the same order, on views of the
    arenas and with the same settings record ``hp``.

    Returns 0; 1 (nothing changed) if an observation or reward of an active agent is not finite;
    ``-n`` when ``n`` agents ended an episode (their neuron traces are already cleared, unless
    learning is off).
    """
    F, N, B = FloatField, IntField, BoolField
    w0, th0, tr0, xt0 = _f4(fb, fl, F.w0), _f3(fb, fl, F.theta0), _f3(fb, fl, F.trace0), \
        _f4(fb, fl, F.x_trace0)
    trp0, xtp0 = _f3(fb, fl, F.trace_prev0), _f4(fb, fl, F.x_trace_prev0)
    w1, th1, tr1, xt1 = _f4(fb, fl, F.w1), _f3(fb, fl, F.theta1), _f3(fb, fl, F.trace1), \
        _f4(fb, fl, F.x_trace1)
    trp1, xtp1 = _f3(fb, fl, F.trace_prev1), _f4(fb, fl, F.x_trace_prev1)
    x0, x1 = _f3(fb, fl, F.x0), _f3(fb, fl, F.x1)
    w_v, c_c, w_a, c_a = _f2(fb, fl, F.w_v), _f2(fb, fl, F.c_c), _f4(fb, fl, F.w_a), \
        _f4(fb, fl, F.c_a)
    low, high, rates, eps = _f1(fb, fl, F.low), _f1(fb, fl, F.high), _f2(fb, fl, F.rates), \
        _f1(fb, fl, F.eps)
    delta = _f1(fb, fl, F.delta)
    wins0, win0, wins1, win1 = _f3(ib, il, N.wins0), _f2(ib, il, N.winner0), \
        _f3(ib, il, N.wins1), _f2(ib, il, N.winner1)
    prev_j, prev_a, n_actions = _f1(ib, il, N.prev_j), _f2(ib, il, N.prev_a), \
        _f1(ib, il, N.n_actions)
    action, winner = _f2(ib, il, N.action), _f1(ib, il, N.winner)
    live, n_live, slot = _f2(ib, il, N.live), _f1(ib, il, N.n_live), _f2(ib, il, N.slot)
    episode_c, steps_c = _f1(ib, il, N.episode_c), _f1(ib, il, N.steps_c)
    episode_a, steps_a = _f1(ib, il, N.episode_a), _f1(ib, il, N.steps_a)
    episode_steps_a = _f1(ib, il, N.episode_steps_a)
    el0, el1, has_prev = _f2(bb, bl, B.eligible0), _f2(bb, bl, B.eligible1), _f1(bb, bl, B.has_prev)
    active, ended = _f1(bb, bl, B.active), _f1(bb, bl, B.ended)
    h = hp[0]
    clip, two_layers, n0, update = h["clip_obs"], h["n_layers"] == 2, h["n0"], h["update"]

    n_batch, dim = obs.shape
    for b in range(n_batch):
        if active[b]:
            if not np.isfinite(reward[b]):
                return 1
            for k in range(dim):
                if not np.isfinite(obs[b, k]):
                    return 1
    if update and h["decay_per_step"]:  # schedules on the step clock (decay_unit: step)
        fill_rates(rates, episode_c, steps_c, hp, active)
    if update and (h["epsilon_per_step"] or h["epsilon_restart"]):
        fill_epsilon(eps, episode_a, steps_a, episode_steps_a, hp, active)
    eta, eta_th, theta_open = rates[ETA], rates[ETA_TH], rates[THETA_OPEN]
    d0 = x0.shape[2]
    for b in range(n_batch):
        for k in range(dim):
            z = obs[b, k]
            if low.size > 0:
                z = (z - low[k]) / (high[k] - low[k])  # the paper's "normalized" inputs
                if clip:
                    z = min(max(z, 0.0), 1.0)
            x0[b, k // d0, k % d0] = z
    layer_step(w0, th0, tr0, xt0, wins0, win0, el0, trp0, xtp0, x0, eta, eta_th, theta_open, hp,
               active)
    if two_layers:
        multi_hot(win0, n0, x1)
        layer_step(w1, th1, tr1, xt1, wins1, win1, el1, trp1, xtp1, x1, eta, eta_th, theta_open,
                   hp, active)
        for b in range(n_batch):
            winner[b] = win1[b, 0]
    else:
        for b in range(n_batch):
            winner[b] = win0[b, 0]
    for b in range(n_batch):
        ended[b] = terminated[b] or truncated[b]
    ac_step(w_v, c_c, w_a, c_a, prev_j, prev_a, has_prev, live, n_live, slot, winner, reward,
            terminated, ended, hp, eps, n_actions, u, active, delta, action)
    if h["td_on"] and update:
        if not two_layers or not h["td_last_only"]:
            td_modulate(w0, th0, tr0, xt0, trp0, xtp0, x0, delta, rates[ETA_TD], hp, active)
        if two_layers:
            td_modulate(w1, th1, tr1, xt1, trp1, xtp1, x1, delta, rates[ETA_TD], hp, active)
    if update:  # the clocks of the schedules (the episode counts advance in Agent.step)
        for b in range(n_batch):
            if active[b]:
                steps_c[b] += 1
        advance_clocks(steps_a, episode_steps_a, ended, active)
    n_ended = 0
    for b in range(n_batch):
        if ended[b] and active[b] and update:
            n_ended += 1
            tr0[b] = 0.0
            if two_layers:
                tr1[b] = 0.0
        else:
            ended[b] = False
    return -n_ended


class Agent:
    """The whole proposed network for ``batch`` independent agents (paper Fig. 6).

    :meth:`step` runs, in order: clustering of the new observation, the actor-critic step with
    the reward of the transition into it, and the TD modulation of the clustering layers by the
    TD error just computed, the same order as the lock-step ROS pipeline.  With one or two
    clustering layers the step is one compiled call over the stages' own arrays (which live in
    shared buffers) and the settings record the two stages share; with more layers it goes stage
    by stage.
    """

    def __init__(self, clustering: ClusteringConfig, actor_critic: ActorCriticConfig, obs_dim: int,
                 n_actions: list[int], batch: int = 1) -> None:
        self.clustering = ClusteringStage(clustering, obs_dim, batch)
        self.actor_critic = ActorCriticStage(actor_critic, self.clustering.n_hidden, n_actions,
                                             batch)
        # one settings record for both stages and the fused step: each stage fills its fields
        self.hp = self.clustering.hp
        self.actor_critic.hp = self.hp
        self.actor_critic.cfg = self.actor_critic.cfg
        self.batch = batch
        self._dims = (batch, obs_dim)
        self._fused = len(self.clustering.layers) <= 2
        if self._fused:
            self._build_arenas()

    @property
    def learning(self) -> bool:
        """False: greedy actions and no learning at all (see the stages); True again resumes."""
        return bool(self.hp[0]["update"])

    @learning.setter
    def learning(self, on: bool) -> None:
        self.hp[0]["update"] = bool(on)

    def _build_arenas(self) -> None:
        cs, acs = self.clustering, self.actor_critic
        B = self.batch
        two = len(cs.layers) == 2
        layers = [cs.layers[0], cs.layers[1] if two else LayerState(
            np.zeros((B, 1, 1, 1)), np.zeros((B, 1, 1)), np.zeros((B, 1, 1)), np.zeros((B, 1, 1, 1)),
            np.zeros((B, 1, 1), np.int64), np.zeros((B, 1), np.int64), np.zeros((B, 1), np.bool_),
            np.zeros((B, 1, 1)), np.zeros((B, 1, 1, 1)))]
        s = acs.state
        floats = {"x0": cs.inputs[0], "x1": cs.inputs[1] if two else np.zeros((B, 1, 1)),
                  "w_v": s.w_v, "c_c": s.c_c, "w_a": s.w_a, "c_a": s.c_a,
                  "low": cs._low if cs._low is not None else np.zeros(0),
                  "high": cs._high if cs._high is not None else np.zeros(0),
                  "rates": cs.rates, "eps": acs.eps, "delta": np.zeros(B)}
        ints = {"prev_j": s.prev_j, "prev_a": s.prev_a, "n_actions": acs.n_actions,
                "action": np.zeros((B, acs.n_actions.size), np.int64),
                "winner": np.zeros(B, np.int64), "episode_c": cs.episode, "episode_a": acs.episode,
                "live": s.live, "n_live": s.n_live, "slot": s.slot, "steps_c": cs.steps,
                "steps_a": acs.steps, "episode_steps_a": acs.episode_steps}
        bools = {"has_prev": s.has_prev, "active": np.ones(B, np.bool_),
                 "ended": np.zeros(B, np.bool_)}
        for i, layer in enumerate(layers):
            for name in ("w", "theta", "trace", "x_trace", "trace_prev", "x_trace_prev"):
                floats[f"{name}{i}"] = getattr(layer, name)
            ints[f"wins{i}"], ints[f"winner{i}"] = layer.wins, layer.winner
            bools[f"eligible{i}"] = layer.eligible
        self._fa = Arena(floats, FloatField, np.float64)
        self._ia = Arena(ints, IntField, np.int64)
        self._ba = Arena(bools, BoolField, np.bool_)
        f, i, b = self._fa.views, self._ia.views, self._ba.views
        # the stages now work on the arena views: every later write is in place
        for n in range(2 if two else 1):
            cs.layers[n] = LayerState(
                f[f"w{n}"], f[f"theta{n}"], f[f"trace{n}"], f[f"x_trace{n}"], i[f"wins{n}"],
                i[f"winner{n}"], b[f"eligible{n}"], f[f"trace_prev{n}"], f[f"x_trace_prev{n}"])
        if two:
            cs.inputs[1] = f["x1"]
        cs.inputs[0] = f["x0"]
        cs.rates, cs.episode, cs.steps = f["rates"], i["episode_c"], i["steps_c"]
        if cs._low is not None:
            cs._low, cs._high = f["low"], f["high"]
        acs.state = ActorCriticState(f["w_v"], f["c_c"], f["w_a"], f["c_a"], i["prev_j"],
                                     i["prev_a"], b["has_prev"], i["live"], i["n_live"], i["slot"])
        acs.eps, acs.episode, acs.n_actions = f["eps"], i["episode_a"], i["n_actions"]
        acs.steps, acs.episode_steps = i["steps_a"], i["episode_steps_a"]
        self._active, self._paused = b["active"], False
        self._out = (i["action"], f["delta"], i["winner"])

    def step(self, obs: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
             truncated: np.ndarray, active: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One environment step for every agent; returns (actions (B, K), TD error (B,), winner (B,)).

        ``active`` (B,) pauses the agents where it is false (``None``: all active, the fast path).
        ``reward``, ``terminated``, ``truncated`` describe the transition that produced ``obs``
        (zeros and false at an episode's first observation).  Where ``terminated | truncated`` the
        returned action is -1 and the episode's traces are cleared.  The returned arrays are
        overwritten by the next call.
        """
        if not self._fused:
            return self._step_stages(obs, reward, terminated, truncated, active)
        if obs.shape != self._dims or obs.dtype != np.float64:
            obs = np.asarray(obs, dtype=np.float64)
            if obs.shape != self._dims:
                raise ValueError(f"observation of shape {obs.shape}, expected {self._dims}")
        vec = (self.batch,)
        if reward.__class__ is not np.ndarray or reward.shape != vec or reward.dtype != np.float64:
            reward = np.asarray(reward, dtype=np.float64).reshape(vec)
        if terminated.__class__ is not np.ndarray or terminated.shape != vec or \
                terminated.dtype != np.bool_:
            terminated = np.asarray(terminated, dtype=np.bool_).reshape(vec)
        if truncated.__class__ is not np.ndarray or truncated.shape != vec or \
                truncated.dtype != np.bool_:
            truncated = np.asarray(truncated, dtype=np.bool_).reshape(vec)
        if active is not None:
            self._active[:] = active
            self._paused = True
        elif self._paused:  # all active again
            self._active[:] = True
            self._paused = False
        fa, ia, ba = self._fa, self._ia, self._ba
        status = fused_step(obs, reward, terminated, truncated, self.actor_critic._draw(active),
                            fa.buf, fa.layout, ia.buf, ia.layout, ba.buf, ba.layout, self.hp)
        if status == 1:
            raise ValueError("observation or reward contains NaN or infinity")
        if status < 0:
            ended = ba.views["ended"]
            self.clustering.episode[ended] += 1
            self.clustering._update_rates()
            self.actor_critic.episode[ended] += 1
            self.actor_critic._update_epsilon()
        return self._out

    def _step_stages(self, obs: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
                     truncated: np.ndarray, active: np.ndarray | None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The same step through the two stages (any number of layers)."""
        winner = self.clustering.step(obs, active)
        delta, action = self.actor_critic.step(winner, reward, terminated, truncated, active)
        self.clustering.modulate(delta, active)
        ended = (np.asarray(terminated) | np.asarray(truncated)).reshape(self.batch)
        if active is not None:
            ended = ended & active
        self.clustering.end_episode(ended)
        return action, delta, winner
