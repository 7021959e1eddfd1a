"""The stall watch (nodes/stall.py): a held executor is seen from a thread of its own, said with
what held it, and the hook that stops the robot runs while it is held."""
from __future__ import annotations

import time

from feast_rl_ros.nodes.stall import Hold, StallWatch


def own(holds: list[Hold]) -> list[Hold]:
    """The holds the test made: not those of a loaded machine that gave this process no CPU
    (the main thread waiting for one most of the time)."""
    return [h for h in holds if not (h.waiting_s > 0.5 * h.seconds)]


def _held(watch: StallWatch, seconds: float, busy: bool) -> None:
    """The 'executor' (this thread) beats, is held ``seconds``, then beats on."""
    before = (watch.holds, watch.setup_worst)
    for _ in range(5):
        watch.beat()
        time.sleep(0.02)
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if not busy:
            time.sleep(seconds)
    for _ in range(10):
        watch.beat()
        time.sleep(0.02)
    deadline = time.monotonic() + 5
    while (watch.holds, watch.setup_worst) == before and time.monotonic() < deadline:
        watch.beat()
        time.sleep(0.02)


def test_a_sleeping_executor_is_seen_and_the_hook_runs_while_it_is_held():
    calls: list[float] = []
    ended = []
    watch = StallWatch(limit=0.3, period=0.02, on_hold=calls.append, on_end=ended.append)
    watch.start()
    try:
        _held(watch, 0.9, busy=False)
    finally:
        watch.stop()
    assert len(own(ended)) == 1, ended
    hold = own(ended)[0]
    assert 0.8 < hold.seconds < 1.5, hold
    assert calls and min(calls) > 0.3 and max(calls) < hold.seconds + 0.05, calls
    assert "_held" in hold.where, hold.where  # the main thread's stack, innermost frames
    if hold.on_cpu_s >= 0:  # Linux: asleep, so hardly on a CPU
        assert hold.on_cpu_s < 0.2, hold
    v = watch.values()
    assert v["stalls"] == len(ended) and v["stall_s"] == round(watch.worst.seconds, 3)
    assert "ran nothing for" in hold.describe()


def test_a_busy_executor_is_said_to_have_been_on_a_cpu_or_waiting_for_one():
    ended: list[Hold] = []
    watch = StallWatch(limit=0.3, period=0.02, on_end=ended.append)
    watch.start()
    try:
        _held(watch, 0.8, busy=True)
    finally:
        watch.stop()
    hold = max(ended, key=lambda h: h.seconds)
    assert hold.seconds > 0.7, ended
    if hold.on_cpu_s >= 0:  # the busy loop ran or waited for a CPU (never asleep)
        assert hold.on_cpu_s + hold.waiting_s > 0.6 * hold.seconds, hold


def test_a_beating_executor_is_never_held_and_a_failing_hook_does_not_end_the_watch():
    def boom(_: float) -> None:
        raise RuntimeError("no robot")

    ended: list[Hold] = []
    watch = StallWatch(limit=0.3, period=0.02, on_hold=boom, on_end=ended.append)
    watch.start()
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.6:
            watch.beat()
            time.sleep(0.05)
        assert own(ended) == [], ended
        _held(watch, 0.5, busy=False)
    finally:
        watch.stop()
    assert [h for h in own(ended) if "on_hold failed: RuntimeError" in h.where], ended


def test_set_up_work_said_in_advance_is_no_stall():
    ended = []
    watch = StallWatch(limit=0.3, period=0.02, on_end=ended.append)
    watch.start()
    try:
        with watch.expect("building the layers"):
            _held(watch, 0.6, busy=False)
        watch.beat()
        time.sleep(0.1)
    finally:
        watch.stop()
    assert own(ended) == [], ended
    assert 0.5 < watch.setup_worst < 1.2, watch.setup_worst
    assert watch.values()["setup_hold_s"] == round(watch.setup_worst, 3)



def test_a_call_that_keeps_the_gil_is_said_after_the_fact():
    """The watch's own thread cannot run while a C call keeps the GIL (``sum`` over a range
    runs in C without letting go of it): the hold is still said, once it is over."""
    took = []
    for _ in range(3):  # the quickest of three: a call sized from it takes at least ~1.2 s
        t0 = time.perf_counter()
        sum(range(10**6))
        took.append(time.perf_counter() - t0)
    n = int(10**6 * 1.2 / max(min(took), 1e-6))
    ended: list[Hold] = []
    watch = StallWatch(limit=0.3, period=0.02, on_end=ended.append)
    watch.start()
    try:
        for _ in range(5):
            watch.beat()
            time.sleep(0.02)
        t1 = time.perf_counter()
        sum(range(n))
        held = time.perf_counter() - t1
        watch.beat()
        deadline = time.monotonic() + 5
        while not any("kept the GIL" in h.where for h in ended) and time.monotonic() < deadline:
            watch.beat()
            time.sleep(0.02)
    finally:
        watch.stop()
    assert held > 0.5, held  # the call was long enough to be a hold
    gil = [h for h in ended if "kept the GIL" in h.where]
    assert gil, ended
    hold = max(gil, key=lambda h: h.seconds)
    assert 0.5 * held < hold.seconds < held + 0.2, (hold, held)
    if hold.on_cpu_s >= 0:  # a call on a CPU (or waiting for one), not asleep
        assert hold.on_cpu_s + hold.waiting_s > 0.5 * hold.seconds, hold


def test_a_hold_while_the_node_is_starting_is_set_up():
    state = {"starting": True}
    ended: list[Hold] = []
    watch = StallWatch(limit=0.3, period=0.02, starting=lambda: state["starting"],
                       on_end=ended.append)
    watch.start()
    try:
        _held(watch, 0.5, busy=False)  # the first steps (kernels loading): set-up
        state["starting"] = False
        _held(watch, 0.5, busy=False)  # later: a stall
    finally:
        watch.stop()
    assert watch.setup_worst > 0.4 and len(own(ended)) == 1, (watch.setup_worst, ended)
