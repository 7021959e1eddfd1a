"""A robot's topics on the ROS graph: their types and QoS, and what is wrong with the wiring.

Every topic ``env_bridge`` reads from a robot is subscribed only once a publisher of it is on
the graph, with the type the publisher gives (reward, end topic) or the adapter needs
(observations, the terminal Bool), and with the **publisher's own QoS**: reliable where every
publisher is reliable (so rewards and ends on reliable topics are never lost), best-effort
otherwise; transient-local where every publisher is.  A topic of another type than its adapter
reads, a topic nobody publishes after ``topic_timeout``, a command topic nobody subscribes to,
or a reset service of the wrong type is one WARN line and a status on ``/diagnostics`` (an
ERROR when it stops the steps: an input that cannot arrive).
"""

from __future__ import annotations

import time
from typing import Any

SIGNAL_DEPTH = 100
"""Queue of a reward or end subscription: a busy executor must not lose one."""
SENSOR_DEPTH = 5
"""Queue of an observation subscription: only the newest state matters."""


def publisher_qos(infos: list[Any], depth: int) -> Any:
    """The QoS a subscription takes from its publishers (``TopicEndpointInfo``): reliable if
    every one is, transient-local if every one is, keep-last ``depth``."""
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    reliable = bool(infos) and all(
        i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else
                      ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else
                      DurabilityPolicy.VOLATILE)


def qos_text(qos: Any) -> str:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    rel = "reliable" if qos.reliability == ReliabilityPolicy.RELIABLE else "best-effort"
    dur = ", transient-local" if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else ""
    return rel + dur


class Wiring:
    """The graph side of a robot source: topic types and QoS, subscriptions, problems."""

    def __init__(self, node: Any, topic_timeout: float) -> None:
        self.node = node
        self.topic_timeout = topic_timeout
        self.problems: dict[str, tuple[str, bool]] = {}  # key -> (text, stops the steps)
        self.subscribed: dict[str, Any] = {}            # topic -> its subscription
        self.qos: dict[str, Any] = {}                   # topic -> the QoS it was subscribed with
        self._t0 = time.monotonic()

    def publishers(self, topic: str) -> list[Any]:
        """The publishers of ``topic`` other than this node."""
        n = self.node
        return [i for i in n.get_publishers_info_by_topic(n.resolve_topic_name(topic))
                if i.node_name != n.get_name() or i.node_namespace != n.get_namespace()]

    def subscribers(self, topic: str) -> list[Any]:
        n = self.node
        return [i for i in n.get_subscriptions_info_by_topic(n.resolve_topic_name(topic))
                if i.node_name != n.get_name() or i.node_namespace != n.get_namespace()]

    def report(self, key: str, text: str, stops: bool = False) -> None:
        """One WARN line per problem (``key``: what is wrong where), kept for /diagnostics."""
        if self.problems.get(key, ("",))[0] != text:
            self.problems[key] = (text, stops)
            self.node.get_logger().warning(text)

    def clear(self, key: str) -> None:
        self.problems.pop(key, None)

    @property
    def late(self) -> bool:
        return time.monotonic() - self._t0 > self.topic_timeout

    def check(self, topic: str, expected: str | None, role: str, subscribers: bool = False
              ) -> str | None:
        """The graph's type of ``topic`` (None while nobody is there, or while it is not the
        ``expected`` one: a mismatch stops the steps); reported once each."""
        infos = self.subscribers(topic) if subscribers else self.publishers(topic)
        types = {i.topic_type for i in infos}
        key = f"{role} {topic}"
        if not types:
            if self.late:
                self.report(key, f"{role} '{topic}': no {'subscriber' if subscribers else 'publisher'}"
                                 f" after {self.topic_timeout:g} s")
            return None
        if expected is not None and expected not in types:
            self.report(key, f"{role} '{topic}' is {', '.join(sorted(types))} on the ROS graph,"
                             f" but the adapter expects {expected}: no step is taken (set the"
                             " adapter that fits the topic's type)", stops=not subscribers)
            return None
        self.clear(key)
        return expected or sorted(types)[0]

    def subscribe(self, topic: str, msg_type: Any, callback: Any, depth: int, role: str) -> Any:
        """Subscribe ``topic`` with its publishers' QoS (once); says the QoS taken."""
        if topic in self.subscribed:
            return self.subscribed[topic]
        qos = publisher_qos(self.publishers(topic), depth)
        sub = self.node.create_subscription(msg_type, topic, callback, qos)
        self.subscribed[topic], self.qos[topic] = sub, qos
        self.node.get_logger().info(f"{role} '{topic}': {msg_type.__module__.split('.')[0]}/"
                                    f"{msg_type.__name__}, {qos_text(qos)} (as its publisher)")
        return sub

    def check_qos(self, topic: str, role: str) -> None:
        """A publisher that appeared later with a QoS this subscription cannot match (a
        best-effort one for a reliable subscription): its messages never arrive; said once."""
        from rclpy.qos import ReliabilityPolicy

        qos = self.qos.get(topic)
        if qos is None or qos.reliability != ReliabilityPolicy.RELIABLE:
            return
        lax = [i for i in self.publishers(topic)
               if i.qos_profile.reliability != ReliabilityPolicy.RELIABLE]
        key = f"{role} qos {topic}"
        if lax:
            self.report(key, f"{role} '{topic}': a best-effort publisher ({lax[0].node_name})"
                             " appeared after the subscription was made reliable: its messages"
                             " do not arrive (restart env_bridge to take the new QoS)")
        else:
            self.clear(key)

    def stopping(self) -> str | None:
        """The first problem that stops the steps, if any."""
        return next((text for text, stops in self.problems.values() if stops), None)
