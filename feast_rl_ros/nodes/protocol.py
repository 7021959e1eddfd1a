"""The pipeline's message protocol, without ROS: field layouts, decoding checks, step sequencing.

Every message of the learning loop is a standard ``std_msgs`` multi-array whose first entries
name the episode and the step it belongs to; ``layout.dim[0].label`` lists the fields, so
``ros2 topic echo spikes`` reads as ``episode,step,neuron``.  A step ``t`` counts observations
within episode ``e`` from 0 (the first observation of an episode has ``t = 0``).

========================  ==========================  ===========================================
topic                     type                        data
========================  ==========================  ===========================================
``observation``           Float64MultiArray           episode, step, terminated, truncated, x[D]
``reward``                Float64MultiArray           episode, step, reward, terminated, truncated
``episode``               Float64MultiArray           episode, length, return, terminated, truncated
``spikes``                Int64MultiArray             episode, step, neuron
``first_layer_spikes``    Int64MultiArray             episode, step, winner[G]
``action``                Int64MultiArray             episode, step, action[K]
``td_error``              Float64MultiArray           episode, step, delta
========================  ==========================  ===========================================

This module holds what both ends of a topic must agree on, so it is tested without rclpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

Key = tuple[int, int]  # (episode, step)

OBSERVATION = "episode,step,terminated,truncated,observation[{}]"
REWARD = "episode,step,reward,terminated,truncated"
EPISODE = "episode,length,return,terminated,truncated"
SPIKES = "episode,step,neuron"
FIRST_LAYER = "episode,step,winner[{}]"
ACTION = "episode,step,action[{}]"
TD_ERROR = "episode,step,delta"


class ProtocolError(ValueError):
    """A message that does not fit the protocol (wrong length, NaN, index out of range...)."""


def _key(data: Sequence[float], what: str) -> Key:
    e, t = data[0], data[1]
    if not (math.isfinite(e) and math.isfinite(t)) or e < 0 or t < 0 or e != int(e) or t != int(t):
        raise ProtocolError(f"{what}: episode/step ({e}, {t}) are not non-negative integers")
    return int(e), int(t)


def _flag(v: float, name: str, what: str) -> bool:
    if v not in (0.0, 1.0):
        raise ProtocolError(f"{what}: '{name}' must be 0 or 1, got {v}")
    return v == 1.0


def _length(data: Sequence, n: int, what: str) -> None:
    if len(data) != n:
        raise ProtocolError(f"{what}: {len(data)} values, expected {n}")


def _finite(data: Sequence[float], what: str) -> None:
    if not all(math.isfinite(v) for v in data):
        i = next(i for i, v in enumerate(data) if not math.isfinite(v))
        raise ProtocolError(f"{what}: contains NaN or infinity (value {i} is {data[i]})")


@dataclass
class Observation:
    key: Key
    terminated: bool
    truncated: bool
    x: list[float]

    @property
    def ended(self) -> bool:
        return self.terminated or self.truncated


def encode_observation(key: Key, terminated: bool, truncated: bool, x: Sequence[float]) -> list[float]:
    return [float(key[0]), float(key[1]), float(terminated), float(truncated), *map(float, x)]


def decode_observation(data: Sequence[float], dim: int | None) -> Observation:
    what = "observation"
    if dim is not None:
        _length(data, 4 + dim, what)
    elif len(data) < 5:
        raise ProtocolError(f"{what}: {len(data)} values, expected at least 5")
    _finite(data, what)
    key = _key(data, what)
    return Observation(key, _flag(data[2], "terminated", what), _flag(data[3], "truncated", what),
                       list(data[4:]))


@dataclass
class Reward:
    key: Key
    reward: float
    terminated: bool
    truncated: bool

    @property
    def ended(self) -> bool:
        return self.terminated or self.truncated


def encode_reward(key: Key, reward: float, terminated: bool, truncated: bool) -> list[float]:
    return [float(key[0]), float(key[1]), float(reward), float(terminated), float(truncated)]


def decode_reward(data: Sequence[float]) -> Reward:
    what = "reward"
    _length(data, 5, what)
    _finite(data, what)
    return Reward(_key(data, what), float(data[2]), _flag(data[3], "terminated", what),
                  _flag(data[4], "truncated", what))


def encode_episode(episode: int, length: int, ret: float, terminated: bool, truncated: bool
                   ) -> list[float]:
    return [float(episode), float(length), float(ret), float(terminated), float(truncated)]


def decode_episode(data: Sequence[float]) -> tuple[int, int, float, bool, bool]:
    what = "episode"
    _length(data, 5, what)
    _finite(data, what)
    e, n = _key(data, what)
    return e, n, float(data[2]), _flag(data[3], "terminated", what), _flag(data[4], "truncated", what)


def decode_spike(data: Sequence[int], n_hidden: int | None) -> tuple[Key, int]:
    what = "spikes"
    _length(data, 3, what)
    key = _int_key(data, what)
    w = int(data[2])
    if w < 0 or (n_hidden is not None and w >= n_hidden):
        raise ProtocolError(f"{what}: neuron {w} outside the hidden layer of {n_hidden}")
    return key, w


def _int_key(data: Sequence[int], what: str) -> Key:
    e, t = int(data[0]), int(data[1])
    if e < 0 or t < 0:
        raise ProtocolError(f"{what}: episode/step ({e}, {t}) are negative")
    return e, t


def decode_action(data: Sequence[int], n_actions: Sequence[int] | None) -> tuple[Key, list[int]]:
    what = "action"
    if n_actions is not None:
        _length(data, 2 + len(n_actions), what)
    key = _int_key(data, what)
    acts = [int(a) for a in data[2:]]
    if n_actions is not None:
        for g, (a, n) in enumerate(zip(acts, n_actions, strict=True)):
            if not 0 <= a < n:
                raise ProtocolError(f"{what}: action {a} of group {g} outside [0, {n - 1}]")
    return key, acts


def decode_td(data: Sequence[float]) -> tuple[Key, float]:
    what = "td_error"
    _length(data, 3, what)
    _finite(data, what)
    return _key(data, what), float(data[2])


def next_key(key: Key, ended: bool) -> Key:
    """The step after ``key``: the next step, or step 0 of the next episode."""
    return (key[0] + 1, 0) if ended else (key[0], key[1] + 1)


@dataclass
class Counters:
    """What a node counts about its inputs (published on ``/diagnostics``)."""

    steps: int = 0
    episodes: int = 0
    rejected: int = 0      # malformed: wrong length, NaN, index out of range
    duplicate: int = 0     # a step already handled (a re-send)
    stale: int = 0         # older than the last step handled
    late: int = 0          # arrived after its step was over (free-running)
    dropped: int = 0       # skipped over: a newer message came first (free-running)
    resent: int = 0        # messages this node sent again (lock-step recovery)
    extra: dict[str, float] = field(default_factory=dict)

    def add(self, name: str, n: float = 1) -> None:
        """Count ``n`` more of ``name``, a counter of one node only (kept in ``extra``)."""
        self.extra[name] = self.extra.get(name, 0) + n

    def as_dict(self) -> dict[str, float]:
        d = {k: getattr(self, k) for k in ("steps", "episodes", "rejected", "duplicate", "stale",
                                           "late", "dropped", "resent")}
        d.update(self.extra)
        return d


class Sequencer:
    """Which ``(episode, step)`` a receiver handles next.

    ``classify(key)`` is ``"next"`` for the expected step (or anything while nothing was handled
    yet), ``"ahead"`` for a later step (lock-step: buffer it; free-running: take it and count
    the skipped steps), ``"last"`` for the step just handled (a re-send) and ``"old"`` for an
    earlier one.
    """

    def __init__(self) -> None:
        self.last: Key | None = None
        self.last_ended = False

    @property
    def expected(self) -> Key | None:
        return None if self.last is None else next_key(self.last, self.last_ended)

    def classify(self, key: Key) -> str:
        if self.last is None:
            return "next"
        if key == self.last:
            return "last"
        if key < self.last:
            return "old"
        return "next" if key == self.expected else "ahead"

    def restarted(self, key: Key) -> bool:
        """``key`` is the first step of an episode before the last one handled: the env side
        started again (a restarted env_bridge; one sender's messages never come out of order)."""
        return self.last is not None and key[1] == 0 and key < self.last

    def skipped(self, key: Key) -> int:
        """Steps between the expected one and ``key`` (within an episode; across an episode end a
        lower bound)."""
        exp = self.expected
        if exp is None or key <= exp:
            return 0
        # across an episode end: the new episode's steps before ``key`` and at least the old
        # episode's end (its length is not known here)
        return key[1] - exp[1] if key[0] == exp[0] else key[1] + 1

    def episodes_skipped(self, key: Key) -> int:
        """Episodes that ended between the last step handled and ``key`` without their final
        step being handled (0 within an episode)."""
        if self.last is None or key[0] <= self.last[0]:
            return 0
        return key[0] - self.last[0] - int(self.last_ended)

    def advance(self, key: Key, ended: bool) -> None:
        self.last = key
        self.last_ended = ended
