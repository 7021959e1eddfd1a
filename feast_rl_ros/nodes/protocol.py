"""The pipeline's message protocol, without ROS: field layouts, decoding checks, step sequencing.

Every message of the learning loop is a standard ``std_msgs`` multi-array whose first entries
name the run it belongs to and the episode and step; ``layout.dim[0].label`` lists the fields,
so ``ros2 topic echo spikes`` reads as ``run,episode,step,neuron``.  A step ``t`` counts
observations within episode ``e`` from 0 (the first observation of an episode has ``t = 0``).

========================  ==========================  ===========================================
topic                     type                        data
========================  ==========================  ===========================================
``observation``           Float64MultiArray           run, episode, step, terminated, truncated, x[D]
``reward``                Float64MultiArray           run, episode, step, reward, terminated, truncated
``episode``               Float64MultiArray           run, episode, length, return, terminated, truncated
``spikes``                Int64MultiArray             run, episode, step, neuron
``first_layer_spikes``    Int64MultiArray             run, episode, step, winner[G]
``action``                Int64MultiArray             run, episode, step, action[K]
``td_error``              Float64MultiArray           run, episode, step, delta
========================  ==========================  ===========================================

**Runs and peers.** ``env_bridge`` names its run (``run_id``: given, kept in its checkpoint, or
drawn at random) in the latched ``env_info``; the learners follow the run of the first valid
``env_info`` (or the ``run_id`` they are given).  The run id is a label: a message is taken only
from the process a node is bound to in its role (:mod:`feast_rl_ros.nodes.peers`), and one of
another run is refused too (:class:`ForeignRun`).  Episode and step numbers are below
:data:`KEY_LIMIT`; a spike of neuron :data:`SKIP` answers a step that clustering refused (the
loop goes on, nothing is learned from it).

This module holds what both ends of a topic must agree on, so it is tested without rclpy.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

Key = tuple[int, int]  # (episode, step)

OBSERVATION = "run,episode,step,terminated,truncated,observation[{}]"
REWARD = "run,episode,step,reward,terminated,truncated"
EPISODE = "run,episode,length,return,terminated,truncated"
SPIKES = "run,episode,step,neuron"
FIRST_LAYER = "run,episode,step,winner[{}]"
ACTION = "run,episode,step,action[{}]"
TD_ERROR = "run,episode,step,delta"

RUN_ID_LIMIT = 10**9
"""Run ids are integers in [1, RUN_ID_LIMIT): exact in every message type, readable in an echo."""
KEY_LIMIT = 10**9
"""Episode and step numbers must be below this (a bigger one is a forged or broken message)."""
MAX_BUFFER = 64
"""Steps a receiver holds ahead of the one it waits for (lock-step); a peer's step beyond it means
the receiver lost track of the run, and it resynchronises to that step."""
SKIP = -1
"""The neuron of a spike that answers a step clustering refused (its observation would have made
the layers non-finite): actor_critic answers it without learning, so lock-step goes on."""
MAX_GROUPS = 64
MAX_ACTIONS = 100_000
MAX_OBS_DIM = 100_000
MAX_HIDDEN = 1_000_000


class ProtocolError(ValueError):
    """A message that does not fit the protocol (wrong length, NaN, index out of range...).

    ``kind`` names the problem for the warning throttle (one line per topic and kind, whatever
    text the message carried)."""

    def __init__(self, text: str, kind: str = "malformed") -> None:
        super().__init__(text)
        self.kind = kind


class ForeignRun(ProtocolError):
    """A well-formed message of another run: refused, counted ``foreign``."""

    def __init__(self, text: str) -> None:
        super().__init__(text, "another run")


def _run(data: Sequence[float], run: int | None, what: str) -> int:
    r = data[0]
    if not math.isfinite(r) or r != int(r) or not 1 <= r < RUN_ID_LIMIT:
        raise ProtocolError(f"{what}: run id {r} is not an integer in [1, {RUN_ID_LIMIT})", "run id")
    if run is not None and int(r) != run:
        raise ForeignRun(f"{what}: message of run {int(r)}, this node follows run {run}")
    return int(r)


def _key(data: Sequence[float], what: str) -> Key:
    e, t = data[1], data[2]
    if not (math.isfinite(e) and math.isfinite(t)) or e < 0 or t < 0 or e != int(e) or t != int(t) \
            or e >= KEY_LIMIT or t >= KEY_LIMIT:
        raise ProtocolError(f"{what}: episode/step ({e}, {t}) are not integers in [0, {KEY_LIMIT})",
                            "key")
    return int(e), int(t)


def _flag(v: float, name: str, what: str) -> bool:
    if v not in (0.0, 1.0):
        raise ProtocolError(f"{what}: '{name}' must be 0 or 1, got {v}", "flag")
    return v == 1.0


def _length(data: Sequence, n: int, what: str) -> None:
    if len(data) != n:
        raise ProtocolError(f"{what}: {len(data)} values, expected {n}", "length")


def _finite(data: Sequence[float], what: str) -> None:
    if not all(math.isfinite(v) for v in data):
        i = next(i for i, v in enumerate(data) if not math.isfinite(v))
        raise ProtocolError(f"{what}: contains NaN or infinity (value {i} is {data[i]})", "nan")


@dataclass
class Observation:
    key: Key
    terminated: bool
    truncated: bool
    x: list[float]
    run: int = 0

    @property
    def ended(self) -> bool:
        return self.terminated or self.truncated


def encode_observation(run: int, key: Key, terminated: bool, truncated: bool,
                       x: Sequence[float]) -> list[float]:
    return [float(run), float(key[0]), float(key[1]), float(terminated), float(truncated),
            *map(float, x)]


def decode_observation(data: Sequence[float], dim: int | None, run: int | None) -> Observation:
    what = "observation"
    if dim is not None:
        _length(data, 5 + dim, what)
    elif len(data) < 6:
        raise ProtocolError(f"{what}: {len(data)} values, expected at least 6", "length")
    _finite(data, what)
    r = _run(data, run, what)
    key = _key(data, what)
    return Observation(key, _flag(data[3], "terminated", what), _flag(data[4], "truncated", what),
                       list(data[5:]), r)


@dataclass
class Reward:
    key: Key
    reward: float
    terminated: bool
    truncated: bool

    @property
    def ended(self) -> bool:
        return self.terminated or self.truncated


def encode_reward(run: int, key: Key, reward: float, terminated: bool, truncated: bool
                  ) -> list[float]:
    return [float(run), float(key[0]), float(key[1]), float(reward), float(terminated),
            float(truncated)]


def decode_reward(data: Sequence[float], run: int | None) -> Reward:
    what = "reward"
    _length(data, 6, what)
    _finite(data, what)
    _run(data, run, what)
    return Reward(_key(data, what), float(data[3]), _flag(data[4], "terminated", what),
                  _flag(data[5], "truncated", what))


def encode_episode(run: int, episode: int, length: int, ret: float, terminated: bool,
                   truncated: bool) -> list[float]:
    return [float(run), float(episode), float(length), float(ret), float(terminated),
            float(truncated)]


def decode_episode(data: Sequence[float], run: int | None
                   ) -> tuple[int, int, float, bool, bool]:
    what = "episode"
    _length(data, 6, what)
    _finite(data, what)
    _run(data, run, what)
    e, n = _key(data, what)
    return e, n, float(data[3]), _flag(data[4], "terminated", what), _flag(data[5], "truncated", what)


def decode_spike(data: Sequence[int], n_hidden: int | None, run: int | None) -> tuple[Key, int]:
    what = "spikes"
    _length(data, 4, what)
    _run(data, run, what)
    key = _key(data, what)
    w = int(data[3])
    if w < SKIP or (n_hidden is not None and w >= n_hidden):
        raise ProtocolError(f"{what}: neuron {w} outside the hidden layer of {n_hidden}", "range")
    return key, w


def decode_action(data: Sequence[int], n_actions: Sequence[int] | None, run: int | None
                  ) -> tuple[Key, list[int]]:
    what = "action"
    if n_actions is not None:
        _length(data, 3 + len(n_actions), what)
    _run(data, run, what)
    key = _key(data, what)
    acts = [int(a) for a in data[3:]]
    if n_actions is not None:
        for g, (a, n) in enumerate(zip(acts, n_actions, strict=True)):
            if not 0 <= a < n:
                raise ProtocolError(f"{what}: action {a} of group {g} outside [0, {n - 1}]",
                                    "range")
    return key, acts


def decode_td(data: Sequence[float], run: int | None) -> tuple[Key, float]:
    what = "td_error"
    _length(data, 4, what)
    _finite(data, what)
    _run(data, run, what)
    return _key(data, what), float(data[3])


# -- the latched set-up messages (JSON in std_msgs/String) ------------------------------------
def _json(text: str, what: str) -> dict[str, Any]:
    if len(text) > 1_000_000:
        raise ProtocolError(f"{what}: {len(text):,} characters of JSON, at most 1,000,000")
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ProtocolError(f"{what}: not JSON ({str(exc)[:80]})") from None
    if not isinstance(doc, dict):
        raise ProtocolError(f"{what}: expected a JSON object")
    return doc


def _int(doc: dict[str, Any], key: str, low: int, high: int, what: str) -> int:
    v = doc.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise ProtocolError(f"{what}: '{key}' must be an integer in [{low}, {high}], got"
                            f" {str(v)[:40]}")
    return v


def _floats(doc: dict[str, Any], key: str, n: int, what: str) -> list[float] | None:
    v = doc.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != n or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v):
        raise ProtocolError(f"{what}: '{key}' must be {n} finite numbers")
    return [float(x) for x in v]


@dataclass
class EnvInfo:
    """``env_info``: what the environment side announces (and the run it names)."""

    run: int
    obs_dim: int
    n_actions: list[int]
    env_id: str = ""
    obs_low: list[float] | None = None
    obs_high: list[float] | None = None
    obs_names: list[str] | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def decode_env_info(text: str) -> EnvInfo:
    what = "env_info"
    doc = _json(text, what)
    run = _int(doc, "run", 1, RUN_ID_LIMIT - 1, what)
    dim = _int(doc, "obs_dim", 1, MAX_OBS_DIM, what)
    acts = doc.get("n_actions")
    if not isinstance(acts, list) or not 1 <= len(acts) <= MAX_GROUPS or not all(
            isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= MAX_ACTIONS for n in acts):
        raise ProtocolError(f"{what}: 'n_actions' must be 1 to {MAX_GROUPS} integers in"
                            f" [1, {MAX_ACTIONS}], got {str(acts)[:60]}")
    low, high = _floats(doc, "obs_low", dim, what), _floats(doc, "obs_high", dim, what)
    if (low is None) != (high is None) or (low is not None and any(
            h <= lo for lo, h in zip(low, high, strict=True))):
        raise ProtocolError(f"{what}: 'obs_low' and 'obs_high' must come together, high > low")
    names = doc.get("obs_names")
    if names is not None and (not isinstance(names, list) or len(names) != dim or not all(
            isinstance(n, str) for n in names)):
        raise ProtocolError(f"{what}: 'obs_names' must be {dim} strings")
    env_id = doc.get("env_id", "")
    return EnvInfo(run, dim, list(acts), str(env_id)[:200], low, high, names,
                   {k: v for k, v in doc.items() if k not in (
                       "run", "obs_dim", "n_actions", "env_id", "obs_low", "obs_high",
                       "obs_names")})


def decode_stage_info(text: str, what: str) -> tuple[int, int]:
    """``clustering_info`` / ``actor_critic_info``: (run, hidden-layer size)."""
    doc = _json(text, what)
    return _int(doc, "run", 1, RUN_ID_LIMIT - 1, what), _int(doc, "n_hidden", 1, MAX_HIDDEN, what)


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
    foreign: int = 0       # messages of a process that is not this node's peer, or of another run
    errors: int = 0        # messages a callback failed on (refused; the node went on)
    conflicts: int = 0     # a second process in a peer's role, or one step sent with two contents
    resyncs: int = 0       # times this node lost track of the run and followed the bridge again
    extra: dict[str, float] = field(default_factory=dict)

    def declare(self, *names: str) -> None:
        """Counters of one node only, shown (as 0) on ``/diagnostics`` from the start."""
        for n in names:
            self.extra.setdefault(n, 0)

    def add(self, name: str, n: float = 1) -> None:
        """Count ``n`` more of ``name``, a counter of one node only (kept in ``extra``)."""
        self.extra[name] = self.extra.get(name, 0) + n

    def as_dict(self) -> dict[str, float]:
        d = {k: getattr(self, k) for k in ("steps", "episodes", "rejected", "duplicate", "stale",
                                           "late", "dropped", "resent", "foreign", "errors",
                                           "conflicts", "resyncs")}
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

    def far_ahead(self, key: Key) -> bool:
        """Lock-step: ``key`` lies beyond what a receiver's buffer holds ahead of the step it
        waits for (:data:`MAX_BUFFER`).  From the run's own bridge that means the receiver lost
        track of the run (the bridge is the one source of truth): it resynchronises."""
        exp = self.expected
        if exp is None:
            return False
        near = (key[0] == exp[0] and key[1] < exp[1] + MAX_BUFFER) or \
            (key[0] == exp[0] + 1 and key[1] < MAX_BUFFER)
        return key > exp and not near

    def resync(self) -> None:
        """Forget the steps handled: the next step that comes is taken (the bridge is there)."""
        self.last = None
        self.last_ended = False
