"""``use_sim_time``: all three nodes follow ``/clock``; a free-running bridge steps at ``rate_hz``
of simulated time (five times faster than the wall when the simulation runs five times faster,
not at all while it is paused)."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import GetParameters
from rosgraph_msgs.msg import Clock

from test.rosutil import ROOT, node_proc, ros_env, stop

pytestmark = pytest.mark.ros
NODES = ("env_bridge", "clustering", "actor_critic")


def test_free_running_steps_on_simulated_time(ros, tmp_path):
    params = tmp_path / "sim.yaml"
    params.write_text((ROOT / "config" / "cart_pole.yaml").read_text()
                      + "\n/**:\n  ros__parameters:\n    timing: free_running\n    use_sim_time: true\n")
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    me = ros.node("sim")
    clock = me.create_publisher(Clock, "/clock", 10)
    sim = {"ns": 0}
    steps: dict[str, tuple[float, int]] = {}  # node -> (steps, diagnostics stamp in ns)
    messages: dict[str, str] = {}  # node -> its last status message

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            v = {kv.key: kv.value for kv in st.values}
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            steps[st.hardware_id] = (float(v.get("steps", 0)), stamp)
            messages[st.hardware_id] = st.message

    me.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)

    def spin_for(seconds: float) -> None:
        """Spin for a span of wall time (what is measured here is what happens in it)."""
        end = time.monotonic() + seconds
        ros.wait(lambda: time.monotonic() >= end, seconds + 5, what=f"{seconds} s")

    def advance(seconds: float, speed: float) -> None:
        """Publish /clock for ``seconds`` of wall time at about ``speed`` x real time, in ticks of
        a quarter of the bridge's period (a busy bridge that takes two at once skips no step)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            sim["ns"] += 25_000_000
            clock.publish(Clock(clock=Time(sec=sim["ns"] // 10**9, nanosec=sim["ns"] % 10**9)))
            spin_for(0.025 / speed)

    procs = [node_proc(n, env, params, {"rate_hz": 10.0, "diagnostics_period": 0.2}
                       if n == "env_bridge" else {"diagnostics_period": 0.2}, tmp_path / f"{n}.log")
             for n in NODES]
    try:
        get = me.create_client(GetParameters, "/clustering/get_parameters")
        assert ros.call(get, GetParameters.Request(names=["use_sim_time"]), 30).values[0].bool_value
        ros.wait(lambda: all(f"/{n}" in steps for n in NODES), 60, what="every node reporting")
        # no /clock yet: nothing steps, and the bridge says why (on /diagnostics, then its log)
        ros.wait(lambda: "waiting for /clock" in messages.get("/env_bridge", ""), 30,
                 what="the bridge's 'waiting for /clock'")
        ros.wait(lambda: "no /clock has come" in (tmp_path / "env_bridge.log").read_text(), 30,
                 what="the bridge's WARN line")
        assert steps["/env_bridge"][0] == 0
        advance(3.0, speed=5.0)  # the learners get going
        s0, t0 = steps["/env_bridge"]
        advance(4.0, speed=5.0)  # about 20 s of simulated time
        s1, t1 = steps["/env_bridge"]
        sim1 = sim["ns"]
        assert t1 - t0 > 5 * 10**9, (t0, t1)
        # steps per simulated second, between two of the bridge's reports (each stamped with the
        # simulated time it was made at, as its step count)
        rate = (s1 - s0) / ((t1 - t0) / 1e9)
        assert 7.0 < rate < 11.0, rate  # rate_hz 10 on the node's (simulated) clock
        # paused: no /clock, no step (the wall clock does not drive it)
        spin_for(1.5)
        paused = steps["/env_bridge"][0]
        spin_for(2.0)
        assert steps["/env_bridge"][0] - paused <= 1
        for n in NODES:  # every node's clock is the simulated one (diagnostics are stamped by it)
            assert abs(steps[f"/{n}"][1] - sim1) < 2 * 10**9, (n, steps[f"/{n}"][1], sim1)
    finally:
        codes = stop(procs)
    assert codes == [0, 0, 0], [(tmp_path / f"{n}.log").read_text()[-800:] for n in NODES]
