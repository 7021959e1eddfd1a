"""``--workers`` by default: worker processes only where they pay for their start-up."""

from __future__ import annotations

import json

import pytest

from feast_rl_ros.experiments import parallel, periodic


def test_workers_pay_only_for_work_longer_than_their_start_up(monkeypatch):
    # n workers: start-up + work / (n * EFFICIENCY); one process: the work, no start-up
    assert parallel.workers_that_pay(1e9, 2, 1.0) == 1  # two at this machine's 0.5: one core's
    assert parallel.workers_that_pay(1e9, 4, 1.0) == 4
    eff = 0.75
    monkeypatch.setattr(parallel, "EFFICIENCY", eff)
    assert parallel.workers_that_pay(1.0, 2, 3.0) == 1
    assert parallel.workers_that_pay(100.0, 2, 3.0) == 2
    assert parallel.workers_that_pay(100.0, 1, 0.0) == 1
    even = 3.0 / (1 - 1 / (2 * eff))  # where two workers take exactly as long as one process
    assert parallel.workers_that_pay(even * 0.99, 2, 3.0) == 1
    assert parallel.workers_that_pay(even * 1.01, 2, 3.0) == 2
    assert parallel.workers_that_pay(1e6, 8, 3.0) == 8


def test_the_start_up_is_the_median_of_the_last_measured(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert parallel.startup_seconds() == parallel.STARTUP_S  # nothing measured yet
    for s in (9.0, 1.0, 2.0, 3.0, 4.0, 5.0):
        parallel.note_startup(s)
    kept = json.loads((tmp_path / "feast_rl_ros" / "worker_startup.json").read_text())["seconds"]
    assert kept == [1.0, 2.0, 3.0, 4.0, 5.0]  # the last KEPT_STARTUPS
    assert parallel.startup_seconds() == 3.0
    (tmp_path / "feast_rl_ros" / "worker_startup.json").write_text("{not json")
    assert parallel.startup_seconds() == parallel.STARTUP_S  # a broken cache is only a cache


def _no_workers(*a, **k):
    raise AssertionError("spawned workers")


def test_a_short_run_stays_in_one_process(tmp_path, monkeypatch):
    from feast_rl_ros.config import load_preset
    from feast_rl_ros.experiments import runner

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(runner, "train_in_workers", _no_workers)
    told = []
    p = load_preset("cart_pole")
    r = periodic.train_and_save(p, 130, 4, tmp_path / "run", 1e-4, False, None,
                                on_workers=lambda n, why: told.append(n),
                                workers=periodic.AUTO)
    assert told == [] and [len(x) for x in r.lengths] == [130] * 4


@pytest.mark.parametrize("algo, want", [("tac", 1), ("random", 1)])
def test_without_stretches_the_default_is_one_process(tmp_path, monkeypatch, algo, want):
    assert periodic.auto_workers(4, algo) == want


def test_work_that_pays_goes_to_workers_with_the_same_episodes(tmp_path, monkeypatch):
    from feast_rl_ros.config import load_preset
    from feast_rl_ros.experiments.runner import train

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(periodic, "startup_seconds", lambda: 0.0)  # as if workers were free
    monkeypatch.setattr(periodic, "worker_limit", lambda: (2, "two cores"))
    monkeypatch.setattr(parallel, "EFFICIENCY", 0.9)  # a machine where two workers pay
    told = []
    p = load_preset("cart_pole")
    r = periodic.train_and_save(p, 110, 3, tmp_path / "run", 1e-4, False, None,
                                on_workers=lambda n, why: told.append((n, why)),
                                workers=periodic.AUTO)
    assert [n for n, _ in told] == [2] and "remaining 10 episodes" in told[0][1]
    assert r.lengths == train(p, 110, 3).lengths
    # the fresh workers' start-up was measured and kept for the next run's choice
    assert 0 < parallel.startup_seconds() < 120 != parallel.STARTUP_S
