"""The fake sensor of ``bench/bench_load.py`` (a process of its own) and its link to the bench."""

from __future__ import annotations

import contextlib
import json
import math
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Any

MAX_LATE = 5  # sensor ticks: a tick later than this many periods is skipped, not sent in a burst


# -- the fake sensor (a process of its own) ------------------------------------------------------
def sensor_main(rate: float, seconds: float, warmup: float) -> int:
    """Once env_bridge subscribes (prints READY), obey commands on stdin: ``open`` / ``close``
    publish one message (prints OPENED n / CLOSED n), ``go`` streams at ``rate`` Hz for
    ``seconds`` s (prints START, MARK at ``warmup`` s, SENT each second, STREAMED), ``exit`` (or
    the end of stdin) ends (prints DONE with the counts)."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    cmds: queue.Queue[str] = queue.Queue()

    def read_commands() -> None:
        for line in sys.stdin:
            cmds.put(line.strip())
        cmds.put("exit")

    threading.Thread(target=read_commands, daemon=True).start()
    node = rclpy.create_node("fake_sensor")
    js_pub = node.create_publisher(JointState, "joint_states", qos_profile_sensor_data)
    rew_pub = node.create_publisher(Float64, "robot_reward", qos_profile_sensor_data)
    from std_msgs.msg import Empty

    node.create_subscription(Empty, "reset", lambda _: None, 10)  # a stream: resets at once
    msg = JointState(name=["j0", "j1"], position=[0.0, 0.0])
    rew = Float64()
    clock = node.get_clock()
    sent = {"opening": 0, "stream": 0, "closing": 0}
    stream: dict[str, Any] = {}

    def publish(ph: float) -> None:  # one tick at phase ``ph`` s
        x0 = 0.5 + 0.5 * math.sin(2 * math.pi * 0.5 * ph)
        msg.position = [x0, 0.5 + 0.5 * math.cos(2 * math.pi * 0.13 * ph)]
        msg.header.stamp = clock.now().to_msg()
        rew.data = 1.0 if x0 > 0.9 else 0.0
        rew_pub.publish(rew)  # the reward first: env_bridge adds it to the step it is in
        js_pub.publish(msg)

    def run_stream() -> None:
        period = 1.0 / rate
        k = n = missed = 0
        t0 = time.monotonic()
        mark, end, next_report = t0 + warmup, t0 + seconds, t0 + 1.0
        print(f"START {t0:.6f}", flush=True)
        marked = False
        while not stop.is_set():
            now = time.monotonic()
            if now >= end:
                break
            if not marked and now >= mark:
                print(f"MARK {now:.6f} {n}", flush=True)
                marked = True
            if now >= next_report:
                print(f"SENT {now:.6f} {n}", flush=True)
                next_report += 1.0
            due = int((now - t0) * rate)  # the latest tick that is due
            if due < k:
                time.sleep(min(t0 + k * period - now, 0.005))
                continue
            if due - k > MAX_LATE:
                missed += due - k - MAX_LATE
                k = due - MAX_LATE
            publish(k * period)
            n += 1
            k += 1
        t1 = time.monotonic()
        if not marked:
            print(f"MARK {t1:.6f} {n}", flush=True)
        sent["stream"] = n
        stream.update(t0=t0, t1=t1, sent=n, missed_ticks=missed, interrupted=stop.is_set(),
                      last_phase=k * period)
        print("STREAMED " + json.dumps(stream), flush=True)

    try:
        deadline = time.monotonic() + 120
        while js_pub.get_subscription_count() == 0 or rew_pub.get_subscription_count() == 0:
            if stop.is_set() or time.monotonic() > deadline:
                print("DONE " + json.dumps({"error": "env_bridge did not subscribe"}), flush=True)
                return 1
            time.sleep(0.01)
        print("READY", flush=True)
        while not stop.is_set():
            try:
                cmd = cmds.get(timeout=0.1)
            except queue.Empty:
                continue
            if cmd == "open":
                publish(0.0)
                sent["opening"] += 1
                print(f"OPENED {sent['opening']}", flush=True)
            elif cmd == "close":
                publish(stream.get("last_phase", 0.0))
                sent["closing"] += 1
                print(f"CLOSED {sent['closing']}", flush=True)
            elif cmd == "go" and not stream:
                run_stream()
            elif cmd == "exit":
                break
        print("DONE " + json.dumps({**stream, "sent_by_phase": sent, "sent_total": sum(sent.values()),
                                    "interrupted": stop.is_set()}), flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


class SensorLink:
    """The sensor process: commands to its stdin, its stdout lines collected by a thread."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self.reader = threading.Thread(target=lambda: self.lines.extend(iter(proc.stdout.readline, "")),
                                       daemon=True)
        self.reader.start()

    def send(self, cmd: str) -> None:
        with contextlib.suppress(BrokenPipeError, OSError, ValueError):
            self.proc.stdin.write(cmd + "\n")
            self.proc.stdin.flush()

    def line(self, prefix: str) -> str | None:
        """The latest line starting with ``prefix``."""
        for line in reversed(self.lines):
            if line.startswith(prefix):
                return line
        return None

    def json(self, prefix: str) -> dict[str, Any]:
        line = self.line(prefix + " ")
        return json.loads(line[len(prefix) + 1:]) if line else {}


