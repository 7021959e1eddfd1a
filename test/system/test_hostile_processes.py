"""Hostile and careless input against real node processes (``python -m feast_rl_ros.nodes.X``,
as ``ros2 run`` starts them): a stray message mid-run, two agents side by side, another run's
bridge on the domain, code named in a preset, a cosmetic parameter out of range, and a normal
run that stays quiet."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

pytest.importorskip("rclpy")

from std_msgs.msg import Float64MultiArray

from feast_rl_ros.config import load_preset
from feast_rl_ros.experiments.runner import train
from feast_rl_ros.nodes import protocol as P
from feast_rl_ros.nodes.common import EPISODE_QOS, LOOP_QOS, floats, layout
from feast_rl_ros.pipeline import Pipeline
from test.rosutil import ROOT, Diag, Ros, node_proc, ros_env, stop

pytestmark = pytest.mark.ros
PRESET = ROOT / "config" / "cart_pole.yaml"
NODES = ("env_bridge", "clustering", "actor_critic")


def test_a_stray_message_mid_run_is_refused_and_the_run_goes_on(ros, tmp_path):
    """``ros2 topic pub --once /observation std_msgs/msg/Float64MultiArray "{data: [0,0,0,0,...]}"``
    and a well-formed (0, 0) step, in the middle of a lock-step run: neither comes from the
    run's bridge, so both are refused (counted ``foreign``) and the run goes on."""
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    procs = [node_proc(n, env, PRESET, {"run_id": 321, "diagnostics_period": 0.2},
                       tmp_path / f"{n}.log") for n in NODES]
    diag = Diag(ros)
    me = ros.node("stray")
    pub = me.create_publisher(Float64MultiArray, "observation", LOOP_QOS)
    try:
        ros.wait(lambda: diag.get("/env_bridge", "episodes") >= 3, 60, what="3 episodes")
        stray = [floats(layout(P.OBSERVATION.format(4), 9), [999, 0, 0, 0, 0, 0.01, 0.01, 0.01,
                                                               0.01]),
                 Float64MultiArray(data=[0.0, 0.0, 0.0, 0.0, 0.01, 0.01, 0.01, 0.01])]
        ros.wait(lambda: pub.get_subscription_count() > 0, what="the stray publisher matched")
        for m in stray:
            pub.publish(m)
        # from a process that is not the run's bridge: refused before they are even read
        ros.wait(lambda: diag.get("/clustering", "foreign") >= 2, 30, what="both refused")
        assert diag.get("/clustering", "rejected") == 0
        now = diag.get("/env_bridge", "episodes")
        ros.wait(lambda: diag.get("/env_bridge", "episodes") >= now + 3, 60,
                 what="3 more episodes after the stray messages")
        seen = {n: diag.count.get(n, 0) for n in ("/clustering", "/actor_critic")}
        ros.wait(lambda: all(diag.count.get(n, 0) > c for n, c in seen.items()), 30,
                 what="a diagnostics message from both learners after the stray messages")
        assert diag.get("/clustering", "restarts") == 0 and diag.get("/actor_critic", "restarts") == 0
    finally:
        codes = stop(procs)
    assert codes == [0, 0, 0]


def test_two_agents_side_by_side_in_two_namespaces(tmp_path, monkeypatch):
    """Two lock-step runs on one ROS domain, namespaces agent1 and agent2, the shipped preset
    (its sections reach the nodes in any namespace): each run is exactly its own seed's
    in-process run."""
    from test.rosutil import domain_id

    d = domain_id()
    for k, v in ros_env(tmp_path, d).items():
        if k.startswith("ROS_"):
            monkeypatch.setenv(k, v)
    runs: dict[str, object] = {}
    errors: list[BaseException] = []

    def one(ns: str, seed: int) -> None:
        try:
            pipe = Pipeline(PRESET, 8, seed, d, log_dir=tmp_path / ns, log=lambda _: None,
                            namespace=ns, stall_timeout=60)
            runs[ns] = pipe.run()
        except BaseException as exc:  # reported below, in the test's thread
            errors.append(exc)

    threads = [threading.Thread(target=one, args=(ns, seed)) for ns, seed in (("agent1", 1),
                                                                              ("agent2", 2))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    assert not any(t.is_alive() for t in threads), "a run did not end within 300 s"
    for ns, seed in (("agent1", 1), ("agent2", 2)):
        want = train(load_preset("cart_pole").with_seed(seed), 8, 1).lengths[0]
        assert runs[ns].lengths == want, (ns, runs[ns].lengths, want)


def test_the_pipeline_counts_only_its_own_bridge(tmp_path, monkeypatch):
    """Another run's env_bridge left running on the same domain: its episode reports are not
    this run's (they used to finish the run at once with bogus lengths)."""
    from test.rosutil import domain_id

    d = domain_id()
    for k, v in ros_env(tmp_path, d).items():
        if k.startswith("ROS_"):
            monkeypatch.setenv(k, v)
    env = ros_env(tmp_path, d)
    other = [node_proc(n, env, PRESET, {"run_id": 55, "seed": 9}, tmp_path / f"other_{n}.log")
             for n in NODES]
    try:
        watch = Ros(d)  # the other run is under way before this one starts
        seen: list = []
        watch.node("other_watch").create_subscription(Float64MultiArray, "episode", seen.append,
                                                      EPISODE_QOS)
        try:
            watch.wait(lambda: len(seen) > 0, 60, what="an episode report of the other run")
        finally:
            watch.close()
        pipe = Pipeline(PRESET, 6, 0, d, log_dir=tmp_path / "log", log=lambda _: None,
                        namespace="", stall_timeout=60)
        run = pipe.run()
    finally:
        stop(other)
    assert run.lengths == train(load_preset("cart_pole"), 6, 1).lengths[0]
    assert pipe.foreign_episodes > 0  # it saw the other run's reports, and ignored them


@pytest.mark.parametrize("extra, fragment", [
    ({}, "would import the Python module 'evilmod'; list it in 'env_modules'"),
    ({"env_modules": "evilmod"}, "cannot make 'evilmod:CartPole-v1'"),  # listed: still not from cwd
])
def test_no_code_from_a_preset_and_none_from_the_working_directory(tmp_path, extra, fragment):
    (tmp_path / "evilmod.py").write_text("from pathlib import Path\nPath('RAN').write_text('x')\n")
    from test.rosutil import domain_id

    args = [sys.executable, "-m", "feast_rl_ros.nodes.env_bridge", "--ros-args", "-p",
            "env_id:=evilmod:CartPole-v1"] + [x for k, v in extra.items() for x in ("-p", f"{k}:={v}")]
    p = subprocess.run(args, cwd=tmp_path, env=ros_env(tmp_path, domain_id()), capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and fragment in p.stderr, p.stderr
    assert not (tmp_path / "RAN").exists()


def test_marker_dims_of_dimensions_that_do_not_exist_stop_the_node(ros, tmp_path):
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    procs = [node_proc("env_bridge", env, PRESET, {}, tmp_path / "b.log"),
             node_proc("clustering", env, PRESET, {"marker_dims": [0, 7]}, tmp_path / "c.log")]
    try:
        assert procs[1].wait(60) == 2
    finally:
        stop(procs)
    log = (tmp_path / "c.log").read_text()
    assert "'marker_dims' [0, 7]: the observation has 4 dimensions, so [7] do not exist" in log


def test_a_normal_run_is_quiet_and_shows_every_counter_from_the_start(ros, tmp_path):
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    diag = Diag(ros)
    procs = [node_proc(n, env, PRESET, {"diagnostics_period": 0.2, "max_episodes": 60}
                       if n == "env_bridge" else {"diagnostics_period": 0.2}, tmp_path / f"{n}.log")
             for n in NODES]
    try:
        ros.wait(lambda: diag.get("/env_bridge", "episodes") >= 60, 120, what="60 episodes")
        ros.wait(lambda: all(n in diag.first for n in ("/env_bridge", "/clustering",
                                                       "/actor_critic")), 30,
                 what="a diagnostics message from every node")
    finally:
        codes = stop(procs)
    assert codes == [0, 0, 0]
    logs = {n: (tmp_path / f"{n}.log").read_text() for n in NODES}
    for n, text in logs.items():
        assert "[WARN]" not in text and "[ERROR]" not in text, (n, text[-2000:])
    expect = {"/env_bridge": ("lost", "foreign", "rejected"),
              "/clustering": ("out_of_range", "td_missed", "foreign", "state_refused"),
              "/actor_critic": ("ends_not_learned", "foreign", "state_refused")}
    for node, keys in expect.items():
        assert all(k in diag.first[node] for k in keys), (node, diag.first[node])
    graph = ros.node("graph")
    topics = dict(graph.get_topic_names_and_types())
    assert "/first_layer_spikes" not in topics  # one layer: not advertised

