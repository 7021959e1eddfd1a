"""The three nodes are managed (lifecycle) nodes, driven here as ``ros2 lifecycle set`` and a
lifecycle manager drive them: through each node's standard ``change_state`` and ``get_state``
services (lifecycle_msgs)."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter

from feast_rl_ros.nodes.actor_critic import ActorCriticNode
from feast_rl_ros.nodes.clustering import ClusteringNode
from feast_rl_ros.nodes.env_bridge import EnvBridge
from test.ros.test_nodes import CP_HIGH, CP_LOW, RUN

pytestmark = pytest.mark.ros

T = Transition


class Manager:
    """What a lifecycle manager does: change a node's state and read it, by its services."""

    def __init__(self, ros) -> None:
        self.ros = ros
        self.node = ros.node("lifecycle_manager")
        self.clients: dict[str, tuple] = {}

    def _clients(self, name: str):
        if name not in self.clients:
            self.clients[name] = (self.node.create_client(ChangeState, f"/{name}/change_state"),
                                  self.node.create_client(GetState, f"/{name}/get_state"))
        return self.clients[name]

    def set(self, name: str, transition: int) -> bool:
        req = ChangeState.Request()
        req.transition.id = transition
        return self.ros.call(self._clients(name)[0], req, attempt=30.0).success

    def state(self, name: str) -> int:
        return self.ros.call(self._clients(name)[1], GetState.Request()).current_state.id


def _nodes(ros, **bridge):
    over = {"env_id": "CartPole-v1", "seed": 0, "run_id": RUN, "autostart": False, **bridge}
    b = ros.add(EnvBridge(context=ros.ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in over.items()]))
    c = ros.add(ClusteringNode(context=ros.ctx, parameter_overrides=[
        Parameter("obs_low", value=CP_LOW), Parameter("obs_high", value=CP_HIGH),
        Parameter("autostart", value=False)]))
    a = ros.add(ActorCriticNode(context=ros.ctx, parameter_overrides=[
        Parameter("autostart", value=False)]))
    return b, c, a


def spin_for(ros, seconds: float) -> None:
    end = time.monotonic() + seconds
    ros.wait(lambda: time.monotonic() >= end, seconds + 5, what=f"{seconds} s")


def test_every_transition_through_the_standard_services(ros):
    bridge, cl, ac = _nodes(ros)
    m = Manager(ros)
    names = ("env_bridge", "clustering", "actor_critic")
    probe = ros.node("probe")
    assert [m.state(n) for n in names] == [State.PRIMARY_STATE_UNCONFIGURED] * 3
    assert probe.count_publishers("/observation") == 0  # configure makes the loop's topics
    for n in names:
        assert m.set(n, T.TRANSITION_CONFIGURE)
    assert [m.state(n) for n in names] == [State.PRIMARY_STATE_INACTIVE] * 3
    ros.wait(lambda: probe.count_publishers("/observation") == 1, what="observation publisher")
    spin_for(ros, 1.0)
    assert bridge.counters.steps == 0  # configured, not active: no step
    for n in ("clustering", "actor_critic", "env_bridge"):
        assert m.set(n, T.TRANSITION_ACTIVATE)
    assert [m.state(n) for n in names] == [State.PRIMARY_STATE_ACTIVE] * 3
    ros.wait(lambda: bridge.counters.steps > 30, 30, what="the loop running")
    # deactivate the bridge: no step within 2 s, the run's state kept; activate: the same run
    run, episode = bridge.run_id, bridge.episode
    assert m.set("env_bridge", T.TRANSITION_DEACTIVATE)
    spin_for(ros, 0.5)
    steps = bridge.counters.steps
    spin_for(ros, 2.0)
    assert bridge.counters.steps == steps and m.state("env_bridge") == State.PRIMARY_STATE_INACTIVE
    assert m.set("env_bridge", T.TRANSITION_ACTIVATE)
    ros.wait(lambda: bridge.counters.steps > steps + 30, 30, what="the same run going on")
    assert bridge.run_id == run and bridge.episode >= episode and bridge.counters.rejected == 0
    # a deactivated learner drops the loop's messages (counted), and learns nothing meanwhile
    assert m.set("clustering", T.TRANSITION_DEACTIVATE)
    ros.wait(lambda: cl.counters.extra["inactive"] > 0, what="messages dropped while inactive")
    # cleanup releases what configure made; configure and activate build it again
    assert m.set("clustering", T.TRANSITION_CLEANUP)
    assert m.state("clustering") == State.PRIMARY_STATE_UNCONFIGURED and not cl.configured
    ros.wait(lambda: probe.count_publishers("/spikes") == 0, what="clustering's publishers gone")
    assert m.set("clustering", T.TRANSITION_CONFIGURE) and m.set("clustering", T.TRANSITION_ACTIVATE)
    steps = bridge.counters.steps
    ros.wait(lambda: bridge.counters.steps > steps + 30, 60, what="the loop with a new clustering")
    # shutdown from active: finalized, and the node's main loop ends
    assert m.set("actor_critic", T.TRANSITION_ACTIVE_SHUTDOWN)
    assert m.state("actor_critic") == State.PRIMARY_STATE_FINALIZED and ac.finished


def test_a_refused_configure_goes_through_error_processing_and_can_be_tried_again(ros):
    bridge, _, _ = _nodes(ros, env_id="NoSuchEnv-v9")
    m = Manager(ros)
    assert not m.set("env_bridge", T.TRANSITION_CONFIGURE)
    assert m.state("env_bridge") == State.PRIMARY_STATE_UNCONFIGURED
    assert "NoSuchEnv-v9" in bridge.configure_error and not bridge.configured
    assert bridge.count_publishers("observation") == 0
    # back in unconfigured (not finalized): configure may be tried again, and says why again
    assert not m.set("env_bridge", T.TRANSITION_CONFIGURE)
    assert m.state("env_bridge") == State.PRIMARY_STATE_UNCONFIGURED
    # the start-up settings (env_id among them) are read-only: a node is given them at start
    assert not bridge.set_parameters([Parameter("env_id", value="CartPole-v1")])[0].successful
    assert m.set("env_bridge", T.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert m.state("env_bridge") == State.PRIMARY_STATE_FINALIZED and bridge.finished
