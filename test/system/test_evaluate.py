"""``feast-rl evaluate``: greedy episodes from saved agents, nothing learned, the same episodes in
process and through the three ROS nodes, and the checkpoints left exactly as they were."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from feast_rl_ros.experiments.evaluate import EVAL_SEED_OFFSET
from test.rosutil import run_proc


def feast(*args: str) -> subprocess.CompletedProcess:
    return run_proc([sys.executable, "-m", "feast_rl_ros.cli", *args], timeout=300)


def test_evaluate_in_process_and_through_the_nodes(tmp_path, monkeypatch):
    pytest.importorskip("rclpy")
    from test.rosutil import domain_id, ros_env

    for k, v in ros_env(tmp_path, domain_id()).items():
        if k.startswith("ROS_"):
            monkeypatch.setenv(k, v)
    run = tmp_path / "run"
    assert feast("train", "--preset", "cart_pole", "--episodes", "150", "--seeds", "2", "--out",
                 str(run)).returncode == 0
    before = {p.name: p.read_bytes() for p in (run / "checkpoints").glob("*.npz")}
    a = feast("evaluate", "--preset", "cart_pole", "--checkpoints", str(run), "--episodes", "3")
    assert a.returncode == 0, a.stderr
    b = feast("evaluate", "--preset", "cart_pole", "--checkpoints", str(run), "--episodes", "3",
              "--through-nodes", "--out", str(tmp_path / "nodes"))
    assert b.returncode == 0, b.stderr
    ra = json.loads((run / "evaluation.json").read_text())
    rb = json.loads((tmp_path / "nodes" / "evaluation.json").read_text())
    assert ra["episodes"] == rb["episodes"]  # step for step the same greedy episodes
    assert set(ra["per_seed"]) == {"0", "1"} and all(v["episodes"] == 3
                                                     for v in ra["per_seed"].values())
    assert {p.name: p.read_bytes() for p in (run / "checkpoints").glob("*.npz")} == before
    # on envs it never trained on, the greedy policy beats the run's exploring last episodes
    trained = [int(x.split(",")[2]) for x in (run / "episodes.csv").read_text().split()[1:]]
    assert ra["mean_length"] > sum(trained[-20:]) / 20
    assert EVAL_SEED_OFFSET == 100_000


def test_evaluate_refuses_what_it_cannot_use(tmp_path):
    p = feast("evaluate", "--checkpoints", str(tmp_path))
    assert p.returncode == 2 and "no checkpoints/seed_<s>.npz" in p.stderr
    run = tmp_path / "run"
    assert feast("train", "--preset", "cart_pole", "--episodes", "3", "--out", str(run)).returncode == 0
    p = feast("evaluate", "--preset", "acrobot", "--checkpoints", str(run))
    assert p.returncode == 2 and f"the checkpoints in {run} are for CartPole-v1" in p.stderr, p.stderr
    p = feast("evaluate", "--preset", "ppo_acrobot", "--checkpoints", str(run))  # another algorithm
    assert p.returncode == 2 and "is a preset of the ppo agent; the checkpoints in" in p.stderr
    assert p.stderr.count("\n") == 1 and not (run / "evaluation.json").exists(), p.stderr
    p = feast("evaluate", "--preset", "cart_pole", "--checkpoints", str(run), "--episodes", "1")
    assert p.returncode == 0, p.stderr  # the checkpoints' own preset recorded beside the one given
    assert json.loads((run / "evaluation.json").read_text())["trained_with"].endswith("cart_pole.yaml")
