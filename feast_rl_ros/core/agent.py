"""The proposed agent: clustering layers feeding the actor-critic layer (paper Fig. 6).

Two stages with explicit state mirror the paper's signal flow and the two learning ROS nodes:

* :class:`ClusteringStage` turns an observation into the winner spike of its last layer
  (eqs. 1-6) and applies the broadcast TD error to its neuron traces (eqs. 13-14);
* :class:`ActorCriticStage` turns a winner spike and a reward into the TD error and an action
  (eqs. 7-12).

:class:`Agent` composes them in the order a lock-step ROS pipeline runs them, so an in-process run
and a three-process run compute the same numbers.  Every array has a leading batch axis over
independent agents; agent ``b`` of a batch seeded ``seed`` is bit-identical to a single agent
seeded ``seed + b``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from . import schedules
from ._jit import kernel
from .actor_critic import ActorCriticConfig, ActorCriticState, ac_step, init_actor_critic
from .clustering import ClusteringConfig, LayerState, init_layer, layer_step, multi_hot, scale_observation
from .modulation import td_modulate
from .params import ParamError, ParamInfo, param_fields

CLUSTERING_STREAM = 1
ACTOR_CRITIC_STREAM = 2
NOISE_BLOCK = 1024


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), stream])


def _structural_change(old: Any, new: Any) -> list[str]:
    infos: dict[str, tuple[dataclasses.Field, ParamInfo]] = param_fields(type(old))
    return [n for n, (_, info) in infos.items()
            if not info.live and getattr(old, n) != getattr(new, n)]


def _check_shapes(targets: dict[str, np.ndarray], arrays: dict[str, np.ndarray]) -> None:
    for key, arr in targets.items():
        if key not in arrays:
            raise ValueError(f"checkpoint has no '{key}'")
        if arrays[key].shape != arr.shape:
            raise ValueError(f"checkpoint '{key}' has shape {arrays[key].shape}, this state needs"
                             f" {arr.shape} (another preset or batch size?)")


class ClusteringStage:
    """Clustering layers of one or many agents (paper section 2.1 and eqs. 13-14).

    ``obs_dim`` is the observation size; ``batch`` the number of independent agents, seeded
    ``cfg.seed + b``.
    """

    def __init__(self, cfg: ClusteringConfig, obs_dim: int, batch: int = 1) -> None:
        cfg.validate()
        self.cfg = cfg
        self.obs_dim = int(obs_dim)
        self.batch = int(batch)
        if cfg.obs_low and len(cfg.obs_low) != obs_dim:
            raise ParamError(f"'obs_low' has {len(cfg.obs_low)} values for a {obs_dim}-dimensional"
                             " observation")
        self._low = np.asarray(cfg.obs_low, dtype=np.float64) if cfg.obs_low else None
        self._high = np.asarray(cfg.obs_high, dtype=np.float64) if cfg.obs_high else None
        self.bounds = (self._low, self._high) if self._low is not None else None
        """(obs_low, obs_high) as arrays, the range eq. 1 maps to [0, 1]; None: no scaling."""
        self.shapes: list[tuple[int, int, int]] = []  # (groups, neurons, input dim) per layer
        groups, dim = (obs_dim, 1) if cfg.per_dimension else (1, obs_dim)
        for n in cfg.n_neurons:
            self.shapes.append((groups, int(n), dim))
            groups, dim = 1, groups * int(n)
        per_agent = [self._init_agent(cfg.seed + b) for b in range(batch)]
        self.layers: list[LayerState] = [
            LayerState(*(np.concatenate([a[i][f] for a in per_agent]) for f in range(7)))
            for i in range(len(self.shapes))
        ]
        self.episode = np.zeros(batch, dtype=np.int64)
        self.inputs = [np.zeros((batch, g, d)) for g, _, d in self.shapes]
        self.rates = np.zeros((4, batch))  # eta, eta_th, theta_open, eta_td of each agent (in place)
        self._update_rates()

    def _init_agent(self, seed: int) -> list[LayerState]:
        rng = _rng(seed, CLUSTERING_STREAM)
        out = []
        for i, (g, n, d) in enumerate(self.shapes):
            if i == 0:
                w_high = 1.0
            else:
                w_high = self.cfg.hidden_w_init if self.cfg.hidden_w_init >= 0 else \
                    1.0 / self.shapes[i - 1][1]
            out.append(init_layer(rng, 1, g, n, d, w_high, self.cfg.theta_init,
                                  center=self.cfg.w_init == "center" and i == 0))
        return out

    @property
    def n_hidden(self) -> int:
        """Neurons of the last layer: the actor-critic layer's hidden states."""
        return self.shapes[-1][1]

    def _update_rates(self) -> None:
        """Scheduled eta, eta_th, theta_open and eta_td of every agent for its episode count
        (Table 3)."""
        c = self.cfg
        self.rates[0] = schedules.decayed(c.eta, c.eta_decay_factor, c.eta_decay_episodes,
                                          self.episode, c.decay_mode)
        self.rates[1] = schedules.decayed(c.eta_th_value(), c.eta_decay_factor,
                                          c.eta_decay_episodes, self.episode, c.decay_mode)
        self.rates[2] = schedules.decayed(c.theta_open, c.theta_open_decay_factor,
                                          c.theta_open_decay_episodes, self.episode, c.decay_mode)
        self.rates[3] = schedules.decayed(c.eta_td, c.eta_td_decay_factor, c.eta_td_decay_episodes,
                                          self.episode, c.decay_mode)

    def scale(self, obs: np.ndarray) -> np.ndarray:
        """Observations (B, D) to the layer's [0, 1] input space."""
        return scale_observation(obs, self._low, self._high, self.cfg.clip_obs)

    def step(self, obs: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
        """Present observations ``obs`` (B, D); returns the winner of the last layer (B,).

        Raises ``ValueError`` for the wrong shape or a non-finite value, before anything is learned.
        """
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (self.batch, self.obs_dim):
            raise ValueError(f"observation of shape {obs.shape}, expected {(self.batch, self.obs_dim)}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or infinity")
        if active is None:
            active = np.ones(self.batch, dtype=np.bool_)
        eta, eta_th, theta_open, _ = self.rates
        decay = 1.0 / self.cfg.tau_i
        all_eligible = self.cfg.trace_on == "eligible"
        x = self.scale(obs)
        g0, _, d0 = self.shapes[0]
        self.inputs[0][...] = x.reshape(self.batch, g0, d0)
        for i, layer in enumerate(self.layers):
            if i > 0:
                multi_hot(self.layers[i - 1].winner, self.shapes[i - 1][1], self.inputs[i])
            layer_step(layer.w, layer.theta, layer.trace, layer.x_trace, layer.wins, layer.winner,
                       layer.eligible, self.inputs[i], eta, eta_th, theta_open, decay,
                       all_eligible, self.cfg.winner_rule == "nearest", self.cfg.learn, active)
        return self.layers[-1].winner[:, 0].copy()

    def first_layer_winners(self) -> np.ndarray:
        """(B, G) winners of every group of the first layer (the multi-hot code of Fig. 6)."""
        return self.layers[0].winner

    def modulate(self, delta: np.ndarray, active: np.ndarray | None = None) -> None:
        """Apply the broadcast TD error (B,) to every layer (eqs. 13-14)."""
        delta = np.asarray(delta, dtype=np.float64).reshape(self.batch)
        if not np.all(np.isfinite(delta)):
            raise ValueError("TD error contains NaN or infinity")
        if self.cfg.eta_td == 0.0 or not self.cfg.learn:
            return
        if active is None:
            active = np.ones(self.batch, dtype=np.bool_)
        stored = self.cfg.td_input == "stored"
        first = len(self.layers) - 1 if self.cfg.td_layers == "last" else 0
        for layer, x in list(zip(self.layers, self.inputs, strict=True))[first:]:
            td_modulate(layer.w, layer.theta, layer.trace, layer.x_trace, x, delta,
                        self.rates[3], stored, self.cfg.td_clip, active)

    def end_episode(self, ended: np.ndarray) -> None:
        """Agents with ``ended[b]`` finished an episode: clear neuron traces, advance schedules."""
        ended = np.asarray(ended, dtype=np.bool_)
        if not ended.any():
            return
        for layer in self.layers:
            layer.trace[ended] = 0.0
        self.episode[ended] += 1
        self._update_rates()

    def warm_up(self) -> None:
        """Load the compiled kernels (numba) by one step of a throwaway copy, so that a node's
        first messages are not answered late; this stage is not touched."""
        spare = ClusteringStage(self.cfg, self.obs_dim, 1)
        low = self._low if self._low is not None else np.zeros(self.obs_dim)
        spare.step(low.reshape(1, self.obs_dim))
        spare.modulate(np.zeros(1))
        spare.end_episode(np.ones(1, dtype=np.bool_))

    def reconfigure(self, cfg: ClusteringConfig) -> None:
        """Take new live hyperparameters (effective at the next step); structural ones must not
        change (``ParamError`` naming them)."""
        cfg.validate()
        changed = _structural_change(self.cfg, cfg)
        if changed:
            raise ParamError(f"{changed} cannot change while running (they fix the layer shapes);"
                             " restart the node with the new value")
        self.cfg = cfg
        self._update_rates()

    # -- checkpointing -------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {"episode": self.episode}
        for i, layer in enumerate(self.layers):
            for name, arr in layer._asdict().items():
                out[f"layer{i}.{name}"] = arr
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Copy a checkpoint's arrays into the state (in place); checks every shape first."""
        targets = dict(self.state_arrays())
        _check_shapes(targets, arrays)
        for key, arr in targets.items():
            arr[...] = arrays[key]
        self._update_rates()


class ActorCriticStage:
    """Actor-critic layer of one or many agents (paper section 2.2, eqs. 7-12).

    ``n_actions``: actions per action group (several independent groups allowed).
    """

    def __init__(self, cfg: ActorCriticConfig, n_hidden: int, n_actions: list[int] | np.ndarray,
                 batch: int = 1) -> None:
        self.cfg = cfg
        self.batch = int(batch)
        self.n_hidden = int(n_hidden)
        self.n_actions = np.asarray(n_actions, dtype=np.int64).reshape(-1)
        if self.n_actions.size == 0 or np.any(self.n_actions < 1):
            raise ParamError(f"every action group needs at least one action, got {list(n_actions)}")
        self.state: ActorCriticState = init_actor_critic(batch, n_hidden, self.n_actions,
                                                         cfg.init_value)
        self.episode = np.zeros(batch, dtype=np.int64)
        self._rngs = [_rng(cfg.seed + b, ACTOR_CRITIC_STREAM) for b in range(batch)]
        self._noise = np.zeros((batch, NOISE_BLOCK, self.n_actions.size, 2))
        self._noise_pos = np.full(batch, NOISE_BLOCK, dtype=np.int64)  # next unused draw per agent
        self._aligned = True  # all agents at the same position (always, unless loaded otherwise)
        self._pos = NOISE_BLOCK  # that position while aligned (``_noise_pos`` is synced on demand)
        self.eps = np.zeros(batch)  # epsilon of each agent (in place)
        self._update_epsilon()
        self._delta = np.zeros(batch)
        self._action = np.zeros((batch, self.n_actions.size), dtype=np.int64)

    def _update_epsilon(self) -> None:
        """Exploration probability of every agent for its episode count (eq. 7)."""
        c = self.cfg
        self.eps[:] = schedules.epsilon(c.epsilon_min, c.epsilon_decay_episodes, self.episode,
                                        c.epsilon_decay_mode)

    def _draw(self, active: np.ndarray | None = None) -> np.ndarray:
        """(B, K, 2) uniform draws: agent ``b`` reads its own generator's stream in blocks, one
        draw per step in which it is active (so pausing an agent does not shift its stream)."""
        if self._aligned:
            if active is None:  # the hot path: one shared position, kept as a Python int
                p = self._pos
                if p >= NOISE_BLOCK:
                    for b, rng in enumerate(self._rngs):
                        self._noise[b] = rng.random((NOISE_BLOCK, self.n_actions.size, 2))
                    p = 0
                self._pos = p + 1
                return self._noise[:, p]
            self._noise_pos[:] = self._pos
            self._aligned = False
        pos = self._noise_pos
        for b in np.flatnonzero(pos >= NOISE_BLOCK):
            self._noise[b] = self._rngs[b].random((NOISE_BLOCK, self.n_actions.size, 2))
            pos[b] = 0
        u = self._noise[np.arange(self.batch), pos]
        if active is None:
            pos += 1
        else:
            pos[active] += 1
        if pos.min() == pos.max():
            self._aligned = True
            self._pos = int(pos[0])
        return u

    def step(self, winner: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
             truncated: np.ndarray, active: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Winner spikes (B,) and the reward of the transition into them; returns the TD error (B,)
        (0 at an episode's first step) and the actions (B, K) (-1 where the episode ended).

        Raises ``ValueError`` for a winner outside the hidden layer or a non-finite reward, before
        anything is learned.
        """
        winner = np.asarray(winner, dtype=np.int64).reshape(self.batch)
        reward = np.asarray(reward, dtype=np.float64).reshape(self.batch)
        if np.any((winner < 0) | (winner >= self.n_hidden)):
            raise ValueError(f"winner index {winner.tolist()} outside the hidden layer of"
                             f" {self.n_hidden} neurons")
        if not np.all(np.isfinite(reward)):
            raise ValueError("reward contains NaN or infinity")
        terminated = np.asarray(terminated, dtype=np.bool_).reshape(self.batch)
        ended = terminated | np.asarray(truncated, dtype=np.bool_).reshape(self.batch)
        if active is None:
            active = np.ones(self.batch, dtype=np.bool_)
        c, s = self.cfg, self.state
        u = self._draw(None if active.all() else active)
        ac_step(s.w_v, s.c_c, s.w_a, s.c_a, s.prev_j, s.prev_a, s.has_prev, s.live, s.n_live, s.slot,
                winner, reward,
                terminated, ended, c.gamma, c.critic_lr, c.actor_lr, 1.0 / c.tau_c, 1.0 / c.tau_a,
                c.trace_gamma, self.eps, self.n_actions, u, active, self._delta, self._action)
        done = ended & active
        if done.any():
            self.episode[done] += 1
            self._update_epsilon()
        return self._delta.copy(), self._action.copy()

    def close_episodes(self, n: int = 1) -> None:
        """``n`` episodes ended without their last step (free-running: skipped): clear the traces
        (no TD error across the boundary) and advance the episode schedule by ``n``."""
        s = self.state
        s.c_c[:] = 0.0
        s.c_a[:] = 0.0
        s.slot[:] = -1
        s.n_live[:] = 0
        s.has_prev[:] = False
        self.episode += n
        self._update_epsilon()

    def warm_up(self) -> None:
        """Load the compiled kernels by one step of a throwaway copy (see ClusteringStage)."""
        ActorCriticStage(self.cfg, self.n_hidden, self.n_actions, 1).step(
            np.zeros(1, dtype=np.int64), np.zeros(1), np.zeros(1, dtype=np.bool_),
            np.zeros(1, dtype=np.bool_))

    def reconfigure(self, cfg: ActorCriticConfig) -> None:
        """Take new live hyperparameters (effective at the next step)."""
        changed = _structural_change(self.cfg, cfg)
        if changed:
            raise ParamError(f"{changed} cannot change while running; restart with the new value")
        self.cfg = cfg
        self._update_epsilon()

    # -- checkpointing -------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {f"ac.{k}": v for k, v in self.state._asdict().items()}
        out["ac.episode"] = self.episode
        if self._aligned:
            self._noise_pos[:] = self._pos
        out["ac.noise"] = self._noise
        out["ac.noise_pos"] = self._noise_pos
        return out

    def rng_states(self) -> list[dict]:
        return [rng.bit_generator.state for rng in self._rngs]

    def load_state_arrays(self, arrays: dict[str, np.ndarray], rng_states: list[dict]) -> None:
        """Copy a checkpoint's arrays and RNG states in (in place); checks every shape first."""
        targets = self.state_arrays()
        _check_shapes(targets, arrays)
        if len(rng_states) != self.batch:
            raise ValueError(f"checkpoint has noise for {len(rng_states)} agents, not {self.batch}")
        for key, arr in targets.items():
            arr[...] = arrays[key]
        self._aligned = bool(np.all(self._noise_pos == self._noise_pos[0]))
        self._pos = int(self._noise_pos[0])
        for rng, st in zip(self._rngs, rng_states, strict=True):
            rng.bit_generator.state = st
        self._update_epsilon()


# Fields of the fused kernel's arenas, in order.  Every state array of the two stages of an
# :class:`Agent` is a view into one of three flat buffers (float, int, bool), so the compiled step
# receives three buffers and a layout table instead of forty arrays (numba's per-argument cost
# would otherwise exceed the learning work itself).
F_FIELDS = ("w0", "th0", "tr0", "xt0", "w1", "th1", "tr1", "xt1", "x0", "x1", "w_v", "c_c", "w_a",
            "c_a", "low", "high", "rates", "eps", "delta", "hyper")
I_FIELDS = ("wins0", "win0", "wins1", "win1", "prev_j", "prev_a", "n_actions", "action", "winner",
            "episode_c", "episode_a", "live", "n_live", "slot")
B_FIELDS = ("el0", "el1", "has_prev", "active", "ended")
N_HYPER = 17


class Arena:
    """Flat float / int / bool buffers holding named arrays, with a (fields, 5) layout table of
    ``offset, d0, d1, d2, d3`` (unused trailing dims are 1)."""

    def __init__(self, arrays: dict[str, np.ndarray], order: tuple[str, ...], dtype: type) -> None:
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
               bb: np.ndarray, bl: np.ndarray) -> int:
    """:meth:`Agent.step` in one compiled call: the same kernels as the stages
    (:func:`layer_step`, :func:`ac_step`, :func:`td_modulate`) in the same order, on views of the
    arenas (field order :data:`F_FIELDS`, :data:`I_FIELDS`, :data:`B_FIELDS`).

    Returns 0; 1 (nothing changed) if an observation or reward of an active agent is not finite;
    ``-n`` when ``n`` agents ended an episode (their neuron traces are already cleared).
    """
    w0, th0, tr0, xt0 = _f4(fb, fl, 0), _f3(fb, fl, 1), _f3(fb, fl, 2), _f4(fb, fl, 3)
    w1, th1, tr1, xt1 = _f4(fb, fl, 4), _f3(fb, fl, 5), _f3(fb, fl, 6), _f4(fb, fl, 7)
    x0, x1 = _f3(fb, fl, 8), _f3(fb, fl, 9)
    w_v, c_c, w_a, c_a = _f2(fb, fl, 10), _f2(fb, fl, 11), _f4(fb, fl, 12), _f4(fb, fl, 13)
    low, high, rates, eps = _f1(fb, fl, 14), _f1(fb, fl, 15), _f2(fb, fl, 16), _f1(fb, fl, 17)
    delta, hp = _f1(fb, fl, 18), _f1(fb, fl, 19)
    wins0, win0, wins1, win1 = _f3(ib, il, 0), _f2(ib, il, 1), _f3(ib, il, 2), _f2(ib, il, 3)
    prev_j, prev_a, n_actions = _f1(ib, il, 4), _f2(ib, il, 5), _f1(ib, il, 6)
    action, winner = _f2(ib, il, 7), _f1(ib, il, 8)
    live, n_live, slot = _f2(ib, il, 11), _f1(ib, il, 12), _f2(ib, il, 13)
    el0, el1, has_prev = _f2(bb, bl, 0), _f2(bb, bl, 1), _f1(bb, bl, 2)
    active, ended = _f1(bb, bl, 3), _f1(bb, bl, 4)
    clip, n_layers, n0 = hp[0] > 0.5, int(hp[1]), int(hp[2])
    trace_decay, all_eligible, learn = hp[3], hp[4] > 0.5, hp[5] > 0.5
    eta_td, use_stored, td_clip = hp[6], hp[7] > 0.5, hp[8] > 0.5
    gamma, eta_c, eta_a, decay_c, decay_a, trace_gamma = hp[9], hp[10], hp[11], hp[12], hp[13], \
        hp[14] > 0.5
    td_last_only, nearest_wins = hp[15] > 0.5, hp[16] > 0.5

    n_batch, dim = obs.shape
    for b in range(n_batch):
        if active[b]:
            if not np.isfinite(reward[b]):
                return 1
            for k in range(dim):
                if not np.isfinite(obs[b, k]):
                    return 1
    d0 = x0.shape[2]
    for b in range(n_batch):
        for k in range(dim):
            z = obs[b, k]
            if low.size > 0:
                z = (z - low[k]) / (high[k] - low[k])
                if clip:
                    z = min(max(z, 0.0), 1.0)
            x0[b, k // d0, k % d0] = z
    layer_step(w0, th0, tr0, xt0, wins0, win0, el0, x0, rates[0], rates[1], rates[2], trace_decay,
               all_eligible, nearest_wins, learn, active)
    if n_layers == 2:
        multi_hot(win0, n0, x1)
        layer_step(w1, th1, tr1, xt1, wins1, win1, el1, x1, rates[0], rates[1], rates[2],
                   trace_decay, all_eligible, nearest_wins, learn, active)
        for b in range(n_batch):
            winner[b] = win1[b, 0]
    else:
        for b in range(n_batch):
            winner[b] = win0[b, 0]
    for b in range(n_batch):
        ended[b] = terminated[b] or truncated[b]
    ac_step(w_v, c_c, w_a, c_a, prev_j, prev_a, has_prev, live, n_live, slot, winner, reward,
            terminated, ended, gamma, eta_c, eta_a, decay_c, decay_a, trace_gamma, eps, n_actions, u,
            active, delta, action)
    if eta_td > 0.0 and learn:
        if n_layers == 1 or not td_last_only:
            td_modulate(w0, th0, tr0, xt0, x0, delta, rates[3], use_stored, td_clip, active)
        if n_layers == 2:
            td_modulate(w1, th1, tr1, xt1, x1, delta, rates[3], use_stored, td_clip, active)
    n_ended = 0
    for b in range(n_batch):
        if ended[b] and active[b]:
            n_ended += 1
            tr0[b] = 0.0
            if n_layers == 2:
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
    shared buffers); with more layers it goes stage by stage.
    """

    def __init__(self, clustering: ClusteringConfig, actor_critic: ActorCriticConfig, obs_dim: int,
                 n_actions: list[int], batch: int = 1) -> None:
        self.clustering = ClusteringStage(clustering, obs_dim, batch)
        self.actor_critic = ActorCriticStage(actor_critic, self.clustering.n_hidden, n_actions,
                                             batch)
        self.batch = batch
        self._dims = (batch, obs_dim)
        self._fused = len(self.clustering.layers) <= 2
        if self._fused:
            self._build_arenas()

    def _build_arenas(self) -> None:
        cs, acs = self.clustering, self.actor_critic
        B = self.batch
        l0 = cs.layers[0]
        two = len(cs.layers) == 2
        l1 = cs.layers[1] if two else LayerState(
            np.zeros((B, 1, 1, 1)), np.zeros((B, 1, 1)), np.zeros((B, 1, 1)), np.zeros((B, 1, 1, 1)),
            np.zeros((B, 1, 1), np.int64), np.zeros((B, 1), np.int64), np.zeros((B, 1), np.bool_))
        s = acs.state
        floats = {"w0": l0.w, "th0": l0.theta, "tr0": l0.trace, "xt0": l0.x_trace, "w1": l1.w,
                  "th1": l1.theta, "tr1": l1.trace, "xt1": l1.x_trace, "x0": cs.inputs[0],
                  "x1": cs.inputs[1] if two else np.zeros((B, 1, 1)), "w_v": s.w_v, "c_c": s.c_c,
                  "w_a": s.w_a, "c_a": s.c_a,
                  "low": cs._low if cs._low is not None else np.zeros(0),
                  "high": cs._high if cs._high is not None else np.zeros(0),
                  "rates": cs.rates, "eps": acs.eps, "delta": np.zeros(B), "hyper": np.zeros(N_HYPER)}
        ints = {"wins0": l0.wins, "win0": l0.winner, "wins1": l1.wins, "win1": l1.winner,
                "prev_j": s.prev_j, "prev_a": s.prev_a, "n_actions": acs.n_actions,
                "action": np.zeros((B, acs.n_actions.size), np.int64), "winner": np.zeros(B, np.int64),
                "episode_c": cs.episode, "episode_a": acs.episode, "live": s.live,
                "n_live": s.n_live, "slot": s.slot}
        bools = {"el0": l0.eligible, "el1": l1.eligible, "has_prev": s.has_prev,
                 "active": np.ones(B, np.bool_), "ended": np.zeros(B, np.bool_)}
        self._fa = Arena(floats, F_FIELDS, np.float64)
        self._ia = Arena(ints, I_FIELDS, np.int64)
        self._ba = Arena(bools, B_FIELDS, np.bool_)
        f, i, b = self._fa.views, self._ia.views, self._ba.views
        # the stages now work on the arena views: every later write is in place
        cs.layers[0] = LayerState(f["w0"], f["th0"], f["tr0"], f["xt0"], i["wins0"], i["win0"],
                                  b["el0"])
        if two:
            cs.layers[1] = LayerState(f["w1"], f["th1"], f["tr1"], f["xt1"], i["wins1"], i["win1"],
                                      b["el1"])
            cs.inputs[1] = f["x1"]
        cs.inputs[0] = f["x0"]
        cs.rates, cs.episode = f["rates"], i["episode_c"]
        if cs._low is not None:
            cs._low, cs._high = f["low"], f["high"]
        acs.state = ActorCriticState(f["w_v"], f["c_c"], f["w_a"], f["c_a"], i["prev_j"],
                                     i["prev_a"], b["has_prev"], i["live"], i["n_live"], i["slot"])
        acs.eps, acs.episode, acs.n_actions = f["eps"], i["episode_a"], i["n_actions"]
        self._hyper_for: tuple[object, object] | None = None
        self._active, self._paused = b["active"], False
        self._out = (i["action"], f["delta"], i["winner"])

    def _hyper(self) -> None:
        """Pack the scalar settings for the kernel (again whenever a stage got a new config)."""
        c, a = self.clustering.cfg, self.actor_critic.cfg
        if self._hyper_for is not None and self._hyper_for[0] is c and self._hyper_for[1] is a:
            return  # identity, not equality: comparing two dataclasses field by field costs more
        self._fa.views["hyper"][:] = (
            c.clip_obs, len(self.clustering.layers), self.clustering.shapes[0][1], 1.0 / c.tau_i,
            c.trace_on == "eligible", c.learn, c.eta_td, c.td_input == "stored", c.td_clip,
            a.gamma, a.critic_lr, a.actor_lr, 1.0 / a.tau_c, 1.0 / a.tau_a, a.trace_gamma,
            c.td_layers == "last", c.winner_rule == "nearest")
        self._hyper_for = (c, a)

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
        self._hyper()
        if active is not None:
            self._active[:] = active
            self._paused = True
        elif self._paused:  # all active again
            self._active[:] = True
            self._paused = False
        fa, ia, ba = self._fa, self._ia, self._ba
        status = fused_step(obs, reward, terminated, truncated, self.actor_critic._draw(active),
                            fa.buf, fa.layout, ia.buf, ia.layout, ba.buf, ba.layout)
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
