"""Free-running under load: a fake sensor streams a robot's topics at 1 kHz for a bounded time into
the three node processes (loopback only, a ROS domain of its own); records each node's memory and
CPU, the rate it reports having processed, its counters, every spike and every TD error, and
checks each node's counters against what it was sent.

The sensor (a process of its own, driven by the bench over its stdin) publishes ``joint_states``
(sensor_msgs/JointState, joints j0 and j1, positions in [0, 1]) and ``robot_reward``
(std_msgs/Float64).  ``env_bridge`` runs ``source: topics`` with ``rate_hz: 0`` (one step per
joint_states message; ``--bridge-rate`` sets a timer rate instead) and episodes of
``max_episode_steps`` + 1 steps (no terminal topic, so an episode's last step is always step
``max_episode_steps``).  The run, in phases:

1. ready: every node reports on /diagnostics, clustering and actor_critic at level OK (0): their
   layers are built (env_bridge stays at WARN until its first sensor message);
2. opening: the sensor sends single messages, one per ``3 * --diag-period`` s at most, until
   env_bridge has stepped and the TD error of a step has come back, so the whole loop is connected
   before the stream.  Opening messages env_bridge never stepped on (before the first one it
   received, which no sequence-number gap can show) are counted ``unobserved_before_first``
   (normally 0);
3. the stream: ``--warmup`` + ``--duration`` s on a deadline schedule: tick k at t0 + k/rate, a
   tick more than ``MAX_LATE`` periods late is skipped (counted ``missed_ticks``), so the rate
   reached is measured, not assumed;
4. closing (``rate_hz: 0``): once env_bridge's counters stand still, single paced messages until
   env_bridge has accounted for every message sent.  Without it a message lost at the very end of
   the stream would follow the last one env_bridge received and no gap would show it; a lost
   closing message shows as a gap at the next one;
5. drain: until every node's counters stand still and the bench has all their spikes and TD
   errors.

Measured over the last ``--duration`` s of the stream (the window):

* memory: every node's VmRSS (/proc/<pid>/status) once a second; the mean of the window's first
  10 s against its last 10 s, and the least-squares slope.  Flat: growth below
  ``--max-rss-growth`` (4) MiB and slope below ``--max-rss-slope`` (2) MiB/min; leaking 16 bytes
  a message at 1 kHz is about 1 MiB/min, and a one-off 1 MiB allocator step mid-window is a
  slope of about 1.5 MiB/min.  CPU: each node's utime + stime over the window;
* rates: ``steps_per_s`` as each node reports it on /diagnostics (mean over the window) and the
  window's step count over its length, and the window's counter deltas;
* queue growth: the lag in steps between env_bridge's current step and the newest TD error.

Accounting, over the whole run (final counters, after the drain), exact for ``rate_hz: 0``:

* env_bridge: ``steps + lost + rejected + unobserved_before_first == sent``.  ``lost`` counts the
  gaps in the sensor's publication sequence numbers (messages overwritten in env_bridge's
  sensor-data queue of depth 5 while it was busy, or lost on the way), so every message between
  the first and the last one env_bridge received is stepped on, lost or rejected; the opening and
  the closing pin down the first and the last.  With a timer (``--bridge-rate``) messages
  superseded between two ticks are received but neither stepped on nor counted, and the timer
  steps on after the stream (``dropped``): only ``steps - dropped + lost <= sent`` is checked;
* clustering: ``steps + dropped`` against the observations env_bridge published (one per step;
  one that overflowed clustering's reader queue is a skipped step like one it passed over).
  ``dropped`` is the steps it skipped as its sequencer counts them: exactly inside an episode;
  across an episode end the new episode's skipped steps + 1 (a lower bound: it cannot know how
  many of the old episode's last steps it missed).  The bench reads the clustered steps off
  ``spikes`` and checks that ``dropped`` is that rule applied to them and that ``observations -
  steps - dropped`` is exactly the old episodes' steps the rule leaves out (``undercount``, 0 when
  no episode end was skipped by more than its last step).  ``td_missed`` (TD errors it gave up on,
  apart from ``dropped``) is compared with a lower bound: its clustered steps, episode ends aside,
  for which actor_critic sent no TD error (TD errors lost in clustering's reader queue come on
  top, unseen by the bench), less those still awaiting their TD error when the stream stops
  (``awaiting_td`` on its diagnostics); below it is a failed check;
* actor_critic: the same against env_bridge's steps, read off ``td_error``; and every episode end
  is learned (a TD error of the episode's last step; one whose own spike was dropped is learned on
  the newest spike before it) or counted in ``ends_not_learned``: ``episodes == ends learned +
  ends_not_learned``, ``ends_not_learned`` == the episode ends the TD stream jumps over, and the
  first TD error of each episode is 0 (no bootstrap across the boundary);
* episodes: the three nodes' counts and their differences; a node counts the episodes from that
  of its first step to that of its last (clustering: the ends it clustered, whose TD error it
  applied or that a new episode overtook, plus those it jumped over), so the differences are
  checked against the first and last steps each node took (0 after the opening and closing);
* diagnostics: ``level`` of every status received is one byte of value 0..3;
* TD errors: every ``td_error`` message is decoded and checked finite.

The bench's own subscriptions to ``spikes`` and ``td_error`` (reliable, depth 1000) cost this
process CPU (reported with the sensor's); the checks need them complete (one spike per clustering
step, one TD error per actor_critic step).

Exit status 1 if a node's memory is not flat, a TD error is not finite or none arrived, a node
died (or did not exit 0 on SIGINT), a diagnostics level is invalid, an episode's first TD error
is not 0, or (``rate_hz: 0``) a count above is not exactly as stated: env_bridge's identity,
``dropped`` by the rule with the rest exactly the undercount, the episode ends, the streams
complete.

    python bench/bench_load.py [--duration 60] [--rate 1000] [--out results/bench_load.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import queue
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NODES = ("env_bridge", "clustering", "actor_critic")
MAX_LATE = 5  # sensor ticks: a tick later than this many periods is skipped, not sent in a burst
COUNTERS = ("steps", "episodes", "dropped", "late", "stale", "rejected", "duplicate", "resent",
            "lost", "td_missed", "ends_not_learned", "reset_wait")  # the last four: one node's own
MAX_PACED = 5  # opening / closing messages sent at most

PARAMS = """\
/**:
  ros__parameters:
    timing: free_running
    diagnostics_period: {diag_period}
env_bridge:
  ros__parameters:
    source: topics
    rate_hz: {bridge_rate}
    max_episode_steps: {episode_steps}
    observation_topics: "[{{topic: joint_states, adapter: joint_state, joints: [j0, j1]}}]"
    reward_topic: robot_reward
    action_topic: cmd
    action_adapter: "{{adapter: int32, n_actions: 2}}"
    reset_topic: reset
clustering:
  ros__parameters:
    n_neurons: [20]
    obs_low: [0.0, 0.0]
    obs_high: [1.0, 1.0]
    eta: 0.01
    theta_open: 0.01
actor_critic:
  ros__parameters:
    gamma: 0.9
    epsilon_decay_episodes: 30.0
"""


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


# -- helpers ---------------------------------------------------------------------------------------
def domain_id() -> int:
    """A ROS domain id in 1..232 (Fast DDS exits above 232), random per run."""
    return random.Random(os.getpid() ^ time.time_ns()).randint(1, 232)


def ros_env(log_dir: Path, domain: int) -> dict[str, str]:
    from feast_rl_ros.pipeline import node_env

    return node_env(domain, log_dir / "ros_log", localhost=True)


def rss_mib(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """utime + stime of process ``pid`` in seconds (/proc/<pid>/stat)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            rest = f.read().rsplit(")", 1)[1].split()
        return (int(rest[11]) + int(rest[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def stop_procs(procs: dict[str, subprocess.Popen], grace: float = 10.0) -> dict[str, int]:
    from feast_rl_ros.pipeline import stop_processes

    return stop_processes(procs, grace)


def slope_per_min(samples: list[tuple[float, float]]) -> float:
    """Least-squares slope of (seconds, MiB) samples, in MiB per minute."""
    if len(samples) < 2:
        return 0.0
    n = len(samples)
    mt = sum(t for t, _ in samples) / n
    mv = sum(v for _, v in samples) / n
    var = sum((t - mt) ** 2 for t, _ in samples)
    if var == 0:
        return 0.0
    return 60.0 * sum((t - mt) * (v - mv) for t, v in samples) / var


def _mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def _tail(path: Path, n: int = 15) -> list[str]:
    try:
        return path.read_text(errors="replace").splitlines()[-n:]
    except OSError:
        return []


def _num(values: dict[str, str], key: str) -> float:
    try:
        return float(values.get(key, 0))
    except ValueError:
        return math.nan


def _count(values: dict[str, str], key: str) -> float | int:
    """``_num``, as an int when it is one (counters)."""
    v = _num(values, key)
    return int(v) if v.is_integer() else v


def _isnum(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def _accounted(values: dict[str, str]) -> float:
    """The sensor messages env_bridge's counters account for: stepped on (a timer's steps without
    a new message are ``dropped``), lost, rejected, or sent before a reset was done
    (``reset_wait``: not an episode's start)."""
    return (_num(values, "steps") - _num(values, "dropped") + _num(values, "lost")
            + _num(values, "rejected") + _num(values, "reset_wait"))


# -- the steps a node took, read off its output ----------------------------------------------------
def step_stream(keys: list[tuple[int, int]], per_episode: int, env_steps: int) -> dict[str, Any]:
    """The steps one node took (the keys of its spikes or TD errors, in the order it sent them)
    against env_bridge's steps 0 .. ``env_steps`` - 1, in episodes of ``per_episode`` steps:

    * ``skipped``: env_bridge's steps it never took = ``before_first`` + ``within_episodes`` +
      ``across_episode_ends`` + ``after_last``;
    * ``dropped_by_rule``: what the nodes' sequencer counts for them: the gap inside an episode,
      across an episode end the new episode's steps before the one taken + 1, nothing before the
      first step (and nothing after the last); ``undercount`` = ``skipped - dropped_by_rule``;
    * ``ends_taken``: episode ends among the steps taken; ``ends_jumped``: the ends passed over
      between two steps taken (``ends_not_learned`` for actor_critic);
    * ``out_of_order``: a key not after the one before (not counted otherwise).
    """
    end_t = per_episode - 1
    out: dict[str, Any] = {"steps": len(keys), "first": None, "last": None, "out_of_order": 0,
                           "before_first": 0, "within_episodes": 0, "across_episode_ends": 0,
                           "after_last": 0, "skipped": 0, "dropped_by_rule": 0, "undercount": 0,
                           "ends_taken": 0, "ends_jumped": 0}
    if not keys:
        out["skipped"] = out["after_last"] = env_steps
        return out

    def g(k: tuple[int, int]) -> int:
        return k[0] * per_episode + k[1]

    prev: tuple[int, int] | None = None
    for k in keys:
        if prev is not None and g(k) <= g(prev):
            out["out_of_order"] += 1
            continue
        out["ends_taken"] += k[1] == end_t
        if prev is not None:
            gap = g(k) - g(prev) - 1
            ended = prev[1] == end_t
            exp = (prev[0] + 1, 0) if ended else (prev[0], prev[1] + 1)
            if k[0] == exp[0]:
                out["within_episodes"] += gap
                out["dropped_by_rule"] += k[1] - exp[1]
            else:
                out["across_episode_ends"] += gap
                out["dropped_by_rule"] += k[1] + 1
            if k[0] > prev[0]:
                out["ends_jumped"] += k[0] - prev[0] - int(ended)
        prev = k
    out["first"], out["last"] = list(keys[0]), list(prev)
    out["before_first"] = g(keys[0])
    out["after_last"] = max(0, env_steps - 1 - g(prev))
    out["skipped"] = (out["before_first"] + out["within_episodes"] + out["across_episode_ends"]
                      + out["after_last"])
    out["undercount"] = out["skipped"] - out["dropped_by_rule"]
    # the episodes a node counts: from that of its first step to that of its last
    out["episodes_spanned"] = prev[0] + int(prev[1] == end_t) - keys[0][0]
    return out


# -- the listener in this process -------------------------------------------------------------------
class Listener:
    """/diagnostics of the three nodes, and every ``spikes`` and ``td_error`` message."""

    def __init__(self, domain: int, episode_steps: int) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray, Int64MultiArray

        from feast_rl_ros.nodes import protocol as P
        from feast_rl_ros.nodes.common import Codec

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain, args=[])
        self.node = rclpy.create_node("bench_load_listener", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.td_codec = Codec(Float64MultiArray, P.TD_ERROR, 4)  # run, episode, step, delta
        self.spike_codec = Codec(Int64MultiArray, P.SPIKES, 4)
        self.per_episode = episode_steps + 1  # steps 0..max_episode_steps (no terminal topic)
        self.diag: dict[str, list[tuple[float, int | None, str, dict[str, str]]]] = {n: [] for n in NODES}
        self.levels: dict[str, dict[str, int]] = {n: {} for n in NODES}  # level -> statuses
        self.bad_levels: dict[str, list[str]] = {n: [] for n in NODES}   # the first few, as repr
        self.spikes: list[tuple[int, int]] = []
        self.spikes_undecodable = 0
        self.td_keys: list[tuple[int, int]] = []
        self.td = {"received": 0, "finite": 0, "nonfinite": 0, "undecodable": 0,
                   "first_nonfinite": None, "min": math.inf, "max": -math.inf,
                   "new_episodes": 0, "new_episode_nonzero": 0, "first_nonzero_new_episode": None}
        self.lag: list[tuple[float, int]] = []  # (time, env_bridge's step - newest TD step)
        self._last_td: tuple[int, int] | None = None
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 200)
        self.node.create_subscription(Float64MultiArray, "td_error", self._on_td, reliable, raw=True)
        self.node.create_subscription(Int64MultiArray, "spikes", self._on_spike, reliable, raw=True)

    def _g(self, e: int, t: int) -> int:
        return e * self.per_episode + t

    def _on_diag(self, msg: Any) -> None:
        now = time.monotonic()
        for st in msg.status:
            name = st.hardware_id.rsplit("/", 1)[-1]
            if name not in self.diag:
                continue
            raw = st.level
            level = raw[0] if isinstance(raw, bytes | bytearray) and len(raw) == 1 and raw[0] <= 3 \
                else None  # DiagnosticStatus.level: one byte, OK/WARN/ERROR/STALE = 0..3
            self.levels[name][str(level)] = self.levels[name].get(str(level), 0) + 1
            if level is None and len(self.bad_levels[name]) < 10:
                self.bad_levels[name].append(repr(raw))
            values = {kv.key: kv.value for kv in st.values}
            self.diag[name].append((now, level, st.message, values))
            if name == "env_bridge" and self._last_td is not None and _isnum(values.get("steps", "")):
                # env_bridge's steps are consecutive from (0, 0): its newest is step ``steps - 1``
                self.lag.append((now, int(float(values["steps"])) - 1 - self._g(*self._last_td)))

    def _on_spike(self, raw: bytes) -> None:
        try:
            data = self.spike_codec.decode(raw)
            self.spikes.append((int(data[1]), int(data[2])))
        except Exception:
            self.spikes_undecodable += 1

    def _on_td(self, raw: bytes) -> None:
        td = self.td
        td["received"] += 1
        try:
            data = self.td_codec.decode(raw)
            e, t, delta = float(data[1]), float(data[2]), float(data[3])
        except Exception:
            td["undecodable"] += 1
            return
        if math.isfinite(delta):
            td["finite"] += 1
            td["min"], td["max"] = min(td["min"], delta), max(td["max"], delta)
        else:
            td["nonfinite"] += 1
            if td["first_nonfinite"] is None:
                td["first_nonfinite"] = [e, t, repr(delta)]
        if not (math.isfinite(e) and math.isfinite(t)):
            td["undecodable"] += 1
            return
        key = (int(e), int(t))
        if self._last_td is not None and key[0] > self._last_td[0]:
            # actor_critic's first step of an episode has TD 0 (no bootstrap across the boundary)
            td["new_episodes"] += 1
            if delta != 0.0:
                td["new_episode_nonzero"] += 1
                td["first_nonzero_new_episode"] = td["first_nonzero_new_episode"] or [e, t, delta]
        self._last_td = key
        self.td_keys.append(key)

    def spin(self, timeout: float = 0.02) -> None:
        self.ex.spin_once(timeout_sec=timeout)

    def latest(self, name: str) -> tuple[float, int | None, str, dict[str, str]] | None:
        return self.diag[name][-1] if self.diag[name] else None

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


# -- the run ---------------------------------------------------------------------------------------
def run_load(args: argparse.Namespace, log_dir: Path, domain: int) -> dict[str, Any]:
    from feast_rl_ros.pipeline import die_with_parent, node_command

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # this process discovers as they do
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    env = ros_env(log_dir, domain)
    params = log_dir / "load.yaml"
    params.write_text(PARAMS.format(diag_period=args.diag_period, bridge_rate=float(args.bridge_rate),
                                    episode_steps=args.episode_steps))
    timer = args.bridge_rate > 0
    pace = max(1.0, 3 * args.diag_period)  # the wait for one opening / closing message
    result: dict[str, Any] = {
        "config": {"duration_s": args.duration, "warmup_s": args.warmup, "rate_hz": args.rate,
                   "bridge_rate_hz": args.bridge_rate, "max_episode_steps": args.episode_steps,
                   "diagnostics_period_s": args.diag_period, "max_rss_growth_mib": args.max_rss_growth,
                   "max_rss_slope_mib_per_min": args.max_rss_slope, "domain_id": domain,
                   "cores": os.cpu_count(), "load_average_start": round(os.getloadavg()[0], 2)},
        "phases": {}, "errors": [], "warnings": []}
    phases = result["phases"]
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Path] = {}
    sensor: subprocess.Popen | None = None
    link: SensorLink | None = None
    listener = Listener(domain, args.episode_steps)
    rss: dict[str, list[tuple[float, float]]] = {n: [] for n in NODES}
    cpu: dict[str, list[tuple[float, float]]] = {n: [] for n in (*NODES, "sensor", "bench")}
    died: dict[str, float] = {}
    t_start = time.monotonic()

    def dead() -> dict[str, int]:
        return {n: p.returncode for n, p in procs.items() if p.poll() is not None}

    def spin_until(cond: Callable[[], Any], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                return False
            listener.spin(0.02)
            if dead():
                raise RuntimeError(f"node(s) exited: {dead()}")
        return True

    def report_after(name: str, t: float) -> dict[str, str] | None:
        """The counters of ``name``'s latest status if it was received after ``t``."""
        r = listener.latest(name)
        return r[3] if r is not None and r[0] > t else None

    def still(name: str, since: float, fn: Callable[[dict[str, str]], Any]) -> bool:
        """``name``'s last two statuses, both received after ``since``, agree on ``fn``."""
        rec = [r for r in listener.diag[name][-2:] if r[0] > since]
        return len(rec) == 2 and fn(rec[0][3]) == fn(rec[1][3])

    def paced(cmd: str, reply: str) -> None:
        n = len([line for line in link.lines if line.startswith(reply)])
        link.send(cmd)
        if not spin_until(lambda: len([line for line in link.lines if line.startswith(reply)]) > n, 10):
            raise RuntimeError(f"the sensor did not answer {cmd!r}")

    try:
        for name in NODES:
            logs[name] = log_dir / f"{name}.log"
            with open(logs[name], "w") as fh:
                procs[name] = subprocess.Popen(node_command(name, params, {"seed": 0}), env=env,
                                               stdout=fh, stderr=subprocess.STDOUT, cwd=ROOT,
                                               start_new_session=True, preexec_fn=die_with_parent)

        # the sensor starts meanwhile: it waits for env_bridge's subscriptions (prints READY)
        logs["sensor"] = log_dir / "sensor.log"
        with open(logs["sensor"], "w") as fh:
            sensor = subprocess.Popen(
                [sys.executable, str(Path(__file__).resolve()), "--sensor", "--rate", str(args.rate),
                 "--duration", str(args.warmup + args.duration), "--warmup", str(args.warmup)],
                env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=fh, text=True, cwd=ROOT,
                start_new_session=True, preexec_fn=die_with_parent)
        link = SensorLink(sensor)

        # 1. ready: every node reports; clustering and actor_critic at level OK (layers built)
        def ready() -> bool:
            lat = {n: listener.latest(n) for n in NODES}
            return all(lat.values()) and lat["clustering"][1] == 0 and lat["actor_critic"][1] == 0

        if not spin_until(ready, args.start_timeout):
            raise RuntimeError(f"the nodes were not ready after {args.start_timeout:.0f} s: " + ", ".join(
                f"{n}: " + (f"level {v[1]}, {v[2]}" if v else "no diagnostics")
                for n, v in ((n, listener.latest(n)) for n in NODES)))
        phases["ready_s"] = round(time.monotonic() - t_start, 2)
        if not spin_until(lambda: link.line("READY") or link.line("DONE") or sensor.poll() is not None,
                          40) or not link.line("READY"):
            raise RuntimeError("sensor: " + str(link.json("DONE").get("error", "did not start")))

        # 2. opening: single messages until env_bridge has stepped and a TD error came back
        t0 = time.monotonic()
        n_open = 0
        while True:
            if n_open >= MAX_PACED:
                r = listener.latest("env_bridge")
                raise RuntimeError(f"no TD error came back for {n_open} opening messages (env_bridge:"
                                   f" {r[2] if r else 'no diagnostics'})")
            paced("open", "OPENED")
            n_open += 1
            t = time.monotonic()
            if spin_until(lambda t=t: listener.td_keys and (v := report_after("env_bridge", t)) is not None
                          and _num(v, "steps") >= 1, pace):
                break
        t = time.monotonic() + 0.1  # a status made after every opening message arrived
        spin_until(lambda: report_after("env_bridge", t) is not None, pace)
        seen = int(_accounted(listener.latest("env_bridge")[3]))
        phases["opening"] = {"messages": n_open, "env_bridge_accounted": seen,
                             "unobserved_before_first": n_open - seen,
                             "seconds": round(time.monotonic() - t0, 2)}

        # 3. the stream
        link.send("go")
        if not spin_until(lambda: link.line("START"), 10):
            raise RuntimeError("the sensor did not start its stream")
        next_sample = time.monotonic()
        hard_end = time.monotonic() + args.warmup + args.duration + 45
        me = os.getpid()
        while not link.line("STREAMED "):
            listener.spin(0.02)
            now = time.monotonic()
            if now >= next_sample:
                for n, p in procs.items():
                    v, c = rss_mib(p.pid), cpu_s(p.pid)
                    if v is not None and c is not None and p.poll() is None:
                        rss[n].append((now, v))
                        cpu[n].append((now, c))
                for n, pid in (("sensor", sensor.pid), ("bench", me)):
                    if (c := cpu_s(pid)) is not None:
                        cpu[n].append((now, c))
                next_sample += 1.0
            for n, code in dead().items():
                if n not in died:
                    died[n] = now
                    result["errors"].append(f"{n} died (exit code {code}) during the stream")
            if died:
                break
            if sensor.poll() is not None:
                raise RuntimeError(f"the sensor exited during the stream ({sensor.returncode})")
            if now > hard_end:
                raise RuntimeError("the sensor did not finish its stream in time")
        stream_end = time.monotonic()
        if died:
            raise RuntimeError("a node died")
        streamed = link.json("STREAMED")

        # 4. closing: once env_bridge stands still, single messages until it accounted for all
        if not timer:
            t0 = time.monotonic()
            still_ok = spin_until(lambda: still("env_bridge", stream_end, _accounted), 20)
            head = phases["opening"]["unobserved_before_first"]
            n_close = 0
            reached = False
            while n_close < MAX_PACED and not reached:
                paced("close", "CLOSED")
                n_close += 1
                t = time.monotonic()
                target = n_open + streamed["sent"] + n_close - head
                reached = spin_until(lambda t=t, target=target: (v := report_after("env_bridge", t))
                                     is not None and _accounted(v) >= target, pace)
            phases["closing"] = {"env_bridge_still_after_stream": still_ok, "messages": n_close,
                                 "all_accounted": reached, "seconds": round(time.monotonic() - t0, 2)}

        # 5. drain: every node's counters stand still, the bench has all spikes and TD errors
        t0 = time.monotonic()
        if timer:  # env_bridge's timer steps on: only a fixed wait
            spin_until(lambda: False, 3 * args.diag_period + 0.5)
            settled = None
        else:
            def drained() -> bool:
                lat = {n: listener.latest(n) for n in NODES}
                if not all(still(n, t0, lambda v: tuple(_num(v, k) for k in COUNTERS)) for n in NODES):
                    return False
                last = _num(lat["env_bridge"][3], "steps") - 1
                return (len(listener.spikes) == _num(lat["clustering"][3], "steps")
                        and listener.td["received"] == _num(lat["actor_critic"][3], "steps")
                        and bool(listener.spikes) and listener._g(*listener.spikes[-1]) == last
                        and bool(listener.td_keys) and listener._g(*listener.td_keys[-1]) == last)

            settled = spin_until(drained, 20)
        phases["drain"] = {"settled": settled, "seconds": round(time.monotonic() - t0, 2)}
        link.send("exit")
        spin_until(lambda: link.line("DONE ") or sensor.poll() is not None, 10)
        for n, code in dead().items():
            if n not in died:
                died[n] = stream_end
                result["errors"].append(f"{n} died (exit code {code}) after the stream")
    except (Exception, KeyboardInterrupt) as exc:  # report what was measured, then fail
        import traceback

        result["errors"].append(f"{type(exc).__name__}: {exc}")
        result["traceback"] = traceback.format_exc()
    finally:
        if sensor is not None and sensor.poll() is None:
            if link is not None:
                link.send("exit")
            with contextlib.suppress(subprocess.TimeoutExpired):
                sensor.wait(timeout=5)
            stop_procs({"sensor": sensor})
        if link is not None:
            link.reader.join(timeout=5)
        t_stop = time.monotonic()
        codes = stop_procs(procs)
        phases["stop_s"] = round(time.monotonic() - t_stop, 2)
        result["config"]["load_average_end"] = round(os.getloadavg()[0], 2)
        result["config"]["seconds"] = round(time.monotonic() - t_start, 1)
        listener.close()
    lines = link.lines if link is not None else []
    return analyse(result, listener, rss, cpu, procs, codes, died, lines, logs, args)


# -- analysis --------------------------------------------------------------------------------------
def _sensor_summary(lines: list[str]) -> tuple[dict[str, Any], float, float]:
    """The sensor's counts and rates, and the window (monotonic start, end)."""
    done: dict[str, Any] = {}
    streamed: dict[str, Any] = {}
    mark: tuple[float, int] | None = None
    for line in lines:
        if line.startswith("DONE "):
            done = json.loads(line[5:])
        elif line.startswith("STREAMED "):
            streamed = json.loads(line[9:])
        elif line.startswith("MARK "):
            _, t, n = line.split()
            mark = (float(t), int(n))
    s: dict[str, Any] = {}
    if "error" in done:
        s["error"] = done["error"]
    if "sent_total" in done:
        s["sent_total"] = done["sent_total"]
        s["sent_by_phase"] = done["sent_by_phase"]
    if not streamed:
        return s, math.nan, math.nan
    t0, t1 = streamed["t0"], streamed["t1"]
    mark = mark or (t0, 0)
    win = max(t1 - mark[0], 1e-9)
    s.update({"stream_sent": streamed["sent"], "stream_s": round(t1 - t0, 3),
              "rate_hz_stream": round(streamed["sent"] / max(t1 - t0, 1e-9), 1),
              "sent_window": streamed["sent"] - mark[1], "window_s": round(win, 3),
              "rate_hz_window": round((streamed["sent"] - mark[1]) / win, 1),
              "missed_ticks": streamed["missed_ticks"], "interrupted": streamed["interrupted"]})
    return s, mark[0], t1


def _node_info(n: str, listener: Listener, rss: list[tuple[float, float]], cpu: list[tuple[float, float]],
               w0: float, w1: float, edge: float) -> dict[str, Any]:
    rec = listener.diag[n]
    final = rec[-1][3] if rec else {}
    inwin = [r for r in rec if w0 <= r[0] <= w1]
    info: dict[str, Any] = {
        "diagnostics_received": len(rec), "levels": listener.levels[n],
        "invalid_levels": listener.bad_levels[n],
        # the counters, and any the node adds (``extra``: restarts, ...)
        "final": {**{k: _count(final, k) for k in COUNTERS},
                  **{k: _count(final, k) for k in final if k not in COUNTERS and _isnum(final[k])}}
        if final else {},
        "final_message": rec[-1][2] if rec else None}
    if len(inwin) >= 2:
        (ta, _, _, va), (tb, _, _, vb) = inwin[0], inwin[-1]
        info["window"] = {k: _count(vb, k) - _count(va, k) for k in COUNTERS}
        info["steps_per_duration"] = round(info["window"]["steps"] / (tb - ta), 1)
        sps = [_num(r[3], "steps_per_s") for r in inwin[1:]]
        info["steps_per_s_reported"] = {"mean": round(_mean(sps), 1), "min": min(sps), "max": max(sps)}
    samples = [(t - w0, v) for t, v in rss if w0 <= t <= w1]
    first = [v for t, v in samples if t <= edge]
    last = [v for t, v in samples if t >= (w1 - w0) - edge]
    if first and last:
        info["rss_mib"] = {"at_start": round(rss[0][1], 2), "first": round(_mean(first), 2),
                           "last": round(_mean(last), 2), "at_end": round(rss[-1][1], 2),
                           "growth": round(_mean(last) - _mean(first), 2),
                           "slope_per_min": round(slope_per_min(samples), 3),
                           "max": round(max(v for _, v in samples), 2),
                           "samples": [[round(t, 1), round(v, 2)] for t, v in samples]}
    c = [(t, v) for t, v in cpu if w0 <= t <= w1]
    if len(c) >= 2:
        info["cpu_percent_window"] = round(100 * (c[-1][1] - c[0][1]) / (c[-1][0] - c[0][0]), 1)
    return info


def analyse(result: dict[str, Any], listener: Listener, rss: dict[str, list[tuple[float, float]]],
            cpu: dict[str, list[tuple[float, float]]], procs: dict[str, subprocess.Popen],
            codes: dict[str, int], died: dict[str, float], sensor_lines: list[str],
            logs: dict[str, Path], args: argparse.Namespace) -> dict[str, Any]:
    timer = args.bridge_rate > 0
    sensor, w0, w1 = _sensor_summary(sensor_lines)
    if "error" in sensor:
        result["errors"].append(f"sensor: {sensor['error']}")
    result["sensor"] = sensor
    edge = min(10.0, args.duration / 3)  # the "first 10 s" and "last 10 s" of the window

    nodes: dict[str, Any] = {}
    for n in NODES:
        info = {"alive_until_stop": n not in died, "exit_code": codes.get(n),
                **_node_info(n, listener, rss[n], cpu[n], w0, w1, edge)}
        if n in died or codes.get(n) not in (0, None):
            info["log_tail"] = _tail(logs[n])
        nodes[n] = info
    result["nodes"] = nodes
    for n in ("sensor", "bench"):
        c = [(t, v) for t, v in cpu[n] if w0 <= t <= w1]
        if len(c) >= 2:
            result["config"][f"{n}_cpu_percent_window"] = round(100 * (c[-1][1] - c[0][1])
                                                                / (c[-1][0] - c[0][0]), 1)

    # accounting over the whole run (final counters, after the drain)
    fin = {n: nodes[n]["final"] for n in NODES}
    td = dict(listener.td)
    acc: dict[str, Any] = {}
    per_episode = args.episode_steps + 1
    if sensor.get("sent_total") is not None and all(fin.values()):
        eb = fin["env_bridge"]
        sent, eb_steps = sensor["sent_total"], int(eb["steps"])
        head = result["phases"].get("opening", {}).get("unobserved_before_first", 0)
        e: dict[str, Any] = {"sent": sent, "steps": eb["steps"], "lost": eb["lost"],
                             "rejected": eb["rejected"], "dropped": eb["dropped"],
                             "reset_wait": eb.get("reset_wait", 0),
                             "unobserved_before_first": head}
        if timer:
            e["identity"] = "steps - dropped + lost + rejected + reset_wait <= sent"
            e["superseded_between_ticks"] = sent - head - _accounted(
                {k: str(v) for k, v in eb.items()})
            e["holds"] = e["superseded_between_ticks"] >= 0
            e["exact"] = None
        else:
            e["identity"] = ("steps + lost + rejected + reset_wait + unobserved_before_first =="
                             " sent")
            e["residual"] = sent - eb["steps"] - eb["lost"] - eb["rejected"] - e["reset_wait"] - head
            e["exact"] = e["residual"] == 0
            e["steps_plus_lost_equals_sent"] = eb["steps"] + eb["lost"] == sent
        acc["env_bridge"] = e
        for n, keys, received in (("clustering", listener.spikes, len(listener.spikes)),
                                  ("actor_critic", listener.td_keys, td["received"])):
            f, s = fin[n], step_stream(keys, per_episode, eb_steps)
            d: dict[str, Any] = {
                "steps_in": eb_steps, "steps": f["steps"], "dropped": f["dropped"],
                "steps_plus_dropped": f["steps"] + f["dropped"],
                "unaccounted": eb_steps - f["steps"] - f["dropped"],
                "received_by_bench": received,
                "stream_complete": received == len(keys) == f["steps"] and s["out_of_order"] == 0,
                "stream": s,
                "dropped_as_documented": f["dropped"] == s["dropped_by_rule"],
            }
            d["identity_exact"] = d["unaccounted"] == 0  # steps + dropped == steps in
            d["unaccounted_is_undercount"] = d["unaccounted"] == s["undercount"]
            d["episodes"] = f["episodes"]
            d["ends_taken"] = s["ends_taken"]
            d["ends_jumped"] = s["ends_jumped"]
            if n == "actor_critic":
                d["ends_not_learned"] = f["ends_not_learned"]
                d["episodes_accounted"] = (f["episodes"] == s["ends_taken"] + f["ends_not_learned"]
                                           and f["ends_not_learned"] == s["ends_jumped"])
            else:
                # clustering gives up on a clustered step's TD error (td_missed) when a newer one
                # is applied first.  At least every clustered step without a TD error but an
                # episode's last (a new episode overtakes that one: counted late) ends so; also
                # those whose TD error it did not get (its reader queue of 50 overflowed), which
                # the bench cannot see: a lower bound.  Below it: steps given up on uncounted
                learned = set(listener.td_keys)
                d["td_missed"] = f["td_missed"]
                d["td_missed_lower_bound"] = sum(1 for k in keys if k not in learned
                                                 and k[1] != per_episode - 1)
                d["awaiting_td"] = int(f.get("awaiting_td", 0))  # still waiting when stopped
                d["td_missed_uncounted"] = max(0, d["td_missed_lower_bound"] - f["td_missed"]
                                               - d["awaiting_td"])
                # the bound needs every TD error actor_critic sent (the bench's reader can fall
                # behind on a busy machine: then it is not checked)
                d["td_stream_complete"] = len(listener.td_keys) == fin["actor_critic"]["steps"]
                if not d["td_stream_complete"]:
                    result["warnings"].append("the bench missed TD errors: td_missed not checked")
                elif d["td_missed_uncounted"]:
                    result["errors"].append(
                        f"clustering gave up on at least {d['td_missed_uncounted']} TD errors without"
                        " counting them in td_missed")
                d["episodes_accounted"] = f["episodes"] == s["ends_taken"] + s["ends_jumped"]
            acc[n] = d
        ep = {n: fin[n]["episodes"] for n in NODES}
        acc["episodes"] = {
            **ep,
            "env_bridge_minus_clustering": ep["env_bridge"] - ep["clustering"],
            "env_bridge_minus_actor_critic": ep["env_bridge"] - ep["actor_critic"],
            "clustering_minus_actor_critic": ep["clustering"] - ep["actor_critic"],
            # a node counts the episodes from that of its first step to that of its last
            "expected_env_bridge_minus_clustering":
                ep["env_bridge"] - acc["clustering"]["stream"].get("episodes_spanned", 0),
            "expected_env_bridge_minus_actor_critic":
                ep["env_bridge"] - acc["actor_critic"]["stream"].get("episodes_spanned", 0)}
    result["accounting"] = acc
    for k in ("min", "max"):
        td[k] = None if not math.isfinite(td[k]) else round(td[k], 6)
    td["first_key"] = list(listener.td_keys[0]) if listener.td_keys else None
    td["last_key"] = list(listener.td_keys[-1]) if listener.td_keys else None
    result["td"] = td
    lag = [(t - w0, v) for t, v in listener.lag if w0 <= t <= w1]
    lf = [v for t, v in lag if t <= edge]
    ll = [v for t, v in lag if t >= (w1 - w0) - edge]
    srt = sorted(v for _, v in lag)
    result["lag_steps"] = {"first": _mean(lf), "last": _mean(ll),
                           "median": srt[len(srt) // 2] if srt else None,
                           "p95": srt[int(0.95 * (len(srt) - 1))] if srt else None,
                           "max": srt[-1] if srt else None}

    growth_ok = all("rss_mib" in nodes[n] and nodes[n]["rss_mib"]["growth"] < args.max_rss_growth
                    and nodes[n]["rss_mib"]["slope_per_min"] < args.max_rss_slope for n in NODES)
    checks: dict[str, bool] = {
        "memory_flat": growth_ok,
        "td_finite": td["nonfinite"] == 0 and td["undecodable"] == 0,
        "td_received": td["received"] > 0,
        "nodes_alive": not died and all(codes.get(n) == 0 for n in NODES),
        "no_errors": not result["errors"],
        "diagnostics_level_valid": all(nodes[n]["diagnostics_received"] > 0
                                       and not nodes[n]["invalid_levels"] for n in NODES),
        "td_zero_at_episode_start": td["new_episode_nonzero"] == 0,
    }
    if not timer:
        cl, ac = acc.get("clustering", {}), acc.get("actor_critic", {})
        checks.update({
            "env_bridge_exact": acc.get("env_bridge", {}).get("exact") is True,
            "streams_complete": bool(cl.get("stream_complete")) and bool(ac.get("stream_complete")),
            "clustering_dropped_as_documented": bool(cl.get("dropped_as_documented"))
            and bool(cl.get("unaccounted_is_undercount")),
            "actor_critic_dropped_as_documented": bool(ac.get("dropped_as_documented"))
            and bool(ac.get("unaccounted_is_undercount")),
            "episode_ends_accounted": bool(cl.get("episodes_accounted"))
            and bool(ac.get("episodes_accounted")),
        })
    result["checks"] = checks
    result["ok"] = all(checks.values())
    return result


# -- report ----------------------------------------------------------------------------------------
def _f(v: Any, spec: str = ",.0f") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v, spec)


def print_report(r: dict[str, Any]) -> None:
    c, s, ph = r["config"], r["sensor"], r["phases"]
    print(f"free-running load: {c['cores']} cores, load average {c['load_average_start']} ->"
          f" {c.get('load_average_end')}; env_bridge rate_hz {c['bridge_rate_hz']}"
          f" ({'one step per message' if not c['bridge_rate_hz'] else 'timer'}), episodes of"
          f" {c['max_episode_steps'] + 1} steps; {c.get('seconds')} s in all, CPU of the sensor"
          f" {_f(c.get('sensor_cpu_percent_window'), '.0f')} %, of this bench"
          f" {_f(c.get('bench_cpu_percent_window'), '.0f')} %")
    if "sent_window" in s:
        print(f"fake sensor: {s['sent_window']:,} joint_states + reward sent in the {s['window_s']:.1f} s"
              f" window = {s['rate_hz_window']:,.1f} Hz (target {c['rate_hz']:g}; missed ticks"
              f" {s['missed_ticks']}); {s.get('sent_total', 0):,} in all ({s.get('sent_by_phase')},"
              f" the stream incl. {c['warmup_s']:g} s warm-up)")
    op, cl, dr = ph.get("opening", {}), ph.get("closing", {}), ph.get("drain", {})
    print(f"phases: ready after {ph.get('ready_s')} s; opening {op.get('messages')} message(s),"
          f" {op.get('unobserved_before_first')} unobserved, {op.get('seconds')} s; closing"
          f" {cl.get('messages')} message(s), all accounted {cl.get('all_accounted')}, {cl.get('seconds')} s;"
          f" drain settled {dr.get('settled')}, {dr.get('seconds')} s")
    print(f"{'node':<13}{'steps/s':>8}{'(min)':>6}{'st/dur':>7}{'steps':>8}{'dropped':>8}{'lost':>7}"
          f"{'late':>7}{'td_mis':>7}{'ends_nl':>8}  {'RSS start':>9}{'first10':>8}{'last10':>7}{'end':>7}"
          f"{'growth':>7}{'MiB/min':>8}{'cpu%':>6} exit")
    for n in NODES:
        i = r["nodes"][n]
        w, m = i.get("window", {}), i.get("rss_mib", {})
        sps = i.get("steps_per_s_reported", {})
        print(f"{n:<13}{_f(sps.get('mean')):>8}{_f(sps.get('min')):>6}{_f(i.get('steps_per_duration')):>7}"
              f"{_f(w.get('steps')):>8}{_f(w.get('dropped')):>8}{_f(w.get('lost')):>7}{_f(w.get('late')):>7}"
              f"{_f(w.get('td_missed')):>7}{_f(w.get('ends_not_learned')):>8}  "
              f"{_f(m.get('at_start'), '.1f'):>9}{_f(m.get('first'), '.1f'):>8}{_f(m.get('last'), '.1f'):>7}"
              f"{_f(m.get('at_end'), '.1f'):>7}{_f(m.get('growth'), '+.2f'):>7}"
              f"{_f(m.get('slope_per_min'), '+.2f'):>8}{_f(i.get('cpu_percent_window'), '.0f'):>6}"
              f" {i['exit_code']}" + ("" if i["alive_until_stop"] else "  DIED"))
    print("  (steps/s: the nodes' own steps_per_s over the window; st/dur and the counters: the"
          " window's deltas; RSS in MiB: first sample, first/last 10 s means, last sample)")
    a = r["accounting"]
    if a:
        e = a["env_bridge"]
        if "residual" in e:
            print(f"env_bridge:   sent {e['sent']:,} = steps {e['steps']:,.0f} + lost {e['lost']:,.0f}"
                  f" + rejected {e['rejected']:,.0f} + unobserved before its first"
                  f" {e['unobserved_before_first']}"
                  f" + residual {e['residual']:,.0f}: " + ("exact" if e["exact"] else "NOT EXACT"))
        else:
            print(f"env_bridge:   sent {e['sent']:,}; steps - dropped + lost + rejected ="
                  f" {e['sent'] - e['superseded_between_ticks'] - e['unobserved_before_first']:,.0f}"
                  f" ({e['superseded_between_ticks']:,.0f} superseded between timer ticks)")
        for n in ("clustering", "actor_critic"):
            d, st = a[n], a[n]["stream"]
            print(f"{n + ':':<13} steps {d['steps']:,.0f} + dropped {d['dropped']:,.0f} ="
                  f" {d['steps_plus_dropped']:,.0f} of {d['steps_in']:,} env steps (unaccounted"
                  f" {d['unaccounted']:,.0f}"
                  + (", exact" if d["identity_exact"] else "") + f"); read off its"
                  f" {'spikes' if n == 'clustering' else 'TD errors'} ({d['received_by_bench']:,} received):"
                  f" skipped {st['skipped']:,} = {st['before_first']} before its first +"
                  f" {st['within_episodes']:,} inside episodes + {st['across_episode_ends']:,} across"
                  f" episode ends + {st['after_last']} after its last; by its rule {st['dropped_by_rule']:,}"
                  f" (undercount {st['undercount']:,}): dropped as documented {d['dropped_as_documented']}")
        ac, cl, ep = a["actor_critic"], a["clustering"], a["episodes"]
        print(f"episodes: env_bridge {ep['env_bridge']:.0f}, clustering {ep['clustering']:.0f}"
              f" ({cl['ends_taken']} ends clustered + {cl['ends_jumped']} jumped over), actor_critic"
              f" {ep['actor_critic']:.0f} ({ac['ends_taken']} ends learned + {ac['ends_not_learned']:.0f}"
              f" not learned; {ac['ends_jumped']} jumped over in the TD stream); env_bridge minus"
              f" clustering {ep['env_bridge_minus_clustering']:.0f} (expected"
              f" {ep['expected_env_bridge_minus_clustering']:.0f}), minus actor_critic"
              f" {ep['env_bridge_minus_actor_critic']:.0f} (expected"
              f" {ep['expected_env_bridge_minus_actor_critic']:.0f}); clustering td_missed"
              f" {cl['td_missed']:,.0f} (at least {cl['td_missed_lower_bound']:,}: its clustered steps"
              " without a TD error, episode ends aside)")
    td = r["td"]
    print(f"TD errors: {td['received']:,} received (actor_critic steps"
          f" {_f(r['nodes']['actor_critic'].get('final', {}).get('steps'))}), {td['finite']:,} finite,"
          f" {td['nonfinite']} non-finite, range [{td['min']}, {td['max']}]; {td['new_episodes']}"
          f" episode starts, {td['new_episode_nonzero']} with a nonzero TD")
    lv = {n: r["nodes"][n]["levels"] for n in NODES}
    print(f"diagnostics levels (level: statuses): {lv}")
    lag = r["lag_steps"]
    print(f"lag env_bridge step - newest TD step (at each env_bridge status): first-10-s mean"
          f" {_f(lag['first'], '.1f')}, last-10-s mean {_f(lag['last'], '.1f')}, median"
          f" {_f(lag['median'])}, p95 {_f(lag['p95'])}, max {_f(lag['max'])} steps")
    for err in r["errors"]:
        print(f"error: {err}")
    for w in r.get("warnings", []):
        print(f"warning: {w}")
    bad = [k for k, v in r["checks"].items() if not v]
    print("verdict: " + ("OK" if r["ok"] else "FAIL (" + ", ".join(bad) + ")")
          + f"  [flat: growth < {c['max_rss_growth_mib']:g} MiB and slope <"
            f" {c['max_rss_slope_mib_per_min']:g} MiB/min]")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="measured seconds (after the warm-up)")
    ap.add_argument("--rate", type=float, default=1000.0, help="sensor messages per second")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_load.json"))
    ap.add_argument("--warmup", type=float, default=5.0, help="seconds of stream before the window")
    ap.add_argument("--bridge-rate", type=float, default=0.0,
                    help="env_bridge rate_hz (0: one step per joint_states message)")
    ap.add_argument("--episode-steps", type=int, default=500, help="env_bridge max_episode_steps")
    ap.add_argument("--diag-period", type=float, default=0.5, help="the nodes' diagnostics_period")
    ap.add_argument("--max-rss-growth", type=float, default=4.0,
                    help="flat: last-10-s minus first-10-s mean RSS below this (MiB)")
    ap.add_argument("--max-rss-slope", type=float, default=2.0,
                    help="flat: RSS least-squares slope below this (MiB/min)")
    ap.add_argument("--start-timeout", type=float, default=60.0)
    ap.add_argument("--domain", type=int, default=None, help="ROS domain id (default: random)")
    ap.add_argument("--log-dir", default=None, help="node logs (default: a temporary directory)")
    ap.add_argument("--quiet", action="store_true", help="no table, only the JSON file")
    ap.add_argument("--sensor", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.sensor:
        return sensor_main(args.rate, args.duration, args.warmup)
    try:
        import rclpy  # noqa: F401
    except ImportError:
        print("bench_load: rclpy is not installed (./run.sh installs requirements/ros.txt)")
        return 0
    log_dir = Path(args.log_dir or tempfile.mkdtemp(prefix="bench_load_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    domain = args.domain if args.domain is not None else domain_id()
    result = run_load(args, log_dir, domain)
    result["config"]["log_dir"] = str(log_dir)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    if not args.quiet:
        print_report(result)
        print(f"wrote {out}")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
