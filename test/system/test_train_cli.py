"""``feast-rl train`` from outside: a signal writes a partial run that --resume continues, and bad
arguments or outputs are refused before any work, in one line."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from feast_rl_ros.experiments.store import read_csv
from feast_rl_ros.pipeline import die_with_parent


def feast(*args: str, **kw) -> subprocess.Popen:
    kw.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen([sys.executable, "-m", "feast_rl_ros.cli", *args], stdout=subprocess.PIPE,
                            text=True, preexec_fn=die_with_parent, **kw)


def episodes_shown(log) -> int:
    """The progress bar's count of finished episodes, from its last update in ``log``."""
    import re

    counts = re.findall(r"\| (\d+)/\d+ \[", log.read_text())
    return int(counts[-1]) if counts else 0


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_signal_writes_a_partial_run_that_resumes(tmp_path, sig, code, workers):
    out = tmp_path / "run"
    log = tmp_path / "stderr.log"
    with open(log, "w") as fh:
        p = feast("train", "--preset", "acrobot", "--episodes", "100000", "--seeds", "2",
                  "--workers", workers, "--out", str(out), stderr=fh)
        deadline = time.monotonic() + 90
        while p.poll() is None and episodes_shown(log) < 4:  # until episodes are being done
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
        p.send_signal(sig)
        p.wait(60)
    err = log.read_text()
    assert p.returncode == code, err
    assert "wrote the partial run" in err, err
    summary = json.loads((out / "run.json").read_text())
    assert summary["interrupted"] is True
    done = read_csv(out / "episodes.csv").lengths
    assert len(done) == 2 and all(len(r) == summary["episodes_per_seed"][i]
                                  for i, r in enumerate(done))
    target = max(len(r) for r in done) + 2
    q = feast("train", "--preset", "acrobot", "--episodes", str(target), "--seeds", "2",
              "--workers", workers, "--out", str(out), "--resume")
    _, err = q.communicate(timeout=120)
    assert q.returncode == 0, err
    again = read_csv(out / "episodes.csv").lengths
    assert [len(r) for r in again] == [target, target]
    assert [r[:len(d)] for r, d in zip(again, done, strict=True)] == done  # kept, then continued


@pytest.mark.parametrize("args, fragment", [
    (["--episodes", "0"], "--episodes: 0 is outside"),
    (["--episodes", "-1"], "--episodes: -1 is outside"),
    (["--seeds", "0"], "--seeds: 0 is outside"),
    (["--seeds", "100000000"], "--seeds: 100000000 is outside"),
    (["--env-id", "NoSuchEnv-v0"], "cannot make 'NoSuchEnv-v0'"),
    (["--env-id", "evilmod:CartPole-v1"], "would import the Python module 'evilmod'"),
    (["--set", "clustering.obs_low=[1,"], "--set clustering.obs_low=[1,: not valid YAML"),
    (["--set", "clustering.eta=fast"], "--set clustering.eta=fast: 'eta' must be a number"),
    (["--preset", "no_such_preset"], "unknown preset 'no_such_preset'"),
])
def test_bad_arguments_are_one_line_before_any_work(tmp_path, args, fragment):
    out = tmp_path / "out"
    p = feast("train", "--out", str(out), *args, cwd=tmp_path)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and fragment in err, err
    assert "Traceback" not in err and not (out / "episodes.csv").exists()


def test_an_output_that_cannot_take_the_run_is_refused_first(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    p = feast("train", "--episodes", "3", "--out", str(afile))
    assert p.wait(60) == 2 and "is a file" in p.stderr.read()
    out = tmp_path / "run"
    assert feast("train", "--episodes", "3", "--out", str(out)).wait(60) == 0
    before = (out / "episodes.csv").read_text()
    p = feast("train", "--episodes", "5", "--out", str(out))
    assert p.wait(60) == 2 and "holds a run already" in p.stderr.read()
    assert (out / "episodes.csv").read_text() == before  # a trained run is never overwritten
    assert feast("train", "--episodes", "5", "--out", str(out), "--force").wait(60) == 0
    p = feast("train", "--episodes", "3", "--out", "/proc/feast_rl_ros_out")  # even root cannot
    assert p.wait(60) == 2 and "cannot write there" in p.stderr.read()
