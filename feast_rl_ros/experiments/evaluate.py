"""``feast-rl evaluate``: greedy episodes from saved agents, nothing learned (deploying what was
learned), as Stable-Baselines3's ``evaluate_policy``: the mean and standard deviation of the
episode return (and length) for each seed.

Every agent of ``--checkpoints DIR`` (``DIR/checkpoints/seed_<s>.npz`` of a ``feast-rl train``
run, or the folder of the ``.npz`` files itself) plays ``--episodes`` episodes with learning off
(:attr:`~feast_rl_ros.core.agent.Agent.learning`: greedy actions, no weight, threshold, trace or
schedule changes), in one batch, on envs seeded ``seed + EVAL_SEED_OFFSET`` (episodes it never
trained on) unless ``--seed`` says otherwise.  ``--through-nodes`` plays the same episodes
through the three ROS nodes (``learning: false``, each node restoring a copy of the checkpoint):
in lock-step they are the same episodes, step for step.

A ``feast-rl pipeline --out`` run (a gymnasium preset's or a robot's) keeps its learners'
checkpoints as ``OUT/checkpoints/clustering.npz`` and ``actor_critic.npz`` (:func:`node_checkpoints`).
Playing episodes through the nodes is :mod:`feast_rl_ros.evaluate_nodes`, beside the pipeline
it runs; this module runs no process.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

EVAL_SEED_OFFSET = 100_000
"""Evaluation envs are seeded ``training seed + EVAL_SEED_OFFSET`` by default."""


def checkpoints(folder: Path) -> dict[int, Path]:
    """``{seed: path}`` of the agents of a run folder (or of a folder of ``seed_<s>.npz``)."""
    d = folder / "checkpoints" if (folder / "checkpoints").is_dir() else folder
    out = {}
    for p in sorted(d.glob("seed_*.npz")):
        m = re.fullmatch(r"seed_(\d+)\.npz", p.name)
        if m:
            out[int(m.group(1))] = p
    if not out:
        raise ValueError(f"{folder}: no checkpoints/seed_<s>.npz (a feast-rl train --out folder)")
    return out


RUN_FILE_BYTES = 16 * 1024**2


def trained_with(preset: Any, folder: Path, paths: dict[int, Path]) -> dict[str, Any]:
    """What trained the agents of ``folder`` (its ``run.json`` and the checkpoints' own
    metadata), refusing a preset of another algorithm or env in one line: the agents are the
    proposed agent's (TAC, PPO and random runs keep no checkpoint), on the env they were
    trained on.  Returns what ``evaluation.json`` records of the training run."""
    from ..core.checkpoint import CheckpointError, load_with_fallback
    from ..files import read_text
    from .batch import algo_of

    run: dict[str, Any] = {}
    run_file = folder / "run.json"
    if os.path.lexists(run_file):
        try:
            run = json.loads(read_text(run_file, RUN_FILE_BYTES, CheckpointError, "run.json"))
        except (ValueError, RecursionError) as exc:
            raise CheckpointError(f"{run_file}: not a run summary ({str(exc)[:120]})") from None
        if not isinstance(run, dict):
            raise CheckpointError(f"{run_file}: not a run summary")
    algo = run.get("algo", "proposed")
    if algo_of(preset) != algo:
        source = f" (trained with {run['preset']})" if run.get("preset") else ""
        raise CheckpointError(f"--preset {preset.path} is a preset of the {algo_of(preset)} agent;"
                              f" the checkpoints in {folder} are of the {algo} agent{source}")
    env_ids = {load_with_fallback(p)[1].get("env_id") for p in paths.values()}
    env_ids |= {run["env_id"]} if isinstance(run.get("env_id"), str) else set()
    if env_ids - {None, preset.env.env_id}:
        raise CheckpointError(f"--preset {preset.path} is for {preset.env.env_id}; the checkpoints"
                              f" in {folder} are for {', '.join(sorted(str(e) for e in env_ids - {None}))}")
    return {"trained_with": run.get("preset"), "algo": algo}


def evaluate_in_process(preset: Any, paths: dict[int, Path], episodes: int,
                        seed: int | None = None) -> dict[int, dict[str, list[float]]]:
    """Greedy episodes of every agent, batched; ``{seed: {"lengths", "returns"}}``."""
    import dataclasses

    from ..core.checkpoint import CheckpointError, load_agents
    from ..envs import EnvBatch

    seeds = sorted(paths)
    agent, metas = load_agents([paths[s] for s in seeds])
    env_ids = {m.get("env_id") for m in metas}
    if env_ids - {None, preset.env.env_id}:
        raise CheckpointError(f"the checkpoints are for {sorted(env_ids)}, the preset's env is"
                              f" {preset.env.env_id}")
    agent.learning = False
    # each agent on its own env; seeds consecutive from the first one's (as a training batch)
    firsts = [s + EVAL_SEED_OFFSET if seed is None else seed + i for i, s in enumerate(seeds)]
    envs = [EnvBatch(dataclasses.replace(preset.env, seed=f), 1) for f in firsts]
    if agent.clustering.obs_dim != envs[0].obs_dim:
        raise CheckpointError(f"the checkpoints observe {agent.clustering.obs_dim} dimensions,"
                              f" {preset.env.env_id} has {envs[0].obs_dim}")
    out: dict[int, dict[str, list[float]]] = {s: {"lengths": [], "returns": []} for s in seeds}
    obs = np.stack([e.reset()[0] for e in envs])
    reward = np.zeros(len(seeds))
    term = np.zeros(len(seeds), dtype=bool)
    trunc = np.zeros(len(seeds), dtype=bool)
    active = np.ones(len(seeds), dtype=bool)
    while active.any():
        actions = agent.step(obs, reward, term, trunc, None if active.all() else active)[0]
        for b, env in enumerate(envs):
            if not active[b]:
                continue
            for _, length, ret in env.finished:
                out[seeds[b]]["lengths"].append(length)
                out[seeds[b]]["returns"].append(ret)
            if len(out[seeds[b]]["lengths"]) >= episodes:
                active[b] = False
                continue
            o, r, te, tr = env.step(actions[b:b + 1], np.ones(1, dtype=bool))
            obs[b], reward[b], term[b], trunc[b] = o[0], r[0], te[0], tr[0]
    return out


LEARNERS = ("clustering", "actor_critic")


def node_checkpoints(folder: Path) -> dict[str, Path] | None:
    """The learners' checkpoints of a ``feast-rl pipeline --out`` folder, or None if it has none
    (then it may be a ``feast-rl train`` run: :func:`checkpoints`)."""
    from ..core.checkpoint import CheckpointError

    paths = {n: folder / "checkpoints" / f"{n}.npz" for n in LEARNERS}
    have = [n for n, p in paths.items() if p.is_file()]
    if not have:
        return None
    if len(have) < len(paths):
        missing = sorted(set(paths) - set(have))
        raise CheckpointError(f"{folder}: checkpoints/{missing[0]}.npz is missing (a feast-rl"
                              " pipeline run keeps both learners')")
    return paths


def summary(results: dict[int, dict[str, list[float]]]) -> dict[str, Any]:
    """Per seed and over all seeds: mean and standard deviation of returns and lengths."""
    def stats(x: list[float]) -> tuple[float, float]:
        a = np.asarray(x, dtype=np.float64)
        return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0

    per_seed = {}
    for s, r in results.items():
        (mr, sr), (ml, sl) = stats(r["returns"]), stats(r["lengths"])
        per_seed[s] = {"mean_return": mr, "std_return": sr, "mean_length": ml, "std_length": sl,
                       "episodes": len(r["lengths"])}
        if "ends" in r:  # how the episodes ended, as the bridge reported them
            per_seed[s]["ends"] = {k: r["ends"].count(k) for k in sorted(set(r["ends"]))}
    allr = [x for r in results.values() for x in r["returns"]]
    alll = [x for r in results.values() for x in r["lengths"]]
    (mr, sr), (ml, sl) = stats(allr), stats(alll)
    return {"per_seed": per_seed, "mean_return": mr, "std_return": sr, "mean_length": ml,
            "std_length": sl}


def write(out: Path, results: dict[int, dict[str, list[float]]], info: dict[str, Any]) -> str:
    sm = summary(results)
    (out / "evaluation.json").write_text(json.dumps({**info, **sm, "episodes": results}, indent=1)
                                         + "\n")
    lines = ["| seed | episodes | return: mean (std) | length: mean (std) |",
             "| ---: | ---: | ---: | ---: |"]
    for s, r in sm["per_seed"].items():
        lines.append(f"| {s} | {r['episodes']} | {r['mean_return']:.1f} ({r['std_return']:.1f}) |"
                     f" {r['mean_length']:.1f} ({r['std_length']:.1f}) |")
    lines.append(f"| all | {sum(r['episodes'] for r in sm['per_seed'].values())} |"
                 f" {sm['mean_return']:.1f} ({sm['std_return']:.1f}) | {sm['mean_length']:.1f}"
                 f" ({sm['std_length']:.1f}) |")
    text = "\n".join(lines) + "\n"
    (out / "evaluation.md").write_text(text)
    return text
