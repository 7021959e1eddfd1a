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
        self._rates: tuple[np.ndarray, np.ndarray, np.ndarray] = self._schedule()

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

    def _schedule(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.cfg
        eta = schedules.decayed(c.eta, c.eta_decay_factor, c.eta_decay_episodes, self.episode,
                                c.decay_mode)
        eta_th = schedules.decayed(c.eta_th_value(), c.eta_decay_factor, c.eta_decay_episodes,
                                   self.episode, c.decay_mode)
        theta_open = schedules.decayed(c.theta_open, c.theta_open_decay_factor,
                                       c.theta_open_decay_episodes, self.episode, c.decay_mode)
        return eta, eta_th, theta_open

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
        eta, eta_th, theta_open = self._rates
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
                       all_eligible, self.cfg.learn, active)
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
        for layer, x in zip(self.layers, self.inputs, strict=True):
            td_modulate(layer.w, layer.theta, layer.trace, layer.x_trace, x, delta,
                        self.cfg.eta_td, stored, self.cfg.td_clip, active)

    def end_episode(self, ended: np.ndarray) -> None:
        """Agents with ``ended[b]`` finished an episode: clear neuron traces, advance schedules."""
        ended = np.asarray(ended, dtype=np.bool_)
        if not ended.any():
            return
        for layer in self.layers:
            layer.trace[ended] = 0.0
        self.episode[ended] += 1
        self._rates = self._schedule()

    def reconfigure(self, cfg: ClusteringConfig) -> None:
        """Take new live hyperparameters (effective at the next step); structural ones must not
        change (``ParamError`` naming them)."""
        cfg.validate()
        changed = _structural_change(self.cfg, cfg)
        if changed:
            raise ParamError(f"{changed} cannot change while running (they fix the layer shapes);"
                             " restart the node with the new value")
        self.cfg = cfg
        self._rates = self._schedule()

    # -- checkpointing -------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {"episode": self.episode}
        for i, layer in enumerate(self.layers):
            for name, arr in layer._asdict().items():
                out[f"layer{i}.{name}"] = arr
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        new_layers = []
        for i, layer in enumerate(self.layers):
            fields = {}
            for name, arr in layer._asdict().items():
                key = f"layer{i}.{name}"
                if key not in arrays:
                    raise ValueError(f"checkpoint has no '{key}'")
                if arrays[key].shape != arr.shape:
                    raise ValueError(f"checkpoint '{key}' has shape {arrays[key].shape}, this"
                                     f" layer needs {arr.shape}")
                fields[name] = np.array(arrays[key], dtype=arr.dtype)
            new_layers.append(LayerState(**fields))
        if arrays["episode"].shape != self.episode.shape:
            raise ValueError(f"checkpoint is for {arrays['episode'].shape[0]} agents, not {self.batch}")
        self.layers = new_layers
        self.episode = np.array(arrays["episode"], dtype=np.int64)
        self._rates = self._schedule()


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
        self._noise_pos = NOISE_BLOCK
        self._eps = self._epsilon()
        self._delta = np.zeros(batch)
        self._action = np.zeros((batch, self.n_actions.size), dtype=np.int64)

    def _epsilon(self) -> np.ndarray:
        c = self.cfg
        return schedules.epsilon(c.epsilon_min, c.epsilon_decay_episodes, self.episode,
                                 c.epsilon_decay_mode)

    @property
    def epsilon(self) -> np.ndarray:
        """Current exploration probability of each agent."""
        return self._eps

    def _draw(self) -> np.ndarray:
        if self._noise_pos >= NOISE_BLOCK:
            for b, rng in enumerate(self._rngs):
                self._noise[b] = rng.random((NOISE_BLOCK, self.n_actions.size, 2))
            self._noise_pos = 0
        u = self._noise[:, self._noise_pos]
        self._noise_pos += 1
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
        u = self._draw()
        ac_step(s.w_v, s.c_c, s.w_a, s.c_a, s.prev_j, s.prev_a, s.has_prev, winner, reward,
                terminated, ended, c.gamma, c.critic_lr, c.actor_lr, 1.0 / c.tau_c, 1.0 / c.tau_a,
                c.trace_gamma, self._eps, self.n_actions, u, active, self._delta, self._action)
        done = ended & active
        if done.any():
            self.episode[done] += 1
            self._eps = self._epsilon()
        return self._delta.copy(), self._action.copy()

    def reconfigure(self, cfg: ActorCriticConfig) -> None:
        """Take new live hyperparameters (effective at the next step)."""
        changed = _structural_change(self.cfg, cfg)
        if changed:
            raise ParamError(f"{changed} cannot change while running; restart with the new value")
        self.cfg = cfg
        self._eps = self._epsilon()

    # -- checkpointing -------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {f"ac.{k}": v for k, v in self.state._asdict().items()}
        out["ac.episode"] = self.episode
        out["ac.noise"] = self._noise
        out["ac.noise_pos"] = np.array(self._noise_pos)
        return out

    def rng_states(self) -> list[dict]:
        return [rng.bit_generator.state for rng in self._rngs]

    def load_state_arrays(self, arrays: dict[str, np.ndarray], rng_states: list[dict]) -> None:
        fields = {}
        for k, v in self.state._asdict().items():
            key = f"ac.{k}"
            if key not in arrays:
                raise ValueError(f"checkpoint has no '{key}'")
            if arrays[key].shape != v.shape:
                raise ValueError(f"checkpoint '{key}' has shape {arrays[key].shape}, this actor-critic"
                                 f" needs {v.shape}")
            fields[k] = np.array(arrays[key], dtype=v.dtype)
        if len(rng_states) != self.batch or arrays["ac.noise"].shape != self._noise.shape:
            raise ValueError("checkpoint noise state does not match this actor-critic")
        self.state = ActorCriticState(**fields)
        self.episode = np.array(arrays["ac.episode"], dtype=np.int64)
        self._noise = np.array(arrays["ac.noise"])
        self._noise_pos = int(arrays["ac.noise_pos"])
        for rng, st in zip(self._rngs, rng_states, strict=True):
            rng.bit_generator.state = st
        self._eps = self._epsilon()


@kernel
def fused_step(obs: np.ndarray, low: np.ndarray, high: np.ndarray, clip: bool,
               n_layers: int, x0: np.ndarray, x1: np.ndarray, n0: int,
               w0: np.ndarray, th0: np.ndarray, tr0: np.ndarray, xt0: np.ndarray, wins0: np.ndarray,
               win0: np.ndarray, el0: np.ndarray,
               w1: np.ndarray, th1: np.ndarray, tr1: np.ndarray, xt1: np.ndarray, wins1: np.ndarray,
               win1: np.ndarray, el1: np.ndarray,
               eta: np.ndarray, eta_th: np.ndarray, theta_open: np.ndarray, trace_decay: float,
               trace_all_eligible: bool, learn: bool, eta_td: float, use_stored: bool,
               td_clip: bool, ac: ActorCriticState, reward: np.ndarray, terminated: np.ndarray,
               truncated: np.ndarray, gamma: float, eta_c: float, eta_a: float, decay_c: float,
               decay_a: float, trace_gamma: bool, eps: np.ndarray, n_actions: np.ndarray,
               u: np.ndarray, active: np.ndarray, delta: np.ndarray, action: np.ndarray,
               ended: np.ndarray, winner: np.ndarray) -> int:
    """:meth:`Agent.step` for one or two clustering layers in a single compiled call: the same
    kernels (:func:`layer_step`, :func:`ac_step`, :func:`td_modulate`) in the same order.

    Returns 0, or 1 (nothing changed) if an observation or a reward of an active agent is not
    finite.
    """
    n_batch, dim = obs.shape
    for b in range(n_batch):
        if active[b]:
            if not np.isfinite(reward[b]):
                return 1
            for k in range(dim):
                if not np.isfinite(obs[b, k]):
                    return 1
    g0 = x0.shape[1]
    d0 = x0.shape[2]
    for b in range(n_batch):
        for k in range(dim):
            z = obs[b, k]
            if low.size > 0:
                z = (z - low[k]) / (high[k] - low[k])
                if clip:
                    z = min(max(z, 0.0), 1.0)
            x0[b, k // d0, k % d0] = z
    layer_step(w0, th0, tr0, xt0, wins0, win0, el0, x0, eta, eta_th, theta_open, trace_decay,
               trace_all_eligible, learn, active)
    if n_layers == 2:
        multi_hot(win0, n0, x1)
        layer_step(w1, th1, tr1, xt1, wins1, win1, el1, x1, eta, eta_th, theta_open, trace_decay,
                   trace_all_eligible, learn, active)
        for b in range(n_batch):
            winner[b] = win1[b, 0]
    else:
        for b in range(n_batch):
            winner[b] = win0[b, 0]
    for b in range(n_batch):
        ended[b] = terminated[b] or truncated[b]
    ac_step(ac.w_v, ac.c_c, ac.w_a, ac.c_a, ac.prev_j, ac.prev_a, ac.has_prev, winner, reward,
            terminated, ended, gamma, eta_c, eta_a, decay_c, decay_a, trace_gamma, eps, n_actions,
            u, active, delta, action)
    if eta_td > 0.0 and learn:
        td_modulate(w0, th0, tr0, xt0, x0, delta, eta_td, use_stored, td_clip, active)
        if n_layers == 2:
            td_modulate(w1, th1, tr1, xt1, x1, delta, eta_td, use_stored, td_clip, active)
    n_ended = 0
    for b in range(n_batch):
        if ended[b] and active[b]:
            n_ended += 1
            for gi in range(g0):
                for i in range(tr0.shape[2]):
                    tr0[b, gi, i] = 0.0
            if n_layers == 2:
                for i in range(tr1.shape[2]):
                    tr1[b, 0, i] = 0.0
        else:
            ended[b] = False
    return 0 if n_ended == 0 else -n_ended


class Agent:
    """The whole proposed network for ``batch`` independent agents (paper Fig. 6).

    :meth:`step` runs, in order: clustering of the new observation, the actor-critic step with
    the reward of the transition into it, and the TD modulation of the clustering layers by the
    TD error just computed, the same order as the lock-step ROS pipeline.
    """

    def __init__(self, clustering: ClusteringConfig, actor_critic: ActorCriticConfig, obs_dim: int,
                 n_actions: list[int], batch: int = 1) -> None:
        self.clustering = ClusteringStage(clustering, obs_dim, batch)
        self.actor_critic = ActorCriticStage(actor_critic, self.clustering.n_hidden, n_actions,
                                             batch)
        self.batch = batch
        self._dims = (batch, obs_dim)
        self._delta = np.zeros(batch)
        self._action = np.zeros((batch, self.actor_critic.n_actions.size), dtype=np.int64)
        self._winner = np.zeros(batch, dtype=np.int64)
        self._ended = np.zeros(batch, dtype=np.bool_)
        self._all = np.ones(batch, dtype=np.bool_)
        cs = self.clustering
        self._low = cs._low if cs._low is not None else np.zeros(0)
        self._high = cs._high if cs._high is not None else np.zeros(0)
        self._fused = len(cs.layers) <= 2

    def step(self, obs: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
             truncated: np.ndarray, active: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One environment step for every agent; returns (actions (B, K), TD error (B,), winner (B,)).

        ``reward``, ``terminated``, ``truncated`` describe the transition that produced ``obs``
        (zeros and false at an episode's first observation).  Where ``terminated | truncated`` the
        returned action is -1 and the episode's traces are cleared.
        """
        if not self._fused:
            return self._step_stages(obs, reward, terminated, truncated, active)
        if obs.shape != self._dims or obs.dtype != np.float64:
            obs = np.asarray(obs, dtype=np.float64)
            if obs.shape != self._dims:
                raise ValueError(f"observation of shape {obs.shape}, expected {self._dims}")
        cs, acs = self.clustering, self.actor_critic
        c, a = cs.cfg, acs.cfg
        l0 = cs.layers[0]
        l1 = cs.layers[1] if len(cs.layers) == 2 else l0
        x1 = cs.inputs[1] if len(cs.layers) == 2 else cs.inputs[0]
        eta, eta_th, theta_open = cs._rates
        status = fused_step(
            obs, self._low, self._high, c.clip_obs, len(cs.layers), cs.inputs[0], x1,
            cs.shapes[0][1], l0.w, l0.theta, l0.trace, l0.x_trace, l0.wins, l0.winner, l0.eligible,
            l1.w, l1.theta, l1.trace, l1.x_trace, l1.wins, l1.winner, l1.eligible,
            eta, eta_th, theta_open, 1.0 / c.tau_i, c.trace_on == "eligible", c.learn, c.eta_td,
            c.td_input == "stored", c.td_clip, acs.state,
            np.asarray(reward, dtype=np.float64).reshape(self.batch),
            np.asarray(terminated, dtype=np.bool_).reshape(self.batch),
            np.asarray(truncated, dtype=np.bool_).reshape(self.batch),
            a.gamma, a.critic_lr, a.actor_lr, 1.0 / a.tau_c, 1.0 / a.tau_a, a.trace_gamma,
            acs._eps, acs.n_actions, acs._draw(), self._all if active is None else active,
            self._delta, self._action, self._ended, self._winner)
        if status == 1:
            raise ValueError("observation or reward contains NaN or infinity")
        if status < 0:
            ended = self._ended
            cs.episode[ended] += 1
            cs._rates = cs._schedule()
            acs.episode[ended] += 1
            acs._eps = acs._epsilon()
        return self._action, self._delta, self._winner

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
