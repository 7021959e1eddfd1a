"""``feast-rl evaluate`` on a robot: a ``feast-rl pipeline`` run on the test robot keeps its
learners' checkpoints, and the evaluation plays greedy episodes on the same robot through the
three nodes, records the episodes the robot had (length, return, end kind) and never writes the
run's checkpoints."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

from feast_rl_ros.config import PresetError
from feast_rl_ros.pipeline import learner_checkpoints
from test.rosutil import domain_id, ros_env, run_proc
from test.system.test_robot import NS, Robot, variant

pytestmark = pytest.mark.ros


def feast(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return run_proc([sys.executable, "-m", "feast_rl_ros.cli", *args], timeout=300,
                    env={**os.environ, **env})


def test_a_robot_run_is_evaluated_on_the_robot_and_its_checkpoints_are_kept(tmp_path):
    domain = domain_id()
    env = ros_env(tmp_path, domain)  # ROS_DOMAIN_ID: the robot's domain, as docs/robots.md says
    params = variant(tmp_path)
    robot = Robot(tmp_path, domain, "--rate", "50", "--limit", "60")  # episodes of at most 60 steps
    run = tmp_path / "run"
    try:
        p = feast(env, "pipeline", "--preset", str(params), "--namespace", NS, "--episodes", "12",
                  "--seed", "3", "--out", str(run), "--quiet")
        assert p.returncode == 0, p.stderr[-2000:]
        saved = {n: (run / "checkpoints" / f"{n}.npz") for n in ("clustering", "actor_critic")}
        assert all(f.is_file() for f in saved.values()), p.stderr[-2000:]
        before = {n: f.read_bytes() for n, f in saved.items()}
        assert json.loads((run / "run.json").read_text())["checkpoints"] == \
            {n: str(f.resolve()) for n, f in saved.items()}
        e = feast(env, "evaluate", "--preset", str(params), "--namespace", NS, "--checkpoints",
                  str(run), "--episodes", "4")
        assert e.returncode == 0, e.stderr[-2000:]
    finally:
        text = robot.stop()
    result = json.loads((run / "evaluation.json").read_text())
    seed = result["per_seed"]["3"]
    assert seed["episodes"] == 4 and sum(seed["ends"].values()) == 4, seed
    assert set(seed["ends"]) <= {"terminated", "truncated"}
    assert result["through_nodes"] and result["trained_with"] == "feast-rl pipeline"
    assert "the robot: greedy episodes, nothing learned" in e.stdout
    # the episodes are the robot's own: the robot counted the same lengths, one after another
    ours = [int(x) for x in result["episodes"]["3"]["lengths"]]
    theirs, _, _ = Robot.parse(text)
    assert any(theirs[i:i + len(ours)] == ours for i in range(len(theirs))), (ours, theirs)
    assert {n: f.read_bytes() for n, f in saved.items()} == before  # never written


def test_a_pipeline_out_folder_keeps_no_stale_checkpoints(tmp_path):
    """A node restores the file it finds: an earlier run's checkpoints in --out would make a new
    run continue the old one, so they are refused, and replaced with --force."""
    old = tmp_path / "checkpoints" / "clustering.npz"
    old.parent.mkdir()
    old.write_bytes(b"old")
    with pytest.raises(PresetError, match=r"clustering\.npz of an earlier run is there; --force"):
        learner_checkpoints(tmp_path, {}, replace=False)
    params: dict = {"actor_critic": {"checkpoint_path": "/elsewhere.npz"}}
    saved = learner_checkpoints(tmp_path, params, replace=True)
    assert not old.exists() and set(saved) == {"clustering"}  # --set checkpoint_path wins
    assert params["clustering"]["checkpoint_path"] == str(old.resolve())
    assert params["actor_critic"]["checkpoint_path"] == "/elsewhere.npz"


def test_a_robot_preset_needs_a_pipeline_run(tmp_path):
    p = run_proc([sys.executable, "-m", "feast_rl_ros.cli", "evaluate", "--preset",
                  "robot_example", "--checkpoints", str(tmp_path)], timeout=120)
    assert p.returncode == 2 and "wires a robot: --checkpoints must be a feast-rl pipeline" in \
        p.stderr and p.stderr.count("\n") == 1, p.stderr
