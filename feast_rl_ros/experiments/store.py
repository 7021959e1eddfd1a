"""Runs on disk: ``episodes.csv``, per-seed checkpoints and ``run.json``, written all or nothing.

A run directory (``feast-rl train --out DIR``) holds ``episodes.csv`` (``seed,episode,length,
return``), ``checkpoints/seed_<s>.npz`` (one resumable agent per seed) and ``run.json`` (the
settings and a summary).  :func:`save_run` writes every file to a temporary folder inside ``DIR``
first and moves them into place only when all are written, so a full disk or an error leaves the
previous run exactly as it was, never an ``episodes.csv`` that disagrees with the checkpoints.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

CSV_COLUMNS = ("seed", "episode", "length", "return")


@dataclass
class RunResult:
    """Episode lengths and returns of every seed: ``lengths[i]`` lists seed ``seeds[i]``'s episodes.

    ``states[i]`` is that seed's checkpoint (arrays, metadata); ``agent`` the trained batch when
    the run happened in this process.
    """

    seeds: list[int]
    lengths: list[list[int]] = field(default_factory=list)
    returns: list[list[float]] = field(default_factory=list)
    steps: int = 0
    seconds: float = 0.0
    states: list[tuple[dict[str, np.ndarray], dict[str, Any]]] = field(default_factory=list)
    agent: Any = None  # the trained Agent, when the run happened in this process
    diagnostics: list[dict[str, Any]] = field(default_factory=list)
    interrupted: bool = False

    def matrix(self, what: str = "length") -> np.ndarray:
        """(seeds, episodes) array, cut to the shortest run."""
        rows = self.lengths if what == "length" else self.returns
        n = min(len(r) for r in rows)
        return np.array([r[:n] for r in rows], dtype=np.float64)

    def last_mean(self, n: int) -> float:
        return float(self.matrix()[:, -n:].mean())

    def per_seed_last_mean(self, n: int) -> np.ndarray:
        return self.matrix()[:, -n:].mean(axis=1)


def seed_checkpoint(out: Path, seed: int) -> Path:
    return out / "checkpoints" / f"seed_{seed}.npz"


def check_resumable(out: Path, seeds: list[int]) -> list[int]:
    """The episodes saved for each of ``seeds`` in the run ``out``, every checkpoint read and
    checked (a missing, damaged or forged one is a one-line
    :class:`~feast_rl_ros.core.checkpoint.CheckpointError` now, before any work)."""
    from ..core.checkpoint import CheckpointError, exists, load_with_fallback

    counts = []
    for s in seeds:
        path = seed_checkpoint(out, s)
        if not exists(path):
            raise CheckpointError(f"--resume: no checkpoint {path}")
        _, meta, used = load_with_fallback(path)
        if meta.get("kind") != "agent" or meta.get("batch") != 1 or "lengths" not in meta:
            raise CheckpointError(f"{used}: not a checkpoint of one seed of a feast-rl train run")
        counts.append(len(meta["lengths"]))
    return counts


class RunWriteError(OSError):
    """A run could not be written (disk full, permissions); the previous files are untouched."""


def _fsync_write(path: Path, text: str) -> None:
    with open(path, "w", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def save_run(out: Path, preset: Any, result: RunResult, extra: dict[str, Any] | None = None) -> None:
    """``out/episodes.csv``, ``out/checkpoints/seed_<s>.npz`` and ``out/run.json``, all or
    nothing (see the module docstring).  ``extra`` goes into ``run.json``."""
    from ..core.checkpoint import install, save_arrays

    out.mkdir(parents=True, exist_ok=True)
    pending = Path(tempfile.mkdtemp(prefix=".pending-", dir=out))
    try:
        try:
            staged = []
            for seed, (arrays, meta) in zip(result.seeds if result.states else [], result.states,
                                            strict=True):  # TAC, PPO and random keep no checkpoint
                tmp = pending / f"seed_{seed}.npz"
                save_arrays(tmp, arrays, meta)
                staged.append((tmp, seed_checkpoint(out, seed)))
            _fsync_write(pending / "episodes.csv", csv_text(result))
            n = min((len(r) for r in result.lengths), default=0)
            summary: dict[str, Any] = {
                "env_id": preset.env.env_id, "preset": str(preset.path) if preset.path else None,
                "seeds": result.seeds, "episodes": n,
                "episodes_per_seed": [len(r) for r in result.lengths], "steps": result.steps,
                "seconds": round(result.seconds, 3), "interrupted": result.interrupted,
                "mean_last_100": result.last_mean(100) if n else None,
                "mean_last_500": result.last_mean(500) if n else None,
                "per_seed_last_500": result.per_seed_last_mean(500).tolist() if n else [],
                "clustering": dataclasses.asdict(preset.clustering),
                "actor_critic": dataclasses.asdict(preset.actor_critic),
                "env": dataclasses.asdict(preset.env), **(extra or {}),
            }
            _fsync_write(pending / "run.json", json.dumps(summary, indent=2) + "\n")
        except OSError as exc:
            raise RunWriteError(f"could not write the run to {out}: {exc.strerror or exc}; the"
                                " files there are as they were before") from None
        for tmp, final in staged:  # renames: no space needed, each one atomic
            install(tmp, final)
        os.replace(pending / "episodes.csv", out / "episodes.csv")
        os.replace(pending / "run.json", out / "run.json")
    finally:
        shutil.rmtree(pending, ignore_errors=True)


def csv_text(result: RunResult) -> str:
    """``seed,episode,length,return``, one row per episode (episodes counted from 0)."""
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CSV_COLUMNS)
    for seed, lens, rets in zip(result.seeds, result.lengths, result.returns, strict=True):
        for e, (n, r) in enumerate(zip(lens, rets, strict=True)):
            w.writerow((seed, e, n, f"{r:g}"))
    return buf.getvalue()


def write_csv(path: Path, result: RunResult) -> None:
    """:func:`csv_text` to ``path`` (atomically: a temporary file renamed over it)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        _fsync_write(Path(tmp), csv_text(result))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make a shared results folder private
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_csv(path: Path) -> RunResult:
    """The inverse of :func:`write_csv`."""
    rows: dict[int, list[tuple[int, int, float]]] = {}
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            rows.setdefault(int(row["seed"]), []).append(
                (int(row["episode"]), int(row["length"]), float(row["return"])))
    seeds = sorted(rows)
    res = RunResult(seeds=seeds)
    for s in seeds:
        ordered = sorted(rows[s])
        res.lengths.append([n for _, n, _ in ordered])
        res.returns.append([r for _, _, r in ordered])
    return res
