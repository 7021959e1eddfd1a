"""The agent on a robot, measured in one run: sensor-to-command latency at 50, 200 and 500 Hz, and
learning on the robot's own episodes.

The robot is the test robot ``python -m feast_rl_ros.robots.pole_robot`` (a pole on a cart stepping
on wall-clock time at the rate given), wired by ``config/robot_example.yaml`` (free-running, one
step per ``joint_states`` message, the agent in the namespace ``agent``).

* **latency** (``--seconds`` s at each rate, after a warm-up): ``env_bridge`` measures, for every
  command, the time from the source timestamp of the sensor message its step used to the
  command's publication (p50, p99), and counts a command *late* when it went out more than one
  control period (the sensor's interval) after its step began; both from its ``/diagnostics``.
  Also the sensor messages the bridge never got (``lost``) and the control periods without a new
  observation (``no_fresh``);
* **learning on a self-resetting robot** (``--runs`` runs of ``--episodes`` at 50 Hz,
  ``--skip-learning`` to leave it out): the robot never publishes the state it falls in (it
  sends its reward 0 and ``episode_done``, then its next start state: ``--final-state no``), the
  bridge has ``final_state: not_published``.  Per run: the package's episode lengths against the
  robot's own count (printed by the robot at exit), aligned episode for episode: equal, off by
  one, merged (one of ours is several of the robot's) or split; and the mean episode length of
  the first and the last 50 episodes.  The claims: every episode equal (``--hogs 2``: two CPU
  hogs run meanwhile, at most 1 % not equal), and last 50 >= 2 x first 50 in each run.  Also the
  CPU time of each process over the latency window (share of one core).  ``--clock SPEED``:
  the learning runs on simulated time (the robot's ``/clock``, SPEED x the wall; the nodes
  ``use_sim_time``); ``--evaluate N``: after each run, N greedy episodes of what it learned on
  the same robot, as ``feast-rl evaluate`` plays them (nothing learned, checkpoints kept).
* ``--repeat N`` measures each rate N times and prints the spread (median, min-max) of p99 and
  of the late share, and in how many runs p99 stayed under one control period; ``--layout
  one`` runs the three nodes composed in one process (``feast_rl_ros.nodes.composed``),
  ``both`` alternates the three processes and the one, run by run.

    python bench/bench_robot.py [--rates 50 200 500] [--seconds 20] [--episodes 300] [--runs 3]
                                [--repeat 1] [--layout three|one|both]
                                [--hogs 0] [--clock SPEED] [--evaluate N]
                                [--skip-latency] [--skip-learning]
                                [--out results/bench_robot.json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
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
          limit: int = 10**6, *args: str) -> subprocess.Popen:
    from feast_rl_ros.pipeline import die_with_parent

    return subprocess.Popen([sys.executable, "-m", "feast_rl_ros.robots.pole_robot",
                             "--rate", str(rate), "--limit", str(limit), "--seed", str(seed), *args],
                            env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT,
                            start_new_session=True, preexec_fn=die_with_parent, cwd=ROOT)


def hogs(n: int) -> list[subprocess.Popen]:
    """``n`` processes that each keep a core busy (a loaded robot computer)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def align(ours: list[int], theirs: list[int]) -> dict[str, int]:
    """Our episode lengths against the robot's own, episode for episode from the best start
    (ours begins and ends somewhere inside the robot's list): counts of equal, off by one,
    merged (one of ours covers k >= 2 of the robot's: its length is their sum, give or take k)
    and split (k >= 2 of ours cover one of the robot's) episodes, and other mismatches."""
    def walk(start: int) -> dict[str, int]:
        c = {"equal": 0, "off_by_one": 0, "merged": 0, "split": 0, "other": 0}
        i, j = 0, start
        while i < len(ours) and j < len(theirs):
            a, b = ours[i], theirs[j]
            if a == b:
                c["equal"] += 1
                i, j = i + 1, j + 1
                continue
            if abs(a - b) == 1:
                c["off_by_one"] += 1
                i, j = i + 1, j + 1
                continue
            for k in (2, 3, 4):
                if abs(a - sum(theirs[j:j + k])) <= k and j + k <= len(theirs):
                    c["merged"] += 1
                    i, j = i + 1, j + k
                    break
                if abs(b - sum(ours[i:i + k])) <= k and i + k <= len(ours):
                    c["split"] += 1
                    i, j = i + k, j + 1
                    break
            else:
                c["other"] += 1
                i, j = i + 1, j + 1
        c["compared"] = i
        return c

    best = max((walk(s) for s in range(len(theirs))),
               key=lambda c: (c["equal"] + c["off_by_one"], c["equal"]),
               default={"equal": 0, "compared": 0})
    return best


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux ``/proc``; 0 elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def latency_at(rate: float, seconds: float, warmup: float, tmp: Path, layout: str = "three"
               ) -> dict[str, Any]:
    """One rate: the robot, the three nodes (``layout`` ``one``: composed in one process), the
    bridge's diagnostics over ``seconds``."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from feast_rl_ros.pipeline import die_with_parent, stop_processes

    domain = random.randint(1, 232)
    env = env_for(domain, tmp / f"log{rate:g}")
    procs = {"robot": robot(rate, env, tmp / f"robot{rate:g}.log")}
    for n in (("composed",) if layout == "one" else NODES):
        procs[n] = subprocess.Popen(
            [sys.executable, "-m", f"feast_rl_ros.nodes.{n}", "--ros-args", "-r", f"__ns:=/{NS}",
             "--params-file", str(PRESET), "-p", "diagnostics_period:=0.5"], env=env, cwd=ROOT,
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
    return {"rate_hz": rate, "layout": layout, "seconds": seconds, "steps": steps,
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


def spread(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per rate and layout over the repeated runs: p99 and late share as median [min-max], and
    the runs whose p99 stayed under one control period."""
    import statistics

    out = []
    for key in dict.fromkeys((r["rate_hz"], r["layout"]) for r in rows):
        runs = [r for r in rows if (r["rate_hz"], r["layout"]) == key]
        p99 = [r["latency_p99_ms"] for r in runs]
        late = [r["late_share"] for r in runs]
        rate = [r["steps_per_s"] for r in runs]
        under = sum(r["latency_p99_ms"] < r["control_period_ms"] for r in runs)
        cpu = {k: round(statistics.median(r["cpu_share"][k] for r in runs), 3)
               for k in runs[0]["cpu_share"]}
        text = (f"{key[0]:.0f} Hz, {key[1]} process{'es' if key[1] == 'three' else ''}, {len(runs)}"
                f" runs: p99 {statistics.median(p99):.2f} ms [{min(p99):.2f}-{max(p99):.2f}],"
                f" late {statistics.median(late):.1%} [{min(late):.1%}-{max(late):.1%}], steps/s"
                f" {statistics.median(rate):.1f} [{min(rate):.1f}-{max(rate):.1f}]; p99 under one"
                f" period in {under} of {len(runs)}; CPU (median share of a core) "
                + ", ".join(f"{k} {v:.0%}" for k, v in cpu.items()))
        out.append({"rate_hz": key[0], "layout": key[1], "runs": len(runs), "p99_ms": p99,
                    "late_share": late, "steps_per_s": rate, "under_one_period": under,
                    "cpu_share_median": cpu, "text": text})
    return out


def bench_preset(tmp: Path, clock: float) -> Path:
    """config/robot_example.yaml for a robot that does not publish its final state
    (``final_state: not_published``), with ``clock``: ``use_sim_time: true`` for all three
    nodes; the same file for the learning run and its evaluation."""
    import yaml

    doc = yaml.safe_load(PRESET.read_text())
    doc["/**/env_bridge"]["ros__parameters"]["final_state"] = "not_published"
    if clock:
        doc.setdefault("/**", {"ros__parameters": {}})["ros__parameters"]["use_sim_time"] = True
    f = tmp / f"robot_example_{clock:g}.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


def learning(episodes: int, seed: int, tmp: Path, clock: float = 0.0, evaluate: int = 0
             ) -> dict[str, Any]:
    """``episodes`` episodes of a self-resetting robot at 50 Hz through feast-rl pipeline's
    Pipeline (the bridge: ``final_state: not_published``): the learner's seed and the robot's
    (its initial states) are both ``seed``; the robot's own lengths from what it prints at exit.
    ``clock``: the robot simulates on its own ``/clock`` that many times faster than the wall
    and the nodes run with ``use_sim_time``; ``evaluate``: then that many greedy episodes of the
    learners' checkpoints on the same robot (``feast-rl evaluate``'s way, nothing learned)."""
    from feast_rl_ros.evaluate_nodes import evaluate_pipeline_run
    from feast_rl_ros.pipeline import Pipeline, learner_checkpoints

    domain = random.randint(1, 232)
    env = env_for(domain, tmp / f"learn_log{seed}")
    os.environ.update({k: v for k, v in env.items() if k.startswith("ROS_")})
    log = tmp / f"robot_learn{seed}.log"
    bot = robot(50.0, env, log, seed, 500, "--final-state", "no",
                *(("--clock", str(clock)) if clock else ()))
    preset = bench_preset(tmp, clock)
    params: dict[str, dict[str, Any]] = {}
    folder = tmp / f"run{seed}"
    saved = learner_checkpoints(folder, params, replace=True) if evaluate else {}
    t0 = time.monotonic()
    greedy: dict[int, dict[str, list[Any]]] = {}
    try:
        run = Pipeline(preset, episodes, seed, domain, log_dir=tmp / f"learn_log{seed}",
                       node_params=params, log=lambda _: None, namespace=NS,
                       stall_timeout=120).run()
        seconds = time.monotonic() - t0
        if evaluate:
            greedy = evaluate_pipeline_run(_loaded(preset), folder, saved, evaluate, namespace=NS)
    finally:
        bot.send_signal(signal.SIGINT)
        bot.wait(20)
    m = re.search(r"LENGTHS \[([^\]]*)\]", log.read_text())
    theirs = [int(x) for x in m.group(1).split(",") if x.strip()] if m else []
    ours = run.lengths[1:]  # the first episode began wherever the robot was
    first, last = run.lengths[:50], run.lengths[-50:]
    out = {"seed": seed, "episodes": len(run.lengths), "seconds": round(seconds, 1),
           "clock": clock or 1.0, "first_50": sum(first) / len(first),
           "last_50": sum(last) / len(last), "alignment": align(ours, theirs),
           "lengths": run.lengths, "robot_lengths": theirs}
    if greedy:
        lengths = next(iter(greedy.values()))["lengths"]
        out["greedy"] = {"episodes": len(lengths), "mean_length": sum(lengths) / len(lengths),
                         "lengths": lengths}
    return out


def _loaded(path: Path) -> Any:
    from feast_rl_ros.config import load_preset

    return load_preset(path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[50.0, 200.0, 500.0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--runs", type=int, default=3,
                    help="learning runs (seeds FIRST-SEED.. of learner and robot), each checked")
    ap.add_argument("--first-seed", type=int, default=2000,
                    help="the first seed of the learning runs (default: the reporting block;"
                         " the robot example's settings were chosen on seeds 400-419)")
    ap.add_argument("--hogs", type=int, default=0,
                    help="CPU hogs (busy processes) running during the learning runs")
    ap.add_argument("--clock", type=float, default=0.0, metavar="SPEED",
                    help="learning runs on simulated time: the robot publishes /clock, SPEED x"
                         " the wall, the nodes use_sim_time (0: the wall's time)")
    ap.add_argument("--evaluate", type=int, default=0, metavar="N",
                    help="after each learning run, N greedy episodes on the robot (evaluate)")
    ap.add_argument("--repeat", type=int, default=1, help="latency runs at each rate (spread)")
    ap.add_argument("--layout", choices=("three", "one", "both"), default="three",
                    help="the nodes as three processes, composed in one, or both alternately")
    ap.add_argument("--skip-latency", action="store_true")
    ap.add_argument("--skip-learning", action="store_true")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="bench_robot_"))
    load = os.getloadavg()[0]
    result: dict[str, Any] = {"load_average": load}
    ok = True
    if not args.skip_latency:
        layouts = ("three", "one") if args.layout == "both" else (args.layout,)
        rows = [latency_at(r, args.seconds, args.warmup, tmp, lay)
                for _ in range(args.repeat) for r in args.rates for lay in layouts]
        result["latency"] = rows
        print(f"sensor -> command latency, free-running, one step per sensor message (load"
              f" average {load:.1f} at the start, {len(os.sched_getaffinity(0))} cores):")
        print(f"{'rate':>7} {'nodes':>7} {'period':>7} {'steps/s':>8} {'p50 ms':>7} {'p99 ms':>7}"
              f" {'late':>6} {'lost':>6}   sensor->bridge p50/p99   learners' loop p50/p99")
        for r in rows:
            print(f"{r['rate_hz']:>5.0f}Hz {r['layout']:>7} {r['control_period_ms']:>6.2f}"
                  f" {r['steps_per_s']:>8.1f}"
                  f" {r['latency_p50_ms']:>7.2f} {r['latency_p99_ms']:>7.2f} {r['late_share']:>6.1%}"
                  f" {r['lost']:>6.0f}   {r['in_p50_ms']:>9.2f} / {r['in_p99_ms']:<9.2f}"
                  f" {r['loop_p50_ms']:>9.2f} / {r['loop_p99_ms']:.2f}")
        print("CPU per process (share of one core): " + "; ".join(
            f"{r['rate_hz']:.0f} Hz {r['layout']} " + ", ".join(
                f"{k} {v:.0%}" for k, v in r["cpu_share"].items()) for r in rows))
        result["latency_spread"] = spread(rows)
        for line in result["latency_spread"]:
            print(line["text"])
    if not args.skip_learning:
        busy = hogs(args.hogs)
        try:
            runs = [learning(args.episodes, seed, tmp, args.clock, args.evaluate)
                    for seed in range(args.first_seed, args.first_seed + args.runs)]
        finally:
            for h in busy:
                h.kill()
        allowed = 0.01 if args.hogs else 0.0
        print(f"learning on a self-resetting robot (no final state published), 50 Hz,"
              f" {args.episodes} episodes a run, robot's limit 500 steps, {args.hogs} CPU hogs"
              + (f", simulated time at {args.clock:g} x the wall" if args.clock else "") + ":")
        for r in runs:
            a = r["alignment"]
            wrong = a["compared"] - a["equal"]
            r["lengths_ok"] = a["compared"] > 0 and wrong <= allowed * a["compared"]
            r["learned_ok"] = r["last_50"] >= 2 * r["first_50"]
            ok = ok and r["lengths_ok"] and r["learned_ok"]
            print(f"  seed {r['seed']}: {r['episodes']} episodes in {r['seconds']:.0f} s; against"
                  f" the robot's own count: {a['equal']} of {a['compared']} equal, off by one"
                  f" {a['off_by_one']}, merged {a['merged']}, split {a['split']}, other"
                  f" {a['other']} ({'holds' if r['lengths_ok'] else 'FAILS'}); mean length first"
                  f" 50: {r['first_50']:.1f}, last 50: {r['last_50']:.1f}"
                  f" ({r['last_50'] / r['first_50']:.2f}x; >= 2x:"
                  f" {'holds' if r['learned_ok'] else 'FAILS'})"
                  + (f"; greedy on the robot: mean length {r['greedy']['mean_length']:.1f} over"
                     f" {r['greedy']['episodes']} episodes" if "greedy" in r else ""))
        result["learning"] = {"hogs": args.hogs, "runs": runs}
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
