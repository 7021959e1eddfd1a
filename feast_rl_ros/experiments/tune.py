"""Hyperparameter tuning with Optuna's TPE sampler, as in the paper (section 3.3).

``feast-rl tune --preset cart_pole --trials 200 --seeds 3 --prune --out runs/tune_cp``

* sampler: TPE after 10 random start-up trials; objective: the mean episode length over the
  last 500 of 1000 episodes (maximised for CartPole, minimised where shorter is better),
  averaged over ``--seeds`` seeds;
* search space: ``config/tune_<preset>.yaml`` (Table 3's choices for the proposed model, plus the
  readings of the open points), ``section: {key: [choices]}``;
* storage: SQLite in ``--out`` by default; with a PostgreSQL URL (``postgresql+psycopg2://...``)
  any number of ``feast-rl tune`` processes, on one machine or many, share one study;
* resumable: the same command continues a study; a trial left running by a killed worker is
  marked failed (heartbeats) and not counted;
* ``--prune``: Optuna's median pruner on the running mean every 100 episodes, from half the
  episodes on (``summary.json`` counts the episodes run against those without pruning);
* a configuration proposed again (TPE does that in an all-categorical space) gets the stored
  result of its first trial instead of a second training run;
* the best parameters are written as a preset file (``--out``/best.yaml) that ``feast-rl train``
  and the nodes accept.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Any

from ..config import PresetError, config_dirs, load_preset, to_yaml
from ..files import read_text
from ..params_file import MAX_BYTES, parse_yaml
from .runner import train

HIGHER_IS_BETTER = {"CartPole-v1": True}
REPORT_EVERY = 100
HEARTBEAT = 30  # seconds


STORAGE_DRIVERS = {"sqlite": ("", "pysqlite"), "postgresql": ("", "psycopg2")}
"""Storage URL schemes taken (``sqlite:///FILE``, ``postgresql[+psycopg2]://...``)."""
CONNECT_TIMEOUT = 2  # seconds; libpq's least


def _masked(url: str) -> str:
    """``url`` with any password hidden, cut for a message."""
    import re

    return re.sub(r"(://[^:/@]*):[^@/]*@", r"\1:***@", url)[:160]


def check_storage(url: str) -> str:
    """An Optuna storage URL that can be used (PostgreSQL's with its driver named), or a one-line
    :class:`PresetError` within a few
    seconds: the scheme (SQLite or PostgreSQL through psycopg2), a SQLite file's folder, and a
    PostgreSQL server that answers (``connect_timeout`` :data:`CONNECT_TIMEOUT` s) - all before
    Optuna is imported, instead of its traceback after retries."""
    from ..files import check_regular

    scheme, sep, rest = url.partition("://")
    dialect, _, driver = scheme.partition("+")
    if not sep or driver not in STORAGE_DRIVERS.get(dialect, ()):
        raise PresetError(f"--storage {_masked(url)}: not a storage this takes; give"
                          " sqlite:///FILE or postgresql+psycopg2://USER@HOST/DATABASE")
    if dialect == "sqlite":
        db = Path(rest[1:].split("?", 1)[0]) if rest.startswith("/") else None
        if db is None or str(db) in ("", ":memory:"):
            raise PresetError(f"--storage {_masked(url)}: give a file (sqlite:///FILE), a study"
                              " in memory is lost when the process ends")
        if not db.parent.is_dir():
            raise PresetError(f"--storage {_masked(url)}: no folder {db.parent}")
        if os.path.lexists(db):
            check_regular(db, PresetError, "SQLite database file")
        return url
    url = f"postgresql+psycopg2://{rest}"  # SQLAlchemy's default driver may be another
    try:
        import sqlalchemy
        from sqlalchemy.pool import NullPool

        engine = sqlalchemy.create_engine(url, poolclass=NullPool,
                                          connect_args={"connect_timeout": CONNECT_TIMEOUT})
        with engine.connect():
            pass
    except ImportError as exc:
        raise PresetError(f"--storage {_masked(url)}: needs {exc.name} (pip install"
                          " psycopg2-binary)") from None
    except Exception as exc:  # sqlalchemy wraps the driver's error; its first line says it
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines() or ["no reason given"]
        raise PresetError(f"--storage {_masked(url)}: cannot connect ({reason[0][:200]})"
                          ) from None
    return url


def load_space(preset: str, path: str | None = None) -> dict[str, dict[str, list[Any]]]:
    """``{section: {key: [choices]}}`` from ``config/tune_<preset>.yaml`` (or ``path``)."""
    if path is None:
        name = Path(preset).stem
        for d in config_dirs():
            cand = d / f"tune_{name}.yaml"
            if cand.is_file():
                path = str(cand)
                break
        else:
            raise PresetError(f"no search space config/tune_{name}.yaml; give --space FILE")
    space = parse_yaml(read_text(path, MAX_BYTES, PresetError, "search space (YAML)"), str(path),
                       flat_lists=False)
    if not isinstance(space, dict):
        raise PresetError(f"{path}: expected {{section: {{key: [choices]}}}}")
    for sec, keys in space.items():
        if not isinstance(keys, dict) or not all(isinstance(v, list) and v for v in keys.values()):
            raise PresetError(f"{path}: section '{sec}' must map keys to non-empty lists of choices")
    # every choice must be a valid preset value: fail before the first trial
    for sec, keys in space.items():
        for key, choices in keys.items():
            for c in choices:
                load_preset(preset, {sec: {key: c}})
    return space


def suggest(trial: Any, space: dict[str, dict[str, list[Any]]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for sec, keys in space.items():
        for key, choices in keys.items():
            # Optuna's categorical needs hashable scalars: lists (obs bounds) go as JSON strings
            enc = [json.dumps(c) if isinstance(c, list) else c for c in choices]
            v = trial.suggest_categorical(f"{sec}.{key}", enc)
            out.setdefault(sec, {})[key] = json.loads(v) if isinstance(v, str) and v[:1] == "[" else v
    return out


def decode(params: dict[str, Any]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for name, v in params.items():
        sec, key = name.split(".", 1)
        out.setdefault(sec, {})[key] = json.loads(v) if isinstance(v, str) and v[:1] == "[" else v
    return out


def _open_study(optuna: Any, name: str, storage: str, direction: str, pruner: Any) -> Any:
    """Create or join the study.  Workers that start together race to create the database schema
    and the study; the loser gets an integrity error and simply joins on a later attempt."""
    import random
    import time

    delay = 0.2
    for attempt in range(8):
        try:
            # heartbeats: a trial whose worker was killed (a session ended) is marked failed
            # when the next worker starts, instead of staying "running" for ever
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                rdb = optuna.storages.RDBStorage(storage, heartbeat_interval=HEARTBEAT,
                                                 grace_period=3 * HEARTBEAT)
            return optuna.create_study(
                study_name=name, storage=rdb, load_if_exists=True, direction=direction,
                pruner=pruner, sampler=optuna.samplers.TPESampler(n_startup_trials=10))
        except Exception:  # sqlalchemy IntegrityError / ProgrammingError from the concurrent DDL
            if attempt == 7:
                raise
            time.sleep(delay * (1.0 + random.random()))
            delay *= 2
    raise AssertionError("unreachable")


def objective_value(lengths: list[list[int]], last: int) -> float:
    return float(sum(sum(r[-last:]) / len(r[-last:]) for r in lengths) / len(lengths))


def tune(preset: str, trials: int, episodes: int = 1000, seeds: int = 3, storage: str | None = None,
         study: str | None = None, out: Path = Path("runs/tune"), prune: bool = False,
         space_file: str | None = None, seed: int = 0, progress: bool = True) -> Any:
    """Run ``trials`` trials (in this process) of a study that other processes may share."""
    from .seeds import check_selection

    check_selection(range(seed, seed + seeds), "feast-rl tune")
    out.mkdir(parents=True, exist_ok=True)
    storage = check_storage(storage or f"sqlite:///{(out / 'study.db').resolve()}")
    import optuna

    if not progress:
        optuna.logging.set_verbosity(optuna.logging.WARNING)
    base = load_preset(preset)
    space = load_space(preset, space_file)
    higher = HIGHER_IS_BETTER.get(base.env.env_id, False)
    name = study or f"feast_{Path(preset).stem}"
    # report steps are episode counts; no pruning before half the episodes (early CartPole lengths
    # are ~20 for every setting and say nothing)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=episodes // 2) \
        if prune else optuna.pruners.NopPruner()
    st = _open_study(optuna, name, storage, "maximize" if higher else "minimize", pruner)
    last = min(500, episodes)

    def objective(trial: Any) -> float:
        overrides = suggest(trial, space)
        # an all-categorical space makes TPE propose a configuration again: reuse its result
        # (a run is deterministic in its seeds) instead of training it a second time
        for old in st.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,
                                                          optuna.trial.TrialState.PRUNED)):
            if old.number != trial.number and old.params == trial.params:
                trial.set_user_attr("duplicate_of", old.number)
                trial.set_user_attr("episodes", 0)
                if old.state == optuna.trial.TrialState.PRUNED:
                    raise optuna.TrialPruned(f"same configuration as trial {old.number} (pruned)")
                return float(old.value)
        p = load_preset(preset, overrides).with_seed(seed)
        recent: dict[int, list[int]] = {}
        done = {"n": 0}

        def on_episode(s: int, episode: int, length: int, ret: float) -> None:
            recent.setdefault(s, []).append(length)
            done["n"] += 1
            if prune and done["n"] % (REPORT_EVERY * seeds) == 0:
                step = done["n"] // seeds
                value = sum(sum(v[-REPORT_EVERY:]) / len(v[-REPORT_EVERY:]) for v in recent.values()) \
                    / len(recent)
                trial.report(value, step)
                if trial.should_prune():
                    trial.set_user_attr("episodes", done["n"])
                    raise optuna.TrialPruned(f"pruned at episode {step}")

        r = train(p, episodes, seeds, on_episode=on_episode, workers=1)
        value = objective_value(r.lengths, last)
        trial.set_user_attr("steps", r.steps)
        trial.set_user_attr("episodes", episodes * seeds)
        return value

    st.optimize(objective, n_trials=trials, show_progress_bar=progress, catch=())
    complete = [t for t in st.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if complete:
        best = st.best_trial
        header = (f"# Best of study '{name}' ({len(complete)} complete trials): mean length over the"
                  f" last {last} of {episodes} episodes = {best.value:.1f}\n"
                  f"# seeds {seed}..{seed + seeds - 1}; base preset {preset}; trial {best.number}\n")
        (out / "best.yaml").write_text(to_yaml(load_preset(preset, decode(best.params)), header))
        summary = {"study": name, "storage": storage.split("@")[-1], "best_value": best.value,
                   "best_params": best.params, "complete": len(complete),
                   "pruned": sum(t.state == optuna.trial.TrialState.PRUNED for t in st.trials),
                   "episodes_run": sum(t.user_attrs.get("episodes", 0) for t in st.trials),
                   "episodes_without_pruning": len(st.trials) * episodes * seeds}
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return st

