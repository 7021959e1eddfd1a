"""Train agents on gymnasium envs: the one call behind ``feast-rl train`` and every experiment.

One call trains ``seeds`` independent agents: in each worker process they are one batch
(:func:`~feast_rl_ros.experiments.batch.run_batch`, the loop per step), and ``workers`` processes
share the seeds between the machine's cores (:mod:`~feast_rl_ros.experiments.parallel`).  With
one env per seed (the default), seed ``s`` gives exactly the episodes of a single run with seed
``s``, whatever the batch or the number of workers.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from ..config import Preset
from .batch import EpisodeCallback, check_algo, run_batch
from .parallel import map_in_workers, train_in_workers
from .store import RunResult


def train(preset: Preset, episodes: int, seeds: int = 1, native: bool = False,
          on_episode: EpisodeCallback | None = None, resume: Path | None = None,
          workers: int = 1, algo: str | None = None, probe: Any = None, stop: Any = None
          ) -> RunResult:
    """Train ``seeds`` agents, seeded ``preset.env.seed + i``, for ``episodes`` episodes each.

    The one training path of ``feast-rl train`` and of every experiment.  ``workers`` processes
    share the seeds (each runs its share as one batch); ``native`` uses gymnasium's own
    vectorized env where one exists (its episodes then depend on the batch).
    ``on_episode(seed, episode, length, return)`` is called as episodes end.  ``resume``: a run
    directory written by :func:`save_run`; its agents continue and ``episodes`` counts the total.
    ``algo``: by default the preset's own (:func:`algo_of`: ``tac`` or ``ppo`` for a preset with
    that section, else ``proposed``); ``random`` runs the random agent on the preset's env.
    ``probe``: a representation probe (:mod:`feast_rl_ros.experiments.representation`).
    ``stop``: anything with ``is_set()`` (a ``threading.Event``); once set, training ends soon
    and returns what was done (``interrupted``; the checkpoints say which seeds stopped
    mid-episode, so ``resume`` abandons that episode and goes on).
    """
    algo = check_algo(preset, algo)
    if episodes < 1 or seeds < 1:
        raise ValueError(f"need at least one episode and one seed, got {episodes} episodes and"
                         f" {seeds} seeds")
    if resume is not None and algo != "proposed":
        raise ValueError("--resume is for the proposed agent")
    base = preset.env.seed
    all_seeds = [base + i for i in range(seeds)]
    if algo == "ppo":
        return _train_ppo(preset, episodes, all_seeds, workers, on_episode)
    workers = max(1, min(workers, seeds))
    if workers == 1:
        return run_batch(preset, episodes, all_seeds, native, on_episode, resume, algo,
                          probe.fresh(all_seeds) if probe is not None else None, stop)
    return train_in_workers(preset, episodes, all_seeds, workers, native, on_episode, resume,
                            algo, probe, stop)


def _ppo_one(args: tuple[Preset, int, int]) -> tuple[list[int], list[float], int]:
    from .baselines.ppo import train_ppo

    preset, episodes, seed = args
    r = train_ppo(preset.env, preset.extra["ppo"][0], episodes, seed)
    return r.lengths, r.returns, r.steps


def _train_ppo(preset: Preset, episodes: int, seeds: list[int], workers: int,
               on_episode: EpisodeCallback | None) -> RunResult:
    """PPO runs (Stable-Baselines3), one process per seed at a time on ``workers`` cores."""
    res = RunResult(seeds=list(seeds))
    t0 = time.perf_counter()
    jobs = [(preset, episodes, s) for s in seeds]
    if workers > 1 and len(seeds) > 1:
        parts = map_in_workers(_ppo_one, jobs, workers)
    else:
        parts = [_ppo_one(j) for j in jobs]
    for seed, (lengths, returns, steps) in zip(seeds, parts, strict=True):
        res.lengths.append(lengths)
        res.returns.append(returns)
        res.steps += steps
        for e, (n, r) in enumerate(zip(lengths, returns, strict=True)):
            if on_episode is not None:
                on_episode(seed, e, n, r)
    res.seconds = time.perf_counter() - t0
    return res
