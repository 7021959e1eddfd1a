"""`ros2 param set` on a robot's bridge (three processes and the test robot): an accepted
``action_timeout`` governs the robot's watchdog at once, not only a later episode or the
start-up's value."""

from __future__ import annotations

import contextlib
import signal

import pytest

pytest.importorskip("rclpy")

from rcl_interfaces.msg import Log
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from test.rosutil import ros_env
from test.system.test_robot import NS, CommandWatch, Robot, _node, end_run, variant

pytestmark = pytest.mark.ros


def test_a_live_action_timeout_governs_the_robots_watchdog_at_once(ros, tmp_path):
    """Start with ``action_timeout`` 30 s, set it to 0.1 s live, pause actor_critic: the
    watchdog stops the robot for want of an action after 0.1 s (its WARN names the new value),
    long before the 30 s the bridge started with.  A pause that an episode end beats (its
    neutral command stops the robot first, and no learned command is left to go stale) is
    undone and tried again, up to five times."""
    domain = ros.ctx.get_domain_id()
    params = variant(tmp_path, action_timeout=30.0)
    robot = Robot(tmp_path, domain)
    watch = CommandWatch(ros)
    me = ros.node("live_setter")
    said: list[str] = []
    me.create_subscription(Log, "/rosout", lambda m: said.append(f"{m.name}: {m.msg}"), 100)
    env = ros_env(tmp_path, domain)
    procs = {n: _node(n, tmp_path, env, params, f"{n}.log")
             for n in ("env_bridge", "clustering", "actor_critic")}
    try:
        ros.wait(lambda: watch.learned() > 30, 60, what="the learner driving the robot")
        cli = me.create_client(SetParameters, f"/{NS}/env_bridge/set_parameters")
        req = SetParameters.Request(parameters=[
            Parameter("action_timeout", value=0.1).to_parameter_msg()])
        result = ros.call(cli, req).results[0]
        assert result.successful, result.reason

        def fired() -> bool:
            return any("env_bridge" in s and "no action for 0.1 s" in s for s in said)

        for attempt in range(5):
            procs["actor_critic"].send_signal(signal.SIGSTOP)
            with contextlib.suppress(AssertionError):  # an episode end stopped it first
                ros.wait(fired, 3, what="the watchdog")
            procs["actor_critic"].send_signal(signal.SIGCONT)
            n = len(watch.got)
            ros.wait(lambda n=n: watch.learned(n) > 10, 30,
                     what="commands again once actor_critic is back")
            if fired():
                print(f"the watchdog fired in pause {attempt + 1}")
                break
        assert fired(), f"no watchdog WARN naming the new action_timeout in five pauses: {said}"
        assert not any("no action for 30 s" in s for s in said), said
    finally:
        text = end_run(procs, robot)
    assert Robot.value(text, "LAST_NEUTRAL") == 1, "the robot's last command was not the neutral one"
