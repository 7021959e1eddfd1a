"""The two stages of the proposed agent, with explicit state (paper Fig. 6).

* :class:`ClusteringStage` turns an observation into the winner spike of its last layer
  (eqs. 1-6) and applies the broadcast TD error to its neuron traces (eqs. 13-14);
* :class:`ActorCriticStage` turns a winner spike and a reward into the TD error and an action
  (eqs. 7-12).

They mirror the paper's signal flow and the two learning ROS nodes; :class:`~feast_rl_ros.core.agent.Agent`
composes them.  Every array has a leading batch axis over independent agents; agent ``b`` of a
batch seeded ``seed`` is bit-identical to a single agent seeded ``seed + b``.  Each stage keeps
its scalar settings in a record (:mod:`feast_rl_ros.core.hyper`) that its kernels read; setting
``cfg`` or ``learning`` refills it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from . import hyper
from .actor_critic import LIVE_CAP, ActorCriticConfig, ActorCriticState, ac_step, init_actor_critic
from .clustering import (
    ClusteringConfig,
    LayerState,
    init_layer,
    layer_step,
    multi_hot,
    probe_winners,
    scale_observation,
)
from .modulation import td_modulate
from .params import ParamError, ParamInfo, param_fields
from .schedules import ETA, ETA_TD, ETA_TH, THETA_OPEN, advance_clocks, fill_epsilon, fill_rates
from .state_checks import check_actor_critic_state, check_clustering_state, check_shapes

CLUSTERING_STREAM = 1
ACTOR_CRITIC_STREAM = 2
NOISE_BLOCK = 1024


class StateError(ValueError):
    """A step that would have made the learner's state non-finite; the state was kept."""


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), stream])


def _structural_change(old: Any, new: Any) -> list[str]:
    infos: dict[str, tuple[dataclasses.Field, ParamInfo]] = param_fields(type(old))
    return [n for n, (_, info) in infos.items()
            if not info.live and getattr(old, n) != getattr(new, n)]


class _Stage:
    """What both stages share: the settings record, the learning switch, the finiteness guard."""

    guard = False
    """With ``guard`` a step that would leave a non-finite weight or threshold is undone and
    raises :class:`StateError` (the nodes set it; in-process training does not pay for it)."""

    hp: np.ndarray

    @property
    def learning(self) -> bool:
        """False: nothing is learned (no weight, threshold, trace or schedule changes) and
        actions are greedy; True again resumes from the state as it was."""
        return bool(self.hp[0]["update"])

    @learning.setter
    def learning(self, on: bool) -> None:
        self.hp[0]["update"] = bool(on)

    def state_arrays(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _finite_arrays(self) -> list[np.ndarray]:
        raise NotImplementedError

    def _guarded(self, fn: Callable[[], Any], what: str) -> Any:
        if not self.guard:
            return fn()
        saved = self._snapshot()
        out = fn()
        if all(np.isfinite(a).all() for a in self._finite_arrays()):
            return out
        self._restore(saved)
        raise StateError(f"{what} would make the learner's state non-finite; refused, state kept")

    def _snapshot(self) -> dict[str, Any]:
        return {k: v.copy() for k, v in self.state_arrays().items()}

    def _restore(self, saved: dict[str, Any]) -> None:
        for k, v in self.state_arrays().items():
            v[...] = saved[k]


class ClusteringStage(_Stage):
    """Clustering layers of one or many agents (paper section 2.1 and eqs. 13-14).

    ``obs_dim`` is the observation size; ``batch`` the number of independent agents, seeded
    ``cfg.seed + b``.
    """

    def __init__(self, cfg: ClusteringConfig, obs_dim: int, batch: int = 1) -> None:
        cfg.validate()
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
        self._cfg = cfg
        per_agent = [self._init_agent(cfg.seed + b) for b in range(batch)]
        n_fields = len(LayerState._fields)
        self.layers: list[LayerState] = [
            LayerState(*(np.concatenate([a[i][f] for a in per_agent]) for f in range(n_fields)))
            for i in range(len(self.shapes))
        ]
        self.episode = np.zeros(batch, dtype=np.int64)
        self.steps = np.zeros(batch, dtype=np.int64)  # learned steps: the clock of decay_unit: step
        self._all = np.ones(batch, dtype=np.bool_)
        self.inputs = [np.zeros((batch, g, d)) for g, _, d in self.shapes]
        self.rates = np.zeros((4, batch))  # rows schedules.ETA ... of each agent (in place)
        self.hp = hyper.new_record()
        self.cfg = cfg

    @property
    def cfg(self) -> ClusteringConfig:
        return self._cfg

    @cfg.setter
    def cfg(self, cfg: ClusteringConfig) -> None:
        self._cfg = cfg
        hyper.fill_clustering(self.hp, cfg, len(self.shapes), self.shapes[0][1])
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
            out.append(init_layer(rng, 1, g, n, d, w_high, self.theta_high(i),
                                  center=self.cfg.w_init == "center" and i == 0))
        return out

    def theta_high(self, layer: int) -> float:
        """Initial thresholds of ``layer`` are uniform in [0, this]: ``theta_init``, times the
        largest distance between two of the layer's inputs with ``theta_init_mode: diameter``
        (sqrt(d) in [0, 1]^d; sqrt(2 G) between two multi-hot codes of G groups)."""
        c = self.cfg
        if c.theta_init_mode == "absolute":
            return c.theta_init
        diameter = np.sqrt(self.shapes[0][2]) if layer == 0 else \
            np.sqrt(2.0 * self.shapes[layer - 1][0])
        return float(c.theta_init * diameter)

    @property
    def n_hidden(self) -> int:
        """Neurons of the last layer: the actor-critic layer's hidden states."""
        return self.shapes[-1][1]

    def _update_rates(self) -> None:
        """Scheduled eta, eta_th, theta_open and eta_td of every agent at its clock (Table 3,
        :mod:`~feast_rl_ros.core.schedules`)."""
        fill_rates(self.rates, self.episode, self.steps, self.hp, self._all)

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
        return self._guarded(lambda: self._step(obs, active), "this observation")

    def _step(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        learning = self.learning
        if learning and self.hp[0]["decay_per_step"]:
            fill_rates(self.rates, self.episode, self.steps, self.hp, active)
        eta, eta_th, theta_open = self.rates[ETA], self.rates[ETA_TH], self.rates[THETA_OPEN]
        x = self.scale(obs)
        g0, _, d0 = self.shapes[0]
        self.inputs[0][...] = x.reshape(self.batch, g0, d0)
        for i, layer in enumerate(self.layers):
            if i > 0:
                multi_hot(self.layers[i - 1].winner, self.shapes[i - 1][1], self.inputs[i])
            layer_step(layer.w, layer.theta, layer.trace, layer.x_trace, layer.wins, layer.winner,
                       layer.eligible, layer.trace_prev, layer.x_trace_prev, self.inputs[i], eta,
                       eta_th, theta_open, self.hp, active)
        if learning:
            self.steps[active] += 1
        return self.layers[-1].winner[:, 0].copy()

    def first_layer_winners(self) -> np.ndarray:
        """(B, G) winners of every group of the first layer (the multi-hot code of Fig. 6)."""
        return self.layers[0].winner

    def winners(self, obs: np.ndarray, agent: int = 0) -> np.ndarray:
        """The last layer's winner for each of ``P`` observations (P, D) under agent ``agent``'s
        current weights and thresholds, without learning or touching any state (a probe of the
        representation)."""
        x = self.scale(np.asarray(obs, dtype=np.float64))
        g0, _, d0 = self.shapes[0]
        inp = x.reshape(len(x), g0, d0)
        nearest = self.cfg.winner_rule == "nearest"
        prev = np.zeros((len(x), 0), dtype=np.int64)  # the previous layer's winners per group
        for i, (layer, (groups, _, _)) in enumerate(zip(self.layers, self.shapes, strict=True)):
            if i > 0:
                g_prev, n_prev, _ = self.shapes[i - 1]
                inp = np.zeros((len(x), 1, g_prev * n_prev))  # multi-hot, as multi_hot()
                for g in range(g_prev):
                    inp[np.arange(len(x)), 0, g * n_prev + prev[:, g]] = 1.0
            prev = np.stack([probe_winners(layer.w[agent, g], layer.theta[agent, g], inp[:, g],
                                           nearest) for g in range(groups)], axis=1)
        win = prev[:, 0]
        return win

    def modulate(self, delta: np.ndarray, active: np.ndarray | None = None) -> None:
        """Apply the broadcast TD error (B,) to every layer (eqs. 13-14)."""
        delta = np.asarray(delta, dtype=np.float64).reshape(self.batch)
        if not np.all(np.isfinite(delta)):
            raise ValueError("TD error contains NaN or infinity")
        if not self.hp[0]["td_on"] or not self.learning:
            return
        if active is None:
            active = np.ones(self.batch, dtype=np.bool_)
        self._guarded(lambda: self._modulate(delta, active), "this TD error")

    def _modulate(self, delta: np.ndarray, active: np.ndarray) -> None:
        first = len(self.layers) - 1 if self.hp[0]["td_last_only"] else 0
        for layer, x in list(zip(self.layers, self.inputs, strict=True))[first:]:
            td_modulate(layer.w, layer.theta, layer.trace, layer.x_trace, layer.trace_prev,
                        layer.x_trace_prev, x, delta, self.rates[ETA_TD], self.hp, active)

    def end_episode(self, ended: np.ndarray) -> None:
        """Agents with ``ended[b]`` finished an episode: clear neuron traces, advance schedules
        (nothing while learning is off)."""
        ended = np.asarray(ended, dtype=np.bool_)
        if not ended.any() or not self.learning:
            return
        for layer in self.layers:
            layer.trace[ended] = 0.0
        self.episode[ended] += 1
        self._update_rates()

    def drop_open_episode(self, which: np.ndarray) -> None:
        """Agents with ``which[b]`` abandon the episode in progress (a run stopped mid-episode and
        resumed from a fresh reset): their neuron traces are cleared, schedules stay."""
        for layer in self.layers:
            layer.trace[np.asarray(which, dtype=np.bool_)] = 0.0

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

    # -- checkpointing -------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {"episode": self.episode, "steps": self.steps}
        for i, layer in enumerate(self.layers):
            for name, arr in layer._asdict().items():
                out[f"layer{i}.{name}"] = arr
        return out

    def _finite_arrays(self) -> list[np.ndarray]:
        return [a for layer in self.layers for a in (layer.w, layer.theta)]

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Copy a checkpoint's arrays into the state (in place) after checking every shape, type,
        finiteness and index range (``ValueError`` naming the array; the state is untouched)."""
        arrays = dict(arrays)
        if "steps" not in arrays and "episode" in arrays:  # written before the step clock existed
            arrays["steps"] = np.zeros_like(self.steps)
        for i in range(len(self.layers)):  # written before the snapshot arrays existed
            for new, old in (("trace_prev", "trace"), ("x_trace_prev", "x_trace")):
                if f"layer{i}.{new}" not in arrays and f"layer{i}.{old}" in arrays:
                    arrays[f"layer{i}.{new}"] = arrays[f"layer{i}.{old}"]
        targets = dict(self.state_arrays())
        check_shapes(targets, arrays)
        check_clustering_state(arrays, self.shapes)
        for key, arr in targets.items():
            arr[...] = arrays[key]
        self._update_rates()


class ActorCriticStage(_Stage):
    """Actor-critic layer of one or many agents (paper section 2.2, eqs. 7-12).

    ``n_actions``: actions per action group (several independent groups allowed).
    """

    def __init__(self, cfg: ActorCriticConfig, n_hidden: int, n_actions: list[int] | np.ndarray,
                 batch: int = 1) -> None:
        self.batch = int(batch)
        self.n_hidden = int(n_hidden)
        self.n_actions = np.asarray(n_actions, dtype=np.int64).reshape(-1)
        if self.n_actions.size == 0 or np.any(self.n_actions < 1):
            raise ParamError(f"every action group needs at least one action, got {list(n_actions)}")
        self.state: ActorCriticState = init_actor_critic(batch, n_hidden, self.n_actions,
                                                         cfg.init_value)
        self.episode = np.zeros(batch, dtype=np.int64)
        self.steps = np.zeros(batch, dtype=np.int64)  # learned steps (epsilon_decay_unit: step)
        self.episode_steps = np.zeros(batch, dtype=np.int64)  # steps of this episode (restart)
        self._all = np.ones(batch, dtype=np.bool_)
        self._rngs = [_rng(cfg.seed + b, ACTOR_CRITIC_STREAM) for b in range(batch)]
        self._noise = np.zeros((batch, NOISE_BLOCK, self.n_actions.size, 2))
        self._noise_pos = np.full(batch, NOISE_BLOCK, dtype=np.int64)  # next unused draw per agent
        self._aligned = True  # all agents at the same position (always, unless loaded otherwise)
        self._pos = NOISE_BLOCK  # that position while aligned (``_noise_pos`` is synced on demand)
        self.eps = np.zeros(batch)  # epsilon of each agent (in place)
        self.hp = hyper.new_record()
        self.cfg = cfg
        self._delta = np.zeros(batch)
        self._action = np.zeros((batch, self.n_actions.size), dtype=np.int64)

    @property
    def cfg(self) -> ActorCriticConfig:
        return self._cfg

    @cfg.setter
    def cfg(self, cfg: ActorCriticConfig) -> None:
        self._cfg = cfg
        hyper.fill_actor_critic(self.hp, cfg)
        self._update_epsilon()

    def _update_epsilon(self) -> None:
        """Exploration probability of every agent at its clock (eq. 7,
        :mod:`~feast_rl_ros.core.schedules`)."""
        fill_epsilon(self.eps, self.episode, self.steps, self.episode_steps, self.hp, self._all)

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
        self._guarded(lambda: self._step(winner, reward, terminated, ended, active),
                      "this reward")
        if self.learning:
            advance_clocks(self.steps, self.episode_steps, ended, active)
            done = ended & active
            if done.any():
                self.episode[done] += 1
                self._update_epsilon()
        return self._delta.copy(), self._action.copy()

    def _step(self, winner: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
              ended: np.ndarray, active: np.ndarray) -> None:
        s = self.state
        h = self.hp[0]
        if h["update"] and (h["epsilon_per_step"] or h["epsilon_restart"]):
            fill_epsilon(self.eps, self.episode, self.steps, self.episode_steps, self.hp, active)
        u = self._draw(None if active.all() else active)
        ac_step(s.w_v, s.c_c, s.w_a, s.c_a, s.prev_j, s.prev_a, s.has_prev, s.live, s.n_live, s.slot,
                winner, reward, terminated, ended, self.hp, self.eps, self.n_actions, u, active,
                self._delta, self._action)

    def _finite_arrays(self) -> list[np.ndarray]:
        return [self.state.w_v, self.state.w_a, self._delta]

    def _snapshot(self) -> dict[str, Any]:
        return {**super()._snapshot(), "rng": self.rng_states()}

    def _restore(self, saved: dict[str, Any]) -> None:
        super()._restore(saved)
        self._after_restore()
        for rng, st in zip(self._rngs, saved["rng"], strict=True):
            rng.bit_generator.state = st

    def _after_restore(self) -> None:
        self._aligned = bool(np.all(self._noise_pos == self._noise_pos[0]))
        self._pos = int(self._noise_pos[0])

    def close_episodes(self, n: int = 1) -> None:
        """``n`` episodes ended without their last step (free-running: skipped): clear the traces
        (no TD error across the boundary) and advance the episode schedule by ``n``."""
        s = self.state
        s.has_prev[:] = False
        if not self.learning:
            return
        s.c_c[:] = 0.0
        s.c_a[:] = 0.0
        s.slot[:] = -1
        s.n_live[:] = 0
        self.episode += n
        self.episode_steps[:] = 0
        self._update_epsilon()

    def drop_open_episode(self, which: np.ndarray) -> None:
        """Agents with ``which[b]`` abandon the episode in progress: no TD error across the gap
        (traces cleared, no open transition); schedules stay."""
        s = self.state
        for b in np.flatnonzero(np.asarray(which, dtype=np.bool_)):
            for h in s.live[b, :s.n_live[b]]:
                s.c_c[b, h] = 0.0
                s.c_a[b, :, :, h] = 0.0
                s.slot[b, h] = -1
            s.n_live[b] = 0
            s.has_prev[b] = False
            self.episode_steps[b] = 0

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

    # -- checkpointing -------------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {f"ac.{k}": v for k, v in self.state._asdict().items()}
        out["ac.episode"] = self.episode
        out["ac.steps"] = self.steps
        out["ac.episode_steps"] = self.episode_steps
        if self._aligned:
            self._noise_pos[:] = self._pos
        out["ac.noise"] = self._noise
        out["ac.noise_pos"] = self._noise_pos
        return out

    def rng_states(self) -> list[dict]:
        return [rng.bit_generator.state for rng in self._rngs]

    def load_state_arrays(self, arrays: dict[str, np.ndarray], rng_states: list[dict]) -> None:
        """Copy a checkpoint's arrays and RNG states in (in place) after checking every shape,
        type, finiteness and index range (``ValueError`` naming the array; state untouched)."""
        targets = self.state_arrays()
        arrays = dict(arrays)
        for key in ("ac.steps", "ac.episode_steps"):  # written before the step clocks existed
            if key not in arrays and "ac.episode" in arrays:
                arrays[key] = np.zeros_like(targets[key])
        check_shapes(targets, arrays)
        check_actor_critic_state(arrays, self.n_hidden, self.n_actions, NOISE_BLOCK,
                                 min(self.n_hidden, LIVE_CAP))
        if len(rng_states) != self.batch:
            raise ValueError(f"checkpoint has noise for {len(rng_states)} agents, not {self.batch}")
        rngs = [np.random.Generator(np.random.PCG64()) for _ in rng_states]
        for rng, st in zip(rngs, rng_states, strict=True):
            try:
                rng.bit_generator.state = st
            except (TypeError, ValueError, KeyError) as exc:
                raise ValueError(f"checkpoint's noise generator state is not valid: {exc}") from None
        for key, arr in targets.items():
            arr[...] = arrays[key]
        self._after_restore()
        for rng, st in zip(self._rngs, rng_states, strict=True):
            rng.bit_generator.state = st
        self._update_epsilon()
