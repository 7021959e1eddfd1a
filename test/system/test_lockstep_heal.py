"""Lock-step with real processes (cart_pole, the gym source): a learner paused past three
re-sends of one step is an ERROR of the bridge (on the log and on ``/diagnostics``: the loop is
stalled); once the learner is back, the loop is in step with the bridge again within 2 s and
the ERROR clears.  (The free-running robot's case is in ``test_robot.py``.)"""

from __future__ import annotations

import signal
import time

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from std_msgs.msg import Float64MultiArray

from feast_rl_ros.nodes.common import LOOP_QOS
from test.rosutil import ROOT, node_proc, ros_env, stop

pytestmark = pytest.mark.ros

NODES = ("env_bridge", "clustering", "actor_critic")
ACTION_TIMEOUT = 0.25


class BridgeReports:
    """The bridge's ``/diagnostics`` reports as (arrival time, level, message, steps)."""

    def __init__(self, ros) -> None:
        self.got: list[tuple[float, int, str, int]] = []
        ros.node("heal_watch").create_subscription(DiagnosticArray, "/diagnostics", self._on, 50)

    def _on(self, msg) -> None:
        for st in msg.status:
            if st.hardware_id == "/env_bridge":
                values = {kv.key: kv.value for kv in st.values}
                level = st.level if isinstance(st.level, int) else int.from_bytes(st.level, "little")
                self.got.append((time.monotonic(), level, st.message, int(float(values["steps"]))))

    def steps(self) -> int:
        return self.got[-1][3] if self.got else -1

    def since(self, t: float) -> list[tuple[float, int, str, int]]:
        return [r for r in self.got if r[0] >= t]


class Steps:
    """The bridge's observations as it sent them: (source time in s, (episode, step)); the
    bridge's own send times, so a test process starved of CPU does not lengthen what it
    measures."""

    def __init__(self, ros) -> None:
        self.sent: list[tuple[float, tuple[int, int]]] = []
        ros.node("step_watch").create_subscription(Float64MultiArray, "observation", self._on,
                                                   LOOP_QOS)

    def _on(self, m, info) -> None:
        self.sent.append((info["source_timestamp"] * 1e-9, (int(m.data[1]), int(m.data[2]))))

    def first_after(self, key: tuple[int, int], wall: float) -> float | None:
        """When the bridge first sent a step beyond ``key`` after ``wall`` (None: not yet)."""
        return next((t for t, k in self.sent if t > wall and k > key), None)


def test_a_paused_learner_in_lock_step_is_an_error_then_heals_within_2_s(ros, tmp_path):
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    preset = ROOT / "config" / "cart_pole.yaml"
    reports = BridgeReports(ros)
    sent = Steps(ros)
    said: list[str] = []
    ros.node("log_watch").create_subscription(
        Log, "/rosout", lambda m: said.append(f"{m.name}: {m.msg}") if m.name == "env_bridge"
        else None, 100)
    procs = {n: node_proc(n, env, preset, {"diagnostics_period": 0.2,
                                           **({"action_timeout": ACTION_TIMEOUT}
                                              if n == "env_bridge" else {})},
                          tmp_path / f"{n}.log") for n in NODES}
    try:
        ros.wait(lambda: reports.steps() > 100, 60, what="the loop stepping")
        for learner in ("actor_critic", "clustering"):
            procs[learner].send_signal(signal.SIGSTOP)
            paused = time.monotonic()
            ros.wait(lambda paused=paused: any(lv == 2 and "the loop is stalled" in m
                                               for _, lv, m, _ in reports.since(paused)), 15,
                     what=f"the stall ERROR with {learner} paused")
            held = reports.steps()
            ros.wait(lambda paused=paused: time.monotonic() - paused > 2.0, 5)
            assert reports.steps() == held, "the bridge stepped without the paused learner"
            waited = max(k for _, k in sent.sent)  # the step re-sent while the learner stood
            back, back_wall = time.monotonic(), time.time()  # read first: conservative
            procs[learner].send_signal(signal.SIGCONT)
            ros.wait(lambda held=held, back=back: any(s > held for _, _, _, s in
                                                      reports.since(back)), 10,
                     what=f"steps again once {learner} is back")
            ros.wait(lambda w=waited, b=back_wall: sent.first_after(w, b) is not None, 10,
                     what="the bridge's next step")
            healed = sent.first_after(waited, back_wall) - back_wall
            print(f"{learner} paused: the bridge sent its next step {healed:.2f} s after SIGCONT")
            assert healed <= 2.0, f"{learner}: in step again only {healed:.2f} s after SIGCONT"
            ros.wait(lambda back=back, held=held: any("stalled" not in m and s > held
                                           for _, _, m, s in reports.since(back)), 5,
                     what="the stall ERROR cleared")
        ros.wait(lambda: sum("the loop runs again" in s for s in said) >= 2, 10,
                 what="'the loop runs again' on the log, once per pause")
        assert sum("the loop is stalled" in s for s in said) == 2, said
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGCONT)
        codes = stop(list(procs.values()))
    assert codes == [0, 0, 0]
