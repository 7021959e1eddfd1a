"""Stop the three processes, start them again: they continue from their checkpoints exactly."""

from __future__ import annotations

import sys

import pytest

pytest.importorskip("rclpy")

from feast_rl_ros.config import load_preset
from feast_rl_ros.core.checkpoint import load_arrays
from feast_rl_ros.experiments.runner import train
from feast_rl_ros.experiments.store import read_csv
from test.rosutil import ROOT, domain_id, ros_env, run_proc

pytestmark = pytest.mark.ros


def _run(tmp_path, out, episodes, seed, ckpt):
    cmd = [sys.executable, "-m", "feast_rl_ros.cli", "pipeline", "--preset", "cart_pole",
           "--episodes", str(episodes), "--seed", str(seed), "--out", str(out),
           "--domain-id", str(domain_id()), "--quiet"]
    for node in ("env_bridge", "clustering", "actor_critic"):
        cmd += ["--set", f"{node}.checkpoint_path={ckpt / (node + '.npz')}"]
    p = run_proc(cmd, 180, env=ros_env(tmp_path, 0), cwd=ROOT)
    assert p.returncode == 0, p.stdout + p.stderr
    return read_csv(out / "episodes.csv").lengths[0], p.stderr


def test_restart_resumes_exactly(tmp_path):
    ckpt = tmp_path / "ckpt"
    first, _ = _run(tmp_path, tmp_path / "a", 12, 7, ckpt)
    c = load_arrays(ckpt / "clustering.npz")[0]
    assert int(c["episode"][0]) == 12  # the last episode's end was applied before saving
    a = load_arrays(ckpt / "actor_critic.npz")[0]
    assert int(a["ac.episode"][0]) == 12
    second, _ = _run(tmp_path, tmp_path / "b", 12, 7, ckpt)
    ref = train(load_preset("cart_pole").with_seed(7), 24, 1).lengths[0]
    assert first == ref[:12]
    assert second == ref[12:]
