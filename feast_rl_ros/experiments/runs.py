"""Runs of one algorithm on one env, stored in ``DIR/runs/<tag>.csv`` and reused while their
settings and learner code stay the same: what every experiment (``suite.py``, ``factorial.py``,
``screen.py``) is made of, with the scale of an experiment and the names of its seed blocks."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import load_preset
from .runner import train
from .seeds import HELD_OUT, reporting_name
from .store import RunResult, read_csv, write_csv
from .versions import code_version, package_versions, settings_hash, settings_of


@dataclass
class Scale:
    """How big an experiment is: the paper's sizes, or ``--quick`` for the test suite.

    ``blocks``: the first seed of each block of seeds every run is made on: the paper's protocol
    (seeds 0..) and the held-out block (1000..), so each table shows both side by side."""

    seeds: int
    episodes: int
    ablation_seeds: int
    ablation_episodes: int
    ablation_last: int
    workers: int = 2
    blocks: tuple[int, ...] = (0, HELD_OUT.start)


FULL = Scale(seeds=10, episodes=1000, ablation_seeds=30, ablation_episodes=2000, ablation_last=1000)
QUICK = Scale(seeds=2, episodes=10, ablation_seeds=3, ablation_episodes=20, ablation_last=10,
              workers=1)

ENVS = {"mountain_car": "MountainCar-v0", "cart_pole": "CartPole-v1", "acrobot": "Acrobot-v1"}
HIGHER_IS_BETTER = {"mountain_car": False, "cart_pole": True, "acrobot": False}


def block_label(first: int, n: int) -> str:
    """``seeds 0-29``, ``held out 1000-1029`` or ``reporting 2000-2029``: a table's column head
    for a block of runs."""
    return f"{reporting_name(first) or 'seeds'} {first}-{first + n - 1}"


def block_tag(tag: str, first: int) -> str:
    """A stored run's name for seed block ``first`` (the paper's block keeps the plain name)."""
    return tag if first == 0 else f"{tag}_s{first}"


_RUN_SECONDS: dict[str, float] = {}  # the runs an experiment used -> seconds they took to compute


def log(line: str) -> None:
    import sys

    print(line, file=sys.stderr, flush=True)


def cached(out: Path, tag: str, settings: dict[str, Any], run: Callable[[], RunResult],
           extra: Callable[[RunResult, Path], None] | None = None, needs: tuple[str, ...] = ()
           ) -> RunResult:
    """The run ``tag`` from ``out/runs/<tag>.csv`` if it was made with these settings by this
    learner code (``<tag>.json`` keeps both hashes, the settings themselves and the seconds the
    run took), else computed and stored there.  ``extra(result, csv_path)`` writes more files of
    the run (``needs``: their suffixes, e.g. ``.diag.json``, which a stored run must also have)."""
    path = out / "runs" / f"{tag}.csv"
    meta = path.with_suffix(".json")
    want = {"settings_hash": settings_hash(settings), "code_version": code_version(settings["algo"])}
    if path.exists() and meta.exists():
        stored = json.loads(meta.read_text())
        have = {k: stored.get(k) for k in want}
        if isinstance(stored.get("settings"), dict):  # the key by the current rules
            have["settings_hash"] = settings_hash(stored["settings"])
        missing = [s for s in needs if not path.with_suffix(s).exists()]
        if have == want and not missing:
            result = read_csv(path)
            result.seconds = float(stored["seconds"])
            _RUN_SECONDS[tag] = result.seconds
            return result
        why = ("its settings changed" if have["settings_hash"] != want["settings_hash"] else
               "the learner code changed" if have["code_version"] != want["code_version"] else
               f"it has no {missing[0]}")
        log(f"feast-rl experiment: stored run {tag} is stale ({why}); computing it again")
    path.parent.mkdir(parents=True, exist_ok=True)
    result = run()
    write_csv(path, result)
    if extra is not None:
        extra(result, path)
    meta.write_text(json.dumps({"seconds": round(result.seconds, 1), "steps": result.steps, **want,
                                "packages": package_versions(settings["algo"]),
                                "settings": settings}) + "\n")
    _RUN_SECONDS[tag] = result.seconds
    return result


def default_preset(env: str, algo: str) -> str:
    return {"proposed": env, "tac": f"tac_{env}", "random": env, "ppo": f"ppo_{env}"}[algo]


def run_algo(env: str, algo: str, scale: Scale, out: Path, seeds: int | None = None,
             episodes: int | None = None, overrides: dict | None = None, tag: str | None = None,
             preset: str | None = None, seed: int = 0, probe: Any = None) -> RunResult:
    """One algorithm on one env, seeds ``seed..seed+seeds-1``, cached as ``out/runs/<tag>.csv``.

    It runs exactly what its preset file says, through the same :func:`train` as ``feast-rl
    train --preset P``: the preset's own algorithm (a ``tac`` or ``ppo`` section) or, for
    ``random``, the random agent on the preset's env."""
    seeds = seeds or scale.seeds
    episodes = episodes or scale.episodes
    tag = block_tag(tag or f"{env}_{algo}_{seeds}x{episodes}", seed)
    p = load_preset(preset or default_preset(env, algo), overrides).with_seed(seed)
    settings = settings_of(p, algo, list(range(seed, seed + seeds)), episodes)
    extra, needs = None, ()
    if probe is not None:
        settings["probe"] = {"every": probe.every, "share": probe.share, "n": len(probe.probes)}
        needs = (".diag.json",)

        def extra(result: RunResult, path: Path) -> None:
            path.with_suffix(".diag.json").write_text(json.dumps(result.diagnostics) + "\n")

    return cached(out, tag, settings, lambda: train(
        p, episodes, seeds, workers=scale.workers, algo="random" if algo == "random" else None,
        probe=probe), extra=extra, needs=needs)


def diagnostics(out: Path, tag: str) -> list[dict[str, Any]]:
    """The representation diagnostics stored beside run ``tag`` (see :func:`run_algo`)."""
    return json.loads((out / "runs" / f"{tag}.diag.json").read_text())
