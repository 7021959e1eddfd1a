"""Why a robot's ``env_bridge`` takes no step, said when it has taken none for long.

A robot's bridge steps on the robot's states (free-running) and may, by design, wait: for a
state after a reset, for a state back inside the bounds that ended the last episode, for the
learners, for a topic's publishers, for the simulator's clock.  Each wait is legitimate for a
while and silent; one that lasts is a stall someone must hear of (silence is a bug).  The
bridge notes each reason it returns without a step (:meth:`IdleWatch.waiting`), each step
(:meth:`IdleWatch.stepped`) and each state (:meth:`IdleWatch.state`); after a limit of wall
time without a step (the bridge's, given at each call), :meth:`IdleWatch.text` says for how
long and why, which the bridge logs (throttled) and reports on ``/diagnostics``.
"""

from __future__ import annotations

import time


class IdleWatch:
    """The last step, the last state and the last reason for no step, on the wall's clock."""

    def __init__(self) -> None:
        self.last_step: float | None = None   # None: no step yet (the start-up has its own WARN)
        self.last_state = time.monotonic()
        self.why = ""

    def stepped(self) -> None:
        self.last_step = time.monotonic()
        self.why = ""

    def state(self) -> None:
        self.last_state = time.monotonic()

    def waiting(self, why: str) -> None:
        self.why = why

    def idle_s(self) -> float:
        """Wall seconds since the last step (0 before the first)."""
        return 0.0 if self.last_step is None else time.monotonic() - self.last_step

    def text(self, limit_s: float) -> str | None:
        """``no step for N s: why`` once ``limit_s`` has passed without a step, else None."""
        idle = self.idle_s()
        if idle <= limit_s:
            return None
        quiet = time.monotonic() - self.last_state
        if quiet > limit_s:
            why = f"no state from the robot for {quiet:.0f} s (is its driver or simulator running?)"
        else:
            why = self.why or "states arrive, yet none was taken as a step (see /diagnostics)"
        return f"no step for {idle:.0f} s: {why}"
