"""Seeds shared among worker processes: how :func:`~feast_rl_ros.experiments.runner.train` uses
the machine's cores.

Nothing here decides a run's numbers: each worker runs its share of the seeds as one batch,
exactly as a single process would (``runner._run_batch``), so this module is not part of the
stored runs' code version (:mod:`feast_rl_ros.experiments.versions`) and a change here keeps
them.  Workers are *spawned*, not forked: a fork copies the parent's locks as they are at that
moment, and one held by another of its threads stays held in the child for good (seen as a
``feast-rl train --seeds 2`` on a busy machine that never started its first episode, its two
workers waiting on the pool's task queue).
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .store import RunResult

START_METHOD = "spawn"


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which stops them through the stop flag."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _worker(args: tuple, events: Any) -> RunResult:
    from .runner import _run_batch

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

    result = _run_batch(preset, episodes, seeds, native, report, resume, algo,
                        probe.fresh(seeds) if probe is not None else None, stop)
    if pending:
        events.put(list(pending))
    result.agent = None  # stays in the worker; its states travel back
    return result


def train_in_workers(preset: Any, episodes: int, seeds: Sequence[int], workers: int,
                     native: bool, on_episode: Callable[..., None] | None, resume: Any,
                     algo: str, probe: Any, stop: Any) -> RunResult:
    """``runner.train`` with ``workers`` processes, each running a contiguous share of
    ``seeds`` as one batch; ``on_episode`` is called in this process as episodes end."""
    chunks = [list(c) for c in np.array_split(list(seeds), workers) if len(c)]
    ctx = mp.get_context(START_METHOD)
    manager = ctx.Manager()
    events = manager.Queue()
    shared_stop = manager.Event() if stop is not None else None
    t0 = time.perf_counter()
    with ctx.Pool(len(chunks), initializer=_ignore_sigint) as pool:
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
    for part in parts:
        out.lengths += part.lengths
        out.returns += part.returns
        out.states += part.states
        out.steps += part.steps
        out.diagnostics += part.diagnostics
        out.interrupted |= part.interrupted
    manager.shutdown()
    return out


def map_in_workers(fn: Callable[[Any], Any], jobs: Sequence[Any], workers: int) -> list[Any]:
    """``[fn(j) for j in jobs]`` on ``workers`` spawned processes (``fn`` importable)."""
    with mp.get_context(START_METHOD).Pool(min(workers, len(jobs))) as pool:
        return pool.map(fn, jobs)
