"""``feast-rl train`` killed with SIGKILL (an OOM kill, a power cut) keeps what it saved last, and
``--resume`` gives the episodes of an uninterrupted run, episode for episode; a second writer on
the same run directory is refused, naming the first; a dead writer's lock does not block."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from feast_rl_ros.config import load_preset
from feast_rl_ros.experiments.runner import train
from feast_rl_ros.experiments.store import read_csv
from feast_rl_ros.pipeline import die_with_parent
from test.rosutil import run_proc


def feast_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "feast_rl_ros.cli", *args]


def start(out: Path, *args: str, log: Path) -> subprocess.Popen:
    """A long ``feast-rl train`` in a process group of its own (its workers die with it)."""
    with open(log, "w") as fh:
        return subprocess.Popen(feast_cmd("train", "--preset", "cart_pole", "--episodes", "100000",
                                          "--out", str(out), *args), stdout=fh, stderr=fh,
                                start_new_session=True, preexec_fn=die_with_parent)


def saved(out: Path) -> list[int]:
    """Episodes per seed of the last save (run.json is written last), [] before any."""
    try:
        return json.loads((out / "run.json").read_text())["episodes_per_seed"]
    except (OSError, ValueError, KeyError):
        return []


def wait_until(cond, timeout: float, what: str, proc: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, f"{what}: the run ended early:\n{log.read_text()[-3000:]}"
        assert time.monotonic() < deadline, f"{what}: not after {timeout} s:\n{log.read_text()[-3000:]}"
        time.sleep(0.05)


@pytest.mark.parametrize("workers", ["1", "2"])
def test_sigkill_after_a_periodic_save_loses_nothing_saved_and_resume_is_exact(tmp_path, workers):
    out, log = tmp_path / "run", tmp_path / "train.log"
    p = start(out, "--seeds", "2", "--workers", workers, "--save-every", "1", log=log)
    try:  # the second save or later: the first stretch is 100 episodes per seed
        wait_until(lambda: min(saved(out) or [0]) > 100, 240, "a periodic save", p, log)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the trainer and its workers, as an OOM kill would
        p.wait(30)
    kept = saved(out)
    print(f"killed with {kept} episodes per seed saved")
    before = read_csv(out / "episodes.csv").lengths
    assert [len(r) for r in before] == kept  # what the last save wrote, whole
    target = max(kept) + 40
    r = run_proc(feast_cmd("train", "--preset", "cart_pole", "--seeds", "2", "--workers", workers,
                           "--episodes", str(target), "--out", str(out), "--resume"), 300)
    assert r.returncode == 0, r.stderr[-3000:]
    resumed = read_csv(out / "episodes.csv").lengths
    whole = train(load_preset("cart_pole"), target, 2).lengths  # one uninterrupted run
    assert resumed == whole  # no episode missing or twice, each the same


def test_a_second_writer_is_refused_naming_the_first_and_a_dead_one_blocks_nothing(tmp_path):
    out, log = tmp_path / "run", tmp_path / "train.log"
    p = start(out, "--save-every", "1", log=log)
    try:
        wait_until(lambda: saved(out), 240, "the first save", p, log)
        for args in (["--resume"], ["--force"]):
            r = run_proc(feast_cmd("train", "--episodes", "5", "--out", str(out), *args), 60)
            lines = r.stderr.strip().splitlines()
            assert r.returncode == 2 and len(lines) == 1, r.stderr
            assert f"in use by another process (pid {p.pid}: feast-rl train --preset cart_pole" \
                   in lines[0], lines
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(30)
    assert f"pid {p.pid}" in (out / ".lock").read_text()  # left behind by the dead writer
    done = min(saved(out))
    r = run_proc(feast_cmd("train", "--episodes", str(done + 3), "--out", str(out), "--resume"), 120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert len(read_csv(out / "episodes.csv").lengths[0]) == done + 3
