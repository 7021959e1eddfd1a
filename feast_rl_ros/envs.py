"""Gymnasium environments for the learner: settings, action mapping and a batch of envs.

Any env with a ``Box`` observation space and a ``Discrete`` or ``MultiDiscrete`` action space
works.  A batch steps ``B`` envs with gymnasium's *next-step* autoreset convention: the step after
an episode ended resets that env and returns its first observation with reward 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from .core.params import ParamError, param


@dataclass
class EnvConfig:
    """The environment side of a preset (the ``env_bridge`` section)."""

    env_id: str = param("CartPole-v1", "gymnasium environment id", live=False)
    seed: int = param(0, "seed of the first reset; later resets continue the env's own RNG",
                      low=0, high=2**31 - 1, live=False)
    max_episode_steps: int = param(0, "time limit per episode (0: the env's registered limit)",
                                   low=0, high=10**9, live=False)
    terminal_reward: float = param(0.0, "reward given on a terminated (not truncated) step when"
                                   " replace_terminal_reward is true", low=-1e6, high=1e6)
    replace_terminal_reward: bool = param(False, "replace the env's reward on terminated steps by"
                                          " terminal_reward (the paper describes a final reward of 0;"
                                          " gymnasium's CartPole gives +1)")
    time_limit: str = param("truncate", "an episode cut by the time limit: 'truncate' bootstraps"
                            " V(t+1) (gymnasium's truncated), 'terminal' treats it as a true end with"
                            " V(t+1) = 0 (old Gym's done)", choices=("truncate", "terminal"),
                            live=False)
    env_modules: str = param("", "comma-separated Python modules an env_id of the form"
                             " 'module:EnvName' may import (nothing else is imported from"
                             " configuration)", live=False)

    def validate(self) -> None:
        check_env_id(self.env_id, self.env_modules)


def check_env_id(env_id: str, env_modules: str = "") -> None:
    """Refuse an id that would import code (``module:Env``) unless ``module`` is listed in
    ``env_modules``; ids of registered envs pass."""
    if ":" not in env_id:
        return
    module = env_id.split(":", 1)[0]
    allowed = {m.strip() for m in env_modules.split(",") if m.strip()}
    if module not in allowed:
        raise ParamError(f"'env_id' {env_id!r} would import the Python module {module!r}; list it"
                         " in 'env_modules' to allow that")


def end_flags(cfg: EnvConfig, terminated: bool, truncated: bool) -> tuple[bool, bool]:
    """(terminated, truncated) of a step under the ``time_limit`` reading."""
    if cfg.time_limit == "terminal" and truncated:
        return True, False
    return terminated, truncated


def make_env(cfg: EnvConfig) -> gym.Env:
    """A single gymnasium env for ``cfg`` (with its time limit)."""
    check_env_id(cfg.env_id, cfg.env_modules)
    kwargs = {"max_episode_steps": cfg.max_episode_steps} if cfg.max_episode_steps else {}
    try:
        return gym.make(cfg.env_id, **kwargs)
    except gym.error.Error as exc:
        raise ParamError(f"'env_id': cannot make {cfg.env_id!r}: {exc}") from None


def action_sizes(space: gym.Space) -> list[int]:
    """Actions per action group: ``[n]`` for Discrete(n), ``nvec`` for MultiDiscrete."""
    if isinstance(space, gym.spaces.Discrete):
        return [int(space.n)]
    if isinstance(space, gym.spaces.MultiDiscrete):
        return [int(n) for n in np.asarray(space.nvec).reshape(-1)]
    raise ParamError(f"action space {space} is not Discrete or MultiDiscrete")


def observation_dim(space: gym.Space) -> int:
    if not isinstance(space, gym.spaces.Box):
        raise ParamError(f"observation space {space} is not a Box")
    return int(np.prod(space.shape))


def finite_bounds(space: gym.spaces.Box) -> tuple[list[float], list[float]] | None:
    """The Box bounds if all are finite, else ``None``."""
    low, high = np.asarray(space.low, float).ravel(), np.asarray(space.high, float).ravel()
    if np.all(np.isfinite(low)) and np.all(np.isfinite(high)):
        return low.tolist(), high.tolist()
    return None


def to_env_action(space: gym.Space, actions: np.ndarray) -> np.ndarray | int:
    """Agent actions (K,) for one env to what ``env.step`` takes."""
    if isinstance(space, gym.spaces.Discrete):
        return int(actions[0]) + int(space.start)
    return np.asarray(actions, dtype=np.int64) + np.asarray(space.start)


class EnvBatch:
    """``B`` environments stepped together, with next-step autoreset.

    ``native=True`` uses the env's own vectorized implementation when gymnasium has one
    (CartPole), but its episodes depend on the batch size, so seed ``s`` of a native batch differs
    from a single run with seed ``s``.  Otherwise env ``b`` is its own env seeded ``seed + b`` at
    its first reset, exactly as a single run with that seed: a gymnasium env, or, for a batch of
    CartPole-v1 or Acrobot-v1 (``compiled``), one slot of a :mod:`feast_rl_ros.compiled_envs`
    batch, which reproduces gymnasium's episodes exactly and steps the whole batch in one call.
    """

    def __init__(self, cfg: EnvConfig, batch: int, native: bool = False,
                 compiled: bool = True) -> None:
        self.cfg = cfg
        self.batch = batch
        self.native = False
        self.compiled = None
        check_env_id(cfg.env_id, cfg.env_modules)
        spec = gym.spec(cfg.env_id)
        from .compiled_envs import COMPILED

        if compiled and not native and batch > 1 and cfg.env_id in COMPILED:
            # exact: the same episodes as one gymnasium env per seed (test_compiled_envs.py)
            self.compiled = COMPILED[cfg.env_id](batch, cfg.max_episode_steps)
            probe = make_env(cfg)
            self.observation_space, self.action_space = probe.observation_space, probe.action_space
            probe.close()
            self._stepping = np.zeros(batch, dtype=np.bool_)
            self._acts = np.zeros(batch, dtype=np.int64)
        elif native and spec.vector_entry_point is not None:
            kwargs = {"max_episode_steps": cfg.max_episode_steps} if cfg.max_episode_steps else {}
            self.venv = gym.make_vec(cfg.env_id, num_envs=batch, vectorization_mode="vector_entry_point",
                                     **kwargs)
            self.native = True
            self.observation_space = self.venv.single_observation_space
            self.action_space = self.venv.single_action_space
        else:
            self.envs = [make_env(cfg) for _ in range(batch)]
            self.observation_space = self.envs[0].observation_space
            self.action_space = self.envs[0].action_space
        self.obs_dim = observation_dim(self.observation_space)
        self.n_actions = action_sizes(self.action_space)
        self._obs = np.zeros((batch, self.obs_dim))
        self._reward = np.zeros(batch)
        self._term = np.zeros(batch, dtype=np.bool_)
        self._trunc = np.zeros(batch, dtype=np.bool_)
        self._prev_end = [False] * batch
        self.ep_len = [0] * batch
        self.ep_ret = [0.0] * batch
        self.steps = 0
        self.finished: list[tuple[int, int, float]] = []
        space = self.action_space
        self._start = int(space.start) if isinstance(space, gym.spaces.Discrete) else \
            np.asarray(space.start)

    def reset(self, resumed: bool = False) -> np.ndarray:
        """First observations (B, D): seeded, or (``resumed``) drawn from the restored RNGs."""
        self._prev_end = [False] * self.batch
        self.ep_len = [0] * self.batch
        self.ep_ret = [0.0] * self.batch
        self.finished = []
        self._reward[:] = 0.0
        self._term[:] = False
        self._trunc[:] = False
        if self.compiled is not None:
            for b in range(self.batch):
                self.compiled.reset(b, None if resumed else self.cfg.seed + b, self._obs)
        elif self.native:
            obs, _ = self.venv.reset(seed=None if resumed else self.cfg.seed)
            self._obs[:] = np.asarray(obs, dtype=np.float64).reshape(self.batch, -1)
        else:
            for b, env in enumerate(self.envs):
                obs, _ = env.reset(seed=None if resumed else self.cfg.seed + b)
                self._obs[b] = np.asarray(obs, dtype=np.float64).ravel()
        return self._obs

    def _generators(self) -> list:
        if self.native:
            return [self.venv.unwrapped]
        return [env.unwrapped for env in self.envs]

    def rng_state(self) -> list[dict]:
        """JSON-able states of the envs' RNGs (for resuming a run; one per env, or one for a
        native vector env)."""
        if self.compiled is not None:
            return [r.bit_generator.state if r is not None else None for r in self.compiled.rngs]
        return [e.np_random.bit_generator.state for e in self._generators()]

    def restore_rng(self, states: list[dict | None]) -> None:
        if self.compiled is not None:
            for b, st in enumerate(states):
                if st is not None:
                    rng = np.random.Generator(np.random.PCG64())
                    rng.bit_generator.state = st
                    self.compiled.rngs[b] = rng
            return
        for e, st in zip(self._generators(), states, strict=False):
            if st is None:
                continue
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = st
            e.np_random = rng

    def step(self, actions: np.ndarray, active: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step every active env with its action row of ``actions`` (B, K); an env whose episode
        ended at the previous step is reset instead (reward 0, next-step autoreset).  Returns
        views that the next call overwrites: (obs, reward, terminated, truncated).  Afterwards
        :attr:`finished` lists ``(env, length, return)`` of the episodes that just ended (the
        env's own rewards, before any terminal-reward replacement)."""
        cfg = self.cfg
        obs_out, rew_out, term_out, trunc_out = self._obs, self._reward, self._term, self._trunc
        prev_end = self._prev_end
        self.finished = []
        if self.compiled is not None:
            stepping, acts = self._stepping, self._acts
            for b in range(self.batch):
                stepping[b] = active[b] and not prev_end[b]
                acts[b] = actions[b, 0]
                if active[b] and prev_end[b]:
                    self.compiled.reset(b, None, obs_out)
                    self._was_reset(b)
            self.compiled.step(acts, stepping, obs_out, rew_out, term_out, trunc_out)
            for b in range(self.batch):
                if stepping[b]:
                    self._stepped(b, float(rew_out[b]), bool(term_out[b] or trunc_out[b]))
        elif self.native:
            acts = actions[:, 0] if len(self.n_actions) == 1 else actions
            obs, rew, term, trunc, _ = self.venv.step(np.where(acts < 0, 0, acts))
            obs_out[:] = np.asarray(obs, dtype=np.float64).reshape(self.batch, -1)
            rew_out[:] = rew
            term_out[:] = term
            trunc_out[:] = trunc
            for b in range(self.batch):
                done = bool(term_out[b] or trunc_out[b])
                if prev_end[b]:  # the vector env reset it in this call
                    self._was_reset(b)
                elif active[b]:
                    self._stepped(b, float(rew_out[b]), done)
                elif done:  # a paused agent's env still steps; its episode ends unrecorded
                    prev_end[b] = True
        else:
            discrete = len(self.n_actions) == 1
            for b, env in enumerate(self.envs):
                if not active[b]:
                    continue
                if prev_end[b]:
                    obs, _ = env.reset()
                    obs_out[b] = obs
                    self._was_reset(b)
                else:
                    a = int(actions[b, 0]) + self._start if discrete else actions[b] + self._start
                    obs, r, te, tr, _ = env.step(a)
                    obs_out[b] = obs
                    rew_out[b], term_out[b], trunc_out[b] = r, te, tr
                    self._stepped(b, float(r), bool(te or tr))
        if cfg.replace_terminal_reward:
            rew_out[term_out] = cfg.terminal_reward
        if cfg.time_limit == "terminal":  # old Gym: a time limit ends the episode for good
            term_out |= trunc_out
            trunc_out[:] = False
        return obs_out, rew_out, term_out, trunc_out

    def _was_reset(self, b: int) -> None:
        """Env ``b`` started a new episode in this step: reward 0, no flags, counters cleared."""
        self._reward[b], self._term[b], self._trunc[b] = 0.0, False, False
        self._prev_end[b] = False
        self.ep_len[b], self.ep_ret[b] = 0, 0.0

    def _stepped(self, b: int, reward: float, done: bool) -> None:
        """Env ``b`` took a step: count it; record the episode if it ended."""
        self.ep_len[b] += 1
        self.ep_ret[b] += reward
        self.steps += 1
        if done:
            self._prev_end[b] = True
            self.finished.append((b, self.ep_len[b], self.ep_ret[b]))

    def close(self) -> None:
        if self.compiled is not None:
            return
        if self.native:
            self.venv.close()
        else:
            for env in self.envs:
                env.close()

