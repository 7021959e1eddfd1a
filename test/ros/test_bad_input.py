"""Every kind of bad input, for each node that reads it, in both timing modes.

For each case the node must (1) log one clear line naming what was wrong, throttled, (2) count it
on its counters and on ``/diagnostics``, (3) learn nothing from it, and (4) keep running: a good
message afterwards is answered as usual.  The log line is read back from ``/rosout``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, Int64MultiArray, MultiArrayDimension, String

from feast_rl_ros.core.params import ParamError
from feast_rl_ros.nodes import protocol as P
from feast_rl_ros.nodes.actor_critic import ActorCriticNode
from feast_rl_ros.nodes.clustering import ClusteringNode
from feast_rl_ros.nodes.common import ints, layout
from feast_rl_ros.nodes.env_bridge import EnvBridge
from test.ros.test_nodes import (
    CP_HIGH,
    CP_LOW,
    RUN,
    F,
    I,
    Peer,
    actor_critic_loop,
    clustering,
    clustering_loop,
    env_info,
    obs_msg,
    reward_msg,
    stage_info,
)

pytestmark = pytest.mark.ros
MODES = ["lock_step", "free_running"]


class Watch:
    """``/rosout`` lines and the latest ``/diagnostics`` values of one node."""

    def __init__(self, peer: Peer, name: str) -> None:
        self.name = name
        self.lines: list[str] = []
        self.all: list[str] = []  # every level
        self.diag: dict[str, str] = {}
        self.status: tuple[bytes, str] = (b"", "")
        # /rosout keeps its recent lines for late subscribers (transient local)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.sub = peer.node.create_subscription(Log, "/rosout", self._log, qos)
        peer.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 10)
        peer.ros.wait(lambda: self.sub.get_publisher_count() >= 2, what="/rosout matched")

    def _log(self, m: Log) -> None:
        if m.name == self.name:
            self.all.append(m.msg)
            if m.level >= Log.WARN:
                self.lines.append(m.msg)

    def _diag(self, m: DiagnosticArray) -> None:
        for st in m.status:
            if st.hardware_id.endswith("/" + self.name):
                self.diag = {kv.key: kv.value for kv in st.values}
                self.status = (st.level, st.message)

    def count(self, fragment: str) -> int:
        return sum(fragment in line for line in self.lines)


def counter(node, name: str) -> float:
    return node.counters.as_dict().get(name, 0)


def check_case(ros, node, watch: Watch, send, name: str, fragment: str, state, repeat: int = 3,
               new_kind: bool = True):
    """Send a bad message ``repeat`` times: counted each time, logged once (throttled per kind
    of problem: a kind already logged, ``new_kind=False``, is only counted), nothing
    learned (``state()`` unchanged), and the count shows on /diagnostics."""
    before, snap = counter(node, name), state()
    logged = watch.count(fragment)
    for _ in range(repeat):
        send()
    ros.wait(lambda: counter(node, name) >= before + repeat, what=f"{name} count ({fragment})")
    if new_kind:
        ros.wait(lambda: watch.count(fragment) > logged, what=f"log line {fragment!r}")
    for _ in range(10):
        ros.spin()
    assert counter(node, name) == before + repeat
    assert watch.count(fragment) == logged + new_kind, watch.lines  # one line for the burst
    for a, b in zip(snap, state(), strict=True):
        assert np.array_equal(a, b), f"learned from a bad message ({fragment})"
    ros.wait(lambda: float(watch.diag.get(name, -1)) >= before + repeat, what=f"diagnostics {name}")


# -- clustering: observations and TD errors -----------------------------------------------------
def _clustering_peer(ros, timing, **params):
    node, peer = clustering_loop(ros, timing=timing, diagnostics_period=0.05, **params)
    return node, peer, Watch(peer, "clustering")  # /rosout keeps the lines logged before


def _layers(node):
    return lambda: [a.copy() for layer in node.stage.layers for a in (layer.w, layer.theta)]


def _raw(label_dims, data):
    msg = Float64MultiArray(data=list(map(float, data)))
    msg.layout.dim = [MultiArrayDimension(label=lab, size=n, stride=n) for lab, n in label_dims]
    return msg


@pytest.mark.parametrize("timing", MODES)
def test_clustering_refuses_bad_observations(ros, timing):
    node, peer, watch = _clustering_peer(ros, timing)
    spikes = peer.got["spikes"]
    pub = peer.pub

    def pub_raw(topic, data: bytes):  # serialized bytes as they come off the wire
        peer.pubs[topic].publish(data)

    obs4 = P.OBSERVATION.format(4)
    cases = [
        ("nan", lambda: pub("observation", obs_msg((0, 0), [math.nan, 0, 0, 0])), "NaN or infinity"),
        ("inf", lambda: pub("observation", obs_msg((0, 0), [0, -math.inf, 0, 0])), "NaN or infinity",
         False),  # throttled per topic and kind of problem, not per text
        ("short", lambda: pub("observation", _raw([(obs4, 9)], [RUN, 0, 0, 0, 0, 0.1, 0.2])),
         "7 values, expected 9"),
        ("no layout, long", lambda: pub("observation", _raw([], [RUN, 0, 0, 0, 0, 1, 2, 3, 4, 5])),
         "values, expected 9", False),  # the same kind as the one before: counted, not logged
        ("another topic's layout", lambda: pub("observation", _raw([(P.TD_ERROR, 9)], [0] * 9)),
         "does not match this topic"),
        ("two-dimensional", lambda: pub("observation", _raw([(obs4, 2), ("x", 4)], [0] * 9)),
         "does not match this topic", False),
        ("bad flag", lambda: pub("observation", _raw([(obs4, 9)], [RUN, 0, 0, 0.5, 0, 0, 0, 0, 0])),
         "'terminated' must be 0 or 1"),
        ("negative step", lambda: pub("observation", obs_msg((0, -1), [0, 0, 0, 0])),
         "are not integers in [0, 1000000000)"),
        ("huge episode", lambda: pub("observation", obs_msg((2**63, 0), [0, 0, 0, 0])),
         "are not integers in [0, 1000000000)", False),
        ("undecodable bytes", lambda: pub_raw("observation", b"\x00\x01\x00\x00\xff\xff"),
         "undecodable message"),
        ("no run id", lambda: pub("observation", _raw([(obs4, 9)], [0.5, 0, 0, 0, 0, 0, 0, 0, 0])),
         "run id 0.5 is not an integer"),
    ]
    for what, send, fragment, *new_kind in cases:
        check_case(ros, node, watch, send, "rejected", fragment, _layers(node),
                   new_kind=bool(new_kind[0]) if new_kind else True)
        assert not spikes, what

    # the node is alive and learns from the next good observation
    pub("observation", obs_msg((0, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: spikes, what="a spike for a good observation")
    assert spikes[0][:2] == [0, 0] and node.counters.steps == 1


@pytest.mark.parametrize("timing", MODES)
def test_clustering_refuses_bad_td_errors(ros, timing):
    node, peer, watch = _clustering_peer(ros, timing)
    peer.pub("observation", obs_msg((0, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: peer.got["spikes"], what="spike")
    state = _layers(node)
    for send, fragment, new_kind in [
        (lambda: peer.pub("td_error", F(P.TD_ERROR, [0, 0, math.nan])), "NaN or infinity", True),
        (lambda: peer.pub("td_error", F(P.TD_ERROR, [0, 0, math.inf])), "NaN or infinity", False),
        (lambda: peer.pub("td_error", _raw([(P.TD_ERROR, 4)], [RUN, 0, 0])), "3 values, expected 4",
         True),
        (lambda: peer.pub("td_error", F(P.TD_ERROR, [0, 5, 0.5])), "which was not clustered", True),
    ]:
        check_case(ros, node, watch, send, "rejected", fragment, state, new_kind=new_kind)
    # the real TD error of (0, 0) is still applied, and the loop goes on
    peer.pub("td_error", F(P.TD_ERROR, [0, 0, 2.0]))
    ros.wait(lambda: node.last_td == (0, 0), what="the good TD error")
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(peer.got["spikes"]) == 2, what="the next spike")
    assert node.counters.rejected == 12


def test_far_out_of_range_observation_is_clipped_by_default(ros):
    node, peer, watch = _clustering_peer(ros, "lock_step")
    n = watch.count("range widths outside")
    peer.pub("observation", obs_msg((0, 0), [1e6, 0.0, 0.0, 0.0]))  # 2.4 + 4.8 * 1.0 < 1e6
    ros.wait(lambda: peer.got["spikes"], what="the spike of the clipped observation")
    assert node.counters.extra["out_of_range"] == 1 and node.counters.rejected == 0
    peer.pub("observation", obs_msg((0, 0), [1e6, 0.0, 0.0, 0.0]))  # re-sent after a timeout
    ros.wait(lambda: node.counters.duplicate == 1, what="the re-sent copy")
    assert node.counters.extra["out_of_range"] == 1  # counted once per step, not per copy
    ros.wait(lambda: any("far out of range clipped" in line for line in watch.all), what="log line")
    line = next(line for line in watch.all if "far out of range clipped" in line)
    assert "x[0] = 1e+06" in line and watch.count("range widths outside") == n  # INFO, not WARN
    # clipped: the winner moved towards x = obs_high, as for an observation at the bound
    w = node.stage.layers[0].w[0, 0, int(peer.got["spikes"][0][2])]
    assert 0.0 < w[0] <= 1.0


def test_far_out_of_range_observation_is_rejected_when_asked(ros):
    node, peer, watch = _clustering_peer(ros, "free_running", out_of_range="reject",
                                         out_of_range_margin=0.5)
    near = [2.4 + 0.4 * 4.8, 0.0, 0.0, 0.0]  # inside the margin: eq. 1 clips it, no complaint
    check_case(ros, node, watch, lambda: peer.pub("observation", obs_msg((0, 0), [0, 0, 0, 99.0])),
               "rejected", "out_of_range: reject", _layers(node))
    assert node.counters.extra["out_of_range"] == 3 and not peer.got["spikes"]
    peer.pub("observation", obs_msg((0, 1), near))
    ros.wait(lambda: peer.got["spikes"], what="the spike of an observation inside the margin")
    assert node.counters.extra["out_of_range"] == 3


def test_reject_needs_free_running(ros):
    with pytest.raises(ParamError, match="needs timing 'free_running'"):
        clustering(ros, out_of_range="reject")
    node = ros.add(ClusteringNode(context=ros.ctx, namespace="c2", parameter_overrides=[
        Parameter("timing", value="free_running")]))
    peer = Peer(ros, {}, {})
    r = peer.params("c2/clustering", out_of_range="drop")[0]
    assert not r.successful and "must be one of" in r.reason
    assert peer.params("c2/clustering", out_of_range="reject")[0].successful
    assert node.settings.out_of_range == "reject"  # in effect at once


# -- actor_critic: spikes and rewards ----------------------------------------------------------
def _ac_peer(ros, timing, **params):
    node, peer = actor_critic_loop(ros, timing=timing, diagnostics_period=0.05, **params)
    return node, peer, Watch(peer, "actor_critic")


def _ac_state(node):
    st = node.stage
    return lambda: [np.array(getattr(st, k), copy=True) for k in vars(st)
                    if isinstance(getattr(st, k), np.ndarray)]


@pytest.mark.parametrize("timing", MODES)
def test_actor_critic_refuses_bad_spikes_and_rewards(ros, timing):
    node, peer, watch = _ac_peer(ros, timing)
    state = _ac_state(node)
    assert len(state()) >= 3  # values, preferences, traces...
    pub = peer.pub
    for send, fragment, *new_kind in [
        (lambda: pub("reward", reward_msg((0, 0), math.nan, False, False)),
         "NaN or infinity"),
        (lambda: pub("reward", reward_msg((0, 0), -math.inf, False, False)),
         "NaN or infinity", False),  # throttled per topic and kind of problem
        (lambda: pub("reward", _raw([(P.REWARD, 6)], [RUN, 0, 0, 1.0])), "4 values, expected 6"),
        (lambda: pub("spikes", I(P.SPIKES, [0, 0, 10])), "neuron 10 outside the hidden layer of 10"),
        (lambda: pub("spikes", I(P.SPIKES, [0, 0, -2])), "neuron -2 outside", False),
        (lambda: pub("spikes", ints(layout(P.SPIKES, 3), [RUN, 0, 0])), "3 values, expected 4"),
        (lambda: pub("spikes", ints(layout(P.ACTION.format(1), 4), [RUN, 0, 0, 1])),
         "does not match this topic"),
    ]:
        check_case(ros, node, watch, send, "rejected", fragment, state, new_kind=not new_kind or new_kind[0])
    assert not peer.got["action"] and not peer.got["td_error"]
    pub("reward", reward_msg((0, 0), 0.0, False, False))
    pub("spikes", I(P.SPIKES, [0, 0, 3]))
    ros.wait(lambda: peer.got["action"], what="the action of a good step")
    assert node.counters.steps == 1


@pytest.mark.parametrize("timing", MODES)
def test_a_step_beyond_reward_limit_or_refused_upstream_is_answered_and_not_learned(ros, timing):
    """A reward beyond ``reward_limit`` (as it is when the step is taken) or a SKIP spike (the
    observation was refused upstream): the step is answered with the last action and a TD error
    of 0, so the loop goes on, and nothing is learned (counted ``skipped``; one line)."""
    node, peer, watch = _ac_peer(ros, timing)
    state = _ac_state(node)
    pub = peer.pub
    pub("reward", reward_msg((0, 0), 0.0))
    pub("spikes", I(P.SPIKES, [0, 0, 3]))
    ros.wait(lambda: len(peer.got["action"]) == 1, what="the first action")
    first = peer.got["action"][0][2:]
    before = state()
    for t, reward, spike, why in [(1, 1e12, 4, "beyond reward_limit 1e+06"),
                                  (2, 1.0, P.SKIP, "clustering refused its observation")]:
        pub("reward", reward_msg((0, t), reward))
        pub("spikes", I(P.SPIKES, [0, t, spike]))
        ros.wait(lambda t=t: len(peer.got["action"]) == t + 1, what=f"the answer of skipped step {t}")
        assert peer.got["action"][-1] == [0, t, *first] and peer.got["td_error"][-1] == [0, t, 0.0]
        ros.wait(lambda why=why: watch.count(why), what=f"the line {why!r}")
    assert node.counters.extra["skipped"] == 2 and node.counters.rejected == 1
    for a, b in zip(before, state(), strict=True):
        if a.dtype != object and a.size < 10**6:
            assert np.array_equal(a, b) or a.shape == (), "learned from a skipped step"
    # the limit is read when the step is taken: raised live, the same reward is learned from
    assert peer.params("actor_critic", reward_limit=1e13)[0].successful
    pub("reward", reward_msg((0, 3), 1e12))
    pub("spikes", I(P.SPIKES, [0, 3, 4]))
    ros.wait(lambda: len(peer.got["action"]) == 4, what="a learned step")
    assert node.counters.extra["skipped"] == 2 and peer.got["td_error"][-1][2] != 0.0


# -- env_bridge: actions --------------------------------------------------------------------------
def _bridge(ros, timing, **params):
    over = {"env_id": "CartPole-v1", "seed": 0, "timing": timing, "diagnostics_period": 0.05,
            "action_timeout": 0.3, "run_id": RUN, **params}
    node = ros.add(EnvBridge(context=ros.ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in over.items()]))
    node._warn_clock = lambda: 0.0  # one line per kind of problem, however slow the machine
    peer = Peer(ros, {"action": Int64MultiArray, "clustering_info": String,
                      "actor_critic_info": String},
                {"observation": Float64MultiArray, "reward": Float64MultiArray})
    watch = Watch(peer, "env_bridge")
    ros.wait(lambda: node.instance, what="the bridge to know its own instance")
    # the learners of this run are ready, and follow this bridge
    peer.pub("clustering_info", stage_info(bridge=node.instance))
    peer.pub("actor_critic_info", stage_info(bridge=node.instance))
    peer.ready("observation", "reward")
    ros.wait(lambda: peer.got["observation"], what="the first observation")
    return node, peer, watch


def act(key, a, run=RUN):
    return ints(layout(P.ACTION.format(1), 4), [run, key[0], key[1], a])


def test_bridge_refuses_bad_actions_and_resends_after_a_timeout(ros):
    node, peer, watch = _bridge(ros, "lock_step")
    obs = peer.got["observation"]
    env_state = lambda: [np.array(node.env.unwrapped.state, copy=True)]  # noqa: E731
    for send, name, fragment, *new_kind in [
        (lambda: peer.pub("action", act((0, 0), 2)), "rejected", "action 2 of group 0 outside [0, 1]"),
        (lambda: peer.pub("action", act((0, 0), -1)), "rejected", "action -1 of group 0", False),
        (lambda: peer.pub("action", ints(layout(P.ACTION.format(2), 5), [RUN, 0, 0, 1, 1])),
         "rejected", "does not match this topic"),
        (lambda: peer.pub("action", act((0, 7), 1)), "rejected", "action for step (0, 7) while"),
    ]:
        check_case(ros, node, watch, send, name, fragment, env_state,
                   new_kind=not new_kind or new_kind[0])
    assert node.step_t == 0
    # no action at all: after action_timeout the observation goes out again, with a warning
    n = len(obs)
    ros.wait(lambda: node.counters.resent >= 2 and len(obs) >= n + 2, what="re-sent observations")
    assert all(o[:2] == [0, 0] for o in obs) and watch.count("no action for step (0, 0) within 0.3 s")
    assert watch.count("no action for step") == 1  # throttled
    ros.wait(lambda: watch.status == (b"\x01", "waiting for the action of step (0, 0)"),
             what="WARN status on /diagnostics while waiting")
    # the real action then steps the env; a duplicate of it is counted and ignored
    peer.pub("action", act((0, 0), 1))
    ros.wait(lambda: node.step_t == 1, what="the env step")
    s1 = env_state()
    peer.pub("action", act((0, 0), 1))
    ros.wait(lambda: node.counters.duplicate >= 1, what="duplicate")
    assert node.step_t == 1 and np.array_equal(s1[0], env_state()[0])


def test_free_running_bridge_counts_late_and_stale_actions(ros):
    node, peer, _ = _bridge(ros, "free_running", rate_hz=50.0)
    ros.wait(lambda: node.counters.late >= 3, what="steps without an action (late)")
    key = (node.episode, node.step_t)
    peer.pub("action", act(key, 1))
    ros.wait(lambda: node.latest_action is not None, what="the action")
    peer.pub("action", act((key[0], max(key[1] - 1, 0)), 0))  # older than the one taken
    peer.pub("action", act(key, 0))  # the same step again
    ros.wait(lambda: node.counters.stale >= 2, what="stale actions")
    assert node.latest_action == (key, [1])


# -- parameters -------------------------------------------------------------------------------
def test_unknown_override_is_refused_before_the_node_starts(ros):
    with pytest.raises(ParamError, match=r"unknown parameter\(s\) \['etaa'\] for node clustering"):
        ClusteringNode(context=ros.ctx, parameter_overrides=[
            Parameter("etaa", value=1.0), Parameter("obs_low", value=CP_LOW),
            Parameter("obs_high", value=CP_HIGH)])
    # a key of another pipeline node (a '/**' section of a preset) is fine
    ros.add(ActorCriticNode(context=ros.ctx, parameter_overrides=[Parameter("eta", value=0.1)]))


def test_warnings_are_throttled_per_kind_and_count_the_quiet_ones(ros):
    node = clustering(ros)
    peer = Peer(ros, {}, {})
    watch = Watch(peer, "clustering")
    now = [1000.0]
    node._warn_clock = lambda: now[0]  # the throttle's clock only: the test's waits keep real time
    def length(n):
        return P.ProtocolError(f"observation: {n} values, expected 8", "length")

    for n in (6, 9, 6):
        node.reject(length(n), "observation")
    node.reject(P.ProtocolError("observation: contains NaN or infinity (value 4 is nan)", "nan"),
                "observation")  # another kind
    node.reject(length(5), "td_error")  # the same kind on another topic
    now[0] += 2.5
    node.reject(length(7), "observation")
    ros.wait(lambda: len(watch.lines) == 4, what="four lines")
    assert watch.lines == ["rejected: observation: 6 values, expected 8",
                           "rejected: observation: contains NaN or infinity (value 4 is nan)",
                           "rejected: observation: 5 values, expected 8",
                           "rejected: observation: 7 values, expected 8 (and 2 more like it since"
                           " the last such line)"]
    assert node.counters.rejected == 6


def test_attacker_text_is_inert_and_cannot_multiply_the_warnings(ros):
    """Layout labels are the sender's text: 2,000 distinct ones are one warning kind (one line),
    and a label holding a newline or ANSI codes is logged escaped, on one line."""
    node, peer, watch = _clustering_peer(ros, "lock_step")
    forged = "x\n[FATAL] [clustering]: forged\x1b[31m"
    for i in range(2000):
        peer.pub("observation", _raw([(f"{forged} {i}", 9)], [0] * 9))
        if i % 20 == 19:  # in batches the loop QoS's queue holds
            ros.wait(lambda i=i: node.counters.rejected == i + 1, what=f"{i + 1} refusals")
    for _ in range(20):
        ros.spin()
    hits = [line for line in watch.lines if "does not match this topic" in line]
    assert len(hits) == 1, hits[:3]
    assert "\n" not in hits[0] and "\x1b" not in hits[0] and "\\n[FATAL]" in hits[0]


# -- messages for the wrong step -----------------------------------------------------------------
@pytest.mark.parametrize("timing", MODES)
def test_clustering_wrong_step_observations_and_td_errors(ros, timing):
    """Duplicated, stale, reordered and missing steps (lock-step holds a step until its turn;
    free-running takes the newest and counts what it skipped)."""
    node, peer, _ = _clustering_peer(ros, timing)
    spikes = peer.got["spikes"]
    lock = timing == "lock_step"

    def obs(t, x=0.0):
        peer.pub("observation", obs_msg((0, t), [x, 0.0, 0.0, 0.0]))

    def td(t, d=0.1):
        peer.pub("td_error", F(P.TD_ERROR, [0, t, d]))

    def keys():
        return [tuple(s[:2]) for s in spikes]

    for t in range(3):
        obs(t, 0.1 * (t + 1))
        ros.wait(lambda t=t: len(spikes) == t + 1, what=f"spike (0, {t})")
        if t < 2:
            td(t)
            ros.wait(lambda t=t: node.last_td == (0, t), what=f"TD (0, {t})")
    state = _layers(node)
    snap = state()
    # duplicate: the same spike again, nothing learned
    obs(2, 0.3)
    ros.wait(lambda: len(spikes) == 4, what="the repeated spike")
    assert spikes[3] == spikes[2] and node.counters.duplicate == 1
    # stale: an older step is dropped (an older step 0 would mean a restarted env_bridge)
    obs(1, 0.9)
    ros.wait(lambda: node.counters.stale == 1, what="stale observation")
    td(1)  # the TD error of a step already modulated: a duplicate
    ros.wait(lambda: node.counters.duplicate == 2, what="duplicate TD error")
    assert all(np.array_equal(a, b) for a, b in zip(snap, state(), strict=True))
    td(2)
    ros.wait(lambda: node.last_td == (0, 2), what="TD (0, 2)")
    # reordered: (0, 4) before (0, 3)
    obs(4, 0.5)
    if lock:
        ros.wait(lambda: (0, 4) in node.buffer, what="(0, 4) arrived")
        assert keys()[-1] == (0, 2)  # held until (0, 3) is done
        obs(3, 0.4)
        ros.wait(lambda: keys()[-1] == (0, 3), what="spike (0, 3)")
        td(3)
        ros.wait(lambda: keys()[-1] == (0, 4), what="spike (0, 4) after the TD error of (0, 3)")
    else:
        ros.wait(lambda: keys()[-1] == (0, 4), what="spike (0, 4)")
        assert node.counters.dropped == 1  # (0, 3) skipped
        obs(3, 0.4)
        ros.wait(lambda: node.counters.stale == 2, what="(0, 3) after (0, 4): stale")
    td(4)
    ros.wait(lambda: node.last_td == (0, 4), what="TD (0, 4)")
    # missing: (0, 5) never comes
    obs(6, 0.6)
    if lock:
        ros.wait(lambda: (0, 6) in node.buffer, what="(0, 6) arrived")
        assert keys()[-1] == (0, 4)  # waits for (0, 5) (the bridge re-sends it)
    else:
        ros.wait(lambda: keys()[-1] == (0, 6), what="spike (0, 6)")
        assert node.counters.dropped == 2
    assert node.counters.rejected == 0


@pytest.mark.parametrize("timing", MODES)
def test_actor_critic_wrong_step_spikes_and_rewards(ros, timing):
    node, peer, _ = _ac_peer(ros, timing)
    actions = peer.got["action"]
    lock = timing == "lock_step"

    def step(t, spike=True, reward=True, w=1):
        if reward:
            peer.pub("reward", reward_msg((0, t), 0.5, False, False))
        if spike:
            peer.pub("spikes", I(P.SPIKES, [0, t, w]))

    def keys():
        return [tuple(a[:2]) for a in actions]

    step(0)
    ros.wait(lambda: len(actions) == 1, what="action (0, 0)")
    state = _ac_state(node)
    snap = state()
    step(0, reward=False)  # duplicate spike: the step's answer again, nothing learned
    ros.wait(lambda: len(actions) == 2, what="the repeated action")
    assert actions[1] == actions[0] and node.counters.duplicate == 1 and node.counters.resent == 1
    step(0, spike=False)  # duplicate reward
    ros.wait(lambda: node.counters.duplicate == 2, what="duplicate reward")
    assert all(np.array_equal(a, b) for a, b in zip(snap, state(), strict=True))
    # reordered: (0, 2) before (0, 1)
    step(2, w=3)
    if lock:
        ros.wait(lambda: (0, 2) in node.spikes and (0, 2) in node.rewards, what="(0, 2) arrived")
        assert keys() == [(0, 0), (0, 0)]  # held
        step(1, w=2)
        ros.wait(lambda: keys()[-2:] == [(0, 1), (0, 2)], what="actions (0, 1), (0, 2) in order")
    else:
        ros.wait(lambda: keys()[-1] == (0, 2), what="action (0, 2)")
        assert node.counters.dropped == 1
        step(1, w=2)
        ros.wait(lambda: node.counters.stale == 2, what="(0, 1) after (0, 2): stale")
    # missing: (0, 3) never comes
    step(4, w=4)
    if lock:
        ros.wait(lambda: (0, 4) in node.spikes and (0, 4) in node.rewards, what="(0, 4) arrived")
        assert keys()[-1] == (0, 2)  # waits for (0, 3)
    else:
        ros.wait(lambda: keys()[-1] == (0, 4), what="action (0, 4)")
        assert node.counters.dropped == 2
    assert node.counters.rejected == 0


# -- parameter files and checkpoints --------------------------------------------------------------
@pytest.mark.parametrize("node_name, body, fragment", [
    ("clustering", "clustering:\n  ros__parameters:\n    etaa: 0.1\n",
     "unknown parameter(s) ['etaa'] for node clustering (from {f}, section 'clustering')"),
    # an old name is refused with its new one (the static-clusters switch beside 'learning')
    ("clustering", "/**/clustering:\n  ros__parameters:\n    learn: false\n",
     "unknown parameter(s) ['learn'] ('learn' is now 'plasticity') for node clustering"),
    ("actor_critic", "/**:\n  ros__parameters:\n    gamma: fast\n",
     "{f}, section '/**': 'gamma' must be a number, got 'fast'"),
    ("env_bridge", "/**/env_bridge:\n  ros__parameters:\n    action_timeout: -1.0\n",
     "{f}, section '/**/env_bridge': 'action_timeout' must be >= 0.01, got -1.0"),
    # a setting that would do nothing is refused, not ignored
    ("env_bridge", "/**/env_bridge:\n  ros__parameters:\n    source: topics\n    timing: free_running\n"
     "    checkpoint_path: /tmp/bridge.npz\n", "'checkpoint_path' with source 'topics'"),
    # the checks see every file and -p together (a file's setting may need another's)
    ("clustering", "clustering:\n  ros__parameters:\n    out_of_range: reject\n",
     "'out_of_range: reject' needs timing 'free_running'"),
    # a file that is for other nodes (or another namespace) says so
    ("clustering", "/agent7/clustering:\n  ros__parameters:\n    eta: 0.1\n",
     "no section of {f} applies to /clustering"),
    # what rcl refuses (or would expand for minutes) is refused first, clearly
    ("clustering", "/**:\n  ros__parameters:\n    obs_low: [-2.4, -1, 0.0]\n",
     "'/**.ros__parameters.obs_low' mixes integers and decimals"),
    ("clustering", "a: &a [1, 1]\nb: &b [*a, *a]\n", "YAML aliases (*a) are not accepted"),
])
def test_bad_parameter_file_stops_the_node_before_it_starts(tmp_path, node_name, body, fragment):
    import subprocess
    import sys

    from test.rosutil import domain_id, ros_env

    f = tmp_path / "bad.yaml"
    f.write_text(body)
    p = subprocess.run([sys.executable, "-m", f"feast_rl_ros.nodes.{node_name}", "--ros-args",
                        "--params-file", str(f)], env=ros_env(tmp_path, domain_id()),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "[FATAL]" in p.stderr and fragment.format(f=f) in p.stderr, p.stderr
    assert p.stderr.count("\n") <= 2, p.stderr  # one clear line, no traceback


def test_settings_from_several_parameter_files_and_overrides_are_checked_together(tmp_path):
    """out_of_range: reject is valid with timing free_running set in another file or by -p."""
    import subprocess
    import sys

    from test.rosutil import domain_id, ros_env

    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("clustering:\n  ros__parameters:\n    out_of_range: reject\n")
    b.write_text("/**:\n  ros__parameters:\n    timing: free_running\n    etaa: 1.0\n")
    for extra in (["--params-file", str(b)], ["-p", "timing:=free_running", "-p", "etaa:=1.0"]):
        p = subprocess.run([sys.executable, "-m", "feast_rl_ros.nodes.clustering", "--ros-args",
                            "--params-file", str(a), *extra], env=ros_env(tmp_path, domain_id()),
                           capture_output=True, text=True, timeout=60)
        # the combination is accepted; the typo 'etaa' (in either place) is what stops the node
        assert p.returncode == 2 and "unknown parameter(s) ['etaa']" in p.stderr, p.stderr
        assert "needs timing" not in p.stderr, p.stderr


def test_damaged_checkpoint_falls_back_to_the_previous_good_one(ros, tmp_path):
    from feast_rl_ros.core.checkpoint import load_arrays, previous

    path = tmp_path / "c.npz"
    node, peer = clustering_loop(ros, checkpoint_path=str(path))
    node.stage.layers[0].w[0, 0, 0, 0] = 0.25
    node.save_checkpoint()
    node.stage.layers[0].w[0, 0, 0, 0] = 0.75
    node.save_checkpoint()
    path.write_bytes(path.read_bytes()[:200])  # truncated (a disk fault)
    ros.remove(node)

    n2 = clustering(ros, checkpoint_path=str(path))
    watch = Watch(peer, "clustering")  # /rosout keeps the lines logged before it matched
    peer.pub("env_info", env_info())
    ros.wait(lambda: n2.stage is not None, what="the restored stage")
    assert n2.stage.layers[0].w[0, 0, 0, 0] == 0.25  # the previous good file
    ros.wait(lambda: any("c.prev.npz" in line for line in watch.all), what="log of the fallback")
    # the next save replaces the damaged file and keeps the good previous one
    n2.save_checkpoint()
    assert load_arrays(previous(path))[0]["layer0.w"][0, 0, 0, 0] == 0.25
    assert load_arrays(path)[0]["layer0.w"][0, 0, 0, 0] == 0.25

    # both damaged: a clear refusal, nothing overwritten
    path.write_bytes(b"junk")
    previous(path).write_bytes(b"junk")
    ros.remove(n2)
    n3 = clustering(ros, checkpoint_path=str(path))
    peer.pub("env_info", env_info())
    ros.wait(lambda: n3.finished, what="refusal")
    assert n3.exit_code == 2 and n3.stage is None and path.read_bytes() == b"junk"


def test_free_running_actor_critic_learns_an_episode_end_whose_spike_was_dropped(ros):
    """Under load the spike of an episode's last step can be dropped: its reward is kept, learned
    (on the newest spike before it) before the next episode's first step, so no TD error crosses
    the episode boundary; an episode not seen at all is closed without learning."""
    node, peer, _ = _ac_peer(ros, "free_running")
    td = peer.got["td_error"]

    def step(e, t, spike=True, ended=False, w=1):
        peer.pub("reward", reward_msg((e, t), 1.0, ended, False))
        if spike:
            peer.pub("spikes", I(P.SPIKES, [e, t, w]))

    step(0, 0)
    step(0, 1)
    ros.wait(lambda: len(td) == 2, what="two steps")
    step(0, 2, spike=False, ended=True)  # the final step's spike is lost
    step(1, 0, w=5)
    ros.wait(lambda: len(td) == 4, what="the end of episode 0, then (1, 0)")
    assert [t[:2] for t in td[-2:]] == [[0.0, 2.0], [1.0, 0.0]]
    assert td[-1][2] == 0.0  # the first step of an episode has no TD error
    assert node.counters.episodes == 1 and int(node.stage.episode[0]) == 1
    # episodes 1 (its end) and 2 entirely unseen: both closed, the schedule follows
    step(3, 0, w=6)
    ros.wait(lambda: len(td) == 5, what="(3, 0)")
    assert td[-1][:3] == [3.0, 0.0, 0.0]
    assert node.counters.extra["ends_not_learned"] == 2 and int(node.stage.episode[0]) == 3


def test_lock_step_clustering_goes_on_when_a_td_error_cannot_come(ros):
    """A restarted actor_critic may hold no reward for the step whose TD error clustering waits
    for: after asking once (its spike re-sent for the first re-sent copy of the held step), the
    second copy makes clustering go on without it (td_missed), as the bridge keeps re-sending."""
    node, peer, watch = _clustering_peer(ros, "lock_step")
    spikes = peer.got["spikes"]
    peer.pub("observation", obs_msg((0, 0), [0.1, 0.0, 0.0, 0.0]))
    ros.wait(lambda: len(spikes) == 1, what="spike (0, 0)")
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0]))
    ros.wait(lambda: (0, 1) in node.buffer, what="(0, 1) held")
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0]))  # the bridge's first re-send
    ros.wait(lambda: len(spikes) == 2, what="spike (0, 0) sent again")
    assert spikes[1] == spikes[0]
    assert node.counters.extra["td_missed"] == 0  # declared from the start, shown as 0
    peer.pub("observation", obs_msg((0, 1), [0.2, 0.0, 0.0, 0.0]))  # and its second
    ros.wait(lambda: len(spikes) == 3, what="spike (0, 1) without the TD error of (0, 0)")
    assert spikes[2][:2] == [0, 1] and node.counters.extra["td_missed"] == 1
    ros.wait(lambda: watch.count("no TD error for step (0, 0) after asking again"), what="log")
    assert node.last_td is None  # no TD error was applied: nothing learned from the missing one
