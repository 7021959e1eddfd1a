"""Wiring mistakes on a robot stop the step, not the learning's truth (real processes, the test
robot): an explicit adapter whose type disagrees with the graph takes no step even with both
learners running and waiting (it used to learn on zero rewards behind a normal progress bar),
and an action table whose rows differ from ``n_actions`` stops ``env_bridge`` at start-up in
one line naming both counts."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

pytest.importorskip("rclpy")

from rcl_interfaces.msg import Log

from test.rosutil import ROOT, Diag, domain_id, ros_env, stop
from test.system.test_robot import NS, CommandWatch, Robot, _node, variant

pytestmark = pytest.mark.ros


def test_an_adapter_of_the_wrong_type_takes_no_step_with_the_learners_running(ros, tmp_path):
    domain = ros.ctx.get_domain_id()
    params = variant(tmp_path, reward_adapter="float64")  # the robot's /reward is Float32
    robot = Robot(tmp_path, domain)
    watch = CommandWatch(ros)
    diag = Diag(ros)
    said: list[str] = []
    ros.node("wiring_log").create_subscription(Log, "/rosout", lambda m: said.append(m.msg), 100)
    env = ros_env(tmp_path, domain)
    procs = {n: _node(n, tmp_path, env, params, f"{n}.log")
             for n in ("env_bridge", "clustering", "actor_critic")}
    bridge = f"/{NS}/env_bridge"
    try:
        ros.wait(lambda: any("but the adapter expects std_msgs/msg/Float64: no step is taken" in s
                             for s in said), 30, what="the wrong-type line")
        # the learners are up and bound (they would answer a step), the robot publishes: still
        # no step, for ten diagnostics periods
        ros.wait(lambda: all(diag.get(f"/{NS}/{n}", "uptime_s") > 0
                             for n in ("clustering", "actor_critic")), 30, what="the learners")
        seen = diag.count.get(bridge, 0)
        ros.wait(lambda: diag.count.get(bridge, 0) >= seen + 10, 20, what="ten bridge reports")
        assert diag.get(bridge, "steps") == 0 and diag.get(bridge, "episodes") == 0
        assert watch.learned() == 0, "a learned command went to the robot"
        for n in ("clustering", "actor_critic"):
            assert diag.get(f"/{NS}/{n}", "steps") == 0, n
    finally:
        stop(list(procs.values()))
        robot.stop()


def test_an_action_table_of_other_rows_stops_the_bridge_at_start_up(tmp_path):
    table = yaml.safe_dump({"adapter": "twist_table", "fields": ["linear.x"],
                            "table": [[1.0], [-1.0], [0.0]]}, default_flow_style=True).strip()
    params = variant(tmp_path, action_adapter=table, n_actions=[2])
    p = subprocess.run([sys.executable, "-m", "feast_rl_ros.nodes.env_bridge", "--ros-args",
                        "-r", f"__ns:=/{NS}", "--params-file", str(params)],
                       env=ros_env(tmp_path, domain_id()), cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    fragment = "action_adapter gives actions [3] (the table's rows), but n_actions is [2]"
    assert p.returncode == 2, p.stdout + p.stderr
    lines = [x for x in (p.stdout + p.stderr).splitlines() if fragment in x]
    assert len(lines) == 1, p.stdout + p.stderr
    shown = subprocess.run([sys.executable, "-m", "feast_rl_ros.cli", "show", str(params)],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert shown.returncode == 2 and fragment in shown.stderr, shown.stderr
