"""``feast-rl evaluate`` through the three ROS nodes: the greedy episodes of saved agents played
by the pipeline (:mod:`feast_rl_ros.pipeline`), nothing learned.

* :func:`evaluate_through_nodes`: the agents of a ``feast-rl train`` run, one seed at a time, in
  lock-step, so they are the same episodes, step for step, as the in-process evaluation
  (:mod:`feast_rl_ros.experiments.evaluate`).
* :func:`evaluate_pipeline_run`: the learners of a ``feast-rl pipeline --out`` run
  (``OUT/checkpoints/clustering.npz`` and ``actor_critic.npz``), each node restoring a copy
  (``learning: false``; the run's files are never written), on the preset's env or on the robot
  of a robot preset; it records the episodes the bridge reported: length, return and end kind.
  On a robot the first episode began wherever the robot was when the bridge started, so one
  more is played and the first is left out.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

from .experiments.evaluate import EVAL_SEED_OFFSET, RUN_FILE_BYTES
from .files import read_text
from .pipeline import Pipeline, choose_domain


def evaluate_through_nodes(preset_path: Path, paths: dict[int, Path], episodes: int,
                           seed: int | None = None, log: Any = None
                           ) -> dict[int, dict[str, list[float]]]:
    """The same greedy episodes through the three ROS nodes (lock-step), one seed at a time."""
    out = {}
    for i, s in enumerate(sorted(paths)):
        env_seed = s + EVAL_SEED_OFFSET if seed is None else seed + i
        with tempfile.TemporaryDirectory(prefix="feast_eval_") as tmp:
            params: dict[str, dict[str, Any]] = {"env_bridge": {"seed": env_seed}}
            for node in ("clustering", "actor_critic"):
                copy = Path(tmp) / f"{node}.npz"  # a copy: nodes save on exit, never over the run
                shutil.copy(paths[s], copy)
                params[node] = {"checkpoint_path": str(copy), "learning": False}
            pipe = Pipeline(preset_path, episodes, env_seed, node_params=params,
                            log=log or (lambda _: None))
            run = pipe.run()
        out[s] = {"lengths": list(map(float, run.lengths)), "returns": list(run.returns)}
    return out


def evaluate_pipeline_run(preset: Any, folder: Path, paths: dict[str, Path], episodes: int,
                          seed: int | None = None, namespace: str = "", log: Any = None
                          ) -> dict[int, dict[str, list[Any]]]:
    """Greedy episodes of a pipeline run's learners through the three nodes (``learning:
    false``, each node on a copy of its checkpoint), on the preset's env or on its robot;
    ``{training seed: {"lengths", "returns", "ends"}}``."""
    run: dict[str, Any] = {}
    if (folder / "run.json").is_file():
        with contextlib.suppress(ValueError, RecursionError, OSError):
            run = json.loads(read_text(folder / "run.json", RUN_FILE_BYTES, ValueError, "run.json"))
    trained = int(run["seed"]) if isinstance(run, dict) and isinstance(run.get("seed"), int) else 0
    robot = preset.extra["env_bridge"][0].source == "topics"
    env_seed = trained + EVAL_SEED_OFFSET if seed is None else seed
    with tempfile.TemporaryDirectory(prefix="feast_eval_") as tmp:
        params: dict[str, dict[str, Any]] = {"env_bridge": {"seed": env_seed}}
        for node, path in paths.items():
            copy = Path(tmp) / f"{node}.npz"  # a copy: nodes save on exit, never over the run
            shutil.copy(path, copy)
            params[node] = {"checkpoint_path": str(copy), "learning": False}
        domain, _ = choose_domain(None)  # ROS_DOMAIN_ID: the robot's domain
        pipe = Pipeline(preset.path, episodes + robot, env_seed, domain, node_params=params,
                        log=log or (lambda _: None), namespace=namespace)
        r = pipe.run()
    first = 1 if robot else 0  # a robot's first episode began where the robot was
    return {trained: {"lengths": list(map(float, r.lengths[first:])),
                      "returns": list(r.returns[first:]), "ends": list(r.ends[first:])}}
