"""feast-rl train end to end on tiny runs, resume, and a learning check with a known answer."""

import csv
import json

import numpy as np
import pytest

from feast_rl_ros.cli import main
from feast_rl_ros.config import load_preset
from feast_rl_ros.experiments.runner import train
from feast_rl_ros.experiments.store import read_csv


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_train_writes_csv_plot_checkpoints_and_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--preset", "cart_pole", "--episodes", "20", "--seeds", "2", "--seed", "5",
                 "--out", str(out), "--workers", "1"]) == 0
    r = rows(out / "episodes.csv")
    assert list(r[0]) == ["seed", "episode", "length", "return"]
    assert len(r) == 40 and {x["seed"] for x in r} == {"5", "6"}
    assert all(float(x["return"]) == float(x["length"]) for x in r)  # CartPole: +1 per step
    assert (out / "learning_curve.png").stat().st_size > 10_000
    assert (out / "checkpoints" / "seed_5.npz").exists() and (out / "checkpoints" / "seed_6.npz").exists()
    summary = json.loads((out / "run.json").read_text())
    assert summary["seeds"] == [5, 6] and summary["episodes"] == 20
    assert "mean length last 100" in capsys.readouterr().out


def test_resume_continues_exactly_where_the_run_stopped(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    common = ["--preset", "cart_pole", "--seeds", "2", "--workers", "1"]
    assert main(["train", *common, "--episodes", "40", "--out", str(a)]) == 0
    assert main(["train", *common, "--episodes", "25", "--out", str(b)]) == 0
    assert main(["train", *common, "--episodes", "40", "--out", str(b), "--resume"]) == 0
    ra, rb = read_csv(a / "episodes.csv"), read_csv(b / "episodes.csv")
    assert ra.lengths == rb.lengths


def test_bad_preset_value_is_a_clear_cli_error(tmp_path, capsys):
    assert main(["train", "--set", "clustering.eta=2", "--out", str(tmp_path)]) == 2
    assert "'eta' must be <= 1.0" in capsys.readouterr().err


def test_cart_pole_learns_clearly_better_than_random():
    # a short run: after 300 episodes epsilon is still about 0.4 (it reaches 0.01 at 500)
    learned = train(load_preset("cart_pole"), 300, seeds=2, workers=2)
    rand = train(load_preset("cart_pole", {"actor_critic": {"epsilon_min": 1.0,
                                                           "epsilon_decay_episodes": 0.0}}), 300, 2)
    ours, theirs = learned.matrix()[:, -100:].mean(), rand.matrix()[:, -100:].mean()
    assert theirs < 30  # a random policy balances ~22 steps
    assert ours > 3 * theirs, (ours, theirs)
    assert np.all(learned.per_seed_last_mean(100) > 2 * theirs)


def test_a_full_disk_during_a_save_leaves_the_run_as_it_was(tmp_path, monkeypatch):
    """Every file of a run is written first and moved into place only when all are: a write that
    fails (ENOSPC) leaves the previous episodes.csv, checkpoints and run.json untouched."""
    import errno

    from feast_rl_ros.experiments import store

    p = load_preset("cart_pole")
    first = train(p, 10, seeds=2)
    store.save_run(tmp_path, p, first)
    before = {f.relative_to(tmp_path): f.read_bytes() for f in tmp_path.rglob("*") if f.is_file()}
    more = train(p, 20, seeds=2)
    real = store._fsync_write

    def full(path, text):  # the checkpoints went through; the CSV does not fit
        if path.name == "episodes.csv":
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, text)

    monkeypatch.setattr(store, "_fsync_write", full)
    with pytest.raises(store.RunWriteError, match=r"No space left on device.*as they were"):
        store.save_run(tmp_path, p, more)
    after = {f.relative_to(tmp_path): f.read_bytes() for f in tmp_path.rglob("*") if f.is_file()}
    assert after == before  # no half-written run, no leftover temporary folder
