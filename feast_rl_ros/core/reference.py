"""The paper's agent in plain numpy, top to bottom: the oracle the compiled learner is tested on.

One agent, no batch axis, no numba, no shared buffers: each equation of the paper is one
function named after its symbols, and each reading of what the paper leaves open is an argument,
the very fields of :class:`~feast_rl_ros.core.clustering.ClusteringConfig`,
:class:`~feast_rl_ros.core.actor_critic.ActorCriticConfig` and
:class:`~feast_rl_ros.envs.EnvConfig` (README, "Readings").  ``test/unit/test_reference.py``
checks that the batched, fused kernel of :class:`~feast_rl_ros.core.agent.Agent` (what
``feast-rl train`` runs) gives the same winners, TD errors, actions and weights, step for step,
over whole episodes.  Nothing here decides a stored run's numbers (it is not part of the code
version, :mod:`feast_rl_ros.experiments.versions`).

It draws from the same random streams as the learner, so that equal means equal: the initial
weights and thresholds from ``default_rng([seed, 1])`` (each layer's weights, then its
thresholds), the exploration noise from ``default_rng([seed, 2])`` in blocks of 1024 steps of
(action groups, 2) uniforms, one row per step.  It keeps two approximations the learner makes,
because they change numbers: actor-critic traces below :data:`TRACE_FLOOR` are dropped to 0, and
neuron traces below ``td_trace_floor`` are not modulated.

One step (Fig. 6, in the order of the lock-step ROS pipeline):

1. the observation, scaled to [0, 1], goes through the clustering layers (eqs. 1-6): distances,
   eligibility, winner, adaptation or threshold opening, neuron traces;
2. the actor-critic (eqs. 7-12): TD error of the transition into the new winner with the traces
   as they stood, critic and actor updates, trace decay, the next action and its traces;
3. TD modulation of the clustering layers by |delta| (eqs. 13-14);
4. at an episode's end: neuron and synaptic traces cleared, schedules advanced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..envs import EnvConfig, end_flags, make_env
from .actor_critic import ActorCriticConfig
from .clustering import ClusteringConfig

TRACE_FLOOR = 1e-6
"""Actor-critic traces below this are set to 0 (as the learner's live-trace list does)."""
NOISE_BLOCK = 1024
"""Exploration draws are taken from the generator in blocks of this many steps."""


# -- Table 3: schedules ------------------------------------------------------------------------

def scheduled(v0: float, factor: float, decay_time: float, clock: float, form: str) -> float:
    """``v0`` on its way to ``v0 * factor`` (Table 3's "decay factor" and "decay time") at
    ``clock``: in a straight line, geometrically or in one step, held after the decay time."""
    frac = 1.0 if decay_time <= 0 else min(clock / decay_time, 1.0)
    if form == "linear":
        return v0 * (1.0 - (1.0 - factor) * frac)
    if form == "exponential":
        if factor <= 0:
            return 0.0 if frac >= 1.0 else v0 * math.exp(math.log(1e-300) * frac)
        return v0 * factor ** frac
    if form == "step":
        return v0 * factor if frac >= 1.0 else v0
    raise ValueError(f"unknown decay form {form!r}")


# -- section 2.1: the clustering layers (eqs. 1-6) ---------------------------------------------

@dataclass
class Layer:
    """One clustering layer of ``G`` WTA groups of ``n`` neurons over ``d``-dimensional inputs."""

    w: np.ndarray            # (G, n, d) weights w_i
    theta: np.ndarray        # (G, n) thresholds theta_i
    c: np.ndarray = field(init=False)         # (G, n) neuron traces c_i (eqs. 13-14)
    x_c: np.ndarray = field(init=False)       # (G, n, d) the input that last set each trace
    c_before: np.ndarray = field(init=False)  # c and x_c as they stood before this step
    x_c_before: np.ndarray = field(init=False)
    wins: np.ndarray = field(init=False)      # (G, n) spike counts
    x: np.ndarray = field(init=False)         # (G, d) the latest input
    winner: np.ndarray = field(init=False)    # (G,) the latest winners
    eligible: np.ndarray = field(init=False)  # (G,) whether each winner was eligible

    def __post_init__(self) -> None:
        g, n, d = self.w.shape
        self.c, self.c_before = np.zeros((g, n)), np.zeros((g, n))
        self.x_c, self.x_c_before = self.w.copy(), self.w.copy()
        self.wins = np.zeros((g, n), dtype=np.int64)
        self.x = np.zeros((g, d))
        self.winner = np.zeros(g, dtype=np.int64)
        self.eligible = np.zeros(g, dtype=np.bool_)


def v_of(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Eq. (1): ``v_i = ||w_i - x||`` for every neuron of a group (``w``: (n, d), ``x``: (d,))."""
    return np.sqrt(((w - x) ** 2).sum(axis=1))


def wta(v: np.ndarray, theta: np.ndarray, winner_rule: str) -> tuple[int, bool]:
    """Eq. (2): the winner of a group and whether it is eligible (``v_i < theta_i``).

    ``eligible``: the eligible neuron of least ``v``, or, if none is, the nearest neuron, not
    eligible (the text); ``nearest``: the nearest neuron, eligible only if ``v < theta`` (eq. 2 as
    a minimum over all neurons).  Ties go to the lowest index."""
    nearest = int(np.argmin(v))
    if winner_rule == "nearest":
        return nearest, bool(v[nearest] < theta[nearest])
    eligible = v < theta
    if not eligible.any():
        return nearest, False
    return int(np.argmin(np.where(eligible, v, np.inf))), True


def delta_theta(v_i: float, theta_i: float) -> float:
    """Eq. (3): ``Delta theta_i = v_i - theta_i``."""
    return v_i - theta_i


def delta_w(x: np.ndarray, w_i: np.ndarray) -> np.ndarray:
    """Eq. (4): ``Delta w_i = x - w_i``."""
    return x - w_i


def layer_step(layer: Layer, x: np.ndarray, eta: float, eta_th: float, theta_open: float,
               cfg: ClusteringConfig, learning: bool) -> None:
    """Eqs. (1)-(6) for every group of ``layer`` on input ``x`` (G, d), with the neuron traces.

    Each eligible winner adapts (eq. 5: ``theta_i += eta_th * Delta theta_i``; eq. 6:
    ``w_i += eta * Delta w_i``); a group with no eligible neuron opens its thresholds by
    ``theta_open`` (``theta_open_scope: group``), or opens every threshold of the layer once
    (``layer``) after all groups chose.  Neuron traces decay with ``tau_i`` and are set to 1 on
    the eligible winner (``trace_on: winner``) or every eligible neuron (``eligible``)."""
    layer.x = x.copy()
    if not learning:  # the winners only
        for g in range(len(x)):
            layer.winner[g], layer.eligible[g] = wta(v_of(layer.w[g], x[g]), layer.theta[g],
                                                     cfg.winner_rule)
        return
    layer.c_before, layer.x_c_before = layer.c.copy(), layer.x_c.copy()
    layer.c = layer.c - layer.c / cfg.tau_i
    adapt = cfg.plasticity
    closed = False
    for g in range(len(x)):
        v = v_of(layer.w[g], x[g])
        i, eligible = wta(v, layer.theta[g], cfg.winner_rule)
        layer.winner[g], layer.eligible[g] = i, eligible
        spiking = np.flatnonzero(v < layer.theta[g]) if cfg.trace_on == "eligible" else \
            (np.array([i]) if eligible else np.array([], dtype=np.int64))
        layer.c[g, spiking] = 1.0
        layer.x_c[g, spiking] = x[g]
        if eligible and adapt:
            layer.theta[g, i] += eta_th * delta_theta(v[i], layer.theta[g, i])  # eq. (5)
            layer.w[g, i] += eta * delta_w(x[g], layer.w[g, i])                 # eq. (6)
        elif not eligible and adapt:
            if cfg.theta_open_scope == "layer":
                closed = True
            else:
                layer.theta[g] += theta_open
        layer.wins[g, i] += 1
    if closed:
        layer.theta += theta_open


def multi_hot(layer: Layer) -> np.ndarray:
    """The winners of a layer as one binary vector (1, G * n): the next layer's input."""
    g, n, _ = layer.w.shape
    out = np.zeros((1, g * n))
    out[0, np.arange(g) * n + layer.winner] = 1.0
    return out


# -- eqs. 13-14: TD modulation -----------------------------------------------------------------

def td_modulate(layer: Layer, delta: float, eta_td: float, cfg: ClusteringConfig) -> None:
    """Eqs. (13)-(14): every neuron with a trace ``c_i >= td_trace_floor`` moves as the
    unsupervised rule would, scaled by ``eta_td * |delta| * c_i`` (at most 1 with ``td_clip``),
    towards the input that set its trace (``td_input: stored``) or the latest (``current``), with
    the traces after this step's winner set its own (``td_timing: after``) or before (``before``)."""
    s = eta_td * abs(delta)
    if s == 0.0:
        return
    before = cfg.td_timing == "before"
    c = layer.c_before if before else layer.c
    stored = layer.x_c_before if before else layer.x_c
    for g in range(layer.w.shape[0]):
        for i in range(layer.w.shape[1]):
            if c[g, i] < cfg.td_trace_floor or c[g, i] <= 0.0:
                continue
            f = s * c[g, i]
            if cfg.td_clip:
                f = min(f, 1.0)
            x = stored[g, i] if cfg.td_input == "stored" else layer.x[g]
            v = float(np.sqrt(((x - layer.w[g, i]) ** 2).sum()))
            layer.theta[g, i] += f * delta_theta(v, layer.theta[g, i])  # eq. (13)
            layer.w[g, i] += f * delta_w(x, layer.w[g, i])              # eq. (14)


# -- section 2.2: the actor-critic layer (eqs. 7-12) -------------------------------------------

@dataclass
class ActorCritic:
    """Critic weights ``w_v`` (H,), actor weights ``w_a`` (K, A, H), their traces, and the open
    transition (the previous hidden state ``j`` and actions)."""

    w_v: np.ndarray
    w_a: np.ndarray
    c_c: np.ndarray
    c_a: np.ndarray
    prev_j: int = 0
    prev_a: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    has_prev: bool = False


def td_error(r: float, v_next: float, v_t: float, gamma: float) -> float:
    """Eq. (10): ``delta = r(t+1) + gamma V(t+1) - V(t)``."""
    return r + gamma * v_next - v_t


def decay(c: np.ndarray, tau: float, gamma: float, trace_gamma: bool) -> np.ndarray:
    """Eqs. (8)-(9): ``c(t+1) = c(t) - c(t) / tau`` (times gamma with ``trace_gamma``)."""
    out = c - c / tau
    return out * gamma if trace_gamma else out


def choose(w_a_j: np.ndarray, n_actions: int, epsilon: float, u: np.ndarray, explore: bool) -> int:
    """Eq. (7): with probability ``epsilon`` a uniform action, else ``argmax_i w_ij`` with ties
    broken uniformly; ``u``: two uniform draws (the test, and the pick)."""
    if explore and u[0] < epsilon:
        return min(int(u[1] * n_actions), n_actions - 1)
    q = w_a_j[:n_actions]
    ties = np.flatnonzero(q == q.max())
    return int(ties[min(int(u[1] * len(ties)), len(ties) - 1)])


def actor_critic_step(ac: ActorCritic, j: int, r: float, terminated: bool, ended: bool,
                      epsilon: float, u: np.ndarray, n_actions: list[int],
                      cfg: ActorCriticConfig, learning: bool) -> tuple[float, np.ndarray | None]:
    """Eqs. (7)-(12) for the new hidden state ``j`` and the reward ``r`` of the transition into
    it; returns the TD error (0 at an episode's first step) and the actions (None at its end).

    The TD error uses ``V(t+1) = 0`` after a true terminal state; the updates use the traces as
    they stood (eqs. 11-12), which then decay (eqs. 8-9); the new action's traces are set to 1.
    With learning off nothing changes but the open transition, and actions are greedy."""
    delta = 0.0
    if ac.has_prev:
        delta = td_error(r, 0.0 if terminated else ac.w_v[j], ac.w_v[ac.prev_j], cfg.gamma)
        if learning:
            ac.w_v += ac.c_c * cfg.critic_lr * delta  # eq. (11)
            ac.w_a += ac.c_a * cfg.actor_lr * delta   # eq. (12)
            ac.c_c = decay(ac.c_c, cfg.tau_c, cfg.gamma, cfg.trace_gamma)
            ac.c_a = decay(ac.c_a, cfg.tau_a, cfg.gamma, cfg.trace_gamma)
            dead = np.maximum(ac.c_c, ac.c_a.max(axis=(0, 1))) < TRACE_FLOOR
            ac.c_c[dead] = 0.0
            ac.c_a[:, :, dead] = 0.0
    if ended:
        if learning:
            ac.c_c[:] = 0.0
            ac.c_a[:] = 0.0
        ac.has_prev = False
        return delta, None
    if learning:
        ac.c_c[j] = 1.0
    actions = np.array([choose(ac.w_a[k, :, j], n, epsilon, u[k], learning)
                        for k, n in enumerate(n_actions)], dtype=np.int64)
    if learning:
        ac.c_a[np.arange(len(n_actions)), actions, j] = 1.0
    ac.prev_j, ac.prev_a, ac.has_prev = j, actions, True
    return delta, actions


# -- the whole agent (Fig. 6) ------------------------------------------------------------------

@dataclass
class StepRecord:
    """What one step gave: the last layer's winner, the TD error and the actions (None at an
    episode's end)."""

    winner: int
    delta: float
    actions: np.ndarray | None


class ReferenceAgent:
    """The proposed network for one agent, seeded by ``clustering.seed`` (initial weights and
    thresholds) and ``actor_critic.seed`` (exploration)."""

    def __init__(self, clustering: ClusteringConfig, actor_critic: ActorCriticConfig, obs_dim: int,
                 n_actions: list[int]) -> None:
        self.cc, self.ac_cfg, self.n_actions = clustering, actor_critic, list(n_actions)
        self.low = np.asarray(clustering.obs_low, float) if clustering.obs_low else None
        self.high = np.asarray(clustering.obs_high, float) if clustering.obs_high else None
        rng = np.random.default_rng([clustering.seed, 1])
        groups, dim = (obs_dim, 1) if clustering.per_dimension else (1, obs_dim)
        self.layers: list[Layer] = []
        prev_groups = 0
        for i, n in enumerate(clustering.n_neurons):
            if i == 0:
                w_high = 1.0
            else:
                w_high = clustering.hidden_w_init if clustering.hidden_w_init >= 0 else \
                    1.0 / clustering.n_neurons[i - 1]
            if i == 0 and clustering.w_init == "center":
                w = np.full((groups, n, dim), 0.5 * w_high)
            else:
                w = rng.uniform(0.0, w_high, size=(groups, n, dim))
            diameter = math.sqrt(dim) if i == 0 else math.sqrt(2.0 * prev_groups)
            theta_high = clustering.theta_init * (
                diameter if clustering.theta_init_mode == "diameter" else 1.0)
            theta = rng.uniform(0.0, theta_high, size=(groups, n)) if theta_high > 0 else \
                np.zeros((groups, n))
            self.layers.append(Layer(w, theta))
            prev_groups = groups
            groups, dim = 1, groups * n
        hidden, amax = clustering.n_neurons[-1], max(self.n_actions)
        assert hidden <= 4096, "the learner keeps at most 4096 live traces; this oracle does not"
        self.ac = ActorCritic(w_v=np.full(hidden, float(actor_critic.init_value)),
                              w_a=np.zeros((len(self.n_actions), amax, hidden)),
                              c_c=np.zeros(hidden), c_a=np.zeros((len(self.n_actions), amax, hidden)))
        self._noise_rng = np.random.default_rng([actor_critic.seed, 2])
        self._noise = np.zeros((NOISE_BLOCK, len(self.n_actions), 2))
        self._noise_pos = NOISE_BLOCK
        self.episodes = 0       # finished episodes (the episode clock of every schedule)
        self.steps = 0          # learned steps (the step clock)
        self.episode_steps = 0  # steps of the current episode (epsilon_restart: episode)

    # the schedules (Table 3) at this step
    def rates(self) -> tuple[float, float, float, float]:
        """eta, eta_th, theta_open and eta_td at this step's clock."""
        c = self.cc
        clock = self.steps if c.decay_unit == "step" else self.episodes
        eta_th = c.eta if c.eta_th < 0 else c.eta_th
        return (scheduled(c.eta, c.eta_decay_factor, c.eta_decay_episodes, clock, c.decay_mode),
                scheduled(eta_th, c.eta_decay_factor, c.eta_decay_episodes, clock, c.decay_mode),
                scheduled(c.theta_open, c.theta_open_decay_factor, c.theta_open_decay_episodes,
                          clock, c.decay_mode),
                scheduled(c.eta_td, c.eta_td_decay_factor, c.eta_td_decay_episodes, clock,
                          c.decay_mode))

    def epsilon(self) -> float:
        """Eq. (7)'s epsilon: from 1 to epsilon_min, over the run or within each episode."""
        c = self.ac_cfg
        if c.epsilon_restart == "episode":
            clock = self.episode_steps
        else:
            clock = self.steps if c.epsilon_decay_unit == "step" else self.episodes
        form = "linear" if c.epsilon_min <= 0 and c.epsilon_decay_mode == "exponential" else \
            c.epsilon_decay_mode
        return scheduled(1.0, c.epsilon_min, c.epsilon_decay_episodes, clock, form)

    def _draw(self) -> np.ndarray:
        if self._noise_pos >= NOISE_BLOCK:
            self._noise = self._noise_rng.random((NOISE_BLOCK, len(self.n_actions), 2))
            self._noise_pos = 0
        self._noise_pos += 1
        return self._noise[self._noise_pos - 1]

    def scale(self, obs: np.ndarray) -> np.ndarray:
        """Each dimension from [obs_low, obs_high] to [0, 1] (clipped with ``clip_obs``)."""
        x = np.asarray(obs, dtype=np.float64)
        if self.low is None:
            return x
        z = (x - self.low) / (self.high - self.low)
        return np.clip(z, 0.0, 1.0) if self.cc.clip_obs else z

    def step(self, obs: np.ndarray, r: float, terminated: bool, truncated: bool,
             learning: bool = True) -> StepRecord:
        """One step of Fig. 6 on observation ``obs`` and the reward and end of the transition
        into it (0 and False at an episode's first observation)."""
        c = self.cc
        ended = terminated or truncated
        eta, eta_th, theta_open, eta_td = self.rates()
        epsilon = self.epsilon()
        u = self._draw()
        x = self.scale(obs)
        first = self.layers[0]
        inp = x.reshape(first.w.shape[0], first.w.shape[2])
        for i, layer in enumerate(self.layers):  # eqs. (1)-(6)
            if i > 0:
                inp = multi_hot(self.layers[i - 1])
            layer_step(layer, inp, eta, eta_th, theta_open, c, learning)
        j = int(self.layers[-1].winner[0])
        delta, actions = actor_critic_step(self.ac, j, r, terminated, ended, epsilon, u,
                                           self.n_actions, self.ac_cfg, learning)  # eqs. (7)-(12)
        if learning and c.plasticity and c.eta_td > 0:  # eqs. (13)-(14)
            for layer in self.layers[-1:] if c.td_layers == "last" else self.layers:
                td_modulate(layer, delta, eta_td, c)
        if learning:
            self.steps += 1
            self.episode_steps = 0 if ended else self.episode_steps + 1
            if ended:
                for layer in self.layers:
                    layer.c[:] = 0.0
                self.episodes += 1
        return StepRecord(j, delta, actions)


# -- the episode loop --------------------------------------------------------------------------

@dataclass
class Episode:
    """One episode: its steps, its length and return (the env's own rewards), how it ended, and
    a copy of the agent's weights and thresholds after its last step."""

    steps: list[StepRecord]
    length: int
    ret: float
    terminated: bool
    state: dict[str, np.ndarray]


def snapshot(agent: ReferenceAgent) -> dict[str, np.ndarray]:
    """Copies of every weight and threshold, the spike counts, the scheduled values."""
    out = {f"layer{i}.{k}": getattr(layer, k).copy() for i, layer in enumerate(agent.layers)
           for k in ("w", "theta", "wins")}
    out.update({"w_v": agent.ac.w_v.copy(), "w_a": agent.ac.w_a.copy(),
                "rates": np.array(agent.rates()), "eps": np.array(agent.epsilon())})
    return out


def run_episodes(agent: ReferenceAgent, env_cfg: EnvConfig, episodes: int,
                 learning: list[bool] | None = None) -> list[Episode]:
    """``episodes`` episodes of a gymnasium env made from ``env_cfg`` (seeded ``env_cfg.seed`` at
    the first reset), the plain loop: reset, then step until the episode ends.  The reward of a
    terminated step is replaced by ``terminal_reward`` with ``replace_terminal_reward``, and a
    time limit is a true terminal state with ``time_limit: terminal`` (as the learner's envs).
    ``learning[n]``: the learning switch at the agent's ``n``-th step (default on)."""
    env = make_env(env_cfg)
    out: list[Episode] = []
    n = 0
    obs, _ = env.reset(seed=env_cfg.seed)
    for _ in range(episodes):
        r, terminated, truncated, length, ret, steps = 0.0, False, False, 0, 0.0, []
        while True:
            on = True if learning is None else learning[n]
            rec = agent.step(obs, r, terminated, truncated, on)
            steps.append(rec)
            n += 1
            if terminated or truncated:
                break
            a = int(rec.actions[0]) if len(agent.n_actions) == 1 else rec.actions
            obs, r, te, tr, _ = env.step(a)
            length, ret = length + 1, ret + float(r)
            if env_cfg.replace_terminal_reward and te:
                r = env_cfg.terminal_reward
            terminated, truncated = end_flags(env_cfg, te, tr)
        out.append(Episode(steps, length, ret, terminated, snapshot(agent)))
        obs, _ = env.reset()
    env.close()
    return out
