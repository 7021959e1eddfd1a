"""``feast-rl train`` that survives a kill: the run is trained in stretches of whole episodes, and
after each stretch every seed's checkpoint, ``episodes.csv`` and ``run.json`` are saved.

A stretch ends when every seed has reached the stretch's episode count, so each seed is saved at
an episode boundary, and the next stretch resumes from those checkpoints exactly as ``--resume``
does (the agent, its RNG and the env's RNG as they were): a run in stretches gives the same
episodes as one uninterrupted run, and a SIGKILL (an OOM kill, a power cut) loses at most the
stretch in progress; ``--resume`` continues from the last save with no episode missing or twice.
Stretches are sized from the speed measured so far so that one takes about ``period`` seconds
of learning if episodes grow to twice their recent length (never beyond the env's time limit).

``workers=AUTO`` (``feast-rl train``'s default) chooses the worker processes from the work: the
first stretch runs in this process, which measures its speed; the rest of the run is shared by as
many workers as finish it soonest, given the measured start-up of a worker
(:func:`~feast_rl_ros.experiments.parallel.workers_that_pay`), and one process when none would.

Nothing here decides a run's numbers (only when it is saved, and in which processes, which do not
change them), so this module is not part of the stored runs' code version
(:mod:`feast_rl_ros.experiments.versions`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .parallel import EFFICIENCY, kept_workers, startup_seconds, worker_limit, workers_that_pay
from .runner import train
from .store import RunResult, check_resumable, save_run

FIRST_STRETCH = 100
"""Episodes per seed of the first stretch, before any speed is known."""
GROWTH = 8
"""A stretch has at most this many times the episodes of the one before."""
AUTO = 0
"""``workers=AUTO``: as many worker processes as pay for their start-up (see the module)."""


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


def auto_workers(seeds: int, algo: str) -> int:
    """``workers=AUTO`` for a run that is not trained in stretches (nothing measured before it
    starts): one process per seed up to the machine's limit for PPO (a seed is minutes of
    torch), else one process."""
    return min(seeds, worker_limit()[0]) if algo == "ppo" else 1


def recent_lengths(result: RunResult) -> list[float]:
    """Each seed's mean length over its last ten episodes (1 before any)."""
    return [sum(r[-10:]) / len(r[-10:]) if r else 1.0 for r in result.lengths]


def workers_for_the_rest(rate: float, recent: list[float], episodes_left: int, seeds: int
                         ) -> tuple[int, str]:
    """The workers for the rest of a run whose first stretch ran in this process at ``rate``
    steps per second (all seeds) with ``recent`` episode lengths, and why: the seconds the rest
    would take here (episodes only as long as the recent ones, so an underestimate while the
    agents learn) against a worker's start-up."""
    one_process = episodes_left * sum(recent) / max(rate, 1e-3)
    startup = startup_seconds()
    limit = min(seeds, worker_limit()[0])
    n = workers_that_pay(one_process, limit, startup)
    return n, (f"the remaining {episodes_left} episodes per seed take ~{one_process:.0f} s in one"
               f" process; a worker starts in ~{startup:.1f} s")


def train_and_save(preset: Any, episodes: int, seeds: int, out: Path, period: float,
                   resume: bool, save: Callable[[RunResult], None] | None = None,
                   on_workers: Callable[[int, str], None] | None = None,
                   **kw: Any) -> RunResult:
    """:func:`~feast_rl_ros.experiments.runner.train` ``seeds`` seeds to ``episodes`` episodes
    into the run directory ``out``, saved (``save(result)``, default :func:`save_run`) after
    every stretch of about ``period`` seconds (0: once, at the end).  ``resume``: continue the
    run in ``out``.  Stretches need checkpoints and exact resumes: the proposed agent on one env
    per seed; anything else is trained in one go.  ``kw`` goes to ``train`` (``algo``,
    ``workers`` (:data:`AUTO`: see the module), ``on_episode``, ``stop``, ``native``).
    ``on_workers(n, why)`` is told when :data:`AUTO` chose ``n`` > 1 workers."""
    save = save or (lambda r: save_run(out, preset, r))
    stretched = period > 0 and kw.get("algo", "proposed") == "proposed" and not kw.get("native")
    if kw.get("workers", 1) == AUTO and not stretched:
        kw["workers"] = auto_workers(seeds, kw.get("algo", "proposed"))
    if not stretched:
        result = train(preset, episodes, seeds, resume=out if resume else None, **kw)
        save(result)
        return result
    first = preset.env.seed
    done = min(check_resumable(out, [first + i for i in range(seeds)])) if resume else 0
    with kept_workers():  # spawned, and their kernels loaded, once for all stretches
        return _stretches(preset, episodes, seeds, out, period, resume, save, done, on_workers,
                          **kw)


def _stretches(preset: Any, episodes: int, seeds: int, out: Path, period: float, resume: bool,
               save: Callable[[RunResult], None], done: int,
               on_workers: Callable[[int, str], None] | None, **kw: Any) -> RunResult:
    """The loop of :func:`train_and_save`: a stretch, a save, the next stretch's size (and after
    the first, with ``workers=AUTO``, the workers for the rest)."""
    target, size = min(episodes, done + FIRST_STRETCH), FIRST_STRETCH
    longest = longest_episode(preset.env)
    steps = 0
    seconds = 0.0
    stop = kw.get("stop")
    auto = kw.get("workers", 1) == AUTO
    if auto:
        kw["workers"] = 1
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
        recent = recent_lengths(result)
        if auto:
            auto = False
            kw["workers"], why = workers_for_the_rest(rate, recent, episodes - target, seeds)
            if kw["workers"] > 1:
                if on_workers is not None:
                    on_workers(kw["workers"], why)
                # the next stretch's rate includes the start-up: size it on what they will learn
                rate *= kw["workers"] * EFFICIENCY
        size = stretch(period, rate, recent, longest, size)
        target = min(episodes, target + size)
