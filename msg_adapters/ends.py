"""Episode ends from what robots publish, and the neutral command: pure functions, no rclpy.

A robot driver rarely publishes a ``std_msgs/Bool`` "episode over".  It publishes a reward that
takes a special value on the step it fails, a message on some topic when an episode is over, or
nothing at all, and the end must be read from the state.  Each kind is a small object here::

    RewardCondition.parse("== 0")(0.0)                     # True: the reward says it fell
    limits = ObservationLimits([{"dim": "pole_hinge.position", "low": -0.4, "high": 0.4}],
                               names=["cart.position", "pole_hinge.position"])
    limits(np.array([0.1, 0.5]))                           # "pole_hinge.position = 0.5 > 0.4"
    end_kind("truncated")                                  # each end is terminated or truncated

:class:`StepInbox` gives each reward and end signal to the step it belongs to, by the time it was
sent (topics are delivered apart, so a reward may arrive before or after its observation).

:func:`neutral_command` builds the command a robot gets when it must not keep moving (shutdown,
a stalled learner, an episode end): a zero Twist for a Twist table, else what ``neutral_action``
says (``"zero"``, action indices ``[1]``, or message fields ``{data: 1}``).
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from msg_adapters.errors import AdapterError

END_KINDS = ("terminated", "truncated")


def end_kind(value: str) -> str:
    """``terminated`` (a true end: V(t+1) = 0) or ``truncated`` (cut short: V(t+1) bootstrapped)."""
    if value not in END_KINDS:
        raise AdapterError(f"an episode end is one of {list(END_KINDS)}, got {value!r}")
    return value


_CONDITION = re.compile(r"^\s*(==|<=|>=|<|>)\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")


@dataclass(frozen=True)
class RewardCondition:
    """The episode ends when the reward ``op`` ``value`` (``==`` within 1e-9 relative)."""

    op: str
    value: float

    @classmethod
    def parse(cls, text: str) -> RewardCondition:
        m = _CONDITION.match(str(text))
        if m is None:
            raise AdapterError(f"reward condition {text!r}: write an operator and a number, e.g."
                               " '== 0', '<= -1' or '>= 10'")
        return cls(m.group(1), float(m.group(2)))

    def __call__(self, reward: float) -> bool:
        r, v = float(reward), self.value
        if self.op == "==":
            return abs(r - v) <= 1e-9 * max(1.0, abs(v))
        return {"<=": r <= v, ">=": r >= v, "<": r < v, ">": r > v}[self.op]

    def __str__(self) -> str:
        return f"reward {self.op} {self.value:g}"


class Signal(NamedTuple):
    """A reward and/or an end, as a robot sent it (``end``: ``(terminated, why)`` or None)."""

    sent_ns: int
    reward: float
    end: tuple[bool, str] | None


_NEVER = -(2**62)  # no end judged yet


class StepInbox:
    """Rewards and end signals kept by the time they were sent, each taken by its own step.

    DDS orders messages within a topic, not across topics, and a busy executor takes one message
    of each ready topic at a time: after a stall, a robot's reward or "episode over" can be
    handled before observations the robot sent earlier.  So each signal is kept with its source
    time and belongs to the first observation sent at or after it (a reward sent just before its
    state goes with that state; an event sent after the final state ends the episode at the next
    one)::

        inbox = StepInbox()
        inbox.add(105, reward=0.0, end=(True, "reward == 0"))  # sent at 105 ns
        inbox.take(100)        # (0.0, None): the observation of 100 was sent before it
        inbox.take(110)        # (0.0, (True, "reward == 0"))
        inbox.start(120)       # a new episode: what was sent before 120 is the old one's

    ``take`` sums the rewards and keeps the strongest end (terminated over truncated).  Every end
    heard is remembered by its send time (also one sent before the episode started, which
    ``add`` refuses): when ``take`` returns an end, the ends up to it that were sent more than
    ``apart_ns`` apart are ends of different robot episodes (one episode's ends go out together,
    in one control tick; two episodes are at least a step apart), and all but the last are
    episodes none of whose states arrived, counted in ``merged`` (a late copy of the end taken
    before is not), at most as many as the states the caller says were lost meanwhile (each
    such episode lost at least its start state: a robot that repeats its end while it waits
    for a reset loses none).  ``ended`` tells it of an episode the caller ended itself (a step
    limit, observation bounds): ends up to then are that episode's.  At most ``capacity``
    signals wait; beyond that the oldest is dropped and counted in ``dropped`` (a robot
    streaming rewards with no observation to take them).
    """

    def __init__(self, capacity: int = 1024) -> None:
        self.capacity = int(capacity)
        self.start_ns = 0
        self.dropped = 0
        self.merged = 0
        self._ends: list[int] = []     # send times of the ends heard and not yet judged
        self._last_end = _NEVER        # send time of the newest end judged
        self._items: list[Signal] = []

    def add(self, stamp_ns: int, reward: float = 0.0, end: tuple[bool, str] | None = None) -> bool:
        """Keep a signal sent at ``stamp_ns``; False (dropped) when it was sent before the
        current episode started: it belongs to the episode before."""
        if end is not None:
            self._ends.append(int(stamp_ns))
            del self._ends[:-self.capacity]
        if stamp_ns < self.start_ns:
            return False
        self._items.append(Signal(int(stamp_ns), float(reward), end))
        if len(self._items) > self.capacity:
            del self._items[0]
            self.dropped += 1
        return True

    def take(self, stamp_ns: int, apart_ns: int | None = None, lost: int | None = None
             ) -> tuple[float, tuple[bool, str] | None]:
        """The reward sum and the end of every signal sent up to ``stamp_ns``, removed; with an
        end and ``apart_ns`` (None: not judged), the robot episodes merged into it are counted,
        at most ``lost`` (the states lost since the last end; None: no bound)."""
        reward, end, keep = 0.0, None, []
        for sig in self._items:
            if sig.sent_ns > stamp_ns:
                keep.append(sig)
                continue
            reward += sig.reward
            if sig.end is not None and (end is None or (sig.end[0] and not end[0])):
                end = sig.end  # terminated (sig.end[0]) wins over truncated
        self._items = keep
        if end is not None:
            self._judge(stamp_ns, apart_ns, lost)
        return reward, end

    def ended(self, stamp_ns: int) -> None:
        """The episode ended at the observation sent at ``stamp_ns`` (for whatever reason): the
        ends sent up to it are its own, none of them another episode's."""
        self._ends = [t for t in self._ends if t > stamp_ns]
        self._last_end = max(self._last_end, int(stamp_ns))

    def _judge(self, stamp_ns: int, apart_ns: int | None, lost: int | None) -> None:
        """Count the episodes whose ends (heard up to ``stamp_ns``) went without a state."""
        ends = sorted(t for t in self._ends if t <= stamp_ns)
        self._ends = [t for t in self._ends if t > stamp_ns]
        if not ends:
            return
        if apart_ns is not None:
            last, groups = self._last_end, 0
            for t in ends:
                groups += t - last > apart_ns  # a new group: another episode's end
                last = t
            merged = max(0, groups - 1)
            self.merged += merged if lost is None else min(merged, max(0, lost))
        self._last_end = ends[-1]

    def has_end(self, stamp_ns: int) -> bool:
        """Whether an end signal sent up to ``stamp_ns`` waits."""
        return any(sig.end is not None and sig.sent_ns <= stamp_ns for sig in self._items)

    def start(self, stamp_ns: int) -> None:
        """An episode may start at the observation sent at ``stamp_ns``: drop what came before."""
        self.start_ns = int(stamp_ns)
        self._items = [sig for sig in self._items if sig.sent_ns > stamp_ns]
        if self._last_end == _NEVER:  # before the first episode: the robot's ends are not ours
            self._ends = [t for t in self._ends if t > stamp_ns]

    def __len__(self) -> int:
        return len(self._items)


class ObservationLimits:
    """The episode ends when a named (or numbered) observation dimension leaves ``[low, high]``.

    ``spec``: a list of ``{dim, low, high}`` (either bound may be left out), ``dim`` a name of
    ``names`` (``pole_hinge.position``) or an index.  Calling it with an observation returns
    ``None`` (inside) or the text of the first violation."""

    def __init__(self, spec: Sequence[dict[str, Any]], names: Sequence[str] | None, size: int) -> None:
        if not isinstance(spec, (list, tuple)) or not spec:
            raise AdapterError("end_observation must be a list of {dim, low, high}")
        self.rules: list[tuple[int, str, float, float]] = []
        for i, rule in enumerate(spec):
            if not isinstance(rule, dict) or "dim" not in rule or set(rule) - {"dim", "low", "high"}:
                raise AdapterError(f"end_observation[{i}] must be a mapping {{dim, low, high}},"
                                   f" got {rule!r}")
            dim = rule["dim"]
            if isinstance(dim, str):
                index = _dimension(dim, names, f"end_observation[{i}]")
            elif isinstance(dim, numbers.Integral) and not isinstance(dim, bool) and 0 <= dim < size:
                index = int(dim)
            else:
                raise AdapterError(f"end_observation[{i}]: dim {dim!r} is not a name or an index"
                                   f" below {size}")
            low, high = float(rule.get("low", -math.inf)), float(rule.get("high", math.inf))
            if not low < high:
                raise AdapterError(f"end_observation[{i}]: low {low} must be below high {high}")
            label = names[index] if names else f"x[{index}]"
            self.rules.append((index, label, low, high))

    def __call__(self, x: np.ndarray) -> str | None:
        for index, label, low, high in self.rules:
            v = float(x[index])
            if v < low:
                return f"{label} = {v:.6g} < {low:g}"
            if v > high:
                return f"{label} = {v:.6g} > {high:g}"
        return None

    def __str__(self) -> str:
        return ", ".join(f"{label} outside [{lo:g}, {hi:g}]" for _, label, lo, hi in self.rules)


def _dimension(dim: str, names: Sequence[str] | None, where: str) -> int:
    """The index of dimension ``dim``: a full name (``/joint_states:pole_hinge.position``) or,
    when only one dimension ends so, the name without its topic (``pole_hinge.position``)."""
    names = list(names or [])
    if dim in names:
        return names.index(dim)
    hits = [i for i, n in enumerate(names) if n.split(":", 1)[-1] == dim]
    if len(hits) == 1:
        return hits[0]
    why = "more than one" if hits else "no"
    raise AdapterError(f"{where}: {why} observation dimension {dim!r}; the dimensions are {names}")


def neutral_command(spec: Any, adapter: Any) -> Any:
    """The command that stops the robot, or ``None`` when there is none to send.

    ``spec``: ``None``/``""`` (the default: a zero Twist for a ``twist_table`` adapter, nothing
    for the others, whose zero may be a real action), ``"zero"`` (the message with every field
    0), ``"none"``, a list of action indices (encoded by the adapter), or a mapping of message
    fields (``{data: 1}``, ``{linear.x: 0.0}``)."""
    if spec in (None, ""):
        spec = "zero" if getattr(adapter, "adapter_name", "") == "twist_table" else "none"
    if spec == "none":
        return None
    msg_type = adapter.msg_type()
    if spec == "zero":
        return msg_type()
    if isinstance(spec, (list, tuple)):
        return adapter.encode(np.asarray(spec, dtype=np.int64))
    if isinstance(spec, dict):
        msg = msg_type()
        for path, value in spec.items():
            obj = msg
            parts = str(path).split(".")
            for part in parts[:-1]:
                if not hasattr(obj, part):
                    raise AdapterError(f"neutral_action: {msg_type.__name__} has no field {path!r}")
                obj = getattr(obj, part)
            if not hasattr(obj, parts[-1]):
                raise AdapterError(f"neutral_action: {msg_type.__name__} has no field {path!r}")
            try:
                setattr(obj, parts[-1], type(getattr(obj, parts[-1]))(value))
            except (TypeError, ValueError, AssertionError) as exc:
                raise AdapterError(f"neutral_action: {path} = {value!r}: {exc}") from None
        return msg
    raise AdapterError(f"neutral_action {spec!r}: '', 'zero', 'none', action indices [..] or"
                       " message fields {field: value}")
