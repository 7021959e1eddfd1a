"""Stop the learners again and again beside the test robot, and count how often that held the
bridge: the measurement behind the nodes' choice of Fast DDS transport (docs/ros.md, "What held
the bridge").

The test robot (``python -m feast_rl_ros.robots.pole_robot --rate RATE``) and the three nodes
wired by ``config/robot_example.yaml`` run in the namespace ``agent`` on their own ROS domain,
with ``--hogs`` busy processes beside them.  Once the bridge has made ``--warm-steps`` steps,
actor_critic and clustering are stopped in turn (SIGSTOP) for ``--pause`` seconds,
``--pauses`` times in all, and continued.
At the end: the bridge's own report from ``/diagnostics`` (``stalls``: holds of its executor
over 0.5 s, the longest ``stall_s`` and what it was, ``slowest_callback_s``), and whether the
bridge process had Fast DDS shared memory mapped.

    python bench/tools/pause_stress.py [--pauses 60] [--pause 1.5] [--rate 200] [--hogs 2]

The environment decides the transport: as it is, the nodes ask for UDPv4 only; set
``FASTDDS_BUILTIN_TRANSPORTS=DEFAULT`` for shared memory.  ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is
left as it is (with ``LOCALHOST`` rmw_fastrtps keeps shared memory whatever is asked).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BRIDGE = "/agent/env_bridge"
KEYS = ("stalls", "stall_s", "stall_cpu_s", "stall_wait_s", "stall_in", "slowest_callback",
        "slowest_callback_s", "transports", "steps", "neutral")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pauses", type=int, default=60)
    ap.add_argument("--pause", type=float, default=1.5, help="seconds each learner stands")
    ap.add_argument("--rate", type=float, default=200.0, help="the robot's rate (Hz)")
    ap.add_argument("--hogs", type=int, default=2)
    ap.add_argument("--warmup", type=float, default=60.0,
                    help="at most this many seconds for the bridge's first --warm-steps steps")
    ap.add_argument("--warm-steps", type=int, default=500)
    ap.add_argument("--domain", type=int, default=100 + os.getpid() % 100)
    args = ap.parse_args()
    logs = Path(os.environ.get("TMPDIR", "/tmp")) / f"pause_stress_{os.getpid()}"
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "ROS_DOMAIN_ID": str(args.domain), "ROS_LOG_DIR": str(logs / "ros_log")}
    os.environ.update(env)
    py = sys.executable

    def start(cmd: list[str], name: str) -> subprocess.Popen:
        return subprocess.Popen([py, "-m", *cmd], env=env, cwd=ROOT, stderr=subprocess.STDOUT,
                                stdout=open(logs / f"{name}.log", "w"))

    procs = {"robot": start(["feast_rl_ros.robots.pole_robot", "--rate", f"{args.rate:g}"], "robot")}
    for n in ("env_bridge", "clustering", "actor_critic"):
        procs[n] = start([f"feast_rl_ros.nodes.{n}", "--ros-args", "-r", "__ns:=/agent",
                          "--params-file", str(ROOT / "config" / "robot_example.yaml"),
                          "-p", "diagnostics_period:=0.2"], n)
    busy = [subprocess.Popen([py, "-c", "while True: pass"]) for _ in range(args.hogs)]
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    rclpy.init()
    node = rclpy.create_node("pause_stress")
    said: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.hardware_id == BRIDGE:
                said.update({kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            rclpy.spin_once(node, timeout_sec=0.1)

    threading.Thread(target=spin, daemon=True).start()
    try:
        deadline = time.monotonic() + args.warmup  # the learners drive the robot: then pause
        while float(said.get("steps", 0)) < args.warm_steps:
            if time.monotonic() > deadline:
                print(f"the bridge made {said.get('steps', 0)} steps in {args.warmup:g} s (of"
                      f" {args.warm_steps}): see {logs}", file=sys.stderr)
                return 1
            time.sleep(0.2)
        maps = Path(f"/proc/{procs['env_bridge'].pid}/maps").read_text()
        shm = "/dev/shm/fastdds_" in maps or "/dev/shm/fastrtps_" in maps  # Fast DDS 3.x, 2.x
        for i in range(args.pauses):
            p = procs["actor_critic" if i % 2 == 0 else "clustering"]
            p.send_signal(signal.SIGSTOP)
            time.sleep(args.pause)
            p.send_signal(signal.SIGCONT)
            time.sleep(1.5)
        time.sleep(1.5)
        print(f"{args.pauses} pauses of {args.pause:g} s at {args.rate:g} Hz, {args.hogs} hogs;"
              f" FASTDDS_BUILTIN_TRANSPORTS={os.environ.get('FASTDDS_BUILTIN_TRANSPORTS', '(unset)')},"
              f" ROS_AUTOMATIC_DISCOVERY_RANGE="
              f"{os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '(unset)')};"
              f" the bridge has shared memory mapped: {shm}")
        print("the bridge says: " + ", ".join(f"{k} {said.get(k, '?')}" for k in KEYS))
        return 0
    finally:
        stop.set()
        for b in busy:
            b.kill()
        for p in procs.values():
            p.send_signal(signal.SIGCONT)
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == "__main__":
    raise SystemExit(main())
