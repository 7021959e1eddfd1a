"""A robot's bridge that takes no step for long says so, and why (silence is a bug)."""

from __future__ import annotations

from feast_rl_ros.nodes import robot_idle
from feast_rl_ros.nodes.robot_idle import IdleWatch


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_no_step_for_long_is_said_with_its_reason(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(robot_idle.time, "monotonic", clock)
    w = IdleWatch()
    clock.t += 60
    assert w.text(5.0) is None  # before the first step: the start-up has its own WARN
    w.stepped()
    clock.t += 4.9
    w.state()
    w.waiting("waiting for the robot's reset to be done (and settled)")
    assert w.text(5.0) is None
    clock.t += 1.0
    assert w.text(5.0) == "no step for 6 s: waiting for the robot's reset to be done (and settled)"
    clock.t += 10.0  # and now no state comes either: that is the reason first
    assert w.text(5.0) == ("no step for 16 s: no state from the robot for 11 s (is its driver or"
                        " simulator running?)")
    w.state()
    w.waiting("")
    assert "states arrive, yet none was taken as a step" in w.text(5.0)
    w.stepped()
    assert w.text(5.0) is None and w.idle_s() == 0.0
