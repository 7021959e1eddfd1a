"""The agent on a robot, measured in one run: sensor-to-command latency at 50, 200 and 500 Hz, and
learning on the robot's own episodes.

The robot is the test robot of ``test/system/pole_robot.py`` (a pole on a cart stepping on
wall-clock time at the rate given), wired by ``config/robot_example.yaml`` (free-running, one
step per ``joint_states`` message, the agent in the namespace ``agent``).

* **latency** (``--seconds`` s at each rate, after a warm-up): ``env_bridge`` measures, for every
  command, the time from the source timestamp of the sensor message its step used to the
  command's publication (p50, p99), and counts a command *late* when it went out more than one
  control period (the sensor's interval) after its step began; both from its ``/diagnostics``.
  Also the sensor messages the bridge never got (``lost``) and the control periods without a new
  observation (``no_fresh``);
* **learning** (``--runs`` runs of ``--episodes`` at 50 Hz, ``--skip-learning`` to leave it
  out): the mean episode length of the first and the last 50 episodes, as the robot ends them
  (its reward at 0 and its ``episode_done``, its time limit 500 steps), per run and over the
  runs; the claim checked, on the mean over the runs, is last 50 >= 1.5 x first 50.  Also the
  CPU time of each process over the latency window (share of one core).

    python bench/bench_robot.py [--rates 50 200 500] [--seconds 20] [--episodes 300] [--runs 3]
                                [--out results/bench_robot.json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PRESET = ROOT / "config" / "robot_example.yaml"
NODES = ("env_bridge", "clustering", "actor_critic")
NS = "agent"


def env_for(domain: int, log_dir: Path) -> dict[str, str]:
    from feast_rl_ros.pipeline import node_env

    return node_env(domain, log_dir, localhost=True)


def robot(rate: float, env: dict[str, str], log: Path, seed: int = 0,
          limit: int = 10**6) -> subprocess.Popen:
    from feast_rl_ros.pipeline import die_with_parent

    return subprocess.Popen([sys.executable, str(ROOT / "test" / "system" / "pole_robot.py"),
                             "--rate", str(rate), "--limit", str(limit), "--seed", str(seed)], env=env,
                            stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=die_with_parent)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux ``/proc``; 0 elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def latency_at(rate: float, seconds: float, warmup: float, tmp: Path,
               executor: str = "events") -> dict[str, Any]:
    """One rate: the robot, the three nodes, the bridge's diagnostics over ``seconds``."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from feast_rl_ros.pipeline import die_with_parent, stop_processes

    domain = random.randint(1, 232)
    env = env_for(domain, tmp / f"log{rate:g}")
    procs = {"robot": robot(rate, env, tmp / f"robot{rate:g}.log")}
    for n in NODES:
        procs[n] = subprocess.Popen(
            [sys.executable, "-m", f"feast_rl_ros.nodes.{n}", "--ros-args", "-r", f"__ns:=/{NS}",
             "--params-file", str(PRESET), "-p", "diagnostics_period:=0.5", "-p",
             f"executor:={executor if n != 'env_bridge' else 'single_threaded'}"], env=env, cwd=ROOT,
            stdout=open(tmp / f"{n}{rate:g}.log", "w"), stderr=subprocess.STDOUT,  # noqa: SIM115
            start_new_session=True, preexec_fn=die_with_parent)
    os.environ.update({k: v for k, v in env.items() if k.startswith("ROS_")})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, args=[])
    node = rclpy.create_node("bench_robot", context=ctx)
    last: dict[str, dict[str, str]] = {}

    def on_diag(msg: Any) -> None:
        for st in msg.status:
            last[st.hardware_id] = {kv.key: kv.value for kv in st.values}

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    bridge = f"/{NS}/env_bridge"

    def spin(until: float) -> None:
        while time.monotonic() < until:
            ex.spin_once(timeout_sec=0.05)

    try:
        deadline = time.monotonic() + 60
        while float(last.get(bridge, {}).get("steps", 0)) < 50:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{rate} Hz: the nodes did not start stepping")
            ex.spin_once(timeout_sec=0.05)
        spin(time.monotonic() + warmup)
        start = dict(last[bridge])
        cpu0 = {k: cpu_seconds(p.pid) for k, p in procs.items()} | {"bench": time.process_time()}
        spin(time.monotonic() + seconds)
        end = dict(last[bridge])
        cpu1 = {k: cpu_seconds(p.pid) for k, p in procs.items()} | {"bench": time.process_time()}
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        stop_processes(procs)

    def num(d: dict[str, str], k: str) -> float:
        return float(d.get(k, 0))

    steps = num(end, "steps") - num(start, "steps")
    return {"rate_hz": rate, "executor": executor, "seconds": seconds, "steps": steps,
            "steps_per_s": steps / seconds,
            "latency_p50_ms": num(end, "latency_p50_ms"), "latency_p99_ms": num(end, "latency_p99_ms"),
            "in_p50_ms": num(end, "latency_in_p50_ms"), "in_p99_ms": num(end, "latency_in_p99_ms"),
            "loop_p50_ms": num(end, "latency_loop_p50_ms"),
            "loop_p99_ms": num(end, "latency_loop_p99_ms"),
            "late_share": num(end, "late_share"), "control_period_ms": num(end, "control_period_ms"),
            "lost": num(end, "lost") - num(start, "lost"),
            "no_fresh": num(end, "no_fresh") - num(start, "no_fresh"),
            "episodes": num(end, "episodes") - num(start, "episodes"),
            "cpu_share": {k: round((cpu1[k] - cpu0[k]) / seconds, 3) for k in cpu0}}


def learning(episodes: int, seed: int, tmp: Path) -> dict[str, Any]:
    """``episodes`` robot episodes at 50 Hz through feast-rl pipeline's Pipeline: the learner's
    seed and the robot's (its initial states) are both ``seed``."""
    from feast_rl_ros.pipeline import Pipeline

    domain = random.randint(1, 232)
    env = env_for(domain, tmp / f"learn_log{seed}")
    os.environ.update({k: v for k, v in env.items() if k.startswith("ROS_")})
    bot = robot(50.0, env, tmp / f"robot_learn{seed}.log", seed, limit=500)
    t0 = time.monotonic()
    try:
        run = Pipeline(PRESET, episodes, seed, domain, log_dir=tmp / f"learn_log{seed}",
                       log=lambda _: None, namespace=NS, stall_timeout=120).run()
    finally:
        bot.send_signal(signal.SIGINT)
        bot.wait(20)
    first, last = run.lengths[:50], run.lengths[-50:]
    return {"seed": seed, "episodes": len(run.lengths), "seconds": round(time.monotonic() - t0, 1),
            "first_50": sum(first) / len(first), "last_50": sum(last) / len(last),
            "lengths": run.lengths}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[50.0, 200.0, 500.0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--runs", type=int, default=3,
                    help="learning runs (seeds 0..runs-1 of learner and robot); the claim is on"
                         " their mean (one run's ratio varies: 0.9x-5x in-process)")
    ap.add_argument("--skip-learning", action="store_true")
    ap.add_argument("--executor", choices=("events", "single_threaded"), default="events",
                    help="the learners' rclpy executor (the preset's; env_bridge with robot topics"
                         " needs single_threaded)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="bench_robot_"))
    load = os.getloadavg()[0]
    rows = [latency_at(r, args.seconds, args.warmup, tmp, args.executor) for r in args.rates]
    print(f"sensor -> command latency, free-running, one step per sensor message (load average"
          f" {load:.1f} at the start, {len(os.sched_getaffinity(0))} cores):")
    print(f"{'rate':>7} {'period':>7} {'steps/s':>8} {'p50 ms':>7} {'p99 ms':>7} {'late':>6}"
          f" {'lost':>6}   sensor->bridge p50/p99   learners' loop p50/p99")
    for r in rows:
        print(f"{r['rate_hz']:>5.0f}Hz {r['control_period_ms']:>6.2f} {r['steps_per_s']:>8.1f}"
              f" {r['latency_p50_ms']:>7.2f} {r['latency_p99_ms']:>7.2f} {r['late_share']:>6.1%}"
              f" {r['lost']:>6.0f}   {r['in_p50_ms']:>9.2f} / {r['in_p99_ms']:<9.2f}"
              f" {r['loop_p50_ms']:>9.2f} / {r['loop_p99_ms']:.2f}")
    print("CPU per process (share of one core): " + "; ".join(
        f"{r['rate_hz']:.0f} Hz " + ", ".join(f"{k} {v:.0%}" for k, v in r["cpu_share"].items())
        for r in rows))
    result: dict[str, Any] = {"latency": rows, "load_average": load}
    if not args.skip_learning:
        runs = [learning(args.episodes, seed, tmp) for seed in range(args.runs)]
        first = sum(r["first_50"] for r in runs) / len(runs)
        last = sum(r["last_50"] for r in runs) / len(runs)
        result["learning"] = {"runs": runs, "first_50": first, "last_50": last,
                              "ratio": last / first, "claim_last_ge_1.5_first": last >= 1.5 * first}
        print(f"learning on the robot's own episodes, 50 Hz, {args.episodes} episodes a run"
              f" (robot's limit 500 steps):")
        for r in runs:
            print(f"  seed {r['seed']}: {r['episodes']} episodes in {r['seconds']:.0f} s; mean length"
                  f" first 50: {r['first_50']:.1f}, last 50: {r['last_50']:.1f}"
                  f" ({r['last_50'] / r['first_50']:.2f}x)")
        print(f"  mean of {len(runs)} runs: first 50 {first:.1f}, last 50 {last:.1f} ({last / first:.2f}x;"
              f" claim last 50 >= 1.5 x first 50:"
              f" {'holds' if last >= 1.5 * first else 'FAILS'})")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0 if args.skip_learning or result["learning"]["claim_last_ge_1.5_first"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
