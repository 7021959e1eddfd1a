"""What the three nodes share: the node base class (throttled warnings, refusals that never kill a
node, publishing once matched, diagnostics, checkpoints, shutdown); a node's process (its
``main()``) is :mod:`feast_rl_ros.nodes.process`.

Its parameters are :mod:`feast_rl_ros.nodes.node_params` (declared from dataclasses, live changes
in effect at once), its peers :mod:`feast_rl_ros.nodes.peering` (loop messages only from the
processes bound in each role), its QoS profiles :mod:`feast_rl_ros.nodes.qos`.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import secrets
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from std_msgs.msg import (
    String,
)
from std_srvs.srv import Trigger

from ..core.params import ParamError
from .codec import Codec, check_layout, deserialize, floats, ints, layout  # noqa: F401 (re-exported)
from .node_params import NodeParameters
from .peering import Peering
from .peers import Peers, printable, show
from .process import make_executor, run  # noqa: F401 (re-exported: each node's main)
from .protocol import Counters, ForeignRun, ProtocolError
from .qos import EPISODE_QOS, INFO_SUB_QOS, LATCHED_QOS, LOOP_QOS, SENSOR_QOS  # noqa: F401 (re-exported)
from .stall import Hold, StallWatch

_NUMBER = re.compile(r"-?\d+(\.\d*)?([eE][-+]?\d+)?")


class LearnerNode(NodeParameters, Peering, LifecycleNode):
    """A managed (lifecycle) node whose parameters are the fields of dataclasses (``self.<attr>``
    for each).

    Subclasses set ``ROLE`` (its name among the peers), call :meth:`declare_config` for each
    dataclass, then :meth:`start_params` and :meth:`start_lifecycle`; an accepted live change
    replaces ``self.<attr>`` at once and calls :meth:`settings_changed`.  Their publishers,
    subscriptions and timers are made in :meth:`configure` (the *configure* transition, which
    also restores the checkpoint); *activate* starts the node's work (:attr:`active`),
    *deactivate* stops it (loop messages are dropped, counted ``inactive``; the bridge steps no
    more and sends the robot the neutral command) and keeps the state, so *activate* goes on
    with the same run; *cleanup* saves and releases everything *configure* made; *shutdown*
    saves and ends the process.  With ``autostart`` (the default) the node configures and
    activates itself at start.
    """

    ROLE = ""

    def __init__(self, name: str, ros_args: list[str] | None = None, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self._given = self._values_from(ros_args, kwargs.get("parameter_overrides") or [])
        self.counters = Counters()
        self.slowest: tuple[str, float] = ("", 0.0)  # the longest callback so far (what, seconds)
        self.stall: StallWatch | None = None  # the watch on this node's executor (run() starts it)
        self.transports = ""  # the Fast DDS transports in use, as found (run(), /diagnostics)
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
        self._graph_cache: dict[str, tuple[float, set[bytes], int]] = {}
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
        self.configured = False  # the lifecycle: configure done (publishers, subscriptions, state)
        self.active = False      # activate done: the node works on loop messages
        self.configure_error: str | None = None
        self._lifecycle_own: set[int] = set()  # what exists before configure (kept on cleanup)
        self.counters.declare("inactive")

    # -- lifecycle (managed node) ----------------------------------------------------------------
    def configure(self) -> None:
        """Subclasses: create the publishers, subscriptions and timers, restore the checkpoint
        (raise ParamError or ValueError to refuse, with the reason)."""

    def activated(self) -> None:
        """Subclasses: the node has just become active."""

    def deactivated(self) -> None:
        """Subclasses: the node has just become inactive (stop what moves)."""

    def start_lifecycle(self) -> None:
        """The end of a node's ``__init__``: with ``autostart`` configure and activate now (a
        refusal raises, as any start-up error: one line, exit 2); without it wait, unconfigured,
        for ``ros2 lifecycle set <node> configure`` (or a lifecycle manager)."""
        if not self.settings.autostart:
            self.get_logger().info("autostart is false: unconfigured until the lifecycle"
                                   " transitions configure and activate")
            return
        self.trigger_configure()
        if self.configure_error is not None:
            raise ValueError(self.configure_error)
        self.trigger_activate()

    def _entities(self) -> set[int]:
        return {id(e) for group in (self.publishers, self.subscriptions, self.timers,
                                    self.services, self.clients) for e in group}

    def _release(self) -> None:
        """Destroy what :meth:`configure` made (the lifecycle and parameter services stay)."""
        for group, destroy in ((self.timers, self.destroy_timer),
                               (self.subscriptions, self.destroy_subscription),
                               (self.clients, self.destroy_client),
                               (self.services, self.destroy_service),
                               (self.publishers, self.destroy_publisher)):
            for e in [e for e in group if id(e) not in self._lifecycle_own]:
                destroy(e)
        self._outbox.clear()
        self._matched.clear()
        self.__dict__.pop("_outbox_timer", None)
        self.peers = Peers(timeout=self.peers.timeout)
        self._unbound.clear()
        self._reported.clear()
        self._others.clear()
        self._graph_cache.clear()
        self.instance = b""

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._lifecycle_own = self._entities()
        self.configure_error = None
        try:
            self.configure()
        except (ParamError, ValueError) as exc:  # on_error releases what was made
            self.configure_error = str(exc)
            if not self.settings.autostart:  # with autostart main says it once (FATAL, exit 2)
                self.get_logger().error(f"configure failed: {printable(str(exc), 400)}")
            return TransitionCallbackReturn.ERROR
        self.configured = True
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        self.activated()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.deactivated()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.finish()
        self._release()
        self.configured = self.active = False
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.finish()
        self.configured = self.active = False
        self.finished = True  # main's loop ends: the process exits
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.configured = self.active = False
        return TransitionCallbackReturn.SUCCESS  # back to unconfigured: configure may be tried again

    def busy(self) -> bool:
        """True while a message this node needs to finish its last step is due (shutdown waits)."""
        return False

    def begin_drain(self) -> None:
        """Shutting down: finish the step in progress, start no new one (subclasses extend)."""
        self.draining = True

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
        counted refusal, any other failure is counted ``errors`` and logged (throttled).  The
        longest call so far is kept (``slowest_callback`` on ``/diagnostics``: a callback that
        holds the executor, e.g. for the watchdog's timer, is named there)."""
        t0 = time.perf_counter()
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
        finally:
            took = time.perf_counter() - t0
            if took > self.slowest[1]:
                self.slowest = (topic or getattr(fn, "__name__", what), took)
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
                  "transports": self.transports,
                  "slowest_callback": self.slowest[0], "slowest_callback_s": round(self.slowest[1], 3),
                  **(self.stall.values() if self.stall is not None else {}),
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

    def setting_up(self, what: str) -> Any:
        """A context for set-up work that holds the executor (a hold in it is no stall WARN)."""
        return self.stall.expect(what) if self.stall is not None else contextlib.nullcontext()

    def executor_held(self, seconds: float) -> None:
        """Called from the stall watch's thread while the executor has run nothing for
        ``seconds`` (more than its limit); the bridge stops the robot here."""

    def executor_was_held(self, hold: Hold) -> None:
        """A hold is over: one WARN line (throttled), the longest on /diagnostics."""
        self.warn(hold.describe(), period=10.0, kind="stall")

    def finish(self) -> None:
        """When the node stops or is cleaned up: saves the checkpoint (once configured)."""
        if not self.configured:
            return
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

