"""Two `feast-rl tune` worker processes share one Optuna study on a real PostgreSQL server
(a private cluster in a temporary directory, Unix socket only); no trial is lost or duplicated."""

import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("psycopg2")

from feast_rl_ros.pipeline import die_with_parent  # noqa: E402


def _pg_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def postgres():
    bindir = _pg_bin()
    if bindir is None:
        pytest.skip("PostgreSQL server binaries not installed (./run.sh test installs them)")
    as_pg: list[str] = []
    if os.geteuid() == 0:  # the server refuses to run as root: run it as the postgres user
        if shutil.which("runuser") is None:
            pytest.skip("runuser missing")
        as_pg = ["runuser", "-u", "postgres", "--"]
    # not under pytest's tmp_path: its parents are private to root, the server user cannot enter
    base = Path(tempfile.mkdtemp(prefix="feast-pg-"))
    base.chmod(0o755)
    data = base / "pg"
    data.mkdir()
    if as_pg:
        shutil.chown(data, "postgres", "postgres")
    port = _free_port()
    subprocess.run([*as_pg, str(bindir / "initdb"), "-D", str(data), "-A", "trust", "-U", "feast"],
                   check=True, capture_output=True)
    subprocess.run([*as_pg, str(bindir / "pg_ctl"), "-D", str(data), "-l", str(data / "log"), "-w",
                    "-t", "60", "-o", f"-p {port} -k {data} -c listen_addresses=''", "start"],
                   check=True, capture_output=True)
    try:
        subprocess.run([*as_pg, str(bindir / "createdb"), "-h", str(data), "-p", str(port), "-U",
                        "feast", "optuna"], check=True, capture_output=True)
        yield f"postgresql+psycopg2://feast@/optuna?host={data}&port={port}"
    finally:
        subprocess.run([*as_pg, str(bindir / "pg_ctl"), "-D", str(data), "-m", "fast", "-w", "stop"],
                       capture_output=True)
        shutil.rmtree(base, ignore_errors=True)


def test_two_workers_share_one_study(postgres, tmp_path):
    cmd = [sys.executable, "-m", "feast_rl_ros.cli", "tune", "--preset", "cart_pole", "--trials", "3",
           "--episodes", "20", "--seeds", "1", "--storage", postgres, "--study", "shared",
           "--no-progress"]
    procs = [subprocess.Popen([*cmd, "--out", str(tmp_path / f"w{i}")], stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, preexec_fn=die_with_parent)
             for i in range(2)]
    deadline = time.monotonic() + 240
    outputs = []
    for p in procs:
        out, _ = p.communicate(timeout=max(1.0, deadline - time.monotonic()))
        outputs.append(out)
        assert p.returncode == 0, out
    study = optuna.load_study(study_name="shared", storage=postgres)
    trials = study.get_trials(deepcopy=False)
    assert len(trials) == 6, outputs
    assert sorted(t.number for t in trials) == list(range(6))
    assert len({t._trial_id for t in trials}) == 6
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    # both workers wrote a best preset that the trainer accepts
    for i in range(2):
        assert (tmp_path / f"w{i}" / "best.yaml").exists()
