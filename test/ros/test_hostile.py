"""Hostile and careless input that used to stall, crash or poison a node (each node in-process,
its own context and domain): another run's messages, far-future and huge keys, episode jumps,
malformed set-up messages, undecodable bytes, absurd or diverging learning, bad checkpoints, and
the live ``learning`` switch.  Each case: a counted refusal (on /diagnostics), nothing learned,
and the node answers the next good message."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.parameter import Parameter
from std_msgs.msg import String

from feast_rl_ros.core.checkpoint import actor_critic_state, clustering_state, save_arrays
from feast_rl_ros.nodes import protocol as P
from feast_rl_ros.nodes.actor_critic import ActorCriticNode
from test.ros.test_bad_input import (
    Watch,
    _ac_peer,
    _ac_state,
    _bridge,
    _clustering_peer,
    _layers,
    act,
    check_case,
)
from test.ros.test_nodes import (
    RUN,
    F,
    I,
    Peer,
    clustering,
    env_info,
    obs_msg,
    reward_msg,
    stage_info,
)
from test.rosutil import needs_named_senders

pytestmark = pytest.mark.ros
OTHER = RUN + 1  # another run's id


def test_another_run_s_messages_are_refused_everywhere(ros):
    node, peer, watch = _clustering_peer(ros, "lock_step")
    check_case(ros, node, watch, lambda: peer.pub("observation", obs_msg((0, 0), [0.1] * 4,
                                                                           run=OTHER)),
               "foreign", "observation: message of run 8, this node follows run 7", _layers(node))
    peer.pub("observation", obs_msg((0, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: peer.got["spikes"], what="the run's own observation")
    check_case(ros, node, watch, lambda: peer.pub("td_error", floats_other(P.TD_ERROR, [0, 0, 5.0])),
               "foreign", "td_error: message of run 8", _layers(node))
    assert node.counters.rejected == 0 and peer.runs["spikes"] == {RUN}


def floats_other(label, values):
    from feast_rl_ros.nodes.common import floats, layout

    return floats(layout(label, len(values) + 1), [OTHER, *values])


def test_a_stray_first_step_mid_run_does_not_restart_the_learners(ros):
    """A ``ros2 topic pub --once observation ...`` of (0, 0) mid-run: not this run's, refused;
    the run's own next step is still taken (it used to make both learners 'follow a restarted
    bridge' and stall for good)."""
    node, peer, _ = _clustering_peer(ros, "lock_step")
    spikes = peer.got["spikes"]
    for t in range(3):
        peer.pub("observation", obs_msg((0, t), [0.1 * t, 0.0, 0.0, 0.0]))
        ros.wait(lambda t=t: len(spikes) == t + 1, what=f"spike (0, {t})")
        peer.pub("td_error", F(P.TD_ERROR, [0, t, 0.0]))
        ros.wait(lambda t=t: node.last_td == (0, t), what=f"TD (0, {t})")
    for data in ([0, 0, 0, 0, 0, 0.01, 0.01, 0.01, 0.01],  # no run id at all: rejected
                 [OTHER, 0, 0, 0, 0, 0.01, 0.01, 0.01, 0.01]):  # another run's: foreign
        from feast_rl_ros.nodes.common import floats, layout

        peer.pub("observation", floats(layout(P.OBSERVATION.format(4), 9), data))
    ros.wait(lambda: node.counters.rejected == 1 and node.counters.foreign == 1, what="refusals")
    assert "restarts" in node.counters.extra and node.counters.extra["restarts"] == 0
    peer.pub("observation", obs_msg((0, 3), [0.3, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(spikes) == 4 and spikes[-1][:2] == [0, 3], what="the run goes on")


def test_one_step_with_two_contents_is_a_conflict_and_the_first_stays(ros):
    """The own bridge's step sent again with another content (an observation to clustering, a
    reward to actor_critic): counted ``conflicts``, one WARN per kind, on /diagnostics; never
    settled by arrival order: the first content stays, nothing is learned from the second, and
    the run goes on."""
    node, peer, watch = _clustering_peer(ros, "lock_step")
    spikes = peer.got["spikes"]
    peer.pub("observation", obs_msg((0, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(spikes) == 1, what="spike (0, 0)")
    check_case(ros, node, watch,
               lambda: peer.pub("observation", obs_msg((0, 0), [0.9, 0.5, 0.0, 0.0])),
               "conflicts", "observation (0, 0) came again with another content", _layers(node))
    assert node.last_data is not None and tuple(node.last_data)[:1] == (0.1,)
    peer.pub("td_error", F(P.TD_ERROR, [0, 0, 0.0]))
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(spikes) >= 2 and spikes[-1][:2] == [0, 1], what="the run goes on")

    node, peer, watch = _ac_peer(ros, "lock_step")
    state = _ac_state(node)
    peer.pub("reward", reward_msg((0, 0), 0.0))
    peer.pub("spikes", I(P.SPIKES, [0, 0, 3]))
    ros.wait(lambda: peer.got["action"], what="the action of step (0, 0)")
    peer.pub("reward", reward_msg((0, 1), 1.0))
    check_case(ros, node, watch, lambda: peer.pub("reward", reward_msg((0, 1), 50.0)),
               "conflicts", "reward (0, 1) came again with another content", state)
    peer.pub("spikes", I(P.SPIKES, [0, 1, 4]))
    ros.wait(lambda: len(peer.got["action"]) >= 2 and len(peer.got["td_error"]) >= 1,
             what="the action and TD error of step (0, 1)")
    delta = peer.got["td_error"][-1][-1]  # [episode, step, delta]: r + gamma V' - V, eq. 9
    assert abs(delta - 1.0) < 1.0, f"TD error {delta}: the second reward (50) was learned"


def stranger(ros, topics):
    """A process that copied the run id (it is public, in env_info) and publishes on the loop
    topics: a participant of its own, not a peer of the node under test."""
    from std_msgs.msg import Float64MultiArray, Int64MultiArray

    types = {"observation": Float64MultiArray, "td_error": Float64MultiArray,
             "reward": Float64MultiArray, "spikes": Int64MultiArray, "action": Int64MultiArray,
             "env_info": String}
    return Peer(ros.other(), {t: types[t] for t in topics}, {})


@needs_named_senders
def test_far_future_steps_never_push_out_the_step_waited_for(ros):
    """A stranger's far-future steps (with the run's id) are refused without being looked at;
    the run's own bridge sending a step far ahead means this node lost track: it follows."""
    node, peer, watch = _clustering_peer(ros, "lock_step")
    spikes = peer.got["spikes"]
    peer.pub("observation", obs_msg((0, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(spikes) == 1, what="spike (0, 0)")
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0]))  # held for the TD of (0, 0)
    ros.wait(lambda: (0, 1) in node.buffer, what="(0, 1) held")
    evil = stranger(ros, ["observation", "td_error"])
    evil.ready()
    for k in range(70):  # used to overflow the buffer and evict (0, 1) every time it was re-sent
        evil.pub("observation", obs_msg((0, 2 + k), [0.0] * 4))
        ros.wait(lambda k=k: node.counters.foreign == k + 1, what=f"refusal {k + 1} (not a peer)")
    evil.pub("td_error", F(P.TD_ERROR, [0, 0, 0.1]))  # a TD error just ahead of the real one
    ros.wait(lambda: node.counters.foreign == 71, what="the stranger's TD error refused")
    assert (0, 1) in node.buffer and len(node.buffer) == 1 and node.last_td is None
    peer.pub("td_error", F(P.TD_ERROR, [0, 0, 0.1]))
    ros.wait(lambda: len(spikes) == 2 and spikes[-1][:2] == [0, 1], what="(0, 1) taken")
    ros.wait(lambda: watch.count("which is not this run's") >= 1, what="the refusal's log line")
    assert watch.count("which is not this run's") == 2  # one per topic, throttled
    # the bridge itself far ahead: this node lost track and follows it
    peer.pub("td_error", F(P.TD_ERROR, [0, 1, 0.1]))
    peer.pub("observation", obs_msg((3, 0), [0.3, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(spikes) == 3 and spikes[-1][:2] == [3, 0], what="(3, 0) followed")
    assert node.counters.resyncs == 1 and node.counters.rejected == 0


@needs_named_senders
def test_huge_keys_are_refused_and_the_bridge_s_jumps_are_followed(ros):
    node, peer, _ = _clustering_peer(ros, "free_running")
    spikes = peer.got["spikes"]
    peer.pub("observation", obs_msg((5, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(spikes) == 1, what="spike (5, 0)")
    schedule = node.stage.rates.copy(), int(node.stage.episode[0])
    peer.pub("observation", obs_msg((10**15, 0), [0.1] * 4))  # used to loop 10^15 times
    peer.pub("observation", obs_msg((2**63, 0), [0.1] * 4))   # used to kill Codec.encode
    ros.wait(lambda: node.counters.rejected == 2, what="two refusals")
    evil = stranger(ros, ["observation"])
    evil.ready()
    evil.pub("observation", obs_msg((5000, 0), [0.1] * 4))    # used to jump the schedules
    ros.wait(lambda: node.counters.foreign == 1, what="the stranger's jump refused")
    assert np.array_equal(node.stage.rates, schedule[0]) and int(node.stage.episode[0]) == schedule[1]
    # the bridge's own jump (a learner paused while a robot went on) is followed, and the
    # schedules count the episodes that ended meanwhile
    peer.pub("observation", obs_msg((55, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(spikes) == 2, what="the bridge's episode 55")
    assert int(node.stage.episode[0]) == schedule[1] + 50


@pytest.mark.parametrize("doc, fragment", [
    ("not json", "not JSON"),
    (json.dumps({"run": RUN, "obs_dim": 4}), "'n_actions' must be"),
    (json.dumps({"run": RUN, "obs_dim": 4, "n_actions": [10**9]}), "'n_actions' must be"),
    (json.dumps({"obs_dim": 4, "n_actions": [2]}), "'run' must be an integer"),
    (json.dumps({"run": RUN, "obs_dim": 10**9, "n_actions": [2]}), "'obs_dim' must be"),
])
def test_a_malformed_env_info_is_refused_and_a_good_one_still_works(ros, doc, fragment):
    cl = clustering(ros, diagnostics_period=0.05)
    ac = ros.add(ActorCriticNode(context=ros.ctx, parameter_overrides=[
        Parameter("diagnostics_period", value=0.05)]))
    peer = Peer(ros, {"env_info": String, "clustering_info": String}, {})
    watches = [Watch(peer, "clustering"), Watch(peer, "actor_critic")]
    peer.pub("env_info", String(data=doc))
    peer.pub("clustering_info", String(data="{broken"))
    ros.wait(lambda: cl.counters.rejected >= 1 and ac.counters.rejected >= 2, what="refusals")
    assert cl.stage is None and ac.stage is None and not cl.finished and not ac.finished
    for w in watches:
        ros.wait(lambda w=w: w.count(fragment), what=f"the line {fragment!r}")
    peer.pub("env_info", env_info())
    peer.pub("clustering_info", stage_info())
    ros.wait(lambda: cl.stage is not None and ac.stage is not None, what="both built at last")


GARBAGE = b"\x00\x01\x00\x00\xde\xad\xbe\xef"


@pytest.mark.parametrize("who", ["clustering", "actor_critic", "env_bridge"])
def test_undecodable_bytes_on_every_loop_topic(ros, who):
    """Bytes that are no message, on each loop topic of each node (one node per test: where rclpy
    names no sender, Jazzy, another node's set-up message would pass for the peer's)."""
    if who == "clustering":
        node, peer, watch = _clustering_peer(ros, "lock_step")
        check_case(ros, node, watch, lambda: peer.pubs["td_error"].publish(GARBAGE), "rejected",
                   "undecodable message", _layers(node))
        return
    if who == "actor_critic":
        ac, apeer, awatch = _ac_peer(ros, "lock_step")
        for topic in ("spikes", "reward"):
            check_case(ros, ac, awatch, lambda topic=topic: apeer.pubs[topic].publish(GARBAGE),
                       "rejected", "undecodable message", lambda: [ac.stage.state.w_v.copy()])
            # (one line per topic and kind of problem)
        return
    bridge, bpeer, bwatch = _bridge(ros, "lock_step")
    check_case(ros, bridge, bwatch, lambda: bpeer.pubs["action"].publish(GARBAGE), "rejected",
               "undecodable message", lambda: [np.array(bridge.env.unwrapped.state)])
    bpeer.pub("action", act((0, 0), 1))
    ros.wait(lambda: bridge.step_t == 1, what="the bridge steps on a good action after it")


def test_a_diverging_learner_says_so(ros):
    node, peer = _ac_peer(ros, "lock_step", critic_lr=10.0, gamma=1.0, reward_limit=1e300)[:2]
    watch = Watch(peer, "actor_critic")
    for t in range(6):
        peer.pub("reward", reward_msg((0, t), 1e200 if t else 0.0))
        peer.pub("spikes", I(P.SPIKES, [0, t, t % 3]))
        ros.wait(lambda t=t: node.seq.last == (0, t) or node.counters.extra["state_refused"] > 0,
                 what=f"step {t}")
    ros.wait(lambda: watch.count("the learner diverges") or node.counters.extra["state_refused"],
             what="a divergence warning or a refused step")
    assert np.isfinite(node.stage.state.w_v).all()  # never non-finite: refused with the state kept


def test_bad_checkpoints_stop_the_node_before_any_kernel_reads_them(ros, tmp_path):
    from feast_rl_ros.core.actor_critic import ActorCriticConfig
    from feast_rl_ros.core.agent import ActorCriticStage, ClusteringStage
    from feast_rl_ros.core.clustering import ClusteringConfig
    from test.ros.test_nodes import CP_HIGH, CP_LOW

    cs = ClusteringStage(ClusteringConfig(obs_low=CP_LOW, obs_high=CP_HIGH), 4, 1)
    arrays, meta = clustering_state(cs)
    arrays = {k: v.copy() for k, v in arrays.items()}
    arrays["layer0.w"][0, 0, 0, 0] = np.nan
    bad = tmp_path / "nan.npz"
    save_arrays(bad, arrays, {**meta, "kind": "clustering_node"})  # a valid checksum, NaN inside
    n = clustering(ros, checkpoint_path=str(bad))
    peer = Peer(ros, {"env_info": String, "clustering_info": String}, {})
    peer.pub("env_info", env_info())
    ros.wait(lambda: n.finished, what="refusal of the NaN checkpoint")
    assert n.exit_code == 2 and n.stage is None
    ac_stage = ActorCriticStage(ActorCriticConfig(), 10, [2], 1)
    arrays, meta = actor_critic_state(ac_stage)
    arrays = {k: v.copy() for k, v in arrays.items()}
    arrays["ac.prev_j"][0] = 10**9  # used to segfault the compiled step
    forged = tmp_path / "index.npz"
    save_arrays(forged, arrays, {**meta, "kind": "actor_critic_node"})
    ac = ros.add(ActorCriticNode(context=ros.ctx, parameter_overrides=[
        Parameter("checkpoint_path", value=str(forged))]))
    peer.pub("clustering_info", stage_info())
    ros.wait(lambda: ac.finished, what="refusal of the out-of-range index")
    assert ac.exit_code == 2 and ac.stage is None


def test_learning_off_acts_greedily_and_learns_nothing_then_resumes(ros):
    node, peer = _ac_peer(ros, "lock_step")[:2]
    actions = peer.got["action"]

    def step(t, reward=1.0):
        peer.pub("reward", reward_msg((0, t), reward if t else 0.0))
        peer.pub("spikes", I(P.SPIKES, [0, t, t % 4]))
        ros.wait(lambda: node.seq.last == (0, t) and len(actions) > t
                 and actions[-1][:2] == [0, t], what=f"step {t} and its action")

    for t in range(5):
        step(t)
    assert all(r.successful for r in peer.params("actor_critic", learning=False))
    step(5)  # applied at this step
    frozen = node.stage.state.w_v.copy(), node.stage.state.w_a.copy(), int(node.stage.episode[0])
    for t in range(6, 30):
        step(t, reward=5.0)
        j = t % 4
        w_a = node.stage.state.w_a[0, 0, :, j]
        assert w_a[actions[-1][2]] == w_a[:2].max()  # greedy
    assert np.array_equal(node.stage.state.w_v, frozen[0])
    assert np.array_equal(node.stage.state.w_a, frozen[1])
    assert peer.params("actor_critic", learning=True)[0].successful
    for t in range(30, 35):
        step(t, reward=5.0)
    assert not np.array_equal(node.stage.state.w_v, frozen[0])  # learning again


def test_learning_off_on_clustering_keeps_the_layers(ros):
    node, peer, _ = _clustering_peer(ros, "lock_step", learning=False)
    before = [a.copy() for layer in node.stage.layers for a in layer]
    for t in range(20):
        peer.pub("observation", obs_msg((0, t), [0.1 * (t % 5), 0.0, 0.0, 0.0]))
        ros.wait(lambda t=t: len(peer.got["spikes"]) == t + 1, what=f"spike {t}")
        peer.pub("td_error", F(P.TD_ERROR, [0, t, 3.0]))
        ros.wait(lambda t=t: node.last_td == (0, t), what=f"TD {t}")
    after = [a for layer in node.stage.layers for a in layer]
    names = [f for _ in node.stage.layers for f in node.stage.layers[0]._fields]
    for name, a, b in zip(names, before, after, strict=True):
        if name not in ("winner", "eligible"):
            assert np.array_equal(a, b), name

