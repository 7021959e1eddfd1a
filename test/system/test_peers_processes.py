"""Only the run's own peers drive a run (three node processes, lock-step): a stranger that copies
the run id from the latched env_info and publishes on every loop topic, and a second env_bridge
of the same run, cannot change one episode of it; both are said (foreign counts, ERROR lines
naming both processes, each process with its own identity on /diagnostics), and the pipeline
counts only its own bridge's episodes."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray, Int64MultiArray, MultiArrayDimension, String

from feast_rl_ros.config import load_preset
from feast_rl_ros.experiments.runner import train
from feast_rl_ros.nodes import protocol as P
from feast_rl_ros.nodes.common import EPISODE_QOS, LATCHED_QOS, LOOP_QOS, floats, ints, layout
from feast_rl_ros.pipeline import Pipeline, PipelineError, die_with_parent, node_command
from test.rosutil import ROOT, SENDERS_NAMED, Diag, needs_named_senders, ros_env

pytestmark = pytest.mark.ros
PRESET = ROOT / "config" / "cart_pole.yaml"
FORGED = "x\n[FATAL] [clustering]: forged line\x1b[31m"


class Stranger:
    """Another process on the domain: it reads the run id from env_info, as anyone can, and
    floods every loop topic with messages of the run's current and next steps."""

    def __init__(self, ros, run: int | None = None) -> None:
        self.ros = ros.other()
        self.node = node = self.ros.node("stranger")
        self.run = run  # read earlier (env_info is latched): it attacks from the first step
        self.key = (0, 0)
        self.sent = 0
        node.create_subscription(String, "env_info", self._info, LATCHED_QOS)
        node.create_subscription(Float64MultiArray, "observation", self._obs, LOOP_QOS)
        self.pubs = {t: node.create_publisher(ty, t, EPISODE_QOS if t == "episode" else LOOP_QOS)
                     for t, ty in (("observation", Float64MultiArray), ("reward", Float64MultiArray),
                                   ("td_error", Float64MultiArray), ("spikes", Int64MultiArray),
                                   ("action", Int64MultiArray), ("episode", Float64MultiArray))}

    def _info(self, msg: String) -> None:
        self.run = json.loads(msg.data)["run"]

    def _obs(self, msg) -> None:
        d = list(msg.data)
        if self.run is None and d:
            self.run = int(d[0])  # the run id is in every loop message too
        if d and d[0] == self.run:
            self.key = (int(d[1]), int(d[2]))

    def attack(self) -> None:
        now = time.monotonic()
        if self.run is None or now - getattr(self, "_last", 0.0) < 0.005:
            return  # at most 200 bursts a second: an attack, not a load test
        self._last = now
        e, t = self.key
        run = self.run
        for k in ((e, t), (e, t + 1), (e + 1, 0), (0, 0)):
            x = [0.0, 0.0, 0.0, 0.0]
            self.pubs["observation"].publish(floats(layout(P.OBSERVATION.format(4), 9),
                                                    P.encode_observation(run, k, False, False, x)))
            self.pubs["reward"].publish(floats(layout(P.REWARD, 6),
                                               P.encode_reward(run, k, 0.9, False, False)))
            self.pubs["td_error"].publish(floats(layout(P.TD_ERROR, 4), [run, *k, 50.0]))
            self.pubs["spikes"].publish(ints(layout(P.SPIKES, 4), [run, *k, 3]))
            self.pubs["action"].publish(ints(layout(P.ACTION.format(1), 4), [run, *k, 1]))
        self.pubs["episode"].publish(floats(layout(P.EPISODE, 6),
                                            P.encode_episode(run, e, 7, 7.0, True, False)))
        bad = Float64MultiArray(data=[float(run), e, t + 1, 0, 0, 0, 0, 0, 0])  # an attacker's label
        bad.layout.dim = [MultiArrayDimension(label=FORGED, size=9, stride=9)]
        self.pubs["observation"].publish(bad)
        self.sent += 1


def run_with(ros, tmp_path, episodes: int, seed: int, during, run_id: int | None = None,
             lines: list[str] | None = None, timing: str = "lock_step"):
    """A pipeline run (namespace-less; lock-step unless ``timing`` says otherwise) while
    ``during()`` is called from the test's spinning thread; returns (run, log lines, pipeline);
    ``lines``: the list to log into."""
    lines = [] if lines is None else lines
    pipe = Pipeline(PRESET, episodes, seed, ros.ctx.get_domain_id(), log_dir=tmp_path / "log",
                    log=lines.append, stall_timeout=60, run_id=run_id,
                    # reports during the run: a node's last one, sent as it exits, may be lost
                    node_params={n: {"diagnostics_period": 0.2, "timing": timing}
                                 for n in ("env_bridge", "clustering", "actor_critic")})
    done = threading.Event()
    failed: list[BaseException] = []

    def spin() -> None:
        try:
            while not done.is_set():
                ros.spin()
                during()
        except BaseException as e:  # said by the test, not lost with the thread
            failed.append(e)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        run = pipe.run()
    finally:
        done.set()
        spinner.join()
    if failed:
        raise AssertionError("the test's spinning thread failed") from failed[0]
    return run, lines, pipe


@needs_named_senders  # Jazzy's rclpy does not say who sent a message (docs/ros.md)
def test_a_stranger_with_the_run_id_changes_nothing(ros, tmp_path):
    """Stray (0, 0) observations, garbage for the next steps, rewards inside reward_limit, TD
    errors and actions just ahead of the real ones, forged episode reports and a label holding a
    newline and ANSI codes, all with the run's id, hundreds of times: the run is exactly
    ``feast-rl train``'s, every node counts the stranger's messages ``foreign``, no forged line
    appears, and episodes.csv holds only the bridge's own episodes."""
    diag = Diag(ros)
    evil = Stranger(ros, run=424242)
    run, lines, pipe = run_with(ros, tmp_path, 40, 4, evil.attack, run_id=424242)
    # bursts of 26 messages each
    assert evil.sent > 20, (evil.sent, evil.run, diag.count, round(run.seconds, 1))
    ref = train(load_preset("cart_pole").with_seed(4), 40, 1).lengths[0]
    assert run.lengths == ref
    for node in ("/env_bridge", "/clustering", "/actor_critic"):
        assert diag.get(node, "foreign") > 0, (node, diag.last.get(node), diag.count, run.seconds)
        assert diag.get(node, "rejected") == 0 and diag.get(node, "conflicts") == 0
    assert diag.get("/clustering", "restarts") == 0 and diag.get("/actor_critic", "restarts") == 0
    print("reports", diag.count, "seconds", round(run.seconds, 1), "sent", evil.sent)
    assert pipe.foreign_episodes > 0
    assert not [x for x in lines if "[FATAL]" in x.split("]", 1)[-1][:12] or "forged line" in x]


@needs_named_senders
def test_a_stranger_in_free_running_mode_and_a_forged_env_info_change_nothing(ros, tmp_path):
    """Free-running, the same attack plus a forged ``env_info`` of the run (other actions and
    dimensions) mid-run: the loop messages are refused ``foreign`` by every node; the learners
    keep taking the bridge's steps (they used to stay at (0, 0) while the bridge stepped on
    stale actions); the forged set-up message, a second process claiming the bridge's role, is
    never followed (no restart, nothing rejected: its other dimensions are never read)."""
    diag = Diag(ros)
    evil = Stranger(ros, run=434343)
    forged = evil.node.create_publisher(String, "env_info", LATCHED_QOS)
    state = {"forged": 0}

    def attack() -> None:
        evil.attack()
        if state["forged"] < 3 and diag.get("/env_bridge", "steps") > 50:
            doc = {"run": 434343, "env_id": "CartPole-v1", "obs_dim": 2, "n_actions": [7],
                   "obs_low": None, "obs_high": None, "obs_names": None, "timing": "free_running"}
            forged.publish(String(data=json.dumps(doc)))
            state["forged"] += 1

    run, lines, pipe = run_with(ros, tmp_path, 40, 5, attack, run_id=434343,
                                timing="free_running")
    assert evil.sent > 20 and state["forged"] == 3, (evil.sent, state)
    assert len(run.lengths) == 40
    steps = diag.get("/env_bridge", "steps")
    for node in ("/env_bridge", "/clustering", "/actor_critic"):
        assert diag.get(node, "foreign") > 0, (node, diag.last.get(node))
        assert diag.get(node, "rejected") == 0, node
    print("conflicts", {n: diag.get(n, "conflicts") for n in ("/clustering", "/actor_critic")})
    for node in ("/clustering", "/actor_critic"):  # in step with the bridge, not at (0, 0)
        assert diag.get(node, "steps") > 0.8 * steps, (node, diag.get(node, "steps"), steps)
        assert diag.get(node, "restarts") == 0, node
    assert pipe.foreign_episodes > 0
    assert not [x for x in lines if "[FATAL]" in x.split("]", 1)[-1][:12] or "forged line" in x]


def _bridge_proc(tmp_path, domain: int, params: dict, log: str) -> subprocess.Popen:
    cmd = node_command("env_bridge", PRESET, {"seed": 9, "diagnostics_period": 0.2, **params})
    return subprocess.Popen(cmd, env=ros_env(tmp_path, domain), cwd=ROOT, start_new_session=True,
                            stdout=open(tmp_path / log, "w"), stderr=subprocess.STDOUT,
                            preexec_fn=die_with_parent)


# what the learners say of a second bridge (Jazzy: they cannot tell which process sent what)
LEARNERS_SAY = "two env_bridge processes" if SENDERS_NAMED else "two or more env_bridge processes"


def test_a_second_bridge_of_the_run_is_an_error_and_never_followed(ros, tmp_path):
    """A second env_bridge of the same run (a duplicated launch) that then stops: an ERROR that
    names both, from the bridges, the learners and the pipeline; each bridge reports as itself
    on /diagnostics; the run's own bridge is followed throughout, so the run is exactly
    ``feast-rl train``'s, and goes on after the second one stops."""
    diag: dict[int, dict] = {}

    def on_diag(msg) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if st.hardware_id == "/env_bridge":
                diag[int(values["pid"])] = {"level": st.level, "message": st.message,
                                            "name": st.name}

    from diagnostic_msgs.msg import DiagnosticArray

    ros.node("diag").create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    progress = Diag(ros)
    state: dict = {"second": None, "stopped": False}
    run_id = 424242

    def during() -> None:
        second = state["second"]
        if second is None and progress.get("/env_bridge", "episodes") >= 1:  # the run is bound
            state["second"] = _bridge_proc(tmp_path, ros.ctx.get_domain_id(), {"run_id": run_id},
                                           "second.log")
        elif second is not None and not state["stopped"] and second.pid in diag and \
                diag[second.pid]["level"] == b"\x02" and (not SENDERS_NAMED or (
                    any("another env_bridge of run" in x for x in lines) and
                    any(LEARNERS_SAY in x for x in lines))):
            # the second bridge, the pipeline and the learners have said so: it stops
            second.send_signal(signal.SIGINT)
            state["stopped"] = True

    lines: list[str] = []
    try:
        run, lines, _ = run_with(ros, tmp_path, 150, 6, during, run_id=run_id, lines=lines)
    finally:
        if state["second"] is not None:
            state["second"].send_signal(signal.SIGINT)
            state["second"].wait(20)
    assert state["stopped"], ("the second bridge, the pipeline or the learners never said so:"
                              f" {diag}; {[x for x in lines if 'ERROR' in x][:6]}")
    if SENDERS_NAMED:  # the learners never followed the second bridge: train's run exactly
        ref = train(load_preset("cart_pole").with_seed(6), 150, 1).lengths[0]
        assert run.lengths == ref
    else:  # Jazzy names no sender: the learners may follow the second bridge while it runs, and
        # come back to the run's own once it stops (it sends its env_info again): never a stall
        assert len(run.lengths) == 150 and run.exit_codes == {
            "env_bridge": 0, "clustering": 0, "actor_critic": 0}, run.exit_codes
    second = state["second"].pid
    assert "another env_bridge on these topics" in diag[second]["message"]
    assert f"pid {second}" in diag[second]["name"] and len(diag) == 2
    text = "\n".join(lines)
    if SENDERS_NAMED:  # (Jazzy: the learners say it on /diagnostics only)
        assert "another env_bridge of run 424242 on this domain" in text  # the pipeline
        assert f"pid {second}" in text and LEARNERS_SAY in text  # the learners
    log = (tmp_path / "second.log").read_text()
    assert "another env_bridge publishes env_info on these topics" in log


def test_the_stall_detector_watches_its_own_bridge_only(ros, tmp_path):
    """A second, free-running bridge of the run keeps stepping while the pipeline's own bridge
    is stopped (SIGSTOP): the pipeline sees its own bridge stall (it used to count the other's
    steps as progress and wait forever)."""
    run_id = 515151
    state: dict = {"second": None}
    progress = Diag(ros)
    bridges: list[tuple[float, int, str]] = []  # every bridge's reports: (time, pid, steps)

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.hardware_id == "/env_bridge":
                v = {kv.key: kv.value for kv in st.values}
                bridges.append((time.monotonic(), int(v["pid"]), v["steps"]))

    ros.node("bridges_watch").create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)

    def during() -> None:
        if state["second"] is None and progress.get("/env_bridge", "episodes") >= 1:
            state["second"] = _bridge_proc(tmp_path, ros.ctx.get_domain_id(), {
                "run_id": run_id, "timing": "free_running", "rate_hz": 50.0}, "second.log")
            state["stopped_at"] = time.monotonic() + 3
        elif state.get("stopped_at") and time.monotonic() > state["stopped_at"] and \
                "own" not in state:
            state["own"] = pipe_holder["pipe"].procs["env_bridge"].pid
            state["own_proc"] = pipe_holder["pipe"].procs["env_bridge"]
            state["own_proc"].send_signal(signal.SIGSTOP)
            state["stop_t"] = time.monotonic()

    pipe_holder: dict = {}
    lines: list[str] = []
    pipe = Pipeline(PRESET, 10**6, 1, ros.ctx.get_domain_id(), log_dir=tmp_path / "log",
                    log=lines.append, stall_timeout=8, run_id=run_id)
    pipe_holder["pipe"] = pipe
    done = threading.Event()
    spinner = threading.Thread(target=lambda: [(ros.spin(), during()) for _ in
                                               iter(done.is_set, True)])
    spinner.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(PipelineError, match="no progress for 8 s"):
            pipe.run()
    finally:
        done.set()
        spinner.join()
        if "own_proc" in state:
            state["own_proc"].send_signal(signal.SIGCONT)
        if state["second"] is not None:
            state["second"].send_signal(signal.SIGINT)
            state["second"].wait(20)
    assert "own" in state and time.monotonic() - t0 < 60
    # not vacuous: while the own bridge stood, the second one's reports came, with a step count
    # other than the own bridge's last (a detector taking every /env_bridge report as progress
    # would have been reset by them)
    own_steps = [s for t, pid, s in bridges if pid == state["own"] and t < state["stop_t"] + 1]
    theirs = [s for t, pid, s in bridges if pid == state["second"].pid and t > state["stop_t"]]
    assert own_steps and theirs and any(s != own_steps[-1] for s in theirs), (own_steps[-3:],
                                                                              theirs[:5])
