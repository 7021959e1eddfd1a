"""A learner that stops answering while the robot's episodes are shorter than ``action_timeout``
(real processes, the test robot, a step limit of 4 steps: 0.2 s episodes against 0.5 s): the
episode-end neutral commands are not the only sign of it.  The bridge says it on
``/diagnostics`` (a WARN after ``action_timeout``, the ERROR "the learners have not answered"
after ten of them, counted from the first unanswered step, not from an episode's start), no
learned command reaches the robot meanwhile, and both clear once the learner is back."""

from __future__ import annotations

import signal
import time

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray

from test.rosutil import ros_env
from test.system.test_robot import NS, CommandWatch, Robot, _node, end_run, variant

pytestmark = pytest.mark.ros


def test_a_learner_that_stops_answering_short_episodes_is_said_and_never_drives(ros, tmp_path):
    domain = ros.ctx.get_domain_id()
    params = variant(tmp_path, action_timeout=0.5, max_episode_steps=4, end_reward=None,
                     end_topic=None)
    robot = Robot(tmp_path, domain)
    watch = CommandWatch(ros)
    status: list[tuple[float, int, str]] = []  # the bridge's reports: (time, level, message)

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.hardware_id == f"/{NS}/env_bridge":
                level = st.level if isinstance(st.level, int) else int.from_bytes(st.level, "little")
                status.append((time.monotonic(), level, st.message))

    ros.node("dead_watch").create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    env = ros_env(tmp_path, domain)
    procs = {n: _node(n, tmp_path, env, params, f"{n}.log")
             for n in ("env_bridge", "clustering", "actor_critic")}

    def since(t: float) -> list[tuple[float, int, str]]:
        return [s for s in status if s[0] >= t]

    try:
        ros.wait(lambda: watch.learned() > 30, 60, what="the learner driving the robot")
        procs["actor_critic"].send_signal(signal.SIGSTOP)
        paused, paused_wall = time.monotonic(), time.time()
        ros.wait(lambda: any(lv == 1 and m.startswith("no action for") for _, lv, m in
                             since(paused)), 5, what="the WARN: no action for the steps sent")
        ros.wait(lambda: any(lv == 2 and "the learners have not answered" in m for _, lv, m in
                             since(paused)), 15, what="the ERROR: the learners have not answered")
        moved = [round(watch.sent[i] - paused_wall, 2) for i in range(len(watch.got))
                 if not CommandWatch.zero(watch.got[i]) and watch.sent[i] > paused_wall + 1.0]
        assert moved == [], f"learned commands while the learner was stopped: {moved} s after"
        procs["actor_critic"].send_signal(signal.SIGCONT)
        back = time.monotonic()
        n = len(watch.got)
        ros.wait(lambda: watch.learned(n) > 10, 30, what="learned commands once it is back")
        ros.wait(lambda: any(lv == 0 for _, lv, _ in since(back)), 10, what="the status OK again")
    finally:
        end_run(procs, robot)
