"""Lock-step pipeline speed: CartPole steps/s through the three node processes, beside the round-trip
rate of a bare three-process message ring measured in the same run, and the in-process rate.

The ring is the transport's ceiling for a three-hop loop: a Float64MultiArray of 4 floats relayed
A -> B -> C -> A, reliable QoS, each process spinning the same executor as the nodes.  The
pipeline's critical path per step is also three hops (observation -> spikes -> action), so the
ratio pipeline / ring says how much the nodes add to the transport.

    python bench/bench_pipeline.py [--seconds 8]

The same nodes composed in one process (``feast_rl_ros.nodes.composed``, ``feast-rl pipeline
--composed``) are measured beside them: the same three hops through the middleware, without the
process switches.

The nodes run rclpy's SingleThreadedExecutor (the EventsExecutor passes no MessageInfo, which
the nodes need to know their peers; they refuse it).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def ring_member(role: str, executor: str, seconds: float) -> int:
    """One process of the ring: A starts and counts round trips, B and C relay."""
    import array

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64MultiArray

    from feast_rl_ros.nodes.common import make_executor

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = {"now": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    node = rclpy.create_node(f"ring_{role}")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    src, dst = {"A": ("ring_c", "ring_a"), "B": ("ring_a", "ring_b"), "C": ("ring_b", "ring_c")}[role]
    pub = node.create_publisher(Float64MultiArray, dst, qos)
    count = {"n": 0, "t0": None, "token": 0.0, "sent": 0.0}

    def relay(msg: Float64MultiArray) -> None:
        if role == "A":
            if msg.data[0] != count["token"]:
                return  # a token given up for lost came back late: drop it, one token circulates
            count["n"] += 1
            if count["n"] == 200:
                count["t0"] = time.perf_counter()
        pub.publish(Float64MultiArray(data=array.array("d", msg.data)))

    def inject() -> None:
        count["token"] += 1.0
        count["sent"] = time.monotonic()
        pub.publish(Float64MultiArray(data=array.array("d", [count["token"], 0.2, 0.3, 0.4])))

    node.create_subscription(Float64MultiArray, src, relay, qos)
    ex = make_executor(executor)
    ex.add_node(node)
    t_end = None
    try:
        while not stop["now"]:
            ex.spin_once(timeout_sec=0.1)
            # A injects the token once B and C are up, again if it is lost while they match
            if role == "A" and count["n"] == 0 and pub.get_subscription_count() > 0 and \
                    time.monotonic() - count["sent"] > 0.5:
                inject()
            if count["t0"] is not None and t_end is None:
                t_end = count["t0"] + seconds
                n0 = count["n"]
            if t_end is not None and time.perf_counter() >= t_end:
                print(f"RING {(count['n'] - n0) / seconds:.1f}", flush=True)
                break
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _env(domain: int, log_dir: str) -> dict[str, str]:
    from feast_rl_ros.pipeline import node_env

    return node_env(domain, Path(log_dir), localhost=True)


def bench_ring(executor: str, seconds: float, domain: int, log_dir: str) -> float:
    env = _env(domain, log_dir)
    procs = {r: subprocess.Popen([sys.executable, __file__, "--ring-member", r, "--executor", executor,
                                  "--seconds", str(seconds)], env=env, stdout=subprocess.PIPE,
                                 text=True, cwd=ROOT) for r in "CBA"}
    try:
        out, _ = procs["A"].communicate(timeout=seconds + 60)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    for line in out.splitlines():
        if line.startswith("RING "):
            return float(line.split()[1])
    raise RuntimeError(f"ring did not report: {out!r}")


def bench_pipeline(executor: str, seconds: float, domain: int, log_dir: str,
                   composed: bool = False) -> float:
    """Steps/s of the lock-step pipeline in steady state: the bridge's step count on
    /diagnostics over ``seconds`` (after its first 500 steps and one more second); ``composed``:
    the three nodes in one process."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from feast_rl_ros.pipeline import NODES, node_command

    env = _env(domain, log_dir)
    preset = ROOT / "config" / "cart_pole.yaml"
    procs = [subprocess.Popen(node_command(n, preset, {"executor": executor}), env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
             for n in (("composed",) if composed else NODES)]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, args=[])
    node = rclpy.create_node("bench_listener", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    steps: list[tuple[float, float]] = []

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.hardware_id == "/env_bridge":
                v = {kv.key: kv.value for kv in st.values}
                steps.append((time.monotonic(), float(v["steps"])))

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    try:
        deadline = time.monotonic() + 60
        while (not steps or steps[-1][1] < 500) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
        t_start = time.monotonic() + 1.0
        while not steps or steps[-1][0] < t_start + seconds:
            ex.spin_once(timeout_sec=0.1)
            if time.monotonic() > deadline + seconds + 30:
                raise RuntimeError("pipeline did not report")
        window = [s for s in steps if s[0] >= t_start]
        (t0, n0), (t1, n1) = window[0], window[-1]
        return (n1 - n0) / (t1 - t0)
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def bench_inprocess(episodes: int = 150) -> float:
    from feast_rl_ros.config import load_preset
    from feast_rl_ros.experiments.runner import train

    train(load_preset("cart_pole"), 2, 1)  # compile / load the kernels
    r = train(load_preset("cart_pole"), episodes, 1)
    return r.steps / r.seconds


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--executor", choices=("single_threaded",), default="single_threaded",
                    help=argparse.SUPPRESS)
    ap.add_argument("--ring-member", choices=("A", "B", "C"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.ring_member:
        return ring_member(args.ring_member, args.executor, args.seconds)
    try:
        import rclpy  # noqa: F401
    except ImportError:
        print("bench_pipeline: rclpy is not installed (./run.sh installs requirements/ros.txt)")
        return 0
    log_dir = tempfile.mkdtemp(prefix="bench_ros_log_")
    base = 1 + os.getpid() % 200
    inproc = bench_inprocess()
    kinds = (args.executor,)
    load = os.getloadavg()[0]
    print(f"in-process (feast-rl train, 1 seed): {inproc:,.0f} steps/s   (load average {load:.1f},"
          f" {os.cpu_count()} cores; ring and pipeline alternate {args.rounds}x, medians)")
    dom = base
    for kind in kinds:
        rings, pipes, comps = [], [], []
        for _ in range(args.rounds):
            rings.append(bench_ring(kind, args.seconds, dom, log_dir))
            pipes.append(bench_pipeline(kind, args.seconds, dom + 1, log_dir))
            comps.append(bench_pipeline(kind, args.seconds, dom + 2, log_dir, composed=True))
            dom += 3
        ring, pipe, comp = (statistics.median(x) for x in (rings, pipes, comps))
        ratios = ", ".join(f"{100 * p / r:.0f}%" for p, r in zip(pipes, rings, strict=True))
        print(f"{kind:>15}: bare 3-process ring {ring:,.0f} round trips/s; lock-step pipeline"
              f" {pipe:,.0f} steps/s = {100 * pipe / ring:.0f}% of the ring (rounds: {ratios});"
              f" {100 * pipe / inproc:.1f}% of in-process")
        ratios = ", ".join(f"{100 * c / r:.0f}%" for c, r in zip(comps, rings, strict=True))
        print(f"{'':>15}  the same nodes composed in one process: {comp:,.0f} steps/s ="
              f" {100 * comp / ring:.0f}% of the ring (rounds: {ratios}), {comp / pipe:.2f}x the"
              " three processes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
