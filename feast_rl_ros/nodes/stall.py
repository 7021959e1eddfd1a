"""A watch on a node's own executor, from a thread of its own.

The executor runs every timer and callback of a node in one thread, so when it is held (a long
callback, a blocking call, a process that gets no CPU) the node's own timers cannot say so: the
robot watchdog is one of them.  :class:`StallWatch` runs beside it: the spin loop calls
:meth:`StallWatch.beat` after each ``spin_once``; a thread looks every ``period`` seconds and,
when the beat is older than ``limit``,

- calls ``on_hold(seconds)`` (the bridge sends the robot its neutral command from there, so a
  held executor never leaves the robot moving on a stale command), and
- keeps what held it: the main thread's Python stack, and from Linux's
  ``/proc/<pid>/task/<tid>/schedstat`` how much of the hold the main thread spent on a CPU and
  how much waiting for one (a starved process, not a busy node).

A hold in which the watch's own thread got no turn either (a call that keeps Python's GIL, such
as a ``publish()`` blocked inside the middleware; a process that gets no CPU) cannot be acted
on; it is said after the fact, with the main thread's CPU and waiting times over it (both near
0: blocked in a call; waiting near the hold: starved).  The longest hold is on
``/diagnostics`` (``stall_s``, ``stall_cpu_s``, ``stall_wait_s``, ``stall_in``) and each hold
over ``limit`` is one WARN line (throttled by the node).  Set-up work the node knows holds it
(building the layers and loading their compiled kernels when a peer's set-up message comes) is
said in advance with :meth:`StallWatch.expect`, and so is the start (``starting``: the node's
first steps, whose first calls load compiled kernels): such a hold is not a WARN, and its
longest is ``setup_hold_s``, apart from the others.
"""
from __future__ import annotations

import contextlib
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass


@dataclass
class Hold:
    """One stretch in which the executor ran nothing: how long, and what it was doing."""

    seconds: float = 0.0
    on_cpu_s: float = -1.0   # the main thread's CPU time in it (-1: not known on this system)
    waiting_s: float = -1.0  # the main thread's time waiting for a CPU in it (-1: not known)
    where: str = ""          # the innermost frames of the main thread's stack during the hold
    expected: str = ""       # set-up work the node said would hold it (:meth:`StallWatch.expect`)

    def describe(self) -> str:
        cpu = (f"; on a CPU {self.on_cpu_s:.2f} s, waiting for one {self.waiting_s:.2f} s"
               if self.on_cpu_s >= 0 else "")
        return f"the executor ran nothing for {self.seconds:.2f} s{cpu}; in {self.where or '?'}"


def _schedstat(tid: int) -> tuple[float, float] | None:
    """(seconds on a CPU, seconds waiting for one) of thread ``tid`` so far, or None."""
    try:
        with open(f"/proc/self/task/{tid}/schedstat") as f:
            run_ns, wait_ns, _ = f.read().split()
        return int(run_ns) * 1e-9, int(wait_ns) * 1e-9
    except (OSError, ValueError):
        return None


def _where(frame: object, depth: int = 4) -> str:
    """The innermost ``depth`` frames of a stack, as ``file:line function`` from outer to inner."""
    if frame is None:
        return ""
    frames = traceback.extract_stack(frame)[-depth:]  # type: ignore[arg-type]
    return " > ".join(f"{f.filename.rsplit('/', 1)[-1]}:{f.lineno} {f.name}" for f in frames)


class StallWatch:
    """Watches the thread that calls :meth:`start` (the spin loop's) from a daemon thread."""

    def __init__(self, limit: float = 0.5, period: float = 0.05,
                 on_hold: Callable[[float], None] | None = None,
                 on_end: Callable[[Hold], None] | None = None,
                 starting: Callable[[], bool] | None = None) -> None:
        self.limit, self.period = limit, period
        self.starting = starting  # True while the node is starting (its first steps load kernels)
        self.on_hold, self.on_end = on_hold, on_end
        self.worst = Hold()
        self.holds = 0  # how many holds were longer than ``limit``
        self._beat = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._main = 0
        self._main_tid = 0
        self._expected = ""
        self.setup_worst = 0.0  # the longest hold in work said in advance (:meth:`expect`)

    @contextlib.contextmanager
    def expect(self, what: str) -> Iterator[None]:
        """Work of the executor's thread that may hold it (set-up): not a stall to warn of."""
        self._expected = what
        try:
            yield
        finally:
            self._expected = ""

    def start(self) -> None:
        self._main, self._main_tid = threading.get_ident(), threading.get_native_id()
        self._beat = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="stall-watch", daemon=True)
        self._thread.start()

    def beat(self) -> None:
        """The executor is alive (called after each ``spin_once``)."""
        self._beat = time.monotonic()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        seen = self._beat
        before = _schedstat(self._main_tid)  # the main thread's counters at the last beat seen
        hold: Hold | None = None
        woke, stat = time.monotonic(), before
        while not self._stop.wait(self.period):
            beat, now = self._beat, time.monotonic()
            last_woke, woke, last_stat, stat = woke, now, stat, _schedstat(self._main_tid)
            if hold is None and now - last_woke > self.period + self.limit:
                # the watch itself got no turn: a call that keeps the GIL (inside the middleware)
                # or a process without CPU; said after the fact, from the main thread's counters
                unseen = Hold(seconds=now - last_woke - self.period, expected=self._said(),
                              where="a call that kept the GIL, or no CPU for the process (the"
                                    " watch's own thread got no turn)")
                if last_stat is not None and stat is not None:
                    unseen.on_cpu_s, unseen.waiting_s = stat[0] - last_stat[0], stat[1] - last_stat[1]
                self._ended(unseen)
            if beat != seen:  # the executor ran: a hold, if there was one, is over
                if hold is not None:
                    hold.seconds = beat - seen
                    after = _schedstat(self._main_tid)
                    if before is not None and after is not None:
                        hold.on_cpu_s, hold.waiting_s = after[0] - before[0], after[1] - before[1]
                    self._ended(hold)
                    hold = None
                seen, before = beat, _schedstat(self._main_tid)
                continue
            if now - beat <= self.limit:
                continue
            if hold is None:  # the hold as it is now: where the main thread stands
                hold = Hold(where=_where(sys._current_frames().get(self._main)))
            hold.expected = hold.expected or self._said()
            if self.on_hold is not None:
                try:
                    self.on_hold(now - beat)
                except Exception as exc:  # the watch must go on (the node says it on its log)
                    hold.where += f" (on_hold failed: {type(exc).__name__}: {exc})"

    def _said(self) -> str:
        """The set-up work going on, if any: said with :meth:`expect`, or the start itself."""
        if self._expected:
            return self._expected
        return "start-up" if self.starting is not None and self.starting() else ""

    def _ended(self, hold: Hold) -> None:
        if hold.expected:
            self.setup_worst = max(self.setup_worst, hold.seconds)
            return
        self.holds += 1
        if hold.seconds > self.worst.seconds:
            self.worst = hold
        if self.on_end is not None:
            with contextlib.suppress(Exception):  # a report must not end the watch
                self.on_end(hold)

    def values(self) -> dict[str, object]:
        """The longest hold so far, for ``/diagnostics``."""
        w = self.worst
        return {"stalls": self.holds, "stall_s": round(w.seconds, 3),
                "stall_cpu_s": round(w.on_cpu_s, 3), "stall_wait_s": round(w.waiting_s, 3),
                "stall_in": w.where, "setup_hold_s": round(self.setup_worst, 3)}


