"""The reset side of a robot (``nodes/robot_reset.py``) without a ROS graph: a fake client whose
answer the test gives, and the rule that a state the robot sent before the reset was done never
opens the next episode, whatever the order the bridge handles them in and whatever the robot's
clock says."""

from __future__ import annotations

import time

import pytest

from feast_rl_ros.nodes.robot_reset import Resets
from feast_rl_ros.settings.nodes import BridgeSettings

S = 10**9


class Future:
    def __init__(self) -> None:
        self.callbacks: list = []

    def add_done_callback(self, cb) -> None:
        self.callbacks.append(cb)

    def result(self) -> object:
        return object()  # std_srvs/Empty: no success field

    def answer(self) -> None:
        for cb in self.callbacks:
            cb(self)


class Client:
    srv_type = type("Srv", (), {"Request": object})

    def __init__(self) -> None:
        self.calls: list[Future] = []
        self.given_up: list[Future] = []

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, request: object) -> Future:
        self.calls.append(Future())
        return self.calls[-1]

    def remove_pending_request(self, future: Future) -> None:
        self.given_up.append(future)


class Graph:
    def __init__(self) -> None:
        self.reports: list[str] = []

    def report(self, key: str, text: str) -> None:
        self.reports.append(text)

    def clear(self, key: str) -> None:
        pass


class Counters:
    def __init__(self) -> None:
        self.n: dict[str, int] = {}

    def add(self, key: str, k: int = 1) -> None:
        self.n[key] = self.n.get(key, 0) + k


class Node:
    def __init__(self, settings: BridgeSettings) -> None:
        self.counters = Counters()
        self.settings = settings

    def get_parameter(self, name: str) -> object:
        assert name == "use_sim_time"
        return type("Parameter", (), {"value": False})()


@pytest.fixture
def clock():
    return {"t": 100.0}


def resets(clock, timeout: float = 1.0, settle: float = 0.0) -> Resets:
    s = BridgeSettings(source="topics", reset_service="/reset_robot", reset_timeout=timeout,
                       reset_settle=settle)
    r = Resets(Node(s), s, Graph(), lambda: clock["t"])
    r.client, r._request = Client(), object
    return r


def info(sent_ns: int, received_ns: int) -> dict:
    return {"source_timestamp": sent_ns, "received_timestamp": received_ns}


@pytest.mark.parametrize("skew_s", [0.0, -10.0, 3.5])  # the robot's clock: ours, behind, ahead
def test_a_state_sent_before_the_answer_is_not_a_start_even_when_handled_after_it(clock, skew_s):
    r = resets(clock)
    here = time.time_ns()
    robot = here + int(skew_s * S)  # the same instant on the robot's clock
    for k in range(5):  # the robot's stream while it waits: delivered in 0.3 ms
        r.heard("/joint_states", info(robot - (10 - k) * S // 20, here - (10 - k) * S // 20 + 300_000))
    r.reset()
    assert r.pending and r.blocking(clock["t"], here)
    r.client.calls[-1].answer()
    assert not r.pending and r.done_ns >= here
    # sent while it waited, 50 ms before the answer, and handled after it (a busy bridge)
    stale = r.heard("/joint_states", info(robot - S // 20, r.done_ns + S // 100))
    assert r.blocking(clock["t"], stale)
    fresh = robot + (r.done_ns - here) + S // 20  # sent 50 ms after the answer
    assert not r.blocking(clock["t"], r.heard("/joint_states", info(fresh, fresh - robot + here
                                                                    + 300_000)))


def test_a_state_sent_within_reset_settle_is_not_a_start_even_when_handled_after_it(clock):
    """reset_settle 0.15 s: a state the robot sent 0.1 s after the reset was done, still in the
    queue of a busy bridge when the settling time is over, is not the next episode's first (a
    robot still acting on its reset may have sent it); one sent 0.2 s after it is."""
    r = resets(clock, settle=0.15)
    here = time.time_ns()
    for k in range(5):
        r.heard("/joint_states", info(here - k * S // 20, here - k * S // 20 + 300_000))
    r.reset()
    r.client.calls[-1].answer()
    clock["t"] += 0.3  # the node's clock: settled
    early = r.done_ns + S // 10
    assert r.blocking(clock["t"], r.heard("/joint_states", info(early, early + 2 * S // 10)))
    late = r.done_ns + 2 * S // 10
    assert not r.blocking(clock["t"], r.heard("/joint_states", info(late, late + 300_000)))


def test_each_topic_has_its_own_clock(clock):
    """Two sensors, one on this machine's clock and one 10 s behind: a fresh message of either
    opens the episode (one offset for both would hold the slow one back for good)."""
    r = resets(clock)
    here = time.time_ns()
    for k in range(5):
        r.heard("/imu", info(here - k * S // 20, here - k * S // 20 + 200_000))
        r.heard("/joint_states", info(here - 10 * S - k * S // 20, here - k * S // 20 + 200_000))
    r.reset()
    r.client.calls[-1].answer()
    later = r.done_ns + S // 20
    assert not r.blocking(clock["t"], r.heard("/joint_states", info(later - 10 * S, later + 200_000)))
    assert not r.blocking(clock["t"], r.heard("/imu", info(later, later + 200_000)))


def test_without_received_timestamps_arrival_alone_decides(clock):
    r = resets(clock)
    sent = r.heard("/joint_states", {"source_timestamp": 5})  # no received time given
    assert sent is None
    r.reset()
    r.client.calls[-1].answer()
    assert not r.blocking(clock["t"], sent)  # a robot clock far behind: never a stall


def test_a_call_given_up_answers_late_and_the_newest_call_decides(clock):
    r = resets(clock, timeout=1.0)
    r.reset()
    first = r.client.calls[-1]
    clock["t"] += 1.5
    r.retry()
    assert len(r.client.calls) == 2 and r.client.given_up == [first]
    assert r.node.counters.n["reset_retries"] == 1 and "did not answer within 1 s" in r.graph.reports[-1]
    first.answer()  # given up on: ignored
    assert r.pending and r.blocking(clock["t"], time.time_ns())
    r.client.calls[-1].answer()
    assert not r.pending and not r.blocking(clock["t"], time.time_ns() + S)


def test_a_robot_that_resets_itself_keeps_no_offsets_and_is_never_blocked(clock):
    """No reset topic or service: the robot resets itself, so a state is never judged by when
    it was sent (nothing is kept per observation) and no episode waits."""
    s = BridgeSettings(source="topics")
    r = Resets(Node(s), s, Graph(), lambda: clock["t"])
    now = time.time_ns()
    assert r.heard("/joint_states", info(now - S, now)) is None
    assert r.offsets == {}
    r.reset()
    assert not r.pending and not r.blocking(clock["t"], None)
