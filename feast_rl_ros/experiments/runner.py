"""Train agents on gymnasium envs: the loop behind ``feast-rl train`` and every experiment.

One call trains ``seeds`` independent agents at once (a batch axis through the whole learner)
and records every episode's length and return.  The loop per step is the paper's signal flow:
observation -> clustering -> actor-critic (TD error, action) -> TD modulation -> env.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Preset
from ..core.agent import Agent
from ..core.checkpoint import load_with_fallback, restore_into, save_agent
from ..envs import EnvBatch, finite_bounds

CSV_COLUMNS = ("seed", "episode", "length", "return")


@dataclass
class RunResult:
    """Episode lengths and returns of every agent: ``lengths[b]`` is a list per episode."""

    seeds: list[int]
    lengths: list[list[int]] = field(default_factory=list)
    returns: list[list[float]] = field(default_factory=list)
    steps: int = 0
    seconds: float = 0.0

    def matrix(self, what: str = "length") -> np.ndarray:
        """(seeds, episodes) array, cut to the shortest run."""
        rows = self.lengths if what == "length" else self.returns
        n = min(len(r) for r in rows)
        return np.array([r[:n] for r in rows], dtype=np.float64)

    def last_mean(self, n: int) -> float:
        m = self.matrix()
        return float(m[:, -n:].mean())

    def per_seed_last_mean(self, n: int) -> np.ndarray:
        return self.matrix()[:, -n:].mean(axis=1)


def resolve_bounds(preset: Preset, env: EnvBatch) -> Preset:
    """Fill empty ``obs_low``/``obs_high`` from the env's Box when it is bounded."""
    c = preset.clustering
    if c.obs_low:
        return preset
    bounds = finite_bounds(env.observation_space)
    if bounds is None:
        raise ValueError(f"{preset.env.env_id} has unbounded observations: set 'obs_low' and"
                         " 'obs_high' in the preset's clustering section")
    return dataclasses.replace(preset, clustering=dataclasses.replace(
        c, obs_low=bounds[0], obs_high=bounds[1]))


def make_agent(preset: Preset, env: EnvBatch, batch: int) -> Agent:
    return Agent(preset.clustering, preset.actor_critic, env.obs_dim, env.n_actions, batch)


def train(preset: Preset, episodes: int, seeds: int = 1, native: bool | None = None,
          on_episode: Callable[[int, int, int, float], None] | None = None,
          resume: Path | None = None, agent: Agent | None = None) -> tuple[RunResult, Agent, EnvBatch]:
    """Train ``seeds`` agents, seeded ``preset``'s seed + b, for ``episodes`` episodes each.

    ``native`` selects gymnasium's own vectorized env when it has one (default: when
    ``seeds > 1``).  ``on_episode(seed_index, episode, length, return)`` is called as episodes end.
    ``resume``: a checkpoint written by :func:`save_run`; its agents continue where they stopped
    and ``episodes`` counts the total.
    """
    if native is None:
        native = seeds > 1
    env = EnvBatch(preset.env, seeds, native=native)
    preset = resolve_bounds(preset, env)
    base = preset.env.seed
    result = RunResult(seeds=[base + b for b in range(seeds)],
                       lengths=[[] for _ in range(seeds)], returns=[[] for _ in range(seeds)])
    if agent is None:
        agent = make_agent(preset, env, seeds)
    if resume is not None:
        arrays, meta, _ = load_with_fallback(resume)
        restore_into(agent, arrays, meta)
        result.lengths = [list(map(int, r)) for r in meta["lengths"]]
        result.returns = [list(map(float, r)) for r in meta["returns"]]
        env.restore_rng(meta.get("env_rng"))
    t0 = time.perf_counter()
    done = np.array([len(r) >= episodes for r in result.lengths], dtype=np.bool_)
    active = ~done
    obs = env.reset(resumed=resume is not None)
    reward = np.zeros(seeds)
    term = np.zeros(seeds, dtype=np.bool_)
    trunc = np.zeros(seeds, dtype=np.bool_)
    ep_len = np.zeros(seeds, dtype=np.int64)
    ep_ret = np.zeros(seeds)
    steps = 0
    while active.any():
        actions, _, _ = agent.step(obs, reward, term, trunc, active)
        ended = (term | trunc) & active
        if ended.any():
            for b in np.flatnonzero(ended):
                result.lengths[b].append(int(ep_len[b]))
                result.returns[b].append(float(ep_ret[b]))
                if on_episode is not None:
                    on_episode(int(b), len(result.lengths[b]) - 1, int(ep_len[b]), float(ep_ret[b]))
                ep_len[b] = 0
                ep_ret[b] = 0.0
                if len(result.lengths[b]) >= episodes:
                    active[b] = False
        obs, reward, term, trunc = env.step(actions, ended | ~active, active)
        stepped = active & ~ended
        ep_len += stepped
        ep_ret += np.where(stepped, reward, 0.0)
        steps += int(stepped.sum())
    result.steps = steps
    result.seconds = time.perf_counter() - t0
    return result, agent, env


def save_run(out: Path, preset: Preset, result: RunResult, agent: Agent, env: EnvBatch) -> None:
    """``out/episodes.csv``, ``out/checkpoint.npz`` (whole batch, resumable) and ``out/run.json``."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "episodes.csv", result)
    save_agent(out / "checkpoint.npz", agent,
               {"lengths": result.lengths, "returns": result.returns, "seeds": result.seeds,
                "env_rng": env.rng_state(), "preset": str(preset.path) if preset.path else None})
    summary: dict[str, Any] = {
        "env_id": preset.env.env_id, "seeds": result.seeds, "episodes": len(result.lengths[0]),
        "steps": result.steps, "seconds": round(result.seconds, 3),
        "mean_last_100": result.last_mean(100), "mean_last_500": result.last_mean(500),
        "per_seed_last_500": result.per_seed_last_mean(500).tolist(),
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
