"""A robot whose reward and end topics are best-effort (``pole_robot --best-effort``; real
processes): the bridge subscribes them best-effort, as their publisher offers, and what it
loses of them is counted, not silent: with the bridge stopped for 8 s (160 rewards at 20 Hz,
more than its queue of 100 holds), ``lost_signals`` on ``/diagnostics`` counts the gap, and
the run goes on."""

from __future__ import annotations

import signal
import time

import pytest

pytest.importorskip("rclpy")

from rclpy.qos import ReliabilityPolicy

from test.rosutil import Diag, ros_env
from test.system.test_robot import NS, CommandWatch, Robot, _node, end_run, variant

pytestmark = pytest.mark.ros


def test_a_best_effort_robot_s_lost_signals_are_counted(ros, tmp_path):
    domain = ros.ctx.get_domain_id()
    params = variant(tmp_path)
    robot = Robot(tmp_path, domain, "--best-effort")
    watch = CommandWatch(ros)
    diag = Diag(ros)
    env = ros_env(tmp_path, domain)
    procs = {n: _node(n, tmp_path, env, params, f"{n}.log")
             for n in ("env_bridge", "clustering", "actor_critic")}
    bridge = f"/{NS}/env_bridge"
    try:
        ros.wait(lambda: watch.learned() > 30, 60, what="the learner driving the robot")
        probe = ros.node("qos_probe")
        for topic in ("/reward", "/episode_done"):
            subs = [i for i in probe.get_subscriptions_info_by_topic(topic)
                    if i.node_name == "env_bridge" and i.node_namespace == f"/{NS}"]
            assert [i.qos_profile.reliability for i in subs] == [ReliabilityPolicy.BEST_EFFORT], \
                (topic, subs)
        assert diag.get(bridge, "lost_signals") == 0
        procs["env_bridge"].send_signal(signal.SIGSTOP)
        stopped = diag.count.get(bridge, 0)
        end = time.monotonic() + 8.0
        ros.wait(lambda: time.monotonic() >= end, 10, what="8 s of a stopped bridge")
        procs["env_bridge"].send_signal(signal.SIGCONT)
        episodes = diag.get(bridge, "episodes")
        ros.wait(lambda: diag.count.get(bridge, 0) > stopped + 2
                 and diag.get(bridge, "lost_signals") > 0, 20,
                 what="lost_signals counted after the stop")
        ros.wait(lambda: diag.get(bridge, "episodes") > episodes + 2, 30, what="the run going on")
        print("lost_signals", diag.get(bridge, "lost_signals"), "lost", diag.get(bridge, "lost"),
              "ends_merged", diag.get(bridge, "ends_merged"))
    finally:
        end_run(procs, robot)
