"""The safety side of a robot's ``env_bridge`` (a part of
:class:`~feast_rl_ros.nodes.robot.RobotSource`): the neutral command, the watchdog that sends it
when the last command is older than ``action_timeout``, the "no step" and "no action" limits,
and the source's ``/diagnostics`` status."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

END_WAIT = 0.05
"""Seconds a robot that does not publish its final state is given, after its end signal, for
the other signals sent with it (a reward on another topic) before the episode is closed."""
IDLE_WARN_S = 5.0
"""No step (or no action for the steps sent) for this long, or ten action_timeouts if longer, is
said: a WARN and /diagnostics."""
NEUTRAL_CONFIRM = 3.5
"""Seconds to wait on shutdown for the neutral command to be acknowledged by every reliable
subscriber (Fast DDS acknowledges on its heartbeat, every 3 s by default)."""


class RobotSafety:
    """Stops the robot when the learners do not answer (its state is the source's, made in its
    ``__init__``: ``cmd_pub``, ``neutral_msg``, ``last_command``, ``closing``, ``resets``,
    ``graph``, ``idle``, the watchdog's and latency's records)."""

    node: Any
    s: Any
    cmd_pub: Any
    neutral_msg: Any
    last_command: tuple[float, bool]
    closing: float | None
    resets: Any
    graph: Any
    idle: Any
    period: float
    unanswered_since: float
    watchdog_fired: bool
    watchdog_late_s: float
    executor_gap_s: float
    _watchdog_ran: float
    _watchdog_timer: Any
    latency_ms: Any
    latency_in_ms: Any
    latency_loop_ms: Any
    late_flags: Any
    _close: Callable[[int | None], None]  # the source's: close a robot episode that ended
    wired: Callable[[], str | None]       # the source's: why no step can be taken (None: wired)

    def _now(self) -> float:
        """Seconds on the node's clock (sim time with use_sim_time)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def neutral(self, why: str, confirm: bool = False) -> None:
        """Publish the neutral command (if there is one); with ``confirm`` wait (bounded) until
        every subscriber has acknowledged it (reliable QoS), as on shutdown."""
        if self.neutral_msg is None:
            return
        self.cmd_pub.publish(self.neutral_msg)
        self.last_command = (self._now(), True)
        self.node.counters.add("neutral")
        if confirm:
            from rclpy.duration import Duration

            if not self.cmd_pub.wait_for_all_acked(Duration(seconds=NEUTRAL_CONFIRM)):
                self.node.get_logger().warning(f"the neutral command ({why}) was not acknowledged"
                                               f" by every subscriber within {NEUTRAL_CONFIRM:g} s")

    def _watchdog(self) -> None:
        """The last command is older than ``action_timeout`` and not the neutral one: stop the
        robot (once per stale command); a robot end not closed yet, or a reset not done, goes on."""
        if self.node.draining:
            return
        if self.closing is not None and time.monotonic() - self.closing > END_WAIT:
            self._close(None)
        self.resets.retry()
        ran, self._watchdog_ran = self._watchdog_ran, time.monotonic()
        if not self.last_command[1]:  # the robot moves: how long the node left it unwatched
            self.executor_gap_s = max(self.executor_gap_s, self._watchdog_ran - ran)
        if self.stop_if_stale("watchdog"):
            self.node.warn(f"no action for {self.s.action_timeout:g} s: sent the neutral command"
                           " (is actor_critic running?)", period=10.0, kind="watchdog")
        idle = self._idle_text()
        if idle is not None:
            self.node.warn(idle, period=10.0, kind="no step")

    def _watchdog_period(self) -> float:
        """The watchdog looks at least four times per ``action_timeout`` (and at 20 Hz)."""
        return min(0.05, self.s.action_timeout / 4)

    def settings_changed(self) -> None:
        """An accepted live change: the watchdog's period follows ``action_timeout`` at once
        (every other setting is read from ``node.settings`` where it is used)."""
        self._watchdog_timer.timer_period_ns = int(self._watchdog_period() * 1e9)

    def too_long_s(self) -> float:
        """How long the loop may wait before it is said: no step, or no action for the steps."""
        return max(IDLE_WARN_S, 10 * self.s.action_timeout)

    def _idle_text(self) -> str | None:
        """How long and why no step was taken, once that is long (None: stepping, or idle by
        design: deactivated, max_episodes done, shutting down)."""
        n = self.node
        if not n.active or n._limit_reached() or n.draining:
            return None
        return self.idle.text(self.too_long_s())

    def stop_if_stale(self, why: str) -> bool:
        """The watchdog's rule: the last command is a learned one older than ``action_timeout``,
        so send the neutral command (True).  Also called from the stall watch's thread while the
        executor is held (:mod:`.stall`), so a held executor never leaves the robot moving."""
        when, neutral = self.last_command
        age = self._now() - when
        if neutral or age <= self.s.action_timeout:
            return False
        self.watchdog_late_s = max(self.watchdog_late_s, age - self.s.action_timeout)
        self.watchdog_fired = True
        self.neutral(why)
        return True

    def unanswered(self) -> float:
        """Seconds since a step went out that no action has answered (0: all answered)."""
        return time.monotonic() - self.unanswered_since if self.unanswered_since else 0.0

    def status(self, level: int, msg: str, extra: dict[str, Any]) -> tuple[int, str]:
        for name, window in (("latency", self.latency_ms), ("latency_in", self.latency_in_ms),
                             ("latency_loop", self.latency_loop_ms)):
            lat = np.asarray(window) if window else np.zeros(1)
            extra[f"{name}_p50_ms"] = float(np.percentile(lat, 50))
            extra[f"{name}_p99_ms"] = float(np.percentile(lat, 99))
        waiting = self.unanswered()
        extra.update(late_share=float(np.mean(self.late_flags)) if self.late_flags else 0.0,
                     control_period_ms=self.period * 1e3, watchdog=self.watchdog_fired,
                     watchdog_late_s=round(self.watchdog_late_s, 3),
                     executor_gap_s=round(self.executor_gap_s, 3),
                     unanswered_s=round(waiting, 2), final_state=self.s.final_state)
        for key, (text, _) in self.graph.problems.items():
            extra[f"problem: {key}"] = text
        stop = self.wired()
        if stop is not None and self.graph.stopping() is not None:
            return 2, stop
        if self.graph.problems:
            return max(level, 1), next(iter(self.graph.problems.values()))[0]
        if stop is not None:
            return max(level, 1), stop
        extra["idle_s"] = round(self.idle.idle_s(), 1)
        if waiting > self.too_long_s():
            return 2, (f"the learners have not answered for {waiting:.0f} s (steps go out, no action"
                       " comes back): the robot is stopped; is actor_critic running?")
        idle = self._idle_text()
        if idle is not None:
            return max(level, 1), idle
        if waiting > self.s.action_timeout:
            return max(level, 1), f"no action for {waiting:.1f} s: robot stopped"
        return level, msg
