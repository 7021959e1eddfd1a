"""Managed nodes on a robot (the test robot, real processes, free-running): the three nodes
offer the lifecycle services ``ros2 lifecycle`` uses; deactivating the bridge stops the robot
(its last command the neutral one, nothing else after it) within 2 s, activating it goes on with
the same run; and a node started with ``autostart: false`` waits, unconfigured, until told."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState

from test.rosutil import Diag, ros_env, stop
from test.system.test_robot import NS, CommandWatch, Robot, _node, variant

pytestmark = pytest.mark.ros
NODES = ("env_bridge", "clustering", "actor_critic")


def _change(ros, node, name: str, transition: int) -> bool:
    req = ChangeState.Request()
    req.transition.id = transition
    return ros.call(node.create_client(ChangeState, f"/{NS}/{name}/change_state"), req,
                    timeout=30, attempt=30.0).success


def _state(ros, node, name: str) -> int:
    return ros.call(node.create_client(GetState, f"/{NS}/{name}/get_state"), GetState.Request(),
                    timeout=30).current_state.id


def test_deactivate_stops_the_robot_and_activate_goes_on_with_the_run(ros, tmp_path):
    domain = ros.ctx.get_domain_id()
    params = variant(tmp_path)
    robot = Robot(tmp_path, domain)
    watch = CommandWatch(ros)
    diag = Diag(ros)
    env = ros_env(tmp_path, domain)
    procs = {n: _node(n, tmp_path, env, params, f"{n}.log", "-p", "run_id:=77")
             for n in NODES}
    manager = ros.node("lifecycle_manager")
    try:
        ros.wait(lambda: watch.learned() > 30, 60, what="the learner driving the robot")
        services = dict(manager.get_service_names_and_types())
        for n in NODES:  # what `ros2 lifecycle nodes` lists
            assert services.get(f"/{NS}/{n}/get_state") == ["lifecycle_msgs/srv/GetState"], n
            assert _state(ros, manager, n) == State.PRIMARY_STATE_ACTIVE
        episodes = diag.get(f"/{NS}/env_bridge", "episodes")
        assert _change(ros, manager, "env_bridge", Transition.TRANSITION_DEACTIVATE)
        asked = time.monotonic()
        ros.wait(lambda: watch.got and CommandWatch.zero(watch.got[-1]), 2.0,
                 what="the neutral command within 2 s")
        n = len(watch.got)
        end = time.monotonic() + 3.0
        ros.wait(lambda: time.monotonic() > end, 10)
        assert watch.learned(n) == 0 and time.monotonic() - asked > 2.0  # stopped, and stays
        assert _state(ros, manager, "env_bridge") == State.PRIMARY_STATE_INACTIVE
        assert _change(ros, manager, "env_bridge", Transition.TRANSITION_ACTIVATE)
        n = len(watch.got)
        ros.wait(lambda: watch.learned(n) > 30, 30, what="the robot driven again")
        ros.wait(lambda: diag.get(f"/{NS}/env_bridge", "episodes") > episodes, 30,
                 what="episodes counted on in the same run")
        assert diag.get(f"/{NS}/env_bridge", "run") == 77
    finally:
        codes = stop(list(procs.values()))
        robot.stop()
    assert codes == [0, 0, 0], [(tmp_path / f"{n}.log").read_text()[-800:] for n in NODES]


def test_autostart_false_waits_unconfigured_until_told(ros, tmp_path):
    domain = ros.ctx.get_domain_id()
    env = ros_env(tmp_path, domain)
    params = variant(tmp_path)
    robot = Robot(tmp_path, domain)
    watch = CommandWatch(ros)
    procs = {n: _node(n, tmp_path, env, params, f"{n}.log", "-p", "autostart:=false")
             for n in NODES}
    manager = ros.node("lifecycle_manager")
    try:
        for n in NODES:
            assert _state(ros, manager, n) == State.PRIMARY_STATE_UNCONFIGURED
        assert manager.count_publishers("/cmd_vel") == 0  # unconfigured: the bridge has none yet
        assert not watch.got
        for n in ("clustering", "actor_critic", "env_bridge"):
            assert _change(ros, manager, n, Transition.TRANSITION_CONFIGURE)
            assert _change(ros, manager, n, Transition.TRANSITION_ACTIVATE)
        ros.wait(lambda: watch.learned() > 10, 60, what="the learner driving the robot")
        assert "autostart is false" in (tmp_path / "env_bridge.log").read_text()
    finally:
        codes = stop(list(procs.values()))
        robot.stop()
    assert codes == [0, 0, 0], [(tmp_path / f"{n}.log").read_text()[-800:] for n in NODES]
