"""Faults with real node processes: a learner SIGKILLed in the middle of an episode resumes from
its last checkpoint and loses at most ``checkpoint_every`` episodes of learning; SIGTERM of any
node (and of ``feast-rl pipeline``) saves the state and leaves no process; nodes started in any
order wait for their peers and then learn without manual steps."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Float64MultiArray

from feast_rl_ros.core.checkpoint import load_arrays, load_with_fallback
from feast_rl_ros.nodes.common import EPISODE_QOS
from feast_rl_ros.pipeline import die_with_parent, node_command
from test.rosutil import ROOT, alive, domain_node_pids, ros_env, session_pids, stop, wait_for

pytestmark = pytest.mark.ros

NODES = ("env_bridge", "clustering", "actor_critic")
PRESET = ROOT / "config" / "cart_pole.yaml"
SEED = 3
EPISODE_KEY = {"clustering": "episode", "actor_critic": "ac.episode"}  # schedule episode arrays


class Watch:
    """What a test sees of the pipeline: the ``episode`` topic and ``/diagnostics`` of each node
    (every report, in order)."""

    def __init__(self, ros) -> None:
        self.ros = ros
        self.episodes: dict[int, int] = {}  # episode index -> length
        self.reports: dict[str, list[tuple[str, dict[str, str]]]] = {}  # node -> (message, values)
        node = ros.node("fault_watcher")
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        node.create_subscription(Float64MultiArray, "episode", self._on_episode, EPISODE_QOS)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            self.reports.setdefault(st.hardware_id.lstrip("/"), []).append(
                (st.message, {kv.key: kv.value for kv in st.values}))

    def _on_episode(self, msg) -> None:
        self.episodes[int(msg.data[1])] = int(msg.data[2])  # run, episode, length, ...

    def last(self, node: str) -> tuple[str, dict[str, str]]:
        return (self.reports.get(node) or [("", {})])[-1]

    def value(self, node: str, key: str) -> float:
        return float(self.last(node)[1].get(key, -1))

    def count(self, node: str, message: str) -> int:
        """Reports of ``node`` whose message is ``message`` (or starts with it, for a ``...``)."""
        if message.endswith("..."):
            return sum(m.startswith(message[:-3]) for m, _ in self.reports.get(node, []))
        return sum(m == message for m, _ in self.reports.get(node, []))

    def stalled(self, node: str, since: int = 0) -> bool:
        """No step between its last two reports (both after the first ``since``), and the step was
        sent again meanwhile: the bridge waits for an action that does not come."""
        last = self.reports.get(node, [])[since:][-2:]
        return len(last) == 2 and last[0][1]["steps"] == last[1][1]["steps"] \
            and int(last[1][1]["resent"]) > int(last[0][1]["resent"])

    def top(self) -> int:
        """The highest episode index announced so far (-1: none)."""
        return max(self.episodes, default=-1)

    def wait(self, cond, timeout: float, what: str) -> None:
        try:
            self.ros.wait(cond, timeout, what)
        except AssertionError as exc:
            raise AssertionError(f"{exc}; episodes {len(self.episodes)}, last reports "
                                 f"{ {n: self.last(n) for n in self.reports} }") from None


class Nodes:
    """The node processes of one test, each with its parameters and its log file(s)."""

    def __init__(self, tmp: Path, domain: int, **extra: dict[str, object]) -> None:
        self.tmp = tmp
        self.env = ros_env(tmp, domain)
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        self.remaps: dict[str, dict[str, str]] = {}
        self.gated: dict[str, Path] = {}  # node -> its gate's folder (run through gated_node.py)
        self.params = {n: {"seed": SEED, "diagnostics_period": 0.2,
                           "checkpoint_path": str(tmp / f"{n}.npz"), **extra.get(n, {})}
                       for n in NODES}
        self.params["env_bridge"].setdefault("action_timeout", 0.3)

    def ckpt(self, name: str) -> Path:
        return Path(str(self.params[name]["checkpoint_path"]))

    def start(self, *names: str) -> None:
        for n in names:
            k = sum(1 for p in self.tmp.glob(f"{n}*.log"))
            self.logs[n] = self.tmp / f"{n}{k or ''}.log"
            cmd = node_command(n, PRESET, self.params[n])
            env = self.env
            if n in self.gated:  # the same node, its loop input through a gate of its own
                cmd[1:3] = [str(GATED_NODE), n]
                env = {**self.env, "FEAST_GATE_DIR": str(self.gated[n])}
            for a, b in self.remaps.get(n, {}).items():
                cmd += ["-r", f"{a}:={b}"]
            with open(self.logs[n], "w") as log:
                self.procs[n] = subprocess.Popen(cmd, env=env, stdout=log,
                                                 stderr=subprocess.STDOUT, cwd=ROOT,
                                                 start_new_session=True, preexec_fn=die_with_parent)

    def log(self, name: str) -> str:
        return self.logs[name].read_text()

    def stop(self) -> dict[str, int]:
        names = list(self.procs)
        return dict(zip(names, stop([self.procs[n] for n in names]), strict=True))

    def all_logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in sorted(self.tmp.glob("*.log")))


def _saved_episodes(name: str, path: Path) -> int:
    """Episodes of learning in a node's checkpoint (the env_bridge: the next episode's index)."""
    arrays, meta = load_arrays(path)
    if name == "env_bridge":
        return int(meta["episode"])
    return int(arrays[EPISODE_KEY[name]][0])


# -- 1. SIGKILL in the middle of an episode ------------------------------------------------------

GATED = ("clustering", "actor_critic")
GATED_NODE = Path(__file__).with_name("gated_node.py")


class Gate:
    """The fault gate inside a learner's own process (``gated_node.py``): once armed, the
    learner's loop input (``observation`` for clustering, ``reward`` for actor_critic) is held
    from the first step the rule picks, so the learner can be killed at a known step, having
    learned everything before it and nothing of it.  Steps sent while held are lost, as they
    would be with the dead process; the bridge sends its current step again.  (A relay in a
    process of its own cannot do this: the learner takes loop messages only from its peers.)"""

    def __init__(self, tmp: Path, learner: str) -> None:
        self.dir = tmp / f"gate_{learner}"
        self.dir.mkdir(exist_ok=True)

    def arm(self, from_episode: int, ended: bool, min_step: int = 0) -> None:
        """Hold from the first step of episode >= ``from_episode`` (and step >= ``min_step``)
        that ends its episode (``ended``) or does not."""
        self.disarm()
        tmp = self.dir / "rule.tmp"
        tmp.write_text(json.dumps({"from_episode": from_episode, "ended": ended,
                                   "min_step": min_step}))
        tmp.replace(self.dir / "rule.json")

    def disarm(self) -> None:
        """No rule (a node started now passes everything)."""
        for f in ("rule.json", "held.json"):
            (self.dir / f).unlink(missing_ok=True)

    @property
    def held(self) -> tuple[int, int] | None:
        f = self.dir / "held.json"
        return tuple(json.loads(f.read_text())) if f.exists() else None


def _gated_nodes(ros, tmp_path, every: int) -> tuple[Watch, Nodes, dict[str, Gate]]:
    w = Watch(ros)
    gates = {n: Gate(tmp_path, n) for n in GATED}
    nodes = Nodes(tmp_path, ros.ctx.get_domain_id(),
                  **{n: {"checkpoint_every": every} for n in NODES})
    for n in GATED:
        nodes.gated[n] = gates[n].dir
    nodes.start(*NODES)
    return w, nodes, gates


def _kill_and_restart(w: Watch, nodes: Nodes, gate: Gate, victim: str, at_end: bool,
                      every: int) -> tuple[int, int]:
    """SIGKILL ``victim`` 3 steps into an episode (or before it learned an episode's final step)
    at least 3 episodes into the run and 1 after the last restart; report and check what it
    lost, restart it.  Returns (episodes the bridge had completed, episodes in the checkpoint)."""
    first = max(3, w.top() + 2)
    if at_end:
        gate.arm(first, ended=True)
    else:
        gate.arm(first, ended=False, min_step=3)
    w.wait(lambda: gate.held is not None, 60, f"{victim}'s input to reach episode {first}")
    held = gate.held
    p = nodes.procs[victim]
    p.kill()
    assert p.wait(timeout=10) == -signal.SIGKILL
    gate.disarm()
    # the loop stalls at the step the dead node did not answer: the bridge sends it again
    n = len(w.reports.get("env_bridge", []))
    w.wait(lambda: w.stalled("env_bridge", n), 30, "the bridge to stall after the kill")
    stalled_at, bridge = w.last("env_bridge")
    done = int(bridge["episodes"])  # episodes the env had completed when the node died
    arrays, _, used = load_with_fallback(nodes.ckpt(victim))
    saved = int(arrays[EPISODE_KEY[victim]][0])
    print(f"\nSIGKILL {victim} at step {held}{' (final step)' if at_end else ''}: bridge"
          f" {stalled_at!r}, {done} episode(s) completed; checkpoint {used.name}: {saved};"
          f" learning lost: {done - saved} episode(s) (checkpoint_every {every})")
    assert saved >= 3
    assert 0 <= done - saved <= every  # the bound
    assert done - saved == (1 if at_end else 0)  # every = 1: only an interrupted final step

    nodes.start(victim)  # the same parameters: it restores its checkpoint
    restored = re.compile(r"restored (\S+) \(episode (\d+)\)")
    w.wait(lambda: restored.search(nodes.log(victim)), 60, f"the restarted {victim} to restore")
    m = restored.search(nodes.log(victim))
    assert m is not None, nodes.log(victim)
    assert int(m.group(2)) == saved
    return done, saved


def _learns_on(w: Watch, nodes: Nodes, victim: str, done: int, saved: int) -> None:
    """3 more episodes after the restart, learned by the restarted node too.  Fails fast on a
    deadlock: the restarted node keeps getting the same re-sent messages (30 duplicates, ~5 s
    of re-sending) without being able to take a single step."""
    r0 = len(w.reports.get(victim, []))

    def stuck() -> bool:
        new = w.reports.get(victim, [])[r0:]
        return bool(new) and int(new[-1][1].get("steps", 0)) == 0 and \
            int(new[-1][1].get("duplicate", 0)) >= 30

    w.wait(lambda: w.top() >= done + 2 or stuck(), 60, "3 episodes after the restart")
    assert not stuck(), (f"the restarted {victim} gets no step it can take: the pipeline is"
                         f" deadlocked; last reports { {n: w.last(n) for n in NODES} }")
    w.wait(lambda: w.value(victim, "schedule_episode") >= saved + 3, 30,
           f"the restarted {victim} to learn 3 more episodes")
    print(f"after the restart: episodes up to {w.top()} done, {victim} schedule episode"
          f" {w.value(victim, 'schedule_episode'):.0f}")


def test_sigkill_resumes_from_checkpoint_and_loses_at_most_checkpoint_every(ros, tmp_path):
    """checkpoint_every 1.  clustering and then actor_critic killed 3 steps into an episode:
    each resumes from the checkpoint written at the episode's start and loses no whole episode,
    only the interrupted one's steps; clustering killed once more before it learned an episode's
    final step (the env had already ended it): it loses that episode, the bound's worst case."""
    every = 1
    w, nodes, gates = _gated_nodes(ros, tmp_path, every)
    try:
        for victim, at_end in (("clustering", False), ("actor_critic", False), ("clustering", True)):
            done, saved = _kill_and_restart(w, nodes, gates[victim], victim, at_end, every)
            _learns_on(w, nodes, victim, done, saved)
    finally:
        codes = nodes.stop()
    assert set(codes.values()) == {0}, (codes, nodes.all_logs())


def test_sigkill_of_actor_critic_at_episode_end_resumes(ros, tmp_path):
    every = 1
    w, nodes, gates = _gated_nodes(ros, tmp_path, every)
    try:
        done, saved = _kill_and_restart(w, nodes, gates["actor_critic"], "actor_critic", True, every)
        _learns_on(w, nodes, "actor_critic", done, saved)
    finally:
        codes = nodes.stop()
    assert set(codes.values()) == {0}, (codes, nodes.all_logs())


# -- 2. SIGTERM saves the state ------------------------------------------------------------------

def _sigterm_and_restart(w: Watch, nodes: Nodes, victim: str) -> None:
    top = w.top()
    w.wait(lambda: w.top() > top, 60, f"an episode before stopping {victim}")
    ckpt = nodes.ckpt(victim)
    assert not ckpt.exists()
    p = nodes.procs[victim]
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    w.wait(lambda: p.poll() is not None, 60, f"{victim} to exit on SIGTERM")
    saved = _saved_episodes(victim, ckpt)
    print(f"\nSIGTERM {victim}: exit code {p.returncode} after {time.monotonic() - t0:.2f} s;"
          f" its checkpoint has {saved} episode(s)")
    assert p.returncode == 0, nodes.log(victim)
    assert session_pids(p.pid) == []
    assert saved >= 1
    assert all(q.poll() is None for n, q in nodes.procs.items() if n != victim)
    nodes.start(victim)
    w.wait(lambda: "restored" in nodes.log(victim), 60, f"{victim} to restore")


def test_sigterm_of_each_node_saves_and_exits_0(ros, tmp_path):
    """checkpoint_every 0, so the only save is the one on shutdown.  Each node in turn, with an
    episode done by the three before: SIGTERM, exit code 0, nothing left of its process group,
    a loadable checkpoint; then it is started again, restores it, and the others go on with it
    (a restarted peer needs no manual step)."""
    w = Watch(ros)
    nodes = Nodes(tmp_path, ros.ctx.get_domain_id())
    nodes.start(*NODES)
    try:
        for victim in NODES:
            _sigterm_and_restart(w, nodes, victim)
        top = w.top()
        w.wait(lambda: w.top() > top, 60, "an episode after the last restart")
    finally:
        codes = nodes.stop()
    assert set(codes.values()) == {0}, (codes, nodes.all_logs())


def _pipeline(ros, tmp_path) -> tuple[subprocess.Popen, list[int], Path]:
    """``feast-rl pipeline`` on the watcher's domain, checkpoints on; returns once an episode is
    done, with the pids of its three nodes."""
    d = ros.ctx.get_domain_id()
    cmd = [sys.executable, "-m", "feast_rl_ros.cli", "pipeline", "--preset", "cart_pole",
           "--episodes", "100000", "--seed", str(SEED), "--out", str(tmp_path / "run"),
           "--domain-id", str(d), "--quiet"]
    for n in NODES:
        cmd += ["--set", f"{n}.checkpoint_path={tmp_path / (n + '.npz')}"]
    w = Watch(ros)
    with open(tmp_path / "pipeline.err", "w") as err:
        p = subprocess.Popen(cmd, env=ros_env(tmp_path, 0), cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=err, preexec_fn=die_with_parent)
    try:
        w.wait(lambda: len(w.episodes) >= 1 or p.poll() is not None, 60, "one episode")
        assert p.poll() is None, (tmp_path / "pipeline.err").read_text()
        pids = domain_node_pids(d)
        assert len(pids) == 3, pids
    except BaseException:
        p.send_signal(signal.SIGINT)  # it stops its nodes
        p.wait(timeout=30)
        raise
    return p, pids, tmp_path / "run"


def _terminate(ros, p: subprocess.Popen, pids: list[int]) -> None:
    p.send_signal(signal.SIGTERM)
    try:
        wait_for(lambda: p.poll() is not None, 30, ros.spin, "the pipeline to exit on SIGTERM")
        wait_for(lambda: not any(map(alive, pids)), 30, ros.spin, "its nodes to exit")
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.fixture(scope="module")
def terminated_pipeline(tmp_path_factory):
    """One ``feast-rl pipeline`` run, SIGTERMed after its first episode, for the two tests below."""
    from test.rosutil import Ros

    tmp = tmp_path_factory.mktemp("pipeline_sigterm")
    ros = Ros()
    try:
        p, pids, out = _pipeline(ros, tmp)
        _terminate(ros, p, pids)
    finally:
        ros.close()
    print(f"\nSIGTERM feast-rl pipeline: exit code {p.returncode}")
    return SimpleNamespace(code=p.returncode, pids=pids, tmp=tmp, out=out,
                           err=(tmp / "pipeline.err").read_text())


def test_sigterm_of_pipeline_saves_every_node_and_leaves_no_process(terminated_pipeline):
    r = terminated_pipeline
    assert [q for q in r.pids if alive(q)] == []
    assert [q for pid in r.pids for q in session_pids(pid)] == []
    for n in NODES:
        assert _saved_episodes(n, r.tmp / f"{n}.npz") >= 1, n


def test_sigterm_of_pipeline_stops_like_ctrl_c(terminated_pipeline):
    r = terminated_pipeline
    assert r.code == 128 + signal.SIGTERM, (r.code, r.err)
    assert "terminated; the nodes were stopped" in r.err, r.err
    assert (r.out / "episodes.csv").read_text().startswith("seed,episode,length,return")


def _reference(episodes: int) -> list[int]:
    """The episode lengths of ``feast-rl train`` (in-process) with the same preset and seed."""
    from feast_rl_ros.config import load_preset
    from feast_rl_ros.experiments.runner import train

    return train(load_preset("cart_pole").with_seed(SEED), episodes, 1).lengths[0]


# -- 3. start order: whoever comes first waits -----------------------------------------------------

def test_learners_first_wait_for_env_bridge(ros, tmp_path):
    w = Watch(ros)
    nodes = Nodes(tmp_path, ros.ctx.get_domain_id(), env_bridge={"max_episodes": 3})
    nodes.start("clustering", "actor_critic")
    try:
        w.wait(lambda: w.count("clustering", "waiting for env_info") >= 5 and
               w.count("actor_critic", "waiting for env_info and clustering_info") >= 5,
               60, "the learners to report that they wait")
        nodes.start("env_bridge")
        w.wait(lambda: len(w.episodes) >= 3, 60, "3 episodes")
    finally:
        codes = nodes.stop()
    assert set(codes.values()) == {0}, (codes, nodes.all_logs())
    assert [w.episodes[e] for e in sorted(w.episodes)] == _reference(3)


def test_env_bridge_first_waits_for_learners(ros, tmp_path):
    w = Watch(ros)
    nodes = Nodes(tmp_path, ros.ctx.get_domain_id(), env_bridge={"max_episodes": 3})
    nodes.start("env_bridge")
    try:
        w.wait(lambda: w.count("env_bridge", "waiting for clustering and actor_critic of run...")
               >= 5, 60, "the bridge to report that it waits for the learners")
        nodes.start("clustering", "actor_critic")
        w.wait(lambda: len(w.episodes) >= 3, 60, "3 episodes")
    finally:
        codes = nodes.stop()
    assert set(codes.values()) == {0}, (codes, nodes.all_logs())
    assert [w.episodes[e] for e in sorted(w.episodes)] == _reference(3)
