"""A node's peers over ROS: set-up messages bind each role to a process, loop messages are taken
only from it (the rules are :mod:`feast_rl_ros.nodes.peers`, pure Python; this is their wiring).

:meth:`Peering.subscribe_loop` checks the sender of every loop message before its callback runs,
:meth:`Peering.offer_peer` binds a role from its set-up message, :meth:`Peering.announce` says
which bridge process a learner follows, and :meth:`Peering.watch_own_role` watches the node's own
set-up topic for a second process in its role (an ERROR naming both).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from std_msgs.msg import String

from . import peers
from .peers import INFO_TOPIC, Offer, Peer, instance_of, instance_of_gid, label_of, named, show
from .protocol import ForeignRun
from .qos import INFO_SUB_QOS, LOOP_QOS


class Peering:
    """Mixin of :class:`~feast_rl_ros.nodes.common.LearnerNode`: uses its ``peers``,
    ``identity``, ``instance``, ``counters``, ``warn`` and ``_survive``."""

    def _on_graph(self, role: str) -> Callable[[bytes], bool]:
        """Whether an instance still publishes ``role``'s set-up topic on the ROS graph (graph
        queries cost the executor a millisecond: the answer is kept for half a second).  An
        unnamed instance (Jazzy) cannot be looked up: it is taken as there while the topic has
        two publishers or more (it and another)."""
        topic = self.resolve_topic_name(INFO_TOPIC[role])

        def on_graph(instance: bytes) -> bool:
            now = time.monotonic()
            seen = self._graph_cache.get(topic)
            if seen is None or now - seen[0] > 0.5:
                infos = self.get_publishers_info_by_topic(topic)
                seen = (now, {instance_of_gid(i.endpoint_gid) for i in infos}, len(infos))
                self._graph_cache[topic] = seen
            return instance in seen[1] if named(instance) else seen[2] >= 2
        return on_graph

    def info_doc(self, doc: dict[str, Any]) -> String:
        """A set-up message: ``doc`` and who this process is (:attr:`identity`)."""
        return String(data=json.dumps({**doc, **self.identity}))

    def announce(self, pub: Any, doc: dict[str, Any]) -> None:
        """A learner's set-up message (latched on ``pub``), naming the bridge process it follows:
        a bridge takes a learner as its peer only when the learner follows it."""
        self._announced = (pub, doc)
        pub.publish(self.info_doc({**doc, "bridge": show(self.peers.instance("env_bridge") or b"")}))

    def announce_again(self) -> None:
        if getattr(self, "_announced", None) is not None:
            self.announce(*self._announced)

    def subscribe_info(self, role: str, callback: Callable[[str, bytes], None]) -> Any:
        """The latched set-up topic of ``role``; ``callback(text, instance)`` per message (the
        instance by the message's nonce where the middleware names no sender: Jazzy)."""
        def on_info(msg: Any, info: Any) -> None:
            instance = instance_of(info)
            if not instance:
                with contextlib.suppress(ValueError, RecursionError):
                    instance = peers.instance_of_doc(json.loads(msg.data))
            callback(msg.data, instance)
        return self.create_subscription(String, INFO_TOPIC[role], on_info, INFO_SUB_QOS)

    def refuse_rival(self, role: str, instance: bytes, what: str) -> None:
        """A set-up message ``what`` of ``role`` that does not fit this node, from another process
        than the bound one while that one still runs: refused ``foreign`` (ForeignRun), never
        judged as a restart to follow (a stranger copying the run id must not make a learner
        ask to be restarted).  From the bound process, or after it went: nothing (the caller
        judges it)."""
        if self.peers.rival(role, instance, time.monotonic(), self._on_graph(role)):
            bound = self.peers.bound[role]
            raise ForeignRun(f"{what} from {show(instance)}, which is not this run's {role}"
                             f" ({bound.describe()}, still running)")

    def offer_peer(self, role: str, instance: bytes, doc: dict[str, Any]) -> Offer:
        """Bind ``role`` to the process of a set-up message ``doc`` (see :class:`Peers`): the first
        of a role binds it, a new process replaces a bound one that has gone or fallen silent
        (:meth:`peer_switched`), a second live one is a conflict (ERROR, not followed)."""
        offer = self.peers.offer(role, instance, label_of(doc, role), time.monotonic(),
                                 self._on_graph(role))
        if offer.verdict == "switched":
            self._switched(role, offer.old, offer.new)
        elif offer.verdict == "conflict":
            self._report_conflicts()
        if offer.verdict == "bound":
            self._replay(role)
        return offer

    def _switched(self, role: str, old: Peer | None, new: Peer) -> None:
        self.get_logger().warning(f"{role}: following {new.describe()}, which replaces"
                                  f" {old.describe() if old else 'none'} (gone from the ROS graph or"
                                  f" silent for {self.peers.timeout:g} s: restarted?)")
        self._reported = {r for r in self._reported if r[0] != role}
        self.peer_switched(role, old, new)
        self._replay(role)

    def peer_switched(self, role: str, old: Peer | None, new: Peer) -> None:
        """Subclasses: ``role`` is now the process ``new`` (a restart of ``old``)."""

    def _replay(self, role: str) -> None:
        """Loop messages of ``role`` that came before its set-up message: taken now if they came
        from the process just bound, counted ``foreign`` otherwise."""
        waiting = self._unbound.pop(role, None)
        for instance, topic, callback, raw in waiting or ():
            if instance == self.peers.instance(role):
                self._survive(f"refused a message on '{topic}'", callback, raw, topic=topic)
            else:
                self.counters.foreign += 1

    def subscribe_loop(self, msg_type: Any, topic: str, role: str, callback: Callable[[Any], None],
                       qos: Any = None) -> Any:
        """A raw loop subscription of ``topic``, whose ``callback(raw)`` sees only messages of the
        process bound to ``role``: a stranger's are counted ``foreign``, a second process's in the
        role too (it is a conflict, on /diagnostics), and any that come before the role's set-up
        message are kept (64) until it binds."""
        def on_msg(raw: Any, info: Any) -> None:
            if not self.active:  # deactivated (lifecycle): nothing is learned or stepped
                self.counters.add("inactive")
                return
            instance = instance_of(info)
            if not instance:
                self.warn("this rclpy gives no publisher GID with a message (Jazzy): peers are"
                          " known by their run id only, and a stranger copying it is not told"
                          " apart (use Kilted)", period=3600.0, kind="no publisher gid")
            verdict = self.peers.check(role, instance, time.monotonic(), self._on_graph(role))
            if verdict == "peer":
                callback(raw)
            elif verdict == "switched":
                self._switched(role, None, self.peers.bound[role])
                callback(raw)
            elif verdict == "unbound":
                box = self._unbound.setdefault(role, deque(maxlen=64))
                if len(box) == box.maxlen:
                    self.counters.foreign += 1  # the oldest held one goes
                box.append((instance, topic, callback, raw))
                self.warn(f"holding {topic} messages of {show(instance)} until a {role} of this run"
                          f" announces itself on {INFO_TOPIC[role]}", period=10.0,
                          kind=f"{topic}:unbound")
            else:
                self.counters.foreign += 1
                bound = self.peers.bound[role]
                self.warn(f"refused: {topic} from {show(instance)}, which is not this run's {role}"
                          f" ({bound.describe()})", period=10.0, kind=f"{topic}:not a peer")
        return self.create_subscription(msg_type, topic, on_msg, qos or LOOP_QOS, raw=True)

    def watch_own_role(self) -> None:
        """Watch this node's own set-up topic: its own message tells it its instance; another
        process's means two nodes in one role on these topics (an ERROR naming both)."""
        def on_own(text: str, instance: bytes) -> None:
            doc = json.loads(text)
            if not isinstance(doc, dict):
                return
            if doc.get("nonce") == self.identity["nonce"] and doc.get("pid") == os.getpid():
                if not self.instance:
                    self.instance = instance
                    self.own_instance_known()
                return
            if instance and instance != self.instance and instance not in self._others:
                self._others[instance] = label_of(doc, self.ROLE)
                self.get_logger().error(
                    f"another {self.ROLE} publishes {INFO_TOPIC[self.ROLE]} on these topics:"
                    f" {self._others[instance]} (instance {show(instance)}); this one is"
                    f" {self._describe_self()}.  Only one {self.ROLE} may run per namespace: the"
                    " peers follow the first they saw and refuse the other; stop one of them")
        self.subscribe_info(self.ROLE, on_own)

    def own_instance_known(self) -> None:
        """Subclasses: :attr:`instance` was just learned (from this node's own set-up message)."""

    def _describe_self(self) -> str:
        i = self.identity
        return f"{i['node']} pid {i['pid']} on {i['host']} (instance {show(self.instance)})"

    def _report_conflicts(self) -> None:
        for role, bound, other in self.peers.conflicts():
            if (role, other.instance) not in self._reported:
                self._reported.add((role, other.instance))
                self.get_logger().error(
                    f"two {role} processes on these topics: {bound.describe()}, which this node"
                    f" follows, and {other.describe()}, which it refuses; stop one of them")

    def _review(self) -> str | None:
        """Peers and own role, every diagnostics period: switches to a newcomer whose predecessor
        went away, conflicts said once; returns what is wrong (an ERROR) or None."""
        for role, old, new in self.peers.review(time.monotonic(), self._on_graph):
            self._switched(role, old, new)
        self._report_conflicts()
        problems = [f"two {role} processes: {b.describe()} (followed) and {o.describe()}"
                    for role, b, o in self.peers.conflicts()]
        problems += [f"two or more {role} processes publish {INFO_TOPIC[role]}; this rclpy names"
                     f" no sender (Jazzy), so this node follows the newest, {p.describe()}"
                     for role, p in self.peers.bound.items()
                     if not named(p.instance) and self._on_graph(role)(p.instance)]
        if self._others:
            on_graph = self._on_graph(self.ROLE)
            for inst in [i for i in self._others if not on_graph(i)]:
                del self._others[inst]
            problems += [f"another {self.ROLE} on these topics: {label} (instance {show(i)})"
                         for i, label in self._others.items()]
        return "; ".join(problems) if problems else None
