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
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.load.accounting import (  # noqa: E402  (the repository on the path first)
    COUNTERS,
    NODES,
    accounted,
    analyse,
    cpu_s,
    domain_id,
    is_number,
    number,
    ros_env,
    rss_mib,
    stop_procs,
)
from bench.load.report import print_report  # noqa: E402
from bench.load.sensor import SensorLink, sensor_main  # noqa: E402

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
            if name == "env_bridge" and self._last_td is not None and is_number(values.get("steps", "")):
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
                          and number(v, "steps") >= 1, pace):
                break
        t = time.monotonic() + 0.1  # a status made after every opening message arrived
        spin_until(lambda: report_after("env_bridge", t) is not None, pace)
        seen = int(accounted(listener.latest("env_bridge")[3]))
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
            still_ok = spin_until(lambda: still("env_bridge", stream_end, accounted), 20)
            head = phases["opening"]["unobserved_before_first"]
            n_close = 0
            reached = False
            while n_close < MAX_PACED and not reached:
                paced("close", "CLOSED")
                n_close += 1
                t = time.monotonic()
                target = n_open + streamed["sent"] + n_close - head
                reached = spin_until(lambda t=t, target=target: (v := report_after("env_bridge", t))
                                     is not None and accounted(v) >= target, pace)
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
                if not all(still(n, t0, lambda v: tuple(number(v, k) for k in COUNTERS)) for n in NODES):
                    return False
                last = number(lat["env_bridge"][3], "steps") - 1
                return (len(listener.spikes) == number(lat["clustering"][3], "steps")
                        and listener.td["received"] == number(lat["actor_critic"][3], "steps")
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

