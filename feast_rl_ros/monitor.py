"""Which processes on the domain are a pipeline's own nodes, for ``feast-rl pipeline``'s monitor.

The pipeline started its three nodes itself, so it knows their pids; each node puts its pid (and
host) into its latched set-up message (``env_info``, ``clustering_info``, ``actor_critic_info``).
The monitor binds each role to the process whose set-up message names its child's pid, and from
then on takes episode reports and ``/diagnostics`` only from that process (its instance, see
:mod:`feast_rl_ros.nodes.peers`): another bridge's reports on the same domain, even with the
run's id, are counted and never written to ``episodes.csv``, and its step counts cannot hide a
stall of the pipeline's own bridge.  A node that reports an ERROR is said once per message.
"""

from __future__ import annotations

import json
import socket
from typing import Any

from .nodes.peers import label_of, printable, show

MAX_HELD_REPORTS = 1000
"""Episode reports kept per unknown process (the ``episode`` topic's depth)."""
MAX_HELD_PROCESSES = 8


class OwnNodes:
    """The pipeline's own node processes: pids given at start, instances learned from their
    set-up messages."""

    def __init__(self, namespace: str) -> None:
        self.namespace = namespace
        self.pids: dict[str, int] = {}          # role -> pid of the child process
        # instance -> roles (one, except b"": where the middleware names no sender, Jazzy)
        self.instances: dict[bytes, set[str]] = {}
        self.others: set[bytes] = set()         # other processes announcing one of the roles
        self.errors: dict[str, str] = {}        # role -> its last ERROR status message
        self.held: dict[bytes, list[Any]] = {}  # episode reports of processes not known yet
        self.host = socket.gethostname()

    def hold(self, instance: bytes, report: Any) -> bool:
        """An episode report from a process not (yet) known: kept until its set-up message says
        whose it is (the monitor may get a bridge's first reports before its ``env_info``).
        False if it is a known other process's, or there is no room (it is then foreign)."""
        if instance in self.others:
            return False
        if instance not in self.held and len(self.held) >= MAX_HELD_PROCESSES:
            return False
        kept = self.held.setdefault(instance, [])
        if len(kept) >= MAX_HELD_REPORTS:
            return False
        kept.append(report)
        return True

    def release(self, instance: bytes) -> list[Any]:
        """The reports held for ``instance`` (now known): ours to take if it is our bridge."""
        return self.held.pop(instance, [])

    def unclaimed(self) -> int:
        """Reports held of processes that never said they were ours: foreign."""
        return sum(map(len, self.held.values()))

    def offer(self, role: str, text: str, instance: bytes, run_id: int) -> str | None:
        """A set-up message of ``role`` from ``instance``: ours if it names our child's pid on
        this host; returns a line to print for another process of this run in the role."""
        try:
            doc = json.loads(text)
        except (ValueError, RecursionError):
            return None
        if not isinstance(doc, dict):
            return None
        if doc.get("pid") == self.pids.get(role) and doc.get("host") == self.host:
            self.instances.setdefault(instance, set()).add(role)
            return None
        if doc.get("run") == run_id and instance not in self.others and \
                instance not in self.instances:
            self.others.add(instance)
            self.held.pop(instance, None)
            return (f"[ERROR] feast-rl pipeline: another {role} of run {run_id} on this domain:"
                    f" {label_of(doc, role)} (instance {show(instance)}); its messages are"
                    " refused by this run's nodes and not counted here")
        return None

    def is_bridge(self, instance: bytes) -> bool:
        return "env_bridge" in self.instances.get(instance, ())

    def node_of(self, instance: bytes, status: Any) -> str | None:
        """The role of a /diagnostics status if it is one of ours (its sender and its node)."""
        for role in self.instances.get(instance, ()):
            if status.hardware_id == (f"{self.namespace}/{role}" if self.namespace else f"/{role}"):
                return role
        return None

    def status(self, role: str, level: Any, message: str) -> str | None:
        """A line to print when one of our nodes newly reports an ERROR (level 2)."""
        lvl = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
        if lvl < 2:
            self.errors.pop(role, None)
            return None
        if self.errors.get(role) == message:
            return None
        self.errors[role] = message
        return f"[ERROR] {role} reports: {printable(message, 300)}"

    def errors_text(self) -> str:
        return "".join(f"; {role} reports: {printable(m, 200)}" for role, m in self.errors.items())
