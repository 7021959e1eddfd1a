"""Seeds shared among worker processes: how :func:`~feast_rl_ros.experiments.runner.train` uses
the machine's cores.

Nothing here decides a run's numbers: each worker runs its share of the seeds as one batch,
exactly as a single process would (:func:`~feast_rl_ros.experiments.batch.run_batch`), so this
module is not part of the stored runs' code version (:mod:`feast_rl_ros.experiments.versions`)
and a change here keeps them.  Workers are *spawned*, not forked: a fork copies the parent's
locks as they are at that moment, and one held by another of its threads stays held in the child
for good (seen as a ``feast-rl train --seeds 2`` on a busy machine that never started its first
episode, its two workers waiting on the pool's task queue).
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import queue
import statistics
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from .batch import run_batch
from .store import RunResult

START_METHOD = "spawn"
WORKER_BYTES = 250 * 1024**2
"""What one spawned worker takes (numpy, numba, gymnasium and a batch: ~230 MB measured)."""
STARTUP_S = 3.0
"""A worker's start-up (a new interpreter, the imports, its env and its compiled kernels loaded
from numba's cache) until one has been measured on this machine: 2-3 s measured on 2 cores."""
EFFICIENCY = 0.5
"""The share of ``n`` cores that ``n`` workers turn into learning (their batches are smaller than
one process's, and the parent takes every episode they report).  Measured on this 2-core machine
for 10 CartPole seeds x 1000 episodes: 0.58-0.65 with workers already running (``train`` in a
script), 0.48 through ``feast-rl train`` (``bench/bench_core.py``, which prints it).  So here two
workers learn about as fast as one process and the default stays with one; with more cores
``n`` workers pay once the work is long enough."""
KEPT_STARTUPS = 5
"""The start-ups remembered (in the user's cache), of which the median is used."""


def worker_limit() -> tuple[int, str]:
    """How many worker processes this machine holds, and why: one per core this process may
    use, and no more than the available memory (``MemAvailable`` of ``/proc/meminfo``) holds at
    :data:`WORKER_BYTES` each.  The one place that says it (``--workers`` is checked here)."""
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    free = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    free = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if free is None:
        return cores, f"{cores} core{'s' if cores != 1 else ''}"
    by_memory = max(1, free // WORKER_BYTES)
    why = (f"{cores} core{'s' if cores != 1 else ''}; {free / 1024**3:.1f} GB of memory available"
           f" at ~{WORKER_BYTES // 1024**2} MB per worker")
    return min(cores, by_memory), why


def _startup_file() -> str:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "feast_rl_ros", "worker_startup.json")


def _kept_startups() -> list[float]:
    """The start-ups kept in the cache file (none if it is missing or broken: only a cache)."""
    try:
        with open(_startup_file()) as fh:
            return [float(x) for x in json.load(fh)["seconds"] if 0 < float(x) < 3600]
    except (OSError, ValueError, KeyError, TypeError):
        return []


def startup_seconds() -> float:
    """A worker's start-up on this machine: the median of the last :data:`KEPT_STARTUPS`
    measured (kept in ``$XDG_CACHE_HOME/feast_rl_ros/worker_startup.json``), else
    :data:`STARTUP_S`."""
    seen = _kept_startups()
    return statistics.median(seen) if seen else STARTUP_S


def note_startup(seconds: float) -> None:
    """Remember one measured start-up of fresh workers (a cache: a failure to write it only
    means the next run decides on the older figures)."""
    path = _startup_file()
    seen = [*_kept_startups(), round(float(seconds), 3)][-KEPT_STARTUPS:]
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        tmp = f"{path}.{os.getpid()}"
        with open(tmp, "w") as fh:
            json.dump({"seconds": seen}, fh)
        os.replace(tmp, path)
    except OSError:
        pass


def workers_that_pay(one_process_s: float, limit: int, startup_s: float) -> int:
    """The number of workers that learns ``one_process_s`` seconds of one process's work the
    soonest: ``n`` workers take ``startup_s + one_process_s / (n * EFFICIENCY)``, one process
    (no start-up: it is this one) ``one_process_s``.  1 unless more workers are faster."""
    best, best_s = 1, one_process_s
    for n in range(2, max(limit, 1) + 1):
        t = startup_s + one_process_s / (n * EFFICIENCY)
        if t < best_s:
            best, best_s = n, t
    return best


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which stops them through the stop flag."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker(args: tuple, events: Any) -> RunResult:
    preset, episodes, seeds, native, resume, algo, probe, stop = args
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

    result = run_batch(preset, episodes, seeds, native, report, resume, algo,
                        probe.fresh(seeds) if probe is not None else None, stop)
    if pending:
        events.put(list(pending))
    result.agent = None  # stays in the worker; its states travel back
    return result


_KEPT: dict[int, tuple[Any, Any]] | None = None  # pool size -> (pool, manager) while kept


@contextlib.contextmanager
def kept_workers() -> Iterator[None]:
    """Within the block, :func:`train_in_workers` keeps its worker processes between calls (a
    run trained in stretches spawns its workers, and loads their compiled kernels, once)."""
    global _KEPT
    if _KEPT is not None:  # nested: the outer block keeps them
        yield
        return
    _KEPT = {}
    try:
        yield
    finally:
        kept, _KEPT = _KEPT, None
        for pool, manager in kept.values():
            pool.terminate()
            pool.join()
            manager.shutdown()


@contextlib.contextmanager
def _workers(n: int) -> Iterator[tuple[Any, Any, bool]]:
    """A pool of ``n`` spawned workers, a manager, and whether they are new: kept ones inside
    :func:`kept_workers`, else new ones, ended after the block.  A pool a failure went through
    is never kept."""
    fresh = _KEPT is None or n not in _KEPT
    if not fresh:
        pool, manager = _KEPT.pop(n)
    else:
        ctx = mp.get_context(START_METHOD)
        manager = ctx.Manager()
        pool = ctx.Pool(n, initializer=_ignore_sigint)
    try:
        yield pool, manager, fresh
    except BaseException:
        pool.terminate()
        pool.join()
        manager.shutdown()
        raise
    if _KEPT is not None:
        _KEPT[n] = (pool, manager)
    else:
        pool.terminate()
        pool.join()
        manager.shutdown()


def train_in_workers(preset: Any, episodes: int, seeds: Sequence[int], workers: int,
                     native: bool, on_episode: Callable[..., None] | None, resume: Any,
                     algo: str, probe: Any, stop: Any) -> RunResult:
    """``runner.train`` with ``workers`` processes, each running a contiguous share of
    ``seeds`` as one batch; ``on_episode`` is called in this process as episodes end."""
    chunks = [list(c) for c in np.array_split(list(seeds), workers) if len(c)]
    t0 = time.perf_counter()
    with _workers(len(chunks)) as (pool, manager, fresh):
        events = manager.Queue()
        shared_stop = manager.Event() if stop is not None else None
        pending = [pool.apply_async(_worker, ((preset, episodes, [int(s) for s in c], native, resume,
                                               algo, probe, shared_stop), events))
                   for c in chunks]
        while not all(p.ready() for p in pending):
            if stop is not None and stop.is_set() and not shared_stop.is_set():
                shared_stop.set()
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
    out = RunResult(seeds=list(seeds), seconds=time.perf_counter() - t0)
    if fresh and not any(part.interrupted for part in parts):
        # everything but the workers' learning: spawning, imports, envs, kernels, the results
        note_startup(out.seconds - max(part.seconds for part in parts))
    for part in parts:
        out.lengths += part.lengths
        out.returns += part.returns
        out.states += part.states
        out.steps += part.steps
        out.diagnostics += part.diagnostics
        out.interrupted |= part.interrupted
    return out


def map_in_workers(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int) -> list[Any]:
    """``[fn(j) for j in jobs]`` on ``workers`` spawned processes (``fn`` importable)."""
    with mp.get_context(START_METHOD).Pool(min(workers, len(jobs))) as pool:
        return pool.map(fn, jobs)
