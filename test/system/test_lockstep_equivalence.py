"""The three nodes as separate processes, lock-step: exactly the episodes of `feast-rl train`."""

from __future__ import annotations

import sys

import pytest

pytest.importorskip("rclpy")

from feast_rl_ros.config import load_preset
from feast_rl_ros.experiments.runner import train
from feast_rl_ros.experiments.store import read_csv
from test.rosutil import ROOT, domain_id, ros_env, run_proc

pytestmark = pytest.mark.ros


def _pipeline(tmp_path, preset: str, episodes: int, seed: int, *extra: str) -> list[int]:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "feast_rl_ros.cli", "pipeline", "--preset", preset, "--episodes",
           str(episodes), "--seed", str(seed), "--out", str(out), "--domain-id", str(domain_id()),
           "--quiet", *extra]
    p = run_proc(cmd, 180, env=ros_env(tmp_path, 0), cwd=ROOT)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (out / "learning_curve.png").is_file()
    return read_csv(out / "episodes.csv").lengths[0]


def test_cart_pole_three_processes_equal_train(tmp_path):
    ros = _pipeline(tmp_path, "cart_pole", 30, 5)
    ref = train(load_preset("cart_pole").with_seed(5), 30, 1).lengths[0]
    assert len(ros) == 30
    assert ros == ref


def test_two_layer_acrobot_equal_train(tmp_path):
    """Two clustering layers (per-dimension groups, first_layer_spikes), several action groups
    would go the same way; Acrobot episodes are long, so a few suffice."""
    ros = _pipeline(tmp_path, "acrobot", 3, 2)
    ref = train(load_preset("acrobot").with_seed(2), 3, 1).lengths[0]
    assert ros == ref


def test_the_events_executor_is_refused_with_its_reason(tmp_path):
    """rclpy's EventsExecutor passes no MessageInfo, so a node could not tell its peers'
    messages from anyone's: refused in one line before any node starts."""
    r = run_proc([sys.executable, "-m", "feast_rl_ros.cli", "pipeline", "--preset", "cart_pole",
                  "--episodes", "1", "--out", str(tmp_path / "o"), "--set",
                  "clustering.executor=events"], timeout=60)
    assert r.returncode == 2, r.stderr
    assert "EventsExecutor passes no MessageInfo" in r.stderr and "Traceback" not in r.stderr


def test_seed_and_set_win_over_a_wildcard_section_that_comes_first(tmp_path):
    """A robot-style file with ``/**`` first: ``--seed 3`` and ``--set`` still reach every node
    (they used to be ignored: seed 3 ran seed 0's episodes while the header said seed 3)."""
    f = tmp_path / "wild_first.yaml"
    f.write_text("/**:\n  ros__parameters:\n    seed: 0\n    diagnostics_period: 1.0\n"
                 + (ROOT / "config" / "cart_pole.yaml").read_text())
    ros = _pipeline(tmp_path, str(f), 10, 3, "--set", "clustering.eta=2e-3")
    ref = train(load_preset("cart_pole", {"clustering": {"eta": 2e-3}}).with_seed(3), 10, 1).lengths[0]
    assert ros == ref


def test_the_nodes_composed_in_one_process_equal_train(tmp_path):
    """``feast-rl pipeline --composed``: the same three nodes on one executor in one process
    (feast_rl_ros.nodes.composed) give exactly train's episodes; a parameter of one node
    (``--set clustering.eta``, the bridge's ``max_episodes``) reaches that node only."""
    ros = _pipeline(tmp_path, "cart_pole", 30, 5, "--composed", "--set", "clustering.eta=2e-3")
    ref = train(load_preset("cart_pole", {"clustering": {"eta": 2e-3}}).with_seed(5), 30,
                1).lengths[0]
    assert ros == ref
    import json

    assert json.loads((tmp_path / "run" / "run.json").read_text())["composed"] is True


def test_two_layer_acrobot_composed_equal_train(tmp_path):
    ros = _pipeline(tmp_path, "acrobot", 3, 2, "--composed")
    assert ros == train(load_preset("acrobot").with_seed(2), 3, 1).lengths[0]
