"""The reward and end signals of a robot (``env_bridge`` with ``source: topics``): each kept by
the time the robot sent it until the step it belongs to takes it (``msg_adapters.ends``,
``StepInbox``), what never arrived counted from the publishers' sequence numbers, and the
robot's episodes none of whose states arrived told from the ends' send times."""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np

from .robot_graph import SIGNAL_DEPTH


class RobotSignals:
    """The signal inputs of :class:`~feast_rl_ros.nodes.robot.RobotSource` (a part of it: its
    state is the source's, made in its ``__init__``: ``inbox``, ``_seq``, ``_sent_gaps``,
    ``_lost_states``, ``signal_subs``, ``closing``)."""

    node: Any
    s: Any
    inbox: Any
    closing: float | None
    closes_itself: bool
    reward_adapter: Any
    end_reward: Any
    signal_subs: list[Any]
    _seq: dict[tuple[str, bytes], tuple[int, int]]
    _sent_gaps: deque[int]
    _lost_states: int
    order: list[str]

    @staticmethod
    def _sent_ns(info: Any) -> int:
        """When the robot sent the message (its source time; else: now, on arrival)."""
        stamp = info.get("source_timestamp") if info else None
        return int(stamp) if stamp else time.time_ns()

    def _on_reward(self, msg: Any, info: Any = None) -> None:
        self._count_lost(self.s.reward_topic, info, "lost_signals")
        try:
            r = self.reward_adapter(msg)
        except ValueError as exc:
            self.node.reject(f"reward: {exc}", "reward topic")
            return
        end = (True, str(self.end_reward)) if self.end_reward is not None and \
            self.end_reward(r) else None
        self._keep(info, r, end)

    def _on_terminal(self, msg: Any, info: Any = None) -> None:
        self._count_lost(self.s.terminal_topic, info, "lost_signals")
        if bool(msg.data):
            self._keep(info, 0.0, (True, f"{self.s.terminal_topic} is true"))

    def _on_end_topic(self, msg: Any, info: Any = None) -> None:
        self._count_lost(self.s.end_topic, info, "lost_signals")
        self._keep(info, 0.0, (self.s.end_topic_kind == "terminated",
                               f"a message on {self.s.end_topic}"))

    def _keep(self, info: Any, reward: float, end: tuple[bool, str] | None) -> None:
        """Into the inbox, by the time it was sent; a signal it had no room for is counted
        ``lost_signals`` and said (throttled).  An end of a robot that does not publish its final
        state starts the episode's closing (:meth:`_close`)."""
        before = self.inbox.dropped
        kept = self.inbox.add(self._sent_ns(info), reward, end)
        if self.inbox.dropped > before:
            self.node.counters.add("lost_signals", self.inbox.dropped - before)
            self.node.warn(f"{self.inbox.capacity} rewards/ends wait for an observation to take"
                           " them: the oldest dropped (no observation arrives?)", kind="inbox full")
        n = self.node
        if kept and end is not None and self.closes_itself and self.closing is None and \
                n.started and not n.prev_ended:
            self.closing = time.monotonic()

    def _drain_signals(self) -> None:
        """Take the rewards and ends already waiting in their subscriptions' queues, before a
        step: DDS orders each topic, not topics among themselves, so a reward or end sent just
        before a state may still wait in its queue when the state is handled."""
        for sub in self.signal_subs:
            for _ in range(SIGNAL_DEPTH):
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                sub.callback(*taken)

    def _count_lost(self, key: str, info: Any, counter: str = "lost") -> None:
        """Messages of topic ``key`` this node never got (overwritten in its queue while it was
        busy, or lost on a best-effort topic): gaps in the publisher's sequence numbers, counted
        ``lost`` for the observation topics, ``lost_signals`` for the reward and end ones (with
        those the inbox had no room for, :meth:`_keep`).  Consecutive states of the first
        observation topic also give the robot's state period as it sent them (their source
        times): half of it tells one episode's ends from two episodes' in :meth:`_take`."""
        seq = info.get("publication_sequence_number") if info else None
        if not seq:
            return  # the middleware does not number its messages
        gid = (info.get("publisher_gid") or {}).get("data", b"")
        sent = int(info.get("source_timestamp") or 0)
        last = self._seq.get((key, gid))
        self._seq[(key, gid)] = (seq, sent)
        if last is None:
            return
        last_seq, last_sent = last
        if seq > last_seq + 1:
            self.node.counters.add(counter, seq - last_seq - 1)
            if key == self.order[0]:
                self._lost_states += seq - last_seq - 1  # bounds the episodes merged (_take)
        elif key == self.order[0] and seq == last_seq + 1 and sent > last_sent:
            self._sent_gaps.append(sent - last_sent)

    def _take(self, until_ns: int) -> tuple[float, tuple[bool, str] | None]:
        """The inbox's rewards and end up to ``until_ns``; ends of robot episodes none of whose
        states arrived (a busy bridge's best-effort queue overwritten) merge into this one's:
        counted ``ends_merged`` (at most the first observation topic's states lost since the
        last end) and said (throttled), as the package's episodes then are fewer than the
        robot's."""
        apart = None  # judged only for an end (the step's own end resets _lost_states)
        if len(self._sent_gaps) >= 3 and self.inbox.has_end(until_ns):
            apart = int(np.median(self._sent_gaps)) // 2
        before = self.inbox.merged
        r, end = self.inbox.take(until_ns, apart, self._lost_states)
        if self.inbox.merged > before:
            self.node.counters.add("ends_merged", self.inbox.merged - before)
            self.node.warn(f"{self.inbox.merged - before} episode(s) of the robot ended with none"
                           " of their states arrived (lost from a best-effort queue): merged into"
                           " this one", kind="ends merged")
        return r, end
