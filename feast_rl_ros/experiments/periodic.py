"""``feast-rl train`` that survives a kill: the run is trained in stretches of whole episodes, and
after each stretch every seed's checkpoint, ``episodes.csv`` and ``run.json`` are saved.

A stretch ends when every seed has reached the stretch's episode count, so each seed is saved at
an episode boundary, and the next stretch resumes from those checkpoints exactly as ``--resume``
does (the agent, its RNG and the env's RNG as they were): a run in stretches gives the same
episodes as one uninterrupted run, and a SIGKILL (an OOM kill, a power cut) loses at most the
stretch in progress; ``--resume`` continues from the last save with no episode missing or twice.
Stretches are sized from the speed measured so far so that one takes about ``period`` seconds
of learning if episodes grow to twice their recent length (never beyond the env's time limit).

Nothing here decides a run's numbers (only when it is saved), so this module is not part of the
stored runs' code version (:mod:`feast_rl_ros.experiments.versions`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .parallel import kept_workers
from .runner import train
from .store import RunResult, check_resumable, save_run

FIRST_STRETCH = 100
"""Episodes per seed of the first stretch, before any speed is known."""
GROWTH = 8
"""A stretch has at most this many times the episodes of the one before."""


def longest_episode(env_cfg: Any) -> int | None:
    """The most steps one episode can take: the preset's ``max_episode_steps`` or the env's own
    time limit (None: no limit known)."""
    if getattr(env_cfg, "max_episode_steps", 0):
        return int(env_cfg.max_episode_steps)
    try:
        import gymnasium as gym

        return gym.spec(env_cfg.env_id).max_episode_steps
    except Exception:  # an env id gymnasium does not know by itself (a module's)
        return None


def stretch(period: float, steps_per_s: float, recent: list[float], longest: int | None,
            last: int) -> int:
    """Episodes per seed of the next stretch: as many as take ``period`` seconds at
    ``steps_per_s`` (all seeds together) if every seed's episodes take twice their ``recent``
    mean length (at most ``longest`` steps), and at most :data:`GROWTH` times ``last``."""
    per_round = sum(min(2.0 * max(r, 1.0), float(longest or "inf")) for r in recent)
    fits = int(period * steps_per_s / max(per_round, 1.0))
    return max(1, min(fits, GROWTH * last))


def train_and_save(preset: Any, episodes: int, seeds: int, out: Path, period: float,
                   resume: bool, save: Callable[[RunResult], None] | None = None,
                   **kw: Any) -> RunResult:
    """:func:`~feast_rl_ros.experiments.runner.train` ``seeds`` seeds to ``episodes`` episodes
    into the run directory ``out``, saved (``save(result)``, default :func:`save_run`) after
    every stretch of about ``period`` seconds (0: once, at the end).  ``resume``: continue the
    run in ``out``.  Stretches need checkpoints and exact resumes: the proposed agent on one env
    per seed; anything else is trained in one go.  ``kw`` goes to ``train`` (``algo``,
    ``workers``, ``on_episode``, ``stop``, ``native``)."""
    save = save or (lambda r: save_run(out, preset, r))
    stretched = period > 0 and kw.get("algo", "proposed") == "proposed" and not kw.get("native")
    if not stretched:
        result = train(preset, episodes, seeds, resume=out if resume else None, **kw)
        save(result)
        return result
    first = preset.env.seed
    done = min(check_resumable(out, [first + i for i in range(seeds)])) if resume else 0
    with kept_workers():  # spawned, and their kernels loaded, once for all stretches
        return _stretches(preset, episodes, seeds, out, period, resume, save, done, **kw)


def _stretches(preset: Any, episodes: int, seeds: int, out: Path, period: float, resume: bool,
               save: Callable[[RunResult], None], done: int, **kw: Any) -> RunResult:
    """The loop of :func:`train_and_save`: a stretch, a save, the next stretch's size."""
    target, size = min(episodes, done + FIRST_STRETCH), FIRST_STRETCH
    longest = longest_episode(preset.env)
    steps = 0
    seconds = 0.0
    stop = kw.get("stop")
    while True:
        result = train(preset, target, seeds, resume=out if resume else None, **kw)
        rate = result.steps / max(result.seconds, 1e-3)  # learning, not starting workers
        steps += result.steps
        seconds += result.seconds
        result.steps, result.seconds = steps, seconds
        if stop is not None and stop.is_set() and target < episodes:
            result.interrupted = True  # a signal during the stretch's last steps or its save
        save(result)
        resume = True
        if result.interrupted or target >= episodes:
            return result
        recent = [sum(r[-10:]) / len(r[-10:]) if r else 1.0 for r in result.lengths]
        size = stretch(period, rate, recent, longest, size)
        target = min(episodes, target + size)
