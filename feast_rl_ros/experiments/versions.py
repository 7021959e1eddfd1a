"""What a stored run was computed with: a hash of its resolved settings and of the learner code.

A stored run (``results/runs/<tag>.csv``) is reused only when both hashes match: a changed preset,
override or seed, or a change to any code that decides the numbers (the learner, the envs, the
training loop, the baselines), makes it stale, and it is computed again.  How the seeds are
shared among processes (``experiments/parallel.py``) does not decide them and is left out.  The
code hash is taken over the modules' syntax trees without docstrings, so editing a comment or a
docstring keeps the stored runs, and any change to the code does not.
"""

from __future__ import annotations

import ast
import dataclasses
import hashlib
import json
from functools import cache
from pathlib import Path
from typing import Any

PACKAGE = Path(__file__).resolve().parents[1]
_ENV_LOOP = ("envs.py", "compiled_envs.py", "experiments/batch.py", "experiments/runner.py")
_ACTOR_CRITIC = ("core/actor_critic.py", "core/schedules.py", "core/stages.py", "core/hyper.py",
                 "core/clustering.py", "core/modulation.py")
LEARNER_MODULES: dict[str, tuple[str, ...]] = {
    "proposed": _ENV_LOOP + _ACTOR_CRITIC + ("core/agent.py",),
    "tac": _ENV_LOOP + _ACTOR_CRITIC + ("experiments/baselines/tac.py", "settings/baselines.py"),
    "random": _ENV_LOOP + _ACTOR_CRITIC + ("experiments/baselines/random_agent.py",),
    "ppo": (*_ENV_LOOP, "experiments/baselines/ppo.py", "settings/baselines.py"),
}
"""For each algorithm, the modules whose code decides its runs' numbers (inside the package)."""


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and \
                isinstance(getattr(body[0], "value", None), ast.Constant) and \
                isinstance(body[0].value.value, str):
            node.body = body[1:] or [ast.Pass()]
    return tree


@cache
def code_version(algo: str = "proposed") -> str:
    """16 hex digits of the code behind ``algo``'s runs (syntax trees without docstrings or
    comments)."""
    h = hashlib.sha256()
    for rel in LEARNER_MODULES[algo]:
        tree = _strip_docstrings(ast.parse((PACKAGE / rel).read_text()))
        h.update(rel.encode())
        h.update(ast.dump(tree, include_attributes=False).encode())
    return h.hexdigest()[:16]


def _plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    if isinstance(obj, (list, tuple)):
        return [_plain(o) for o in obj]
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    return obj


NODE_ONLY = ("env_bridge", "clustering", "actor_critic")
"""Sections of ``Preset.extra`` that hold the nodes' own settings (timing, checkpoints, ...):
they do not decide an in-process run's numbers, so they are not part of its key."""


def settings_of(preset: Any, algo: str, seeds: list[int], episodes: int) -> dict[str, Any]:
    """Everything a run's numbers depend on besides the code: every resolved learning setting
    (defaults filled in; the baselines' sections too), the algorithm, the seeds and the number of
    episodes."""
    return {"algo": algo, "seeds": list(seeds), "episodes": int(episodes),
            "env": _plain(preset.env), "clustering": _plain(preset.clustering),
            "actor_critic": _plain(preset.actor_critic),
            "extra": {k: _plain(v) for k, v in sorted(preset.extra.items()) if k not in NODE_ONLY}}


ADDED_LATER: dict[str, dict[str, Any]] = {
    "clustering": {"theta_open_scope": "group", "theta_init_mode": "absolute",
                   "decay_unit": "episode"},
    "actor_critic": {"epsilon_decay_unit": "episode", "epsilon_restart": "run"},
}
"""Settings added after runs were stored, each with the value that does what the code did before
it existed (shown number-neutral when it was added): at that value a setting is left out of the
key, so the runs stored without it keep theirs; any other value makes a new key."""


HASHED_AS: dict[str, dict[str, str]] = {"clustering": {"plasticity": "learn"}}
"""Settings renamed after runs were stored (new name: old name, see ``core.params.RENAMED``):
hashed under the old name, so a run stored with the old name keeps its key."""


def settings_hash(settings: dict[str, Any]) -> str:
    """16 hex digits of ``settings`` under the current rules (node-only sections left out, and
    :data:`ADDED_LATER` settings at their old behaviour, :data:`HASHED_AS` settings under their
    old names, so a run stored with or without them keeps its key)."""
    kept = {**settings, "extra": {k: v for k, v in (settings.get("extra") or {}).items()
                                  if k not in NODE_ONLY}}
    for section, old in HASHED_AS.items():
        if isinstance(kept.get(section), dict):
            kept[section] = {old.get(k, k): v for k, v in kept[section].items()}
    for section, neutral in ADDED_LATER.items():
        if isinstance(kept.get(section), dict):
            kept[section] = {k: v for k, v in kept[section].items()
                             if not (k in neutral and v == neutral[k])}
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()[:16]


def package_versions(algo: str) -> dict[str, str]:
    """Library versions that decide the numbers too (gymnasium; PPO's torch and SB3)."""
    from importlib.metadata import PackageNotFoundError, version

    names = ["gymnasium", "numpy"] + (["torch", "stable-baselines3"] if algo == "ppo" else [])
    out = {}
    for n in names:
        try:
            out[n] = version(n)
        except PackageNotFoundError:
            out[n] = "missing"
    return out


def rekey(results: Path, algo: str, old: str, keep: tuple[str, ...] = ()) -> list[str]:
    """Give the stored runs of ``algo`` made by code version ``old`` this checkout's version,
    except the tags in ``keep``; returns the tags changed.

    Only for a code change shown not to move any number, and the showing is the procedure: rekey
    all but a few runs of each algorithm (``keep``), let ``feast-rl experiment`` compute those few
    again (they are still stale), and check with ``git diff results/runs`` that their CSVs came
    out byte for byte the same.  Runs of another algorithm or version are left alone, and only
    the code version changes: a run stale for its settings stays stale.
    """
    new = code_version(algo)
    done = []
    for meta in sorted((results / "runs").glob("*.json")):
        if meta.name.endswith(".diag.json") or meta.stem in keep:
            continue
        m = json.loads(meta.read_text())
        if (m.get("settings") or {}).get("algo") == algo and m.get("code_version") == old:
            m["code_version"] = new
            meta.write_text(json.dumps(m) + "\n")
            done.append(meta.stem)
    return done


def rekey_readings(store: Path, old: str) -> list[str]:
    """:func:`rekey` for a ``feast-rl readings`` store (``docs/readings/<preset>.json``, the
    proposed learner's): its entries measured by code version ``old`` get this checkout's."""
    results = json.loads(store.read_text())
    new, done = code_version("proposed"), []
    for key, r in results.items():
        if isinstance(r, dict) and r.get("code_version") == old:
            r["code_version"] = new
            done.append(key)
    if done:
        store.write_text(json.dumps(results, indent=1) + "\n")
    return done


def main(argv: list[str] | None = None) -> int:
    """``python -m feast_rl_ros.experiments.versions``: this checkout's code version of each
    algorithm; ``... rekey RESULTS ALGO OLD [KEEP_TAG ...]``: :func:`rekey`;
    ``... rekey-readings STORE OLD``: :func:`rekey_readings`."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    if not args:
        for algo in LEARNER_MODULES:
            print(f"{algo}: {code_version(algo)}")
        return 0
    if args[0] == "rekey-readings" and len(args) == 3:
        done = rekey_readings(Path(args[1]), args[2])
        print(f"{len(done)} reading(s) in {args[1]} now carry code version {code_version()}")
        return 0
    if args[0] != "rekey" or len(args) < 4:
        print("usage: python -m feast_rl_ros.experiments.versions [rekey RESULTS ALGO OLD"
              " [KEEP_TAG ...] | rekey-readings STORE OLD]", file=sys.stderr)
        return 2
    done = rekey(Path(args[1]), args[2], args[3], tuple(args[4:]))
    print(f"{len(done)} stored {args[2]} run(s) now carry code version {code_version(args[2])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
