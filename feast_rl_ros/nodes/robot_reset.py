"""Resetting a robot after an episode (``env_bridge`` with ``source: topics``): a reset topic, a
reset service or nothing (the robot resets itself), and resets that can fail.

* ``reset_topic``: a ``std_msgs/Empty`` is published; it is delivered once the topic has a
  subscriber.  Without one it is published again every ``reset_timeout`` seconds, said in a
  WARN and on ``/diagnostics``.
* ``reset_service``: a ``std_srvs/srv/Empty`` or ``Trigger`` service (its type read from the ROS
  graph) is called; a call not answered within ``reset_timeout`` is given up (a late answer is
  ignored) and made again, said the same way.  A ``Trigger`` answering ``success: false`` is a
  WARN.
* either way, no episode starts before the reset is done and ``reset_settle`` seconds have
  passed (:meth:`Resets.blocking`), and its first state is one the robot *sent* after the reset
  was done and (on the wall clock) ``reset_settle`` later: a state it sent while it waited may
  still sit in the bridge's queue when the answer is handled or the settling time is over (a
  busy machine), and arrive after it.  A robot that takes longer than ``reset_settle`` to act
  on a reset topic sends states of before its reset that open the next episode: set
  ``reset_settle`` above its slowest reaction (a reset service's answer has no such doubt).
  "Sent" is the message's source timestamp, put on this machine's clock by the offset the
  topic's messages show (the least of received minus sent over its last 32 messages: clock
  skew plus the quickest delivery), so a robot whose clock is off by seconds is judged as well
  as one on this machine.  The robot is also
  reset once before the first episode, as an env is.

``reset_timeout`` and ``reset_settle`` are seconds of the node's clock: simulated seconds with
``use_sim_time`` (a simulator five times faster than the wall settles five times sooner).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any

from ..settings.nodes import BridgeSettings
from .qos import LOOP_QOS
from .robot_graph import Wiring


class Resets:
    """The reset side of a :class:`~feast_rl_ros.nodes.robot.RobotSource`."""

    @property
    def s(self) -> BridgeSettings:
        """The bridge's settings now (a live ``ros2 param set`` replaces ``node.settings``)."""
        return self.node.settings

    def __init__(self, node: Any, s: BridgeSettings, graph: Wiring, now: Callable[[], float]
                 ) -> None:
        self.node = node
        self.now = now  # seconds on the node's clock (simulated with use_sim_time)
        self.graph = graph
        self.resetting_until = 0.0     # node clock: no episode starts before this
        self.pending = False           # a reset is out and not done (answered or delivered)
        self.call: tuple[Any, float] | None = None  # (future, deadline) of a service call
        self.due = 0.0                 # a reset topic without subscriber: published again then
        self.done_ns = 0               # this machine's wall ns when the last reset was done
        self.sim = bool(node.get_parameter("use_sim_time").value)
        self.offsets: dict[str, deque[int]] = {}  # topic -> received - sent (ns), recent messages
        self.first = bool(s.reset_topic or s.reset_service)  # reset before the first episode
        self.pub = None
        if s.reset_topic:
            from std_msgs.msg import Empty

            self.pub = node.create_publisher(Empty, s.reset_topic, LOOP_QOS)
            self._empty = Empty
        self.client: Any = None

    @property
    def service_known(self) -> bool:
        """No reset service is configured, or its client exists (its type is known)."""
        return not self.s.reset_service or self.client is not None

    def heard(self, topic: str, info: Any) -> int | None:
        """When an observation on ``topic`` was sent, on this machine's wall clock (ns): its
        source timestamp plus the least received-minus-sent of the topic's last 32 messages
        (each topic its own: its publisher's clock may be another's).  None without both
        timestamps (a middleware that gives no received time), and without a reset to wait for
        (a robot that resets itself: nothing is judged by it, nothing is kept)."""
        if self.pub is None and not self.s.reset_service:
            return None
        sent = info.get("source_timestamp") if info else None
        received = info.get("received_timestamp") if info else None
        if not (sent and received):
            return None
        offsets = self.offsets.setdefault(topic, deque(maxlen=32))
        offsets.append(int(received) - int(sent))
        return int(sent) + min(offsets)

    def blocking(self, last_obs_time: float, sent_here: int | None) -> bool:
        """An episode may not start yet: the reset is not done, or no observation has come since
        it was (and ``reset_settle`` passed; ``last_obs_time`` on the node's clock), or the
        newest one was sent before it was done and settled (``sent_here``, from :meth:`heard`;
        None: judged by arrival alone)."""
        return self.now() < self.resetting_until or self.pending or \
            last_obs_time < self.resetting_until or \
            (bool(self.done_ns) and sent_here is not None and
             sent_here < self.done_ns + self.settle_ns)

    @property
    def settle_ns(self) -> int:
        """``reset_settle`` in wall ns (a simulated second has no fixed wall length: 0 there)."""
        return 0 if self.sim else int(self.s.reset_settle * 1e9)

    def find_service(self) -> None:
        """The reset service's type from the ROS graph (Empty or Trigger), then its client."""
        s, n = self.s, self.node
        name = n.resolve_service_name(s.reset_service)
        types = {t for svc, ts in n.get_service_names_and_types() if svc == name for t in ts}
        known = {"std_srvs/srv/Empty", "std_srvs/srv/Trigger"}
        key = f"reset service {s.reset_service}"
        if not types:
            if self.graph.late:
                self.graph.report(key, f"reset service '{s.reset_service}': nobody offers it after"
                                       f" {s.topic_timeout:g} s")
            return
        usable = sorted(types & known)
        if not usable:
            self.graph.report(key, f"reset service '{s.reset_service}' is {', '.join(sorted(types))};"
                                   " a reset service must be std_srvs/srv/Empty or Trigger")
            return
        from msg_adapters import import_message

        self.graph.clear(key)
        self.client = n.create_client(import_message(usable[0]), s.reset_service)
        self._request = self.client.srv_type.Request

    def reset(self) -> None:
        """Reset the robot (the episode ended, or the first one is about to start).  A robot
        that resets itself is not waited for: its next state may open the next episode (for one
        that does not publish its final state, the very state that follows the end signal)."""
        if self.pub is None and not self.s.reset_service:
            return
        self.resetting_until = self.now() + self.s.reset_settle
        if self.pub is not None:
            self.pending = True
            self._publish()
        elif self.client is not None or self.s.reset_service:
            self.pending = True
            self._call()

    def _publish(self) -> None:
        s = self.s
        self.pub.publish(self._empty())
        key = f"reset topic {s.reset_topic}"
        if self.pub.get_subscription_count() > 0:
            self.pending = False
            self.done_ns = time.time_ns()
            self.resetting_until = self.now() + s.reset_settle
            self.graph.clear(key)
            return
        self.due = self.now() + s.reset_timeout
        self.node.counters.add("reset_retries")
        self.graph.report(key, f"reset topic '{s.reset_topic}': nobody subscribes to it; no episode"
                               f" starts until the robot is reset (published again every"
                               f" {s.reset_timeout:g} s)")

    def _call(self) -> None:
        s = self.s
        key = f"reset call {s.reset_service}"
        if self.client is None or not self.client.service_is_ready():
            self.call = (None, self.now() + s.reset_timeout)
            self.graph.report(key, f"reset service '{s.reset_service}' is not ready; no episode starts"
                                   f" until the robot is reset (called again every"
                                   f" {s.reset_timeout:g} s)")
            return
        future = self.client.call_async(self._request())
        future.add_done_callback(self._done)
        self.call = (future, self.now() + s.reset_timeout)

    def _done(self, future: Any) -> None:
        if self.call is None or self.call[0] is not future:
            return  # a call given up on (timed out) that answered late
        self.call = None
        self.pending = False
        self.done_ns = time.time_ns()
        self.resetting_until = self.now() + self.s.reset_settle
        self.graph.clear(f"reset call {self.s.reset_service}")
        result = future.result()
        if result is not None and hasattr(result, "success") and not result.success:
            self.node.warn(f"reset service '{self.s.reset_service}' says: {result.message}",
                           kind="reset refused")

    def retry(self) -> None:
        """A reset not done within ``reset_timeout``: try again (said once per kind, counted)."""
        now = self.now()
        if self.pub is not None and self.pending and now > self.due:
            self._publish()
        elif self.call is not None and now > self.call[1]:
            future = self.call[0]
            if future is not None:
                self.client.remove_pending_request(future)
                self.graph.report(f"reset call {self.s.reset_service}", f"reset service"
                                  f" '{self.s.reset_service}' did not answer within"
                                  f" {self.s.reset_timeout:g} s; calling it again")
            self.node.counters.add("reset_retries")
            self._call()
