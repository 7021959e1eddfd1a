"""One batch of agents trained in this process: the loop per step that decides a run's numbers.

``seeds`` consecutive seeds run as one batch (a leading axis through the whole learner and one
env per seed), and seed ``s`` gives exactly the episodes of a single run with seed ``s``.  The
loop per step is the paper's signal flow: observation -> clustering -> actor-critic (TD error,
action) -> TD modulation -> env.  :func:`~feast_rl_ros.experiments.runner.train` calls it in this
process or in worker processes (:mod:`~feast_rl_ros.experiments.parallel`).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Preset
from ..core.agent import Agent
from ..core.checkpoint import agent_state, load_agents
from ..envs import EnvBatch, finite_bounds
from .store import RunResult, seed_checkpoint

EpisodeCallback = Callable[[int, int, int, float], None]


def resolve_bounds(preset: Preset, space: Any) -> Preset:
    """Fill empty ``obs_low``/``obs_high`` from the env's Box when it is bounded."""
    c = preset.clustering
    if c.obs_low:
        return preset
    bounds = finite_bounds(space)
    if bounds is None:
        raise ValueError(f"{preset.env.env_id} has unbounded observations: set 'obs_low' and"
                         " 'obs_high' in the preset's clustering section")
    return dataclasses.replace(preset, clustering=dataclasses.replace(
        c, obs_low=bounds[0], obs_high=bounds[1]))


ALGOS = ("proposed", "tac", "random", "ppo")


def algo_of(preset: Preset) -> str:
    """The algorithm a preset file is for: its ``tac`` or ``ppo`` section says so, else the
    proposed agent."""
    for name in ("tac", "ppo"):
        if name in preset.extra:
            return name
    return "proposed"


def check_algo(preset: Preset, algo: str | None) -> str:
    """``algo`` (default: the preset's own), refusing one that would ignore the preset's sections:
    a TAC or PPO preset run as the proposed agent would silently use default clustering."""
    own = algo_of(preset)
    algo = algo or own
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {ALGOS}")
    if own != "proposed" and algo != own:
        raise ValueError(f"{preset.path}: this is a {own.upper()} preset (section '{own}');"
                         f" it cannot run as {algo!r}")
    if algo in ("tac", "ppo") and own != algo:
        raise ValueError(f"{preset.path}: a {algo.upper()} run needs a '{algo}' section (see"
                         f" config/{algo}_*.yaml)")
    return algo


def make_agent(algo: str, preset: Preset, obs_dim: int, n_actions: list[int], batch: int) -> Any:
    """The proposed agent, the TAC baseline or the random agent, all with ``Agent``'s ``step``."""
    if algo == "proposed":
        return Agent(preset.clustering, preset.actor_critic, obs_dim, n_actions, batch)
    if algo == "tac":
        from .baselines.tac import TabularAgent

        if "tac" not in preset.extra:
            raise ValueError(f"{preset.path}: a TAC run needs a 'tac' section (see config/tac_*.yaml)")
        return TabularAgent(preset.extra["tac"][0], preset.actor_critic, obs_dim, n_actions, batch)
    if algo == "random":
        from .baselines.random_agent import RandomAgent

        return RandomAgent(preset.actor_critic, n_actions, batch)
    raise ValueError(f"unknown algorithm {algo!r}; known: {ALGOS}")


STOP_CHECK_EVERY = 1024
"""Steps of a batch between two looks at the stop flag (a cheap check, but not free)."""


def run_batch(preset: Preset, episodes: int, seeds: list[int], native: bool,
               on_episode: EpisodeCallback | None, resume: Path | None,
               algo: str = "proposed", probe: Any = None, stop: Any = None) -> RunResult:
    """Train the consecutive ``seeds`` as one batch in this process.  ``probe``, if given, is
    called as ``probe(agent, b, episodes_done)`` after each episode of agent ``b`` (the
    representation diagnostics); what it returns per agent ends up in ``result.diagnostics``."""
    preset = preset.with_seed(seeds[0])
    batch = len(seeds)
    env = EnvBatch(preset.env, batch, native=native)
    if algo == "proposed":
        preset = resolve_bounds(preset, env.observation_space)
    result = RunResult(seeds=list(seeds), lengths=[[] for _ in seeds], returns=[[] for _ in seeds])
    if resume is not None:
        if algo != "proposed":
            raise ValueError("--resume is for the proposed agent")
        agent, metas = load_agents([seed_checkpoint(resume, s) for s in seeds])
        if agent.clustering.obs_dim != env.obs_dim:
            raise ValueError(f"{resume}: checkpoints are for {agent.clustering.obs_dim}-dimensional"
                             f" observations, {preset.env.env_id} has {env.obs_dim}")
        agent.clustering.reconfigure(dataclasses.replace(
            preset.clustering, seed=agent.clustering.cfg.seed))
        agent.actor_critic.reconfigure(dataclasses.replace(
            preset.actor_critic, seed=agent.actor_critic.cfg.seed))
        result.lengths = [list(map(int, m["lengths"])) for m in metas]
        result.returns = [list(map(float, m["returns"])) for m in metas]
        cut = np.array([bool(m.get("interrupted")) for m in metas])
        if cut.any():  # stopped mid-episode: that episode is abandoned, the next starts afresh
            agent.clustering.drop_open_episode(cut)
            agent.actor_critic.drop_open_episode(cut)
        if not env.native:
            env.restore_rng([m.get("env_rng") for m in metas])
    else:
        agent = make_agent(algo, preset, env.obs_dim, env.n_actions, batch)
    active = np.array([len(r) < episodes for r in result.lengths], dtype=np.bool_)
    n_active = int(active.sum())
    t0 = time.perf_counter()
    obs = env.reset(resumed=resume is not None and not env.native)
    reward, term, trunc = env._reward, env._term, env._trunc
    tick = 0
    while n_active:
        tick += 1
        if stop is not None and tick % STOP_CHECK_EVERY == 0 and stop.is_set():
            result.interrupted = True
            break
        actions = agent.step(obs, reward, term, trunc, None if n_active == batch else active)[0]
        for b, length, ret in env.finished:  # episodes whose last observation was just learned
            result.lengths[b].append(length)
            result.returns[b].append(ret)
            if on_episode is not None:
                on_episode(seeds[b], len(result.lengths[b]) - 1, length, ret)
            if probe is not None:
                probe(agent, b, len(result.lengths[b]))
            if len(result.lengths[b]) >= episodes:
                active[b] = False
                n_active -= 1
        obs, reward, term, trunc = env.step(actions, active)
    result.steps = env.steps
    result.seconds = time.perf_counter() - t0
    env_rng = env.rng_state() if not env.native else [None] * batch
    for b in range(batch if isinstance(agent, Agent) else 0):
        arrays, meta = agent_state(agent, b)
        meta.update(lengths=result.lengths[b], returns=result.returns[b], env_rng=env_rng[b],
                    env_id=preset.env.env_id,
                    interrupted=bool(result.interrupted and len(result.lengths[b]) < episodes))
        result.states.append((arrays, meta))
    result.agent = agent
    if probe is not None:
        result.diagnostics = probe.results()
    env.close()
    return result
