"""Who drives a run: a node's peers, known by the process that sends, not by the run id.

The run id every loop message carries is public (it is in the latched ``env_info``), so it is a
label, never a credential.  What a process on the domain cannot copy is *where* a message comes
from: rclpy hands each subscription callback the message's MessageInfo, whose ``publisher_gid``
names the DDS writer that sent it.  Its first :data:`GUID_PREFIX` bytes are the RTPS GUID prefix
of the writer's participant, which every publisher of one process (one rclpy context) shares:
that prefix is the sender's **instance**.

Each node binds every role it listens to (``env_bridge``, ``clustering``, ``actor_critic``) to
the instance whose set-up message (``env_info``, ``clustering_info``, ``actor_critic_info``) it
accepted, and takes loop messages of that role from that instance only.  A new instance of a
role (a restarted node, with a fresh set-up message) replaces the bound one when the bound one
has left the ROS graph or has sent nothing for ``timeout`` seconds; while the bound one still
sends, the newcomer is a **conflict**: a second process in the role, reported as an ERROR that
names both, and never followed.  A conflict ends when either of the two goes (leaves the graph
or falls silent), or when the bound one is replaced.

Where the middleware names no sender (rclpy 7.1, Jazzy, has no ``publisher_gid``), a set-up
message's process is known by the ``nonce`` it carries (:func:`instance_of_doc`, an *unnamed*
instance), and loop messages cannot be told apart: they are taken as the bound peer's, the
newest set-up message of a role is followed (a restart), and two processes in a role are seen
only on the ROS graph (two publishers of its set-up topic).

Pure Python, no rclpy: the nodes pass the time and a graph query (``on_graph(instance)``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

GUID_PREFIX = 12
"""Bytes of a DDS GUID that name its participant (RTPS: 12-byte prefix, then a 4-byte entity id)."""

ROLES = ("env_bridge", "clustering", "actor_critic")
INFO_TOPIC = {"env_bridge": "env_info", "clustering": "clustering_info",
              "actor_critic": "actor_critic_info"}
"""The latched set-up topic by which each role announces itself."""

OnGraph = Callable[[bytes], bool]


def instance_of(info: Any) -> bytes:
    """The sending process of a message, from its MessageInfo (``b""`` if the middleware does not
    say: such a message cannot be told from a stranger's)."""
    try:
        gid = bytes(info["publisher_gid"]["data"])
    except (KeyError, TypeError, ValueError):
        return b""
    return gid[:GUID_PREFIX] if len(gid) >= GUID_PREFIX else b""


NONCE_MARK = b"nonce:"


def instance_of_doc(doc: Any) -> bytes:
    """The process of a set-up message by the ``nonce`` it carries, where the middleware names
    no sender (Jazzy); ``b""`` if it has none.  Anyone can copy it: a label, not a credential."""
    nonce = doc.get("nonce") if isinstance(doc, dict) else None
    if not isinstance(nonce, int) or isinstance(nonce, bool):
        return b""
    return NONCE_MARK + (nonce % 2**64).to_bytes(8, "big")


def named(instance: bytes) -> bool:
    """Whether ``instance`` is a sender the middleware named (a participant's GUID prefix)."""
    return len(instance) == GUID_PREFIX


def instance_of_gid(gid: Any) -> bytes:
    """The participant of an endpoint GID as the ROS graph lists it (``TopicEndpointInfo``)."""
    data = bytes(gid)
    return data[:GUID_PREFIX] if len(data) >= GUID_PREFIX else b""


def show(instance: bytes) -> str:
    """An instance as people read it (hex)."""
    return instance.hex() if instance else "unknown"


@dataclass
class Peer:
    """One process in a role: its instance, what it says of itself, when it was last heard."""

    instance: bytes
    label: str        # e.g. "pid 4242 on robot1, run 7" (printable, cut)
    first_seen: float
    last_seen: float

    def describe(self) -> str:
        return f"{self.label} (instance {show(self.instance)})"


@dataclass
class Offer:
    """What a set-up message of a role did: ``bound`` (the first of the role), ``same`` (from
    the bound instance), ``switched`` (a new instance replaced a gone or silent one: ``old``),
    ``conflict`` (a second live process: ``new`` is not followed)."""

    verdict: str
    new: Peer
    old: Peer | None = None


class Peers:
    """The instance each role is bound to, and the candidates that would replace one."""

    def __init__(self, timeout: float) -> None:
        self.timeout = float(timeout)
        self.bound: dict[str, Peer] = {}
        self.candidates: dict[str, Peer] = {}

    def unbind(self, role: str) -> None:
        """``role`` has no peer any more (it follows another process)."""
        self.bound.pop(role, None)
        self.candidates.pop(role, None)

    def instance(self, role: str) -> bytes | None:
        peer = self.bound.get(role)
        return peer.instance if peer is not None else None

    def _gone(self, peer: Peer, now: float, on_graph: OnGraph) -> bool:
        # an unnamed instance (rclpy 7.1, Jazzy, gives no publisher GID) cannot be looked up on
        # the graph, nor its loop messages told from a newcomer's: a newer set-up message wins
        return not named(peer.instance) or now - peer.last_seen > self.timeout or \
            not on_graph(peer.instance)

    def rival(self, role: str, instance: bytes, now: float, on_graph: OnGraph) -> bool:
        """A set-up message of ``role`` from another process than the bound one while that one
        is still there: whatever it says is not this run's (its content is never judged)."""
        old = self.bound.get(role)
        return old is not None and instance != old.instance and not self._gone(old, now, on_graph)

    def offer(self, role: str, instance: bytes, label: str, now: float, on_graph: OnGraph) -> Offer:
        """A set-up message of ``role`` from ``instance``."""
        new = Peer(instance, label, now, now)
        old = self.bound.get(role)
        if old is None:
            self.bound[role] = new
            return Offer("bound", new)
        if instance == old.instance:
            old.label, old.last_seen = label, now
            return Offer("same", old)
        cand = self.candidates.get(role)
        if cand is not None and cand.instance == instance:
            cand.label, cand.last_seen = label, now
            new = cand
        if self._gone(old, now, on_graph):
            self.bound[role] = new
            self.candidates.pop(role, None)
            return Offer("switched", new, old)
        self.candidates[role] = new
        return Offer("conflict", new, old)

    def check(self, role: str, instance: bytes, now: float, on_graph: OnGraph) -> str:
        """A loop message of ``role`` from ``instance``: ``peer`` (take it), ``switched`` (take it:
        its instance just replaced a gone or silent one), ``candidate`` (a second process in the
        role, or a newcomer whose predecessor still sends), ``unbound`` (nobody is bound to the
        role yet) or ``foreign``."""
        peer = self.bound.get(role)
        if peer is None:
            return "unbound"
        if instance == peer.instance or (not instance and not named(peer.instance)):
            peer.last_seen = now  # unnamed: the middleware names no sender (Jazzy)
            return "peer"
        cand = self.candidates.get(role)
        if cand is None or cand.instance != instance or not instance:
            return "foreign"
        cand.last_seen = now
        if self._gone(peer, now, on_graph):
            self.bound[role] = cand
            del self.candidates[role]
            return "switched"
        return "candidate"

    def review(self, now: float, graph: Callable[[str], OnGraph]) -> list[tuple[str, Peer, Peer]]:
        """Drop candidates that went away, and promote one whose bound peer went away
        (``graph(role)``: the graph query of that role); returns the switches made,
        ``(role, old, new)``."""
        switched = []
        for role, cand in list(self.candidates.items()):
            peer, on_graph = self.bound[role], graph(role)
            if self._gone(cand, now, on_graph):
                del self.candidates[role]
            elif self._gone(peer, now, on_graph):
                self.bound[role] = cand
                del self.candidates[role]
                switched.append((role, peer, cand))
        return switched

    def conflicts(self) -> list[tuple[str, Peer, Peer]]:
        """Roles with a second live process: ``(role, bound, other)`` where the bound one has sent
        since the other appeared (a restart whose predecessor is merely not yet off the graph is
        not a conflict)."""
        return [(role, self.bound[role], cand) for role, cand in self.candidates.items()
                if self.bound[role].last_seen >= cand.first_seen]


def label_of(doc: dict[str, Any], role: str, limit: int = 80) -> str:
    """What a set-up message says of its sender (``pid``, ``host``, ``node``, ``run``), as a short
    printable label (attacker text is cut and escaped, see :func:`printable`)."""
    parts = [printable(str(doc.get("node", role)), 60)]
    if doc.get("pid") is not None:
        parts.append(f"pid {printable(str(doc.get('pid')), 12)}")
    if doc.get("host"):
        parts.append(f"on {printable(str(doc.get('host')), 40)}")
    if doc.get("run") is not None:
        parts.append(f"run {printable(str(doc.get('run')), 12)}")
    return printable(" ".join(parts), limit)


def printable(text: str, limit: int = 120) -> str:
    """``text`` safe to log: control characters (newlines, ANSI escapes) shown as escapes, cut to
    ``limit`` characters (a message's labels and JSON fields are the sender's text)."""
    out = []
    for ch in str(text)[:limit + 1]:
        if ch.isprintable() or ch == " ":
            out.append(ch)
        else:
            out.append(ch.encode("unicode_escape").decode("ascii"))
    s = "".join(out)
    return s if len(s) <= limit else s[:limit - 3] + "..."
