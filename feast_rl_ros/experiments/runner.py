"""Train agents on gymnasium envs: the loop behind ``feast-rl train`` and every experiment.

One call trains ``seeds`` independent agents: in each worker process they are one batch (a
leading axis through the whole learner), and ``workers`` processes share the seeds between the
machine's cores.  With one env per seed (the default), seed ``s`` gives exactly the episodes of a
single run with seed ``s``, whatever the batch or the number of workers.  The loop per step is the
paper's signal flow: observation -> clustering -> actor-critic (TD error, action) -> TD
modulation -> env.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import multiprocessing as mp
import os
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Preset
from ..core.agent import Agent
from ..core.checkpoint import agent_state, load_agents, save_arrays
from ..envs import EnvBatch, finite_bounds

CSV_COLUMNS = ("seed", "episode", "length", "return")
EpisodeCallback = Callable[[int, int, int, float], None]


@dataclass
class RunResult:
    """Episode lengths and returns of every seed: ``lengths[i]`` lists seed ``seeds[i]``'s episodes.

    ``states[i]`` is that seed's checkpoint (arrays, metadata); ``agent`` the trained batch when
    the run happened in this process.
    """

    seeds: list[int]
    lengths: list[list[int]] = field(default_factory=list)
    returns: list[list[float]] = field(default_factory=list)
    steps: int = 0
    seconds: float = 0.0
    states: list[tuple[dict[str, np.ndarray], dict[str, Any]]] = field(default_factory=list)
    agent: Agent | None = None

    def matrix(self, what: str = "length") -> np.ndarray:
        """(seeds, episodes) array, cut to the shortest run."""
        rows = self.lengths if what == "length" else self.returns
        n = min(len(r) for r in rows)
        return np.array([r[:n] for r in rows], dtype=np.float64)

    def last_mean(self, n: int) -> float:
        return float(self.matrix()[:, -n:].mean())

    def per_seed_last_mean(self, n: int) -> np.ndarray:
        return self.matrix()[:, -n:].mean(axis=1)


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


def seed_checkpoint(out: Path, seed: int) -> Path:
    return out / "checkpoints" / f"seed_{seed}.npz"


ALGOS = ("proposed", "tac", "random")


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


def _run_batch(preset: Preset, episodes: int, seeds: list[int], native: bool,
               on_episode: EpisodeCallback | None, resume: Path | None,
               algo: str = "proposed") -> RunResult:
    """Train the consecutive ``seeds`` as one batch in this process."""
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
        if not env.native:
            env.restore_rng([m.get("env_rng") for m in metas])
    else:
        agent = make_agent(algo, preset, env.obs_dim, env.n_actions, batch)
    active = np.array([len(r) < episodes for r in result.lengths], dtype=np.bool_)
    n_active = int(active.sum())
    t0 = time.perf_counter()
    obs = env.reset(resumed=resume is not None and not env.native)
    reward, term, trunc = env._reward, env._term, env._trunc
    while n_active:
        actions = agent.step(obs, reward, term, trunc, None if n_active == batch else active)[0]
        for b, length, ret in env.finished:  # episodes whose last observation was just learned
            result.lengths[b].append(length)
            result.returns[b].append(ret)
            if on_episode is not None:
                on_episode(seeds[b], len(result.lengths[b]) - 1, length, ret)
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
                    env_id=preset.env.env_id)
        result.states.append((arrays, meta))
    result.agent = agent
    env.close()
    return result


def _worker(args: tuple, events: Any) -> RunResult:
    preset, episodes, seeds, native, resume, algo = args

    pending: list[tuple[int, int, int, float]] = []
    last = [time.perf_counter()]

    def report(seed: int, episode: int, length: int, ret: float) -> None:
        # episodes travel to the parent in batches: one queue message each would cost more than
        # a compiled batch spends learning them
        pending.append((seed, episode, length, ret))
        now = time.perf_counter()
        if now - last[0] > 0.25:
            events.put(list(pending))
            pending.clear()
            last[0] = now

    result = _run_batch(preset, episodes, seeds, native, report, resume, algo)
    if pending:
        events.put(list(pending))
    result.agent = None  # stays in the worker; its states travel back
    return result


def default_workers(seeds: int) -> int:
    return max(1, min(seeds, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                      else os.cpu_count() or 1))


def train(preset: Preset, episodes: int, seeds: int = 1, native: bool = False,
          on_episode: EpisodeCallback | None = None, resume: Path | None = None,
          workers: int = 1, algo: str = "proposed") -> RunResult:
    """Train ``seeds`` agents, seeded ``preset.env.seed + i``, for ``episodes`` episodes each.

    ``workers`` processes share the seeds (each runs its share as one batch); ``native`` uses
    gymnasium's own vectorized env where one exists (its episodes then depend on the batch).
    ``on_episode(seed, episode, length, return)`` is called as episodes end.  ``resume``: a run
    directory written by :func:`save_run`; its agents continue and ``episodes`` counts the total.
    ``algo``: ``proposed``, ``tac`` (needs a ``tac`` section) or ``random``.
    """
    base = preset.env.seed
    all_seeds = [base + i for i in range(seeds)]
    workers = max(1, min(workers, seeds))
    if workers == 1:
        return _run_batch(preset, episodes, all_seeds, native, on_episode, resume, algo)
    chunks = [list(c) for c in np.array_split(all_seeds, workers) if len(c)]
    ctx = mp.get_context("fork")
    events = ctx.Manager().Queue()
    t0 = time.perf_counter()
    with ctx.Pool(len(chunks)) as pool:
        pending = [pool.apply_async(_worker, ((preset, episodes, [int(s) for s in c], native, resume,
                                               algo), events)) for c in chunks]
        while not all(p.ready() for p in pending):
            try:
                evs = events.get(timeout=0.2)
            except queue.Empty:
                continue
            if on_episode is not None:
                for ev in evs:
                    on_episode(*ev)
        parts = [p.get() for p in pending]
    while on_episode is not None and not events.empty():
        for ev in events.get():
            on_episode(*ev)
    out = RunResult(seeds=all_seeds, seconds=time.perf_counter() - t0)
    for part in parts:
        out.lengths += part.lengths
        out.returns += part.returns
        out.states += part.states
        out.steps += part.steps
    return out


def save_run(out: Path, preset: Preset, result: RunResult) -> None:
    """``out/episodes.csv``, ``out/checkpoints/seed_<s>.npz`` (one resumable agent per seed) and
    ``out/run.json`` (settings and summary)."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "episodes.csv", result)
    for seed, (arrays, meta) in zip(result.seeds, result.states, strict=True):
        save_arrays(seed_checkpoint(out, seed), arrays, meta)
    summary: dict[str, Any] = {
        "env_id": preset.env.env_id, "preset": str(preset.path) if preset.path else None,
        "seeds": result.seeds, "episodes": len(result.lengths[0]), "steps": result.steps,
        "seconds": round(result.seconds, 3),
        "mean_last_100": result.last_mean(100), "mean_last_500": result.last_mean(500),
        "per_seed_last_500": result.per_seed_last_mean(500).tolist(),
        "clustering": dataclasses.asdict(preset.clustering),
        "actor_critic": dataclasses.asdict(preset.actor_critic), "env": dataclasses.asdict(preset.env),
    }
    (out / "run.json").write_text(json.dumps(summary, indent=2) + "\n")


def write_csv(path: Path, result: RunResult) -> None:
    """``seed,episode,length,return``, one row per episode (episodes counted from 0)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for seed, lens, rets in zip(result.seeds, result.lengths, result.returns, strict=True):
            for e, (n, r) in enumerate(zip(lens, rets, strict=True)):
                w.writerow((seed, e, n, f"{r:g}"))


def read_csv(path: Path) -> RunResult:
    """The inverse of :func:`write_csv`."""
    rows: dict[int, list[tuple[int, int, float]]] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            rows.setdefault(int(row["seed"]), []).append(
                (int(row["episode"]), int(row["length"]), float(row["return"])))
    seeds = sorted(rows)
    res = RunResult(seeds=seeds)
    for s in seeds:
        ordered = sorted(rows[s])
        res.lengths.append([n for _, n, _ in ordered])
        res.returns.append([r for _, _, r in ordered])
    return res
