"""Each node in-process (own context and domain): parameters, the protocol checks, checkpoints."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("rclpy")

from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, Int64MultiArray, String
from std_srvs.srv import Trigger

from feast_rl_ros.core.agent import ClusteringStage
from feast_rl_ros.core.checkpoint import clustering_state, load_arrays, save_arrays
from feast_rl_ros.core.clustering import ClusteringConfig
from feast_rl_ros.nodes import protocol as P
from feast_rl_ros.nodes.actor_critic import ActorCriticNode
from feast_rl_ros.nodes.clustering import ClusteringNode
from feast_rl_ros.nodes.common import LATCHED_QOS, LOOP_QOS, floats, ints, layout

pytestmark = pytest.mark.ros
CP_LOW, CP_HIGH = [-2.4, -0.75, -0.2095, -0.75], [2.4, 0.75, 0.2095, 0.75]
RUN = 7  # the run of every loop message here; recorders drop it (see Peer)


def F(label: str, values: list) -> Float64MultiArray:
    """A Float64MultiArray loop message of this run: ``[RUN, *values]``."""
    return floats(layout(label, len(values) + 1), [RUN, *values])


def I(label: str, values: list) -> Int64MultiArray:  # noqa: E743 - as F, for Int64MultiArray
    return ints(layout(label, len(values) + 1), [RUN, *values])


def reward_msg(key, reward, term=False, trunc=False, run=RUN):
    return floats(layout(P.REWARD, 6), P.encode_reward(run, key, reward, term, trunc))


class Peer:
    """The test's side of a node: publishers of its inputs, recorders of its outputs."""

    def __init__(self, ros, inputs: dict, outputs: dict) -> None:
        self.ros = ros
        self.node = ros.node("peer")
        self.pubs = {t: self.node.create_publisher(ty, t, LATCHED_QOS if t.endswith("info") else LOOP_QOS)
                     for t, ty in inputs.items()}
        self.got: dict[str, list] = {t: [] for t in outputs}
        self.runs: dict[str, set] = {t: set() for t in outputs}
        for t, ty in outputs.items():
            self.node.create_subscription(ty, t, lambda m, t=t: self._got(t, list(m.data)),
                                          LOOP_QOS)

    def _got(self, topic: str, data: list) -> None:
        self.runs[topic].add(data[0])  # every loop message leads with its run id
        self.got[topic].append(data[1:])

    def ready(self, *outputs: str) -> None:
        self.ros.wait(lambda: all(p.get_subscription_count() > 0 for t, p in self.pubs.items()
                                  if not t.endswith("info"))  # info: read once, then unsubscribed
                      and all(self.node.count_publishers(t) > 0 for t in outputs),
                      what="discovery")

    def pub(self, topic: str, msg) -> None:
        self.pubs[topic].publish(msg)

    def params(self, target: str, **values):
        cli = self.node.create_client(SetParameters, f"/{target}/set_parameters")
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                for k, v in values.items()])
        return self.ros.call(cli, req).results


def obs_msg(key, x, term=False, trunc=False, run=RUN):
    return floats(layout(P.OBSERVATION.format(len(x)), 5 + len(x)),
                  P.encode_observation(run, key, term, trunc, x))


def env_info(obs_dim=4, n_actions=(2,), low=None, high=None, run=RUN, nonce=None):
    """A bridge's set-up message; ``nonce``: drawn per process start, as a real bridge's (where
    rclpy names no sender, Jazzy, it is what tells a restarted bridge from the old one)."""
    doc = {"run": run, "env_id": "CartPole-v1", "obs_dim": obs_dim, "n_actions": list(n_actions),
           "obs_low": low, "obs_high": high}
    if nonce is not None:
        doc["nonce"] = nonce
    return String(data=json.dumps(doc))


def stage_info(n_hidden=10, run=RUN, bridge=None):
    """A learner's set-up message; ``bridge``: the instance of the bridge it follows (a bridge
    takes a learner as its peer only then; learners ignore the field)."""
    doc = {"run": run, "n_hidden": n_hidden}
    if bridge is not None:
        from feast_rl_ros.nodes.peers import show

        doc["bridge"] = show(bridge)
    return String(data=json.dumps(doc))


def clustering(ros, **params):
    over = [Parameter("obs_low", value=CP_LOW), Parameter("obs_high", value=CP_HIGH)]
    over += [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(ClusteringNode(context=ros.ctx, parameter_overrides=over))


def clustering_loop(ros, **params):
    """A clustering node that knows the env, and a peer with its loop topics, discovered."""
    node = clustering(ros, **params)
    node._warn_clock = lambda: 0.0  # one line per kind of problem, however slow the machine
    peer = Peer(ros, {"env_info": String, "actor_critic_info": String,
                      "observation": Float64MultiArray, "td_error": Float64MultiArray},
                {"spikes": Int64MultiArray})
    peer.pub("env_info", env_info())
    peer.pub("actor_critic_info", stage_info(10))  # the peer is the bridge and the actor-critic
    ros.wait(lambda: node.stage is not None and node.peers.instance("actor_critic") is not None,
             what="stage and peers")
    peer.ready("spikes")
    return node, peer


def actor_critic_loop(ros, n_actions=(2,), **params):
    """An actor-critic node that knows the env and the hidden layer (10), and its peer."""
    node = ros.add(ActorCriticNode(context=ros.ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))
    node._warn_clock = lambda: 0.0  # one line per kind of problem, however slow the machine
    peer = Peer(ros, {"env_info": String, "clustering_info": String, "spikes": Int64MultiArray,
                      "reward": Float64MultiArray},
                {"td_error": Float64MultiArray, "action": Int64MultiArray})
    peer.pub("env_info", env_info(n_actions=n_actions))
    peer.pub("clustering_info", stage_info(10))
    ros.wait(lambda: node.stage is not None, what="stage")
    peer.ready("td_error", "action")
    return node, peer


def test_parameters_have_descriptors_and_reject_bad_values(ros):
    node = clustering(ros, theta_open=0.005)
    peer = Peer(ros, {}, {})
    cli = peer.node.create_client(DescribeParameters, "/clustering/describe_parameters")
    d = {x.name: x for x in ros.call(cli, DescribeParameters.Request(
        names=["eta", "n_neurons", "trace_on", "seed", "timing"])).descriptors}
    assert "weight learning rate" in d["eta"].description
    r = d["eta"].floating_point_range[0]
    assert (r.from_value, r.to_value) == (0.0, 1.0)
    assert d["n_neurons"].read_only and not d["eta"].read_only
    assert d["seed"].integer_range[0].to_value == 2**31 - 1
    assert "winner" in d["trace_on"].description and "lock_step" in d["timing"].description
    get = peer.node.create_client(GetParameters, "/clustering/get_parameters")
    vals = ros.call(get, GetParameters.Request(names=["theta_open", "obs_low"])).values
    assert vals[0].double_value == 0.005 and list(vals[1].double_array_value) == CP_LOW

    res = peer.params("clustering", eta=0.002)
    assert res[0].successful
    for bad, why in [({"eta": 2.0}, "out of range"), ({"trace_on": "all"}, "must be one of"),
                     ({"n_neurons": [50]}, "read-only"),
                     ({"eta": "fast"}, "'eta' is a decimal number (double); got a string 'fast'"),
                     ({"marker_dims": [0]}, "2 or 3 dimensions")]:
        r = peer.params("clustering", **bad)[0]
        assert not r.successful and why.lower() in r.reason.lower(), (bad, r.reason)
    assert node.get_parameter("eta").value == 0.002
    # what a file accepts, a live change accepts: an integer for a decimal
    assert peer.params("clustering", theta_open=0)[0].successful
    assert node.get_parameter("theta_open").type_ == Parameter.Type.DOUBLE
    assert node.cfg.theta_open == 0.0
    # a refused value's reason is cut to a readable length
    r = peer.params("clustering", marker_dims=list(range(10**5)))[0]
    assert not r.successful and len(r.reason) <= 300, len(r.reason)
    # accepted values are in effect at once: the layers are built with them
    peer2 = Peer(ros, {"env_info": String, "observation": Float64MultiArray},
                 {"spikes": Int64MultiArray})
    peer2.pub("env_info", env_info())
    ros.wait(lambda: node.stage is not None, what="stage")
    assert node.stage.cfg.eta == 0.002 and node.stage.cfg.theta_open == 0.0
    assert peer.params("clustering", eta=0.003)[0].successful
    assert node.stage.cfg.eta == 0.003  # no step needed


def test_clustering_lock_step_order_and_rejections(ros):
    node, peer = clustering_loop(ros)
    peer.pub("observation", obs_msg((0, 0), [0.1, 0.0, 0.0, 0.0]))
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0]))  # held until TD of (0, 0)
    ros.wait(lambda: len(peer.got["spikes"]) >= 1, what="first spike")
    for _ in range(20):
        ros.spin()
    assert [s[:2] for s in peer.got["spikes"]] == [[0, 0]]
    peer.pub("td_error", F(P.TD_ERROR, [0, 0, 0.5]))
    ros.wait(lambda: len(peer.got["spikes"]) >= 2, what="second spike")
    assert peer.got["spikes"][1][:2] == [0, 1]
    # a repeated observation is answered with the same spike, nothing is learned
    w = node.stage.layers[0].w.copy()
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(peer.got["spikes"]) >= 3, what="repeated spike")
    assert peer.got["spikes"][2] == peer.got["spikes"][1]
    assert np.array_equal(w, node.stage.layers[0].w)
    # malformed input: counted, never learned from
    peer.pub("observation", obs_msg((0, 2), [math.nan, 0.0, 0.0, 0.0]))
    peer.pub("observation", obs_msg((0, 2), [0.0, 0.0]))
    peer.pub("td_error", F(P.TD_ERROR, [0, 7, 0.5]))
    ros.wait(lambda: node.counters.rejected >= 3, what="rejections")
    assert node.counters.duplicate == 1 and node.counters.steps == 2
    assert np.array_equal(w, node.stage.layers[0].w)


def test_actor_critic_joins_spikes_and_rewards(ros):
    node, peer = actor_critic_loop(ros, n_actions=(2, 3))
    peer.pub("spikes", I(P.SPIKES, [0, 0, 4]))
    for _ in range(10):
        ros.spin()
    assert not peer.got["action"]  # no reward for (0, 0) yet
    peer.pub("reward", reward_msg((0, 0), 0.0, False, False))
    ros.wait(lambda: peer.got["action"], what="action")
    e, t, *acts = peer.got["action"][0]
    assert (e, t) == (0, 0) and len(acts) == 2 and 0 <= acts[0] < 2 and 0 <= acts[1] < 3
    assert peer.got["td_error"][0] == [0.0, 0.0, 0.0]
    peer.pub("spikes", I(P.SPIKES, [0, 1, 10]))  # outside the hidden layer of 10
    ros.wait(lambda: node.counters.rejected == 1, what="rejection")
    peer.pub("reward", reward_msg((0, 1), 1.0, True, False))
    peer.pub("spikes", I(P.SPIKES, [0, 1, 9]))
    ros.wait(lambda: len(peer.got["td_error"]) == 2, what="final TD error")
    for _ in range(10):
        ros.spin()
    assert len(peer.got["action"]) == 1  # no action for an episode's final step
    assert node.counters.episodes == 1 and int(node.stage.episode[0]) == 1


def test_checkpoint_save_service_and_wrong_shape(ros, tmp_path):
    path = tmp_path / "c.npz"
    node, peer = clustering_loop(ros, checkpoint_path=str(path))
    node.stage.layers[0].w[0, 0, 0, 0] = 0.123
    cli = peer.node.create_client(Trigger, "/clustering/save")
    res = ros.call(cli, Trigger.Request())
    assert res.success, res.message
    assert load_arrays(path)[0]["layer0.w"][0, 0, 0, 0] == 0.123

    # a checkpoint of another shape: a clear error, the file stays as it was
    other = ClusteringStage(ClusteringConfig(n_neurons=[50], obs_low=CP_LOW, obs_high=CP_HIGH), 4)
    bad = tmp_path / "bad.npz"
    save_arrays(bad, *clustering_state(other))
    before = bad.read_bytes()
    ros.remove(node)
    n2 = clustering(ros, checkpoint_path=str(bad))
    peer.pub("env_info", env_info())
    ros.wait(lambda: n2.finished, what="refusal")
    assert n2.exit_code == 2 and n2.stage is None
    assert bad.read_bytes() == before


def test_layer_state_and_markers(ros):
    from visualization_msgs.msg import MarkerArray

    node = clustering(ros, state_period=0.05, marker_dims=[0, 2])
    peer = Peer(ros, {"env_info": String, "observation": Float64MultiArray}, {})
    got: dict[str, list] = {"state": [], "markers": []}
    peer.node.create_subscription(String, "clustering_state",
                                  lambda m: got["state"].append(json.loads(m.data)), LATCHED_QOS)
    peer.node.create_subscription(MarkerArray, "markers", lambda m: got["markers"].append(m),
                                  LATCHED_QOS)
    peer.pub("env_info", env_info())
    ros.wait(lambda: node.stage is not None, what="stage")
    peer.ready()
    peer.pub("observation", obs_msg((0, 0), [0.0, 0.0, 0.0, 0.0]))
    ros.wait(lambda: node.counters.steps == 1, what="a step")
    n = len(got["markers"])  # markers go out on a timer: the next but one is made after the step
    ros.wait(lambda: got["state"] and got["state"][-1]["step"] == 0 and len(got["markers"]) > n + 1,
             what="state and markers after the step")
    st = got["state"][-1]["layers"][0]
    assert st["shape"] == [1, 100, 4] and sum(map(sum, st["wins"])) == 1
    ma = got["markers"][-1]
    assert len(ma.markers) == 100 and ma.markers[0].header.frame_id == "feast_input"
    w = node.stage.layers[0].w[0, 0]
    m0 = ma.markers[0]
    assert (m0.pose.position.x, m0.pose.position.y) == (w[0, 0], w[0, 2])
    assert all(0.0 <= m.pose.position.x <= 1.0 for m in ma.markers)


def test_periodic_checkpoint_after_each_episode(ros, tmp_path):
    path = tmp_path / "p.npz"
    _, peer = clustering_loop(ros, checkpoint_path=str(path), checkpoint_every=1)
    peer.pub("observation", obs_msg((0, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(peer.got["spikes"]) == 1, what="spike 1")
    peer.pub("td_error", F(P.TD_ERROR, [0, 0, 0.0]))
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0], term=True))
    ros.wait(lambda: len(peer.got["spikes"]) == 2, what="spike 2")
    assert not path.exists()
    peer.pub("td_error", F(P.TD_ERROR, [0, 1, 1.0]))
    ros.wait(lambda: path.exists(), what="the checkpoint after the episode")
    assert int(load_arrays(path)[0]["episode"][0]) == 1


def test_actor_critic_goes_on_when_a_step_is_lost_for_good(ros):
    """A spike of a later step that comes twice means the expected step is gone (its clustering
    node was restarted): the actor-critic goes on from the later step instead of waiting."""
    node, peer = actor_critic_loop(ros)
    peer.pub("reward", reward_msg((0, 0), 0.0, False, False))
    peer.pub("spikes", I(P.SPIKES, [0, 0, 1]))
    ros.wait(lambda: len(peer.got["action"]) == 1, what="action (0, 0)")
    # (0, 1) is the final step; its spike is lost; the next episode's spike comes twice
    peer.pub("reward", reward_msg((0, 1), 1.0, True, False))
    peer.pub("reward", reward_msg((1, 0), 0.0, False, False))
    peer.pub("spikes", I(P.SPIKES, [1, 0, 2]))
    for _ in range(20):
        ros.spin()
    assert len(peer.got["action"]) == 1
    peer.pub("spikes", I(P.SPIKES, [1, 0, 2]))
    ros.wait(lambda: len(peer.got["action"]) == 2, what="action (1, 0)")
    assert peer.got["action"][1][:2] == [1, 0] and node.counters.dropped >= 1


def test_learners_follow_a_restarted_env_bridge(ros):
    """A restarted bridge is a new process with a fresh env_info: the learners follow it from
    its first step (and only then: the same (0, 0) from the old process is a stale step)."""
    cl = clustering(ros)
    ac = ros.add(ActorCriticNode(context=ros.ctx))
    old = ros.other()
    inputs = {"env_info": String, "observation": Float64MultiArray, "reward": Float64MultiArray}
    peer = Peer(old, inputs, {})
    got: list = []
    ros.node("actions").create_subscription(Int64MultiArray, "action",
                                            lambda m: got.append(list(m.data)[1:]), LOOP_QOS)
    peer.pub("env_info", env_info(nonce=1))
    ros.wait(lambda: cl.stage is not None and ac.stage is not None, what="stages")
    peer.ready()

    def step(p, key, expect=True):
        n = len(got)
        p.pub("observation", obs_msg(key, [0.1 * key[1], 0.0, 0.0, 0.0]))
        p.pub("reward", reward_msg(key, 0.0, False, False))
        if not expect:
            for _ in range(30):
                ros.spin()
            assert len(got) == n, got
            return
        ros.wait(lambda: len(got) > n, what=f"action {key}")
        assert got[-1][:2] == list(key)

    for key in [(4, 0), (4, 1), (4, 2)]:
        step(peer, key)
    step(peer, (0, 0), expect=False)  # the same process again at (0, 0): a stale step
    assert cl.counters.stale == 1 and cl.counters.extra["restarts"] == 0
    old.remove(peer.node)  # the old bridge leaves the graph; a new process starts
    new = Peer(ros.other(), inputs, {})
    new.pub("env_info", env_info(nonce=2))
    ros.wait(lambda: cl.counters.extra["restarts"] == 1 and ac.counters.extra["restarts"] == 1,
             what="the learners to follow the new bridge")
    new.ready()
    step(new, (0, 0))
    step(new, (0, 1))
