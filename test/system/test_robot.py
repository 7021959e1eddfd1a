"""A robot wired by parameters alone (config/robot_example.yaml and variants of it), against the
test robot ``feast_rl_ros/robots/pole_robot.py`` in a process of its own: every kind of episode
end is detected and the package's episodes are the robot's own, for a robot that publishes the
state its episode ends in and for one that does not; rewards and actions flow; the robot gets a
neutral command on SIGTERM and on a stalled learner; and wiring mistakes (a topic of another
type, a topic nobody publishes) are said in one line."""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, Int64MultiArray

from feast_rl_ros.nodes.common import LOOP_QOS
from feast_rl_ros.pipeline import Pipeline, PipelineError, die_with_parent
from test.rosutil import ROOT, Diag, node_proc, ros_env, stop

pytestmark = pytest.mark.ros
EXAMPLE = ROOT / "config" / "robot_example.yaml"
NS = "agent"


def variant(tmp_path: Path, **bridge: object) -> Path:
    """config/robot_example.yaml with some env_bridge settings changed (None: removed)."""
    doc = yaml.safe_load(EXAMPLE.read_text())
    params = doc["/**/env_bridge"]["ros__parameters"]
    for k, v in bridge.items():
        if v is None:
            params.pop(k, None)
        else:
            params[k] = v
    f = tmp_path / "robot.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


class Robot:
    """The test robot in its own process; ``lengths``/``commands`` from what it prints at exit."""

    def __init__(self, tmp_path: Path, domain: int, *args: str) -> None:
        self.log = tmp_path / "robot.log"
        self.fh = open(self.log, "w")  # noqa: SIM115 - closed in stop()
        # 20 Hz: a control period of 50 ms, room for a loaded 2-core machine
        self.p = subprocess.Popen([sys.executable, "-m", "feast_rl_ros.robots.pole_robot",
                                   "--rate", "20", *args], env=ros_env(tmp_path, domain), stdout=self.fh,
                                  stderr=subprocess.STDOUT, start_new_session=True,
                                  preexec_fn=die_with_parent)

    def stop(self) -> str:
        self.p.send_signal(signal.SIGINT)
        self.p.wait(timeout=20)
        self.fh.close()
        return self.log.read_text()

    @staticmethod
    def parse(text: str) -> tuple[list[int], int, int]:
        lengths = [int(x) for x in re.search(r"LENGTHS \[([^\]]*)\]", text).group(1).split(",")
                   if x.strip()]
        m = re.search(r"COMMANDS (\d+) NEUTRAL (\d+)", text)
        return lengths, int(m.group(1)), int(m.group(2))

    @staticmethod
    def reset_late_ms(text: str) -> list[float]:
        """How late (ms after it was sent) the robot acted on each reset topic message."""
        found = re.search(r"RESET_LATE_MS \[([^\]]*)\]", text)
        return [float(x) for x in found.group(1).split(",") if x.strip()] if found else []

    @staticmethod
    def value(text: str, key: str) -> int:
        return int(re.search(rf"{key} (\d+)", text).group(1))


def run_pipeline(tmp_path: Path, params: Path, episodes: int, domain: int, *robot_args: str,
                 node_params: dict | None = None, ros=None, during=None):
    """A pipeline run (in the namespace NS) against a fresh robot; ``ros``: a test context to
    spin meanwhile (its subscriptions see the run); ``during(robot)``: done in a thread of its
    own while the run goes on (what it raises fails the test)."""
    import threading

    robot = Robot(tmp_path, domain, *robot_args)
    lines: list[str] = []
    pipe = Pipeline(params, episodes, 0, domain, node_params=node_params, log_dir=tmp_path / "log",
                    log=lines.append, stall_timeout=40, namespace=NS, episode_timeout=40)
    done = threading.Event()
    spinner = threading.Thread(target=lambda: [ros.spin() for _ in iter(done.is_set, True)]) \
        if ros is not None else None
    failed: list[BaseException] = []

    def act() -> None:
        try:
            during(robot)
        except BaseException as exc:  # re-raised in the test's thread
            failed.append(exc)
    actor = threading.Thread(target=act) if during is not None else None
    for t in (spinner, actor):
        if t is not None:
            t.start()
    error: PipelineError | None = None
    try:
        run = pipe.run()
    except PipelineError as exc:
        error = exc
    finally:
        if actor is not None:
            actor.join()
        done.set()
        if spinner is not None:
            spinner.join()
        text = robot.stop()
    if error is not None:  # what the nodes, the robot and the test's own thread saw
        raise PipelineError(f"{error}; their last lines:\n" + "\n".join(lines[-40:])
                            + f"\nduring the run: {failed!r}\nthe robot's last lines:\n"
                            + "\n".join(text.splitlines()[-12:])) from None
    if failed:
        raise failed[0]
    assert run.exit_codes == {"env_bridge": 0, "clustering": 0, "actor_critic": 0}, lines
    return run, Robot.parse(text), lines


def aligned(sub: list[int], seq: list[int], slack: tuple[int, int | list[int]], skips: int = 0
            ) -> int | None:
    """``sub`` is a run of ``seq`` with at most ``skips`` of its episodes left out (the robot's
    episodes none of whose states the bridge got: ``ends_merged``), each ``a`` of ``sub`` within
    ``b + slack[0] <= a <= b + slack[1]`` of its ``b`` (``slack[1]`` one number, or one per
    episode of ``sub``): the fewest steps ``sub`` is short of the episodes it matched (None: no
    such run)."""
    from functools import cache

    upper = slack[1] if isinstance(slack[1], list) else [slack[1]] * len(sub)

    @cache
    def short(j: int, k: int, left: int) -> float:
        if j == len(sub):
            return 0
        if k == len(seq):
            return float("inf")
        best = float("inf")
        if seq[k] + slack[0] <= sub[j] <= seq[k] + upper[j]:
            best = seq[k] - sub[j] + short(j + 1, k + 1, left)
        if left and j:
            best = min(best, short(j, k + 1, left - 1))
        return best

    found = min((short(0, i, skips) for i in range(len(seq))), default=float("inf"))
    return None if found == float("inf") else int(found)


# The robot publishes its start state and then a state per step; its end goes with (or, for a
# robot that does not publish its final state, instead of) the state it ends: our episodes are
# the robot's own, step for step, except for a state the bridge never got (a busy machine's
# best-effort sensor queue; counted `lost`, a step fewer each).  After a reset topic the agent
# waits reset_settle (0.15 s: 3 of the robot's steps at 20 Hz) before it takes a state as the
# next episode's first; after a reset service it waits for the answer, which a busy bridge may
# handle after the robot's first new states (skipped: a state before the answer may be stale).
@pytest.mark.parametrize("case, bridge, robot_args, slack", [
    # the example: the fall from the reward (== 0), the time limit from episode_done (truncated)
    ("reward condition", {}, (), (0, 0)),
    ("any message on an event topic (Int32)", {"end_reward": None, "end_topic_kind": "terminated"},
     (), (0, 0)),
    ("a Bool terminal topic", {"end_reward": None, "end_topic": None, "terminal_topic": "/fallen"},
     ("--bool",), (0, 0)),
    ("no final state: the reward and the event end it", {"final_state": "not_published"},
     ("--final-state", "no"), (0, 0)),
    ("no final state: only the event ends it", {"final_state": "not_published", "end_reward": None,
                                                "end_topic_kind": "terminated"},
     ("--final-state", "no"), (0, 0)),
    ("a reset topic", {"reset_topic": "/reset", "reset_settle": 0.15}, ("--reset", "topic"), (-5, 0)),
    ("a reset service", {"reset_service": "/reset_robot"}, ("--reset", "service"), (-3, 0)),
])
def test_episode_ends_from_what_the_robot_publishes(ros, tmp_path, case, bridge, robot_args, slack):
    params = variant(tmp_path, **bridge)
    diag = Diag(ros)
    # the bridge's lost and ends_merged counts while episode 0 ran (start-up: not compared)
    before = {"lost": 0, "ends_merged": 0}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            v = {kv.key: kv.value for kv in st.values}
            if st.hardware_id == f"/{NS}/env_bridge" and v.get("episodes") == "0":
                before.update({k: int(float(v.get(k, 0))) for k in before})

    ros.node("lost_watch").create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    run, (robot_lengths, commands, neutral), _ = run_pipeline(
        tmp_path, params, 6, ros.ctx.get_domain_id(), *robot_args, ros=ros)
    ours = run.lengths[1:]  # the first episode started wherever the robot was
    if "reset_settle" in bridge:  # a robot (starved by a busy machine) that acted on a reset
        # later than reset_settle sent states of before it that the bridge took as the next
        # episode's: as many steps too many as it sent meanwhile (at 20 Hz), and no more.  The
        # k-th reset opens episode k (the first one goes before episode 0)
        late = Robot.reset_late_ms((tmp_path / "robot.log").read_text())
        if len(late) < len(run.lengths):  # a reset not paired (not seen): the latest for all
            late = [max(late, default=0.0)] * len(run.lengths)
        extra = [math.ceil(max(0.0, ms / 1e3 - bridge["reset_settle"]) * 20)
                 for ms in late[1:len(run.lengths)]]
        slack = (slack[0], [slack[1] + e for e in extra])
        print(f"{case}: the robot acted on the resets {late} ms after they were sent")
    # the robot's states the bridge says it never got (a busy machine's best-effort queue) in
    # the episodes compared: each makes one episode a step shorter, and no more than that
    lost = max(0, int(diag.get(f"/{NS}/env_bridge", "lost")) - before["lost"])
    merged = max(0, int(diag.get(f"/{NS}/env_bridge", "ends_merged")) - before["ends_merged"])
    assert int(diag.get(f"/{NS}/env_bridge", "lost_signals")) == 0  # reliable: none lost
    short = aligned(ours, robot_lengths, (slack[0] - lost, slack[1]), merged)
    print(f"{case}: lost {lost} merged {merged} (before {before}); ours {run.lengths};"
          f" robot {robot_lengths}")
    assert short is not None, (case, run.lengths, str(robot_lengths), lost, merged)
    # steps fewer than the robot's, over the episodes compared
    assert short <= lost - slack[0] * len(ours), (case, "steps missing beyond the states lost",
                                                  short, lost)
    assert all(r > 0 for r in run.returns[1:]), run.returns  # the rewards arrive, not zeros
    assert commands > len(run.lengths) and neutral >= len(run.lengths) - 1  # a stop at each end


def test_episode_ends_from_observation_bounds_and_a_step_limit(ros, tmp_path):
    """Ends the robot knows nothing of: a dimension leaving bounds (checked on every observation
    the agent got: inside until the final one), and a step limit (every episode 5 steps)."""
    from std_msgs.msg import Float64MultiArray

    from feast_rl_ros.nodes.common import LOOP_QOS

    seen: list[list[float]] = []
    me = ros.node("obs_watch")
    me.create_subscription(Float64MultiArray, f"/{NS}/observation", lambda m: seen.append(
        list(m.data)), LOOP_QOS)
    bounds = {"end_observation": "[{dim: pole_hinge.position, low: -0.05, high: 0.05}]",
              "end_reward": None, "end_topic": None}
    run, _, _ = run_pipeline(tmp_path, variant(tmp_path, **bounds), 10, ros.ctx.get_domain_id(),
                             ros=ros)
    assert len(run.lengths) == 10
    for _, _, _, term, trunc, *x in seen:  # run, episode, step, flags, x[4]
        assert (abs(x[2]) > 0.05) == bool(term) and not trunc, (term, x)
    # the watcher may discover the bridge only after its first episodes (a loaded machine:
    # short episodes go fast); every episode it saw begin, it sees end, at the bounds
    begun = {int(o[1]) for o in seen if o[2] == 0}
    ended = {int(o[1]) for o in seen if o[3]}
    assert begun and begun <= ended, (sorted(begun), sorted(ended))
    limit = {"max_episode_steps": 5, "end_reward": None, "end_topic": None}
    run, _, _ = run_pipeline(tmp_path, variant(tmp_path, **limit), 6, ros.ctx.get_domain_id())
    assert run.lengths == [5] * 6


class CommandWatch:
    """The commands on the robot's /cmd_vel, as the robot sees them, with their arrival times
    (``at``, this process's monotonic clock) and the times the bridge sent them (``sent``, from
    the message info: a loaded test process takes them late, the bridge's timing is in ``sent``)."""

    def __init__(self, ros) -> None:
        self.got: list[Twist] = []
        self.at: list[float] = []
        self.sent: list[float] = []
        self.seq: list[int] = []  # the publisher's sequence numbers: a gap is a command not seen
        self.node = ros.node("cmd_watch")
        self.node.create_subscription(Twist, "/cmd_vel", self._on, 50)

    def _on(self, m: Twist, info) -> None:
        self.got.append(m)
        self.at.append(time.monotonic())
        self.sent.append(info["source_timestamp"] * 1e-9)
        self.seq.append(info.get("publication_sequence_number") or 0)

    @staticmethod
    def zero(m: Twist) -> bool:
        return not any((m.linear.x, m.linear.y, m.linear.z, m.angular.x, m.angular.y, m.angular.z))

    def learned(self, since: int = 0) -> int:
        return sum(not self.zero(m) for m in self.got[since:])


class InStep:
    """The bridge's observations and actor_critic's actions as (the time their publisher sent
    them, (episode, step)): when the learner first answered a step that the bridge sent after a
    given moment, on the publishers' own clocks (a loaded test process takes them late)."""

    def __init__(self, ros) -> None:
        self.obs: list[tuple[float, tuple[int, int]]] = []
        self.acts: list[tuple[float, tuple[int, int]]] = []
        node = ros.node("in_step_watch")
        node.create_subscription(Float64MultiArray, f"/{NS}/observation",
                                 lambda m, info: self._on(self.obs, m, info), LOOP_QOS)
        node.create_subscription(Int64MultiArray, f"/{NS}/action",
                                 lambda m, info: self._on(self.acts, m, info), LOOP_QOS)

    @staticmethod
    def _on(into: list, m, info) -> None:
        into.append((info["source_timestamp"] * 1e-9, (int(m.data[1]), int(m.data[2]))))

    def answered_after(self, wall: float) -> float | None:
        """When actor_critic sent the action of a step the bridge sent after ``wall``."""
        fresh = {k for t, k in self.obs if t > wall}
        return next((t for t, k in self.acts if t > wall and k in fresh), None)


def _nodes(tmp_path: Path, domain: int, params: Path) -> dict[str, subprocess.Popen]:
    env = ros_env(tmp_path, domain)
    procs = {}
    for n in ("env_bridge", "clustering", "actor_critic"):
        p = node_proc(n, env, params, {"diagnostics_period": 0.2}, tmp_path / f"{n}.log")
        procs[n] = p
    return procs


def test_a_simulator_faster_than_the_wall_runs_the_nodes_on_its_clock(ros, tmp_path):
    """A robot on its own ``/clock`` at 5 x the wall (20 steps per simulated second, 100 per
    wall second) and the nodes with ``use_sim_time``: the package's episodes are still the
    robot's own, step for step, and the watchdog counts simulated seconds: with the simulator
    paused (SIGSTOP: its clock stands) for three times action_timeout of the wall, no neutral
    command goes out (a wall-clock watchdog would send one after 0.5 s), and the run goes on."""
    diag = Diag(ros)
    watch = CommandWatch(ros)
    paused: dict[str, object] = {}

    def pause(robot: Robot) -> None:
        from test.rosutil import wait_for

        wait_for(lambda: watch.learned() > 30, 90, what="the learner driving the robot")
        robot.p.send_signal(signal.SIGSTOP)
        t0, n = time.time(), len(watch.got)
        end = time.monotonic() + 1.5  # a stretch of wall time: what matters is what happens in it
        wait_for(lambda: time.monotonic() >= end, 5, what="1.5 s")
        t1 = time.time()
        robot.p.send_signal(signal.SIGCONT)
        # an episode end already on its way may still stop the robot at once; later, until the
        # simulation goes on again, nothing
        m = len(watch.got)
        wait_for(lambda: watch.learned(m) > 20, 30, what="commands again after the pause")
        paused["zeros"] = [round(watch.sent[i] - t0, 2) for i in range(n, len(watch.got))
                           if CommandWatch.zero(watch.got[i]) and t0 + 0.3 < watch.sent[i] < t1]

    sim = {n: {"use_sim_time": True} for n in ("env_bridge", "clustering", "actor_critic")}
    run, (robot_lengths, _, _), _ = run_pipeline(
        tmp_path, variant(tmp_path), 40, ros.ctx.get_domain_id(), "--clock", "5",
        node_params=sim, ros=ros, during=pause)
    assert paused["zeros"] == [], f"neutral commands while the simulation stood: {paused}"
    ours = run.lengths[1:]  # the first episode started wherever the robot was
    lost = int(diag.get(f"/{NS}/env_bridge", "lost"))
    merged = int(diag.get(f"/{NS}/env_bridge", "ends_merged"))
    print(f"5 x: lost {lost} merged {merged}; ours {run.lengths}; robot {robot_lengths}")
    assert aligned(ours, robot_lengths, (-lost, 0), merged) is not None, \
        f"ours {run.lengths} robot {robot_lengths} lost {lost} merged {merged}"
    assert all(r > 0 for r in run.returns[1:]), run.returns


def _node(n: str, tmp_path: Path, env: dict, params: Path, log: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", f"feast_rl_ros.nodes.{n}", "--ros-args", "-r", f"__ns:=/{NS}",
         "--params-file", str(params), "-p", "diagnostics_period:=0.2", *extra], env=env,
        stdout=open(tmp_path / log, "w"), stderr=subprocess.STDOUT, cwd=ROOT,
        start_new_session=True, preexec_fn=die_with_parent)


def end_run(procs: dict[str, subprocess.Popen], robot: Robot) -> str:
    """The nodes (continued first, should a test have left one stopped) and the robot stopped;
    returns the robot's output (``Robot.value(text, "LAST_NEUTRAL")``: its last command)."""
    for p in procs.values():
        p.send_signal(signal.SIGCONT)
    stop(list(procs.values()))
    return robot.stop()


def test_a_paused_learner_heals_and_the_robot_never_moves_on_a_stale_command(ros, tmp_path):
    """The shipped free-running robot example: a learner paused for 10 s (a GC pause, a swap
    storm) stops the robot within action_timeout of its last command and drives it again within
    2 s of its return (it used to refuse every later step as 'jumps 50 episodes ahead' for
    good); SIGINT and SIGTERM of env_bridge end with the neutral command, acknowledged (the
    robot's own last command), and a restarted bridge is followed by the learners."""
    domain = ros.ctx.get_domain_id()
    params = variant(tmp_path)
    timeout = yaml.safe_load(params.read_text())["/**/env_bridge"]["ros__parameters"][
        "action_timeout"]
    robot = Robot(tmp_path, domain)
    watch = CommandWatch(ros)
    in_step = InStep(ros)
    diag = Diag(ros)
    env = ros_env(tmp_path, domain)
    run_id = ("-p", "run_id:=4242")  # a restarted bridge goes on with the run of the learners
    procs = {n: _node(n, tmp_path, env, params, f"{n}.log", *run_id)
             for n in ("env_bridge", "clustering", "actor_critic")}
    text = ""
    try:
        ros.wait(lambda: watch.learned() > 30, 60, what="the learner driving the robot")
        # QoS from the publisher: the robot's reward and episode_done are reliable, its
        # joint_states best-effort; the bridge subscribes each as its publisher offers
        probe = ros.node("qos_probe")
        for topic, want in (("/reward", ReliabilityPolicy.RELIABLE),
                            ("/episode_done", ReliabilityPolicy.RELIABLE),
                            ("/joint_states", ReliabilityPolicy.BEST_EFFORT)):
            subs = [i for i in probe.get_subscriptions_info_by_topic(topic)
                    if i.node_name == "env_bridge" and i.node_namespace == f"/{NS}"]
            assert [i.qos_profile.reliability for i in subs] == [want], (topic, subs)
        for learner, pause in (("actor_critic", 10.0), ("clustering", 5.0)):
            episodes = diag.get(f"/{NS}/env_bridge", "episodes")
            procs[learner].send_signal(signal.SIGSTOP)  # a paused learner
            paused, paused_wall = time.monotonic(), time.time()
            n = len(watch.got)
            ros.wait(lambda n=n: any(CommandWatch.zero(m) for m in watch.got[n:]), 10,
                     what="the watchdog's neutral command")
            last = max((i for i, m in enumerate(watch.got) if not CommandWatch.zero(m)), default=0)
            stopped = next(i for i in range(last, len(watch.got)) if CommandWatch.zero(watch.got[i]))
            late = watch.sent[stopped] - watch.sent[last]  # the bridge's clock: when it sent them
            if late >= timeout + 0.5:  # what the bridge saw of it, for the failure's reader
                name = f"/{NS}/env_bridge"  # a report sent after the neutral command
                seen = diag.count.get(name, 0)
                ros.wait(lambda name=name, seen=seen: diag.count.get(name, 0) >= seen + 2, 5,
                         what="a fresh report")
                said = {k: diag.last.get(name, {}).get(k)  # as reported (a name is no number)
                        for k in ("watchdog_late_s", "executor_gap_s", "unanswered_s", "neutral",
                                  "slowest_callback", "slowest_callback_s", "stalls", "stall_s",
                                  "stall_cpu_s", "stall_wait_s", "stall_in")}
                times = [round(t - watch.sent[last], 3) for t in watch.sent[last - 3:stopped + 2]]
                log = (tmp_path / "env_bridge.log").read_text(errors="replace").splitlines()[-12:]
                raise AssertionError(f"stopped {late:.2f} s after the last command (sent at"
                                     f" {watch.sent[last]:.3f}); bridge: {said}; send times around"
                                     f" it: {times}; their sequence numbers:"
                                     f" {watch.seq[last - 3:stopped + 2]}; the bridge's log ends:\n"
                                     + "\n".join(log))
            ros.wait(lambda paused=paused, pause=pause: time.monotonic() - paused > pause, pause + 2)
            # actions the learner sent before it stopped may still be taken (a busy bridge takes
            # them late); later, while it is paused, the robot gets no learned command
            moved = [round(watch.sent[i] - paused_wall, 2) for i in range(stopped, len(watch.got))
                     if not CommandWatch.zero(watch.got[i])
                     and watch.sent[i] > paused_wall + timeout + 0.5]
            assert moved == [], f"moved on while the learner was paused: {moved} s after SIGSTOP"
            assert diag.get(f"/{NS}/env_bridge", "episodes") > episodes  # the robot went on
            back, back_wall = time.monotonic(), time.time()  # before: a late reading would
            procs[learner].send_signal(signal.SIGCONT)      # shorten what is measured
            n = len(watch.got)
            ros.wait(lambda n=n: watch.learned(n) > 10, 30,
                     what=f"commands again once {learner} is back")
            ros.wait(lambda b=back_wall: in_step.answered_after(b) is not None, 10,
                     what=f"an action for a fresh step once {learner} is back")
            healed = in_step.answered_after(back_wall) - back_wall
            first = next(i for i in range(n, len(watch.got)) if not CommandWatch.zero(watch.got[i]))
            print(f"{learner} paused {pause:g} s: in step again {healed:.2f} s after SIGCONT"
                  f" (an action for a step sent after it), learned commands seen here"
                  f" {watch.at[first] - back:.2f} s after it")
            assert healed <= 2.0, f"in step again only {healed:.2f} s after SIGCONT"
        for node in ("clustering", "actor_critic"):
            assert diag.get(f"/{NS}/{node}", "rejected") == 0, diag.last.get(f"/{NS}/{node}")
        assert stop([procs["env_bridge"]]) == [0]  # SIGINT: a neutral command on the way out
        ros.wait(lambda: CommandWatch.zero(watch.got[-1]), 10, what="the neutral command on exit")
        n = len(watch.got)
        procs["env_bridge"] = _node("env_bridge", tmp_path, env, params, "env_bridge2.log", *run_id)
        ros.wait(lambda: watch.learned(n) > 10, 60, what="a new bridge driving the robot")
        procs["env_bridge"].send_signal(signal.SIGTERM)
        assert procs["env_bridge"].wait(20) == 0
        ros.wait(lambda: CommandWatch.zero(watch.got[-1]), 10, what="the neutral command on SIGTERM")
    finally:
        text = end_run(procs, robot)
    assert Robot.value(text, "LAST_NEUTRAL") == 1, "the robot's last command was not the neutral one"


@pytest.mark.parametrize("bridge, fragment", [
    ({"reward_adapter": "float64"}, "reward topic '/reward' is std_msgs/msg/Float32 on the ROS graph,"
     " but the adapter expects std_msgs/msg/Float64: no step is taken"),
    ({"terminal_topic": "/episode_done"}, "terminal topic '/episode_done' is std_msgs/msg/Int32 on"
     " the ROS graph, but the adapter expects std_msgs/msg/Bool"),
    ({"end_topic": "/nobody_publishes_this", "topic_timeout": 1.0},
     "end topic '/nobody_publishes_this': no publisher after 1 s"),
])
def test_wiring_mistakes_are_one_clear_line(ros, tmp_path, bridge, fragment):
    domain = ros.ctx.get_domain_id()
    params = variant(tmp_path, **bridge)
    robot = Robot(tmp_path, domain)
    me = ros.node("wiring_watch")
    lines: list[str] = []
    diag: dict[str, str] = {}
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    me.create_subscription(Log, "/rosout", lambda m: lines.append(m.msg)
                           if m.level >= Log.WARN else None, qos)

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.hardware_id == f"/{NS}/env_bridge":
                diag["level"], diag["message"] = st.level, st.message

    me.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    proc = subprocess.Popen([sys.executable, "-m", "feast_rl_ros.nodes.env_bridge", "--ros-args",
                             "-r", f"__ns:=/{NS}", "--params-file", str(params), "-p",
                             "diagnostics_period:=0.2"], env=ros_env(tmp_path, domain), cwd=ROOT,
                            stdout=open(tmp_path / "bridge.log", "w"),  # noqa: SIM115
                            stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=die_with_parent)
    try:
        ros.wait(lambda: any(fragment in x for x in lines), 30, what=f"the line {fragment!r}")
        assert sum(fragment in x for x in lines) == 1  # once, not every check
        level = b"\x01" if "no publisher" in fragment else b"\x02"  # a mismatch stops the steps
        ros.wait(lambda: diag.get("level") == level and fragment in diag.get("message", ""), 10,
                 what="the problem on /diagnostics")
    finally:
        stop([proc])
        robot.stop()


@pytest.mark.parametrize("bridge, robot_args, fragment", [
    ({"reset_service": "/reset_robot", "reset_timeout": 1.0}, ("--reset", "service", "--no-answer"),
     "reset service '/reset_robot' did not answer within 1 s; calling it again"),
    ({"reset_topic": "/nobody_resets", "reset_timeout": 1.0}, (),
     "reset topic '/nobody_resets': nobody subscribes to it"),
])
def test_a_reset_that_never_happens_is_said_and_tried_again(ros, tmp_path, bridge, robot_args,
                                                            fragment):
    """A reset service that never answers, a reset topic nobody subscribes to: a WARN, the
    status on /diagnostics, the reset tried again every reset_timeout, and no episode starts on
    a robot that was not reset (it used to wait in silence, /diagnostics OK)."""
    domain = ros.ctx.get_domain_id()
    params = variant(tmp_path, **bridge)
    robot = Robot(tmp_path, domain, *robot_args)
    diag = Diag(ros)
    lines: list[str] = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ros.node("reset_watch").create_subscription(Log, "/rosout", lambda m: lines.append(m.msg)
                                                if m.level >= Log.WARN else None, qos)
    env = ros_env(tmp_path, domain)
    procs = [_node(n, tmp_path, env, params, f"{n}.log")
             for n in ("env_bridge", "clustering", "actor_critic")]
    bridge_id = f"/{NS}/env_bridge"
    try:
        ros.wait(lambda: any(fragment in x for x in lines), 60, what=f"the line {fragment!r}")
        ros.wait(lambda: diag.get(bridge_id, "reset_retries") >= 3, 30, what="three retries")
        status = diag.last[bridge_id]
        assert any(fragment in v for k, v in status.items() if k.startswith("problem"))
        assert sum(fragment in x for x in lines) == 1  # said once, counted every time
        assert diag.get(bridge_id, "episodes") == 0 and diag.get(bridge_id, "steps") == 0
    finally:
        stop(procs)
        text = robot.stop()
    if "--no-answer" in robot_args:
        assert Robot.value(text, "RESET_CALLS") >= 3
