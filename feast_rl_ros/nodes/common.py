"""What the three nodes share: parameters from dataclasses, QoS, peers, diagnostics, main().

Parameters: every :func:`~feast_rl_ros.core.params.param` field of a node's dataclasses is a
declared ROS parameter whose descriptor carries the field's description and range; structural
fields (``live=False``) are read-only.  The on-set callback checks a new value with
:func:`~feast_rl_ros.core.params.check_value` and the dataclass's ``validate()`` and refuses it
with the reason (an integer where a decimal is expected is taken, as in a file); an accepted
value is in effect at once (:meth:`LearnerNode.settings_changed`).

Peers: loop messages are taken only from the process a node is bound to in each role
(:mod:`feast_rl_ros.nodes.peers`): :meth:`LearnerNode.subscribe_loop` checks the sender of every
message before its callback runs, :meth:`LearnerNode.offer_peer` binds a role from its set-up
message, and every node watches its own set-up topic for a second process in its own role.
"""

from __future__ import annotations

import array
import dataclasses
import faulthandler
import gc
import itertools
import json
import math
import os
import re
import secrets
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import (
    String,
)
from std_srvs.srv import Trigger

from ..core.params import ParamError, check_value, clip, field_default, param_fields
from ..params_file import Value, node_values, read_file
from ..params_file import ros_args as ros_args_of
from .codec import Codec, check_layout, deserialize, floats, ints, layout  # noqa: F401 (re-exported)
from .peers import INFO_TOPIC, Offer, Peer, Peers, instance_of, instance_of_gid, printable, show
from .protocol import Counters, ForeignRun, ProtocolError

REASON_LIMIT = 300
"""Characters of a refused parameter's reason (a 10^6-element list is not echoed back whole)."""

_NUMBER = re.compile(r"-?\d+(\.\d*)?([eE][-+]?\d+)?")

# REP 2003: reliable for the learning loop (a lost step would stall lock-step), a deep enough
# queue for the few messages in flight; sensor-data QoS for robot observations.
LOOP_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)
INFO_SUB_QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Subscriptions of the set-up topics: one latched message per publisher, and a second process in
a role must not overwrite the first in the queue (it is a conflict to see)."""
EPISODE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SENSOR_QOS = qos_profile_sensor_data
_T = Parameter.Type
_TYPE_NAMES = {_T.DOUBLE: "a decimal number (double)", _T.INTEGER: "an integer", _T.BOOL: "a bool",
               _T.STRING: "a string", _T.DOUBLE_ARRAY: "a list of decimals",
               _T.INTEGER_ARRAY: "a list of integers", _T.STRING_ARRAY: "a list of strings",
               _T.BOOL_ARRAY: "a list of bools", _T.BYTE_ARRAY: "a list of bytes"}
SHUTDOWN_LIMIT_S = 10.0
"""After SIGINT/SIGTERM a node that has not exited within this many seconds prints every
thread's stack (what it is stuck in) and exits with code 1, rather than hanging on."""


def _descriptor(name: str, f: dataclasses.Field, info: Any) -> ParameterDescriptor:
    doc = info.doc
    if info.choices:
        doc += f" (one of: {', '.join(info.choices)})"
    if not info.live:
        doc += " [read-only while running: restart the node to change it]"
    d = ParameterDescriptor(name=name, description=doc, read_only=not info.live)
    default = field_default(f)
    if isinstance(default, (bool, list, str)):
        if isinstance(default, list) and (info.low is not None or info.high is not None):
            d.additional_constraints = f"every element in [{info.low}, {info.high}]"
        return d
    if isinstance(default, int) and (info.low is not None or info.high is not None):
        d.integer_range = [IntegerRange(from_value=int(info.low if info.low is not None else -2**63),
                                        to_value=int(info.high if info.high is not None else 2**63 - 1),
                                        step=0)]
    elif isinstance(default, float) and (info.low is not None or info.high is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(info.low if info.low is not None else -sys.float_info.max),
            to_value=float(info.high if info.high is not None else sys.float_info.max), step=0.0)]
    return d


def _typed_parameter(name: str, value: Any, default: Any) -> Parameter:
    """``value`` (already checked) as a Parameter of the type the field is declared with."""
    if isinstance(value, list):
        ints = bool(default) and all(isinstance(d, int) and not isinstance(d, bool) for d in default)
        kind = Parameter.Type.INTEGER_ARRAY if ints else Parameter.Type.DOUBLE_ARRAY
        return Parameter(name, kind, [int(x) for x in value] if ints else [float(x) for x in value])
    return Parameter(name, value=value)


def _ros_value(v: Any) -> Any:
    if isinstance(v, (array.array, tuple)):
        return list(v)
    if hasattr(v, "tolist"):
        return v.tolist()
    return v


class LearnerNode(Node):
    """A node whose parameters are the fields of dataclasses (``self.<attr>`` for each).

    Subclasses set ``ROLE`` (its name among the peers), call :meth:`declare_config` for each
    dataclass, then :meth:`start_params`; an accepted live change replaces ``self.<attr>`` at once
    and calls :meth:`settings_changed`.
    """

    ROLE = ""

    def __init__(self, name: str, ros_args: list[str] | None = None, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self._given = self._values_from(ros_args, kwargs.get("parameter_overrides") or [])
        self.counters = Counters()
        self._owners: dict[str, tuple[str, type]] = {}
        self._lock = threading.Lock()
        self.identity: dict[str, Any] = {"node": self.get_fully_qualified_name(),
                                         "pid": os.getpid(), "host": socket.gethostname(),
                                         "nonce": secrets.randbits(62)}
        """Who this process is, in every set-up message and on /diagnostics (``nonce``: drawn per
        start, so a restarted node's set-up message is a fresh one)."""
        self.instance = b""  # this process's own instance, once its set-up message came back
        self.peers = Peers(timeout=5.0)  # the timeout is the peer_timeout setting (start_common)
        self._unbound: dict[str, deque] = {}  # role -> loop messages that came before its set-up
        self._reported: set[tuple[str, bytes]] = set()  # conflicts already said (role, instance)
        self._graph_cache: dict[str, tuple[float, set[bytes]]] = {}
        self._others: dict[bytes, str] = {}  # other processes in this node's own role -> label
        self._t0 = time.monotonic()
        self._diag_steps = 0
        self._diag_time = time.monotonic()
        self.finished = False
        self.exit_code: int | None = None
        self.draining = False  # shutting down: finish the current step, start no new one
        self._outbox: dict[Any, list[Any]] = {}
        self._warned: dict[str, tuple[float, int]] = {}
        self._warn_clock: Callable[[], float] = time.monotonic  # of the warning throttle (tests set it)
        self._matched: set[Any] = set()
        from rclpy.clock import Clock, ClockType

        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        """Wall-clock timers (diagnostics, lock-step time-outs) that sim time must not stop."""

    # -- parameters ---------------------------------------------------------------------------
    def _values_from(self, ros_args: list[str] | None, explicit: list[Parameter]
                     ) -> dict[str, Value]:
        """This node's parameter values from its command line (``--params-file``, ``-p``), read
        by :mod:`feast_rl_ros.params_file` with ``feast-rl``'s rules and precedence: ``-p`` wins
        over every section of every file, whatever their order (rcl alone lets a node-specific
        section beat ``-p`` when a ``/**`` section comes first).  Values given to the
        constructor (``parameter_overrides``, the tests') win over both."""
        if not ros_args:
            return {}
        files, cli = ros_args_of(ros_args)
        fqn = self.get_fully_qualified_name()
        values, matched = node_values(files, fqn)
        if files and not matched:
            keys = sorted({k for f in files for k in read_file(f)})
            raise ParamError(f"no section of {', '.join(files)} applies to {fqn} (sections: {keys});"
                             f" write '/**/{self.get_name()}:' to reach this node in any namespace")
        values.update(cli)
        given = {p.name for p in explicit}
        return {k: v for k, v in values.items() if k not in given}

    def declare_config(self, attr: str, cls: type) -> Any:
        values: dict[str, Any] = {}
        for name, (f, info) in param_fields(cls).items():
            default = field_default(f)
            desc = _descriptor(name, f, info)
            v = self._given.get(name)
            if v is not None:  # checked by feast-rl's rules, typed as declared, from its source
                if name == "checkpoint_path" and v.wildcard and v.value:
                    raise ParamError(f"{v.source}: 'checkpoint_path' in a wildcard section would"
                                     " make every node write the same file; set it per node")
                try:
                    checked = check_value(name, v.value, f, info)
                except ParamError as exc:
                    raise ParamError(f"{v.source}: {exc}") from None
                self._parameter_overrides[name] = _typed_parameter(name, checked, default)
            try:
                if isinstance(default, list) and not default:
                    p = self.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, desc)
                else:
                    p = self.declare_parameter(name, default, desc)
            except Exception as exc:  # wrong type in a params file, out-of-range value
                raise ParamError(f"parameter '{name}' of {self.get_name()}: {exc}"
                                 f" (expected a value like {default!r})") from None
            if p.value is not None:
                values[name] = _ros_value(p.value)
            self._owners[name] = (attr, cls)
        from ..core.params import build

        obj = build(cls, values, where=f"{self.get_name()} parameters")
        setattr(self, attr, obj)
        return obj

    def start_params(self) -> None:
        """Refuse overrides (``--params-file``, ``-p``) that name no parameter of the pipeline
        (a typo would otherwise be ignored by rclpy), then accept live changes."""
        from ..config import is_ros_builtin, known_keys

        known = known_keys()
        unknown = sorted(n for n in self._parameter_overrides
                         if not self.has_parameter(n) and not is_ros_builtin(n) and n not in known)
        if unknown:
            where = sorted({self._given[n].source for n in unknown if n in self._given}) or \
                ["--params-file or -p"]
            raise ParamError(f"unknown parameter(s) {unknown} for node {self.get_name()} (from"
                             f" {'; '.join(where)}); its parameters: {sorted(self._owners)}")
        self.add_on_set_parameters_callback(self._on_set)

    def _coerce(self, params: list[Parameter]) -> list[Parameter] | SetParametersResult:
        """What a file accepts, a live change accepts: an integer (or integer list) for a decimal
        parameter is taken as a decimal; a value of another type is refused with the type names
        (rclpy's own reason gives numeric type codes)."""
        out = []
        for p in params:
            owner = self._owners.get(p.name)
            if owner is None or not self.has_parameter(p.name):
                out.append(p)
                continue
            want = self.get_parameter(p.name).type_
            T = Parameter.Type
            if want == T.DOUBLE and p.type_ == T.INTEGER:
                p = Parameter(p.name, T.DOUBLE, float(p.value))
            elif want == T.DOUBLE_ARRAY and p.type_ == T.INTEGER_ARRAY:
                p = Parameter(p.name, T.DOUBLE_ARRAY, [float(x) for x in p.value])
            elif want == T.INTEGER_ARRAY and p.type_ == T.DOUBLE_ARRAY and not len(p.value):
                p = Parameter(p.name, T.INTEGER_ARRAY, [])
            elif p.type_ != want and p.type_ != T.NOT_SET:
                return SetParametersResult(successful=False, reason=clip(
                    f"'{p.name}' is {_TYPE_NAMES.get(want, want.name)}; got"
                    f" {_TYPE_NAMES.get(p.type_, p.type_.name)} {clip(repr(_ros_value(p.value)), 60)}",
                    REASON_LIMIT))
            out.append(p)
        return out

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """As Node's (the parameter service's path), with :meth:`_coerce` first and the reason
        cut to :data:`REASON_LIMIT` characters."""
        checked = self._coerce(parameter_list)
        if isinstance(checked, SetParametersResult):
            return checked
        result = super().set_parameters_atomically(checked)
        result.reason = clip(result.reason, REASON_LIMIT)
        return result

    def set_parameters(self, parameter_list: list[Parameter]) -> list[SetParametersResult]:
        return [self.set_parameters_atomically([p]) for p in parameter_list]

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        changes: dict[str, dict[str, Any]] = {}
        for p in params:
            owner = self._owners.get(p.name)
            if owner is None:
                continue
            attr, cls = owner
            f, info = param_fields(cls)[p.name]
            try:
                changes.setdefault(attr, {})[p.name] = check_value(p.name, _ros_value(p.value), f, info)
            except ParamError as exc:
                return SetParametersResult(successful=False, reason=clip(str(exc), REASON_LIMIT))
        new: dict[str, Any] = {}
        for attr, ch in changes.items():
            obj = dataclasses.replace(getattr(self, attr), **ch)
            try:
                validate = getattr(obj, "validate", None)
                if validate is not None:
                    validate()
                self.check_change(attr, obj)
            except (ParamError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=clip(str(exc), REASON_LIMIT))
            new[attr] = obj
        for attr, obj in new.items():  # in effect at once: the next message is handled with it
            setattr(self, attr, obj)
        if new:
            self.settings_changed(set(new))
        for ch in changes.values():
            self.get_logger().info(f"parameters {clip(str(ch), 200)} accepted and in effect")
        return SetParametersResult(successful=True)

    def busy(self) -> bool:
        """True while a message this node needs to finish its last step is due (shutdown waits)."""
        return False

    def begin_drain(self) -> None:
        """Shutting down: finish the step in progress, start no new one (subclasses extend)."""
        self.draining = True

    def check_change(self, attr: str, obj: Any) -> None:
        """Subclasses: raise ``ParamError`` to refuse a new settings object."""

    def settings_changed(self, attrs: set[str]) -> None:
        """Subclasses: settings objects ``attrs`` were just replaced (hand them to the stage)."""

    # -- throttled warnings ----------------------------------------------------------------------
    def warn(self, text: str, period: float = 2.0, kind: str | None = None) -> None:
        """Log ``text`` as a warning, at most once per ``period`` seconds for each ``kind`` of
        problem (by default the text with its numbers taken out: give a kind whenever the text
        holds what a message said), so a burst of one fault does not hide another; the next line
        of a kind says how many were not logged.  The text is made printable and cut."""
        kind = _NUMBER.sub("#", text) if kind is None else kind
        now = self._warn_clock()
        last, quiet = self._warned.get(kind, (-math.inf, 0))
        if now - last < period:
            self._warned[kind] = (last, quiet + 1)
            return
        if len(self._warned) > 256:
            self._warned.clear()
        self._warned[kind] = (now, 0)
        more = f" (and {quiet} more like it since the last such line)" if quiet else ""
        self.get_logger().warning(printable(text, 400) + more)

    def reject(self, problem: object, topic: str = "") -> None:
        """A message that is not used: counted ``rejected`` (``foreign`` for another run's) and
        logged, throttled per topic and kind of problem."""
        kind = f"{topic}:{getattr(problem, 'kind', 'refused')}"
        if isinstance(problem, ForeignRun):
            self.counters.foreign += 1
            self.warn(f"refused: {problem}", period=10.0, kind=kind)
            return
        self.counters.rejected += 1
        self.warn(f"rejected: {problem}", kind=kind)

    def _survive(self, what: str, fn: Callable[..., Any], *args: Any, topic: str = "") -> Any:
        """``fn(*args)``, such that nothing it raises kills the node: a protocol problem is a
        counted refusal, any other failure is counted ``errors`` and logged (throttled)."""
        try:
            return fn(*args)
        except ProtocolError as exc:
            self.reject(exc, topic)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:
            self.counters.errors += 1
            self.warn(f"{what}: {type(exc).__name__}: {str(exc)[:160]} (the node goes on)",
                      kind=f"{what}:{type(exc).__name__}")
        return None

    def _guarded(self, topic: str, cb: Callable[..., Any]) -> Callable[..., Any]:
        """``cb`` under :meth:`_survive`, keeping its arity (rclpy passes MessageInfo to
        two-argument callbacks)."""
        import inspect

        what = f"refused a message on '{topic}'"
        try:
            inspect.signature(cb).bind(object(), object())
        except TypeError:
            return lambda msg: self._survive(what, cb, msg, topic=topic)
        return lambda msg, info: self._survive(what, cb, msg, info, topic=topic)

    # -- peers ---------------------------------------------------------------------------------
    def _on_graph(self, role: str) -> Callable[[bytes], bool]:
        """Whether an instance still publishes ``role``'s set-up topic on the ROS graph (graph
        queries cost the executor a millisecond: the answer is kept for half a second)."""
        topic = self.resolve_topic_name(INFO_TOPIC[role])

        def on_graph(instance: bytes) -> bool:
            now = time.monotonic()
            seen = self._graph_cache.get(topic)
            if seen is None or now - seen[0] > 0.5:
                seen = (now, {instance_of_gid(i.endpoint_gid)
                              for i in self.get_publishers_info_by_topic(topic)})
                self._graph_cache[topic] = seen
            return instance in seen[1]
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
        """The latched set-up topic of ``role``; ``callback(text, instance)`` per message."""
        def on_info(msg: Any, info: Any) -> None:
            callback(msg.data, instance_of(info))
        return self.create_subscription(String, INFO_TOPIC[role], on_info, INFO_SUB_QOS)

    def offer_peer(self, role: str, instance: bytes, doc: dict[str, Any]) -> Offer:
        """Bind ``role`` to the process of a set-up message ``doc`` (see :class:`Peers`): the first
        of a role binds it, a new process replaces a bound one that has gone or fallen silent
        (:meth:`peer_switched`), a second live one is a conflict (ERROR, not followed)."""
        from .peers import label_of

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
            instance = instance_of(info)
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
        from .peers import label_of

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
        if self._others:
            on_graph = self._on_graph(self.ROLE)
            for inst in [i for i in self._others if not on_graph(i)]:
                del self._others[inst]
            problems += [f"another {self.ROLE} on these topics: {label} (instance {show(i)})"
                         for i, label in self._others.items()]
        return "; ".join(problems) if problems else None

    # -- topics ------------------------------------------------------------------------------
    def create_publisher(self, *args: Any, **kwargs: Any) -> Any:
        """As Node's, without the default QoS-event handlers (two waitables per publisher in every
        wait of the executor); pass ``event_callbacks`` to keep them."""
        from rclpy.event_handler import PublisherEventCallbacks

        kwargs.setdefault("event_callbacks", PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(*args, **kwargs)

    def create_timer(self, period: float, callback: Callable[[], Any], *args: Any, **kwargs: Any
                     ) -> Any:
        """As Node's, with the callback under :meth:`_survive`: an error in a timer is counted
        ``errors`` and logged (throttled), and the node goes on."""
        what = f"error in {getattr(callback, '__name__', 'a timer')}"
        return super().create_timer(period, lambda: self._survive(what, callback), *args, **kwargs)

    def create_subscription(self, msg_type: Any, topic: str, callback: Callable[..., Any],
                            *args: Any, **kwargs: Any) -> Any:
        """As Node's, with the callback guarded (:meth:`_guarded`) and without the default
        QoS-event handlers."""
        from rclpy.event_handler import SubscriptionEventCallbacks

        kwargs.setdefault("event_callbacks", SubscriptionEventCallbacks(use_default_callbacks=False))
        return super().create_subscription(msg_type, topic, self._guarded(topic, callback), *args,
                                           **kwargs)

    # -- sending ------------------------------------------------------------------------------
    def send(self, pub: Any, msg: Any, limit: int = 1000) -> None:
        """Publish ``msg`` once ``pub`` has matched a subscriber (a message published before the
        receiver is discovered would be lost); until then keep it, in order."""
        if pub in self._matched:
            pub.publish(msg)
            return
        box = self._outbox.get(pub)
        if box is None and pub.get_subscription_count() > 0:
            self._matched.add(pub)  # from now on publish directly (lock-step recovers losses)
            pub.publish(msg)
            return
        if box is None:
            box = self._outbox[pub] = []
            if not hasattr(self, "_outbox_timer"):
                self._outbox_timer = self.create_timer(0.02, self._flush_outbox, clock=self.steady)
        box.append(msg)
        del box[:-limit]

    def _flush_outbox(self) -> None:
        for pub in list(self._outbox):
            if pub.get_subscription_count() > 0:
                for m in self._outbox.pop(pub):
                    pub.publish(m)
                self._matched.add(pub)
        if not self._outbox:
            self.destroy_timer(self._outbox_timer)
            del self._outbox_timer

    # -- diagnostics, services ------------------------------------------------------------------
    def start_common(self, settings: Any) -> None:
        self.peers.timeout = settings.peer_timeout
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(settings.diagnostics_period, self._publish_diagnostics, clock=self.steady)
        self.create_service(Trigger, "~/save", self._on_save)
        self.watch_own_role()

    def status(self) -> tuple[int, str, dict[str, Any]]:
        """(level, message, extra values) for the diagnostics message; subclasses extend."""
        return DiagnosticStatus.OK, "running", {}

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        rate = (self.counters.steps - self._diag_steps) / max(now - self._diag_time, 1e-9)
        self._diag_steps, self._diag_time = self.counters.steps, now
        level, message, extra = self.status()
        wrong = self._review()
        if wrong is not None:
            level, message = DiagnosticStatus.ERROR, wrong
        i = self.identity
        values = {**self.counters.as_dict(), "steps_per_s": round(rate, 1),
                  "uptime_s": round(now - self._t0, 1), **extra, "pid": i["pid"], "host": i["host"],
                  "instance": show(self.instance),
                  **{f"peer {r}": p.describe() for r, p in self.peers.bound.items()}}
        values = {k: _readable(v) for k, v in values.items()}
        if not isinstance(level, bytes):  # DiagnosticStatus.level is a byte: an int serializes garbage
            level = bytes([int(level)])
        fqn = self.get_fully_qualified_name()
        st = DiagnosticStatus(level=level, name=f"feast_rl_ros: {fqn} (pid {i['pid']} on {i['host']})",
                              message=printable(message, 400), hardware_id=fqn,
                              values=[KeyValue(key=k, value=printable(str(v), 400))
                                      for k, v in values.items()])
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def save_checkpoint(self) -> Path | None:
        """Write the node's state to ``checkpoint_path``; subclasses implement :meth:`_save`."""
        path = getattr(self.settings, "checkpoint_path", "")
        if not path:
            return None
        out = self._save(Path(path))
        if out is not None:
            self.get_logger().info(f"saved state to {out}")
        return out

    def _save(self, path: Path) -> Path | None:
        raise NotImplementedError

    def _on_save(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.settings.checkpoint_path:
            response.success, response.message = False, "no checkpoint_path parameter set"
            return response
        try:
            out = self.save_checkpoint()
        except Exception as exc:  # report, don't crash the node
            response.success, response.message = False, f"save failed: {exc}"
            return response
        response.success = out is not None
        response.message = f"saved {out}" if out is not None else "nothing to save yet"
        return response

    def maybe_periodic_save(self, episodes_done: int) -> None:
        n = self.settings.checkpoint_every
        if n > 0 and episodes_done > 0 and episodes_done % n == 0:
            self.save_checkpoint()

    def on_shutdown(self) -> None:
        """Called once when the node stops (saves the checkpoint)."""
        try:
            self.save_checkpoint()
        except Exception as exc:
            self.get_logger().error(f"could not save the checkpoint on shutdown: {exc}")


def _readable(v: Any) -> Any:
    """Diagnostic values as a person reads them: floats to 6 significant digits."""
    if isinstance(v, float):
        return int(v) if v.is_integer() and abs(v) < 1e15 else float(f"{v:.6g}")
    return v


def info_msg(text: str) -> String:
    return String(data=text)


def make_executor(kind: str, context: Any = None) -> Any:
    """The executor of a node process (``single_threaded``: the settings refuse the others)."""
    return SingleThreadedExecutor(context=context)


def params_files(args: list[str]) -> list[str]:
    """The ``--params-file`` paths of a ROS command line (for error messages)."""
    return [b for a, b in itertools.pairwise(args) if a == "--params-file"]


def no_import_from_cwd() -> None:
    """``python -m`` puts the working directory first on ``sys.path``: a node never imports from
    there (a ``module:Env`` id, even an allowed one, comes from the installed packages)."""
    import os

    here = os.getcwd()
    sys.path[:] = [p for p in sys.path if p not in ("", ".", here)]


def _fatal(text: str) -> int:
    print(f"[FATAL] {text}", file=sys.stderr, flush=True)
    return 2


def run(factory: Callable[..., LearnerNode], args: list[str] | None = None) -> int:
    """A node's main: init, spin with ``spin_once`` until SIGINT/SIGTERM or the node is finished,
    save on the way out.  Returns the exit code (2 for a settings or checkpoint error)."""
    args = sys.argv if args is None else args
    no_import_from_cwd()
    files = params_files(args)
    try:  # our reader first: rcl's errors for the same files are far less clear
        for f in files:
            read_file(f)
        ros_args_of(args)
    except ParamError as exc:
        return _fatal(str(exc))
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        return _fatal(f"ROS could not start with these arguments: {str(exc).splitlines()[0]}"
                      + (f" (parameter files: {', '.join(files)})" if files else ""))
    stop = threading.Event()

    def _stop(*_: Any) -> None:
        if not stop.is_set():  # a stuck shutdown says where it is stuck, and ends
            faulthandler.dump_traceback_later(SHUTDOWN_LIMIT_S, exit=True)
        stop.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _stop)
    node = None
    executor = None
    try:
        try:
            node = factory(ros_args=args)
        except (ParamError, ValueError) as exc:  # before any learning: name the files too
            text = str(exc)
            if files and not any(f in text for f in files):
                text += f" (parameter file{'s' if len(files) > 1 else ''}: {', '.join(files)})"
            return _fatal(text)
        executor = make_executor(node.settings.executor)
        executor.add_node(node)
        gc.collect()
        gc.freeze()  # the start-up objects: later collections need not walk them (latency)
        while not stop.is_set() and rclpy.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.1)
        # before saving, handle what has arrived or is due (e.g. the TD error of the last step)
        node.begin_drain()
        deadline = time.monotonic() + 2.0
        for i in range(1000):
            if not rclpy.ok() or (not node.busy() and i > 20) or time.monotonic() > deadline:
                break
            executor.spin_once(timeout_sec=0.01 if node.busy() else 0.0)
        if rclpy.ok():  # the final counters on /diagnostics (the timer's may be a period old)
            try:
                node._publish_diagnostics()
            except Exception as exc:  # a report must not stop the save below
                node.get_logger().error(f"final diagnostics not published: {exc}")
            for _ in range(2):  # a moment for them to go out
                executor.spin_once(timeout_sec=0.05)
        return node.exit_code or 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except RCLError:
        if not rclpy.ok():
            return 0
        raise
    finally:
        if node is not None:
            node.on_shutdown()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
