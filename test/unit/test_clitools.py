"""What the feast-rl commands share (issue 16): namespaces checked as ROS checks them, the
worker bound, run-directory locks, and training in stretches that gives the same episodes."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from feast_rl_ros.clitools import check_namespace, checked_workers, lock_run_dir
from feast_rl_ros.config import PresetError


@pytest.mark.parametrize("text, normal", [("", "/"), ("/", "/"), ("agent1", "/agent1"),
                                          ("/a/b_2", "/a/b_2"), ("_x", "/_x")])
def test_namespaces_ros_takes_are_normalized(text, normal):
    assert check_namespace(text) == normal


@pytest.mark.parametrize("text, fragment", [
    ("9ns", "'9ns' starts with a digit"), ("a/../b", "'..' is not a name"),
    ("a//b", "empty name"), ("a/", "empty name"), ("~/x", "substitutions"), ("{ns}", "substitutions"),
    ("a-b", "other than letters"), ("x" * 300, "at most 200"),
])
def test_namespaces_ros_refuses_are_refused_with_the_rule(text, fragment):
    with pytest.raises(ValueError, match=fragment):
        check_namespace(text)


def test_workers_beyond_the_machine_are_refused_with_the_reason():
    from feast_rl_ros.experiments.parallel import worker_limit

    limit, why = worker_limit()
    assert 1 <= limit <= os.cpu_count() and "core" in why
    assert checked_workers(limit) == limit and checked_workers(0) == 1
    with pytest.raises(PresetError, match=rf"--workers {limit + 1}: this machine holds at most"
                                          rf" {limit} \("):
        checked_workers(limit + 1)


def test_memory_bounds_the_workers(monkeypatch):
    import builtins
    import io

    from feast_rl_ros.experiments import parallel

    real = builtins.open
    monkeypatch.setattr(builtins, "open", lambda f, *a, **k: io.StringIO(
        "MemTotal: 1000 kB\nMemAvailable:   400000 kB\n") if f == "/proc/meminfo" else real(f, *a, **k))
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)))
    assert parallel.worker_limit() == (1, "8 cores; 0.4 GB of memory available at ~250 MB per"
                                          " worker")


def test_a_run_directory_has_one_writer(tmp_path):
    lock_run_dir(tmp_path)
    lock_run_dir(tmp_path)  # this process again: fine
    assert f"pid {os.getpid()}:" in (tmp_path / ".lock").read_text()
    code = ("import sys; from pathlib import Path; from feast_rl_ros.clitools import lock_run_dir;"
            " lock_run_dir(Path(sys.argv[1]))")
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode != 0 and f"in use by another process (pid {os.getpid()}:" in p.stderr
    other = tmp_path / "other"
    other.mkdir()
    (other / ".pending-x").mkdir()
    (other / ".lock").write_text("pid 1: feast-rl train (long dead)\n")  # a dead writer's file
    p = subprocess.run([sys.executable, "-c", code, str(other)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 0, p.stderr
    assert not (other / ".pending-x").exists()  # a killed save's leftovers, removed


def test_stretch_sizes_aim_at_the_period():
    from feast_rl_ros.experiments.periodic import GROWTH, stretch

    # 10,000 steps/s, two seeds at 50 steps an episode, taken as 100: 60 s hold 3000 episodes
    assert stretch(60.0, 10_000.0, [50.0, 50.0], 500, 1000) == 3000
    assert stretch(60.0, 10_000.0, [400.0, 400.0], 500, 1000) == 600  # never beyond the limit
    assert stretch(60.0, 10_000.0, [50.0, 50.0], None, 10) == 10 * GROWTH
    assert stretch(0.001, 1.0, [500.0], 500, 10) == 1


def test_training_in_stretches_gives_the_episodes_of_one_run(tmp_path):
    from feast_rl_ros.config import load_preset
    from feast_rl_ros.experiments import periodic
    from feast_rl_ros.experiments.runner import train

    saves = []
    p = load_preset("acrobot")
    r = periodic.train_and_save(p, 130, 2, tmp_path, 1e-4, False,
                                lambda res: (saves.append([len(x) for x in res.lengths]),
                                             periodic.save_run(tmp_path, p, res)))
    assert len(saves) > 3 and saves[0] == [100, 100] and saves[-1] == [130, 130]
    assert r.lengths == train(p, 130, 2).lengths


def test_the_pipeline_runs_on_ros_domain_id_when_it_is_set(monkeypatch):
    from feast_rl_ros.pipeline import choose_domain

    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    assert choose_domain(None) == (7, "from ROS_DOMAIN_ID")
    assert choose_domain(12) == (12, "--domain-id")  # the option wins
    monkeypatch.setenv("ROS_DOMAIN_ID", " ")
    domain, why = choose_domain(None)
    assert 1 <= domain <= 232 and why.startswith("a free one")
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert choose_domain(None)[1].startswith("a free one")
    for bad in ("x", "233", "1.5"):
        monkeypatch.setenv("ROS_DOMAIN_ID", bad)
        with pytest.raises(ValueError, match=r"a domain is an integer in 0\.\.232"):
            choose_domain(None)
