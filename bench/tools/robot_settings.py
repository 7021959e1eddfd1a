"""Choose the robot example's learner settings on an in-process proxy, on seeds of their own.

The robot example (``config/robot_example.yaml``) learns on a pole robot for a few hundred
episodes, far fewer than the paper's 1000, and ``bench/bench_robot.py`` claims that the last 50
of 300 episodes are at least twice as long as the first 50 in each run.  Which learner settings
do that is a choice, so it is made here, in process (gymnasium's CartPole-v1, the same dynamics
and 500-step limit as the pole robot, lock-step), on the seed block ``robot_settings``
(:data:`feast_rl_ros.experiments.seeds.BLOCKS`), never on the seeds ``bench_robot`` reports on.

    python bench/tools/robot_settings.py [--episodes 300] [--out results/robot_settings.json]

Each candidate is the robot example's clustering and actor_critic sections with some values
changed; per candidate: the mean of the first and the last 50 episodes over the block's seeds,
how many seeds reach ``last 50 >= 2 x first 50``, and the lowest ratio.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from feast_rl_ros.config import load_preset  # noqa: E402
from feast_rl_ros.experiments.runner import train  # noqa: E402
from feast_rl_ros.experiments.seeds import BLOCKS, check_selection, seed_range  # noqa: E402

CANDIDATES: dict[str, dict[str, dict[str, object]]] = {
    "robot_example as shipped": {},
    "+ cart_pole's adopted TD readings": {
        "clustering": {"td_timing": "before", "td_trace_floor": 0.5}},
    "+ readings, epsilon over 300 episodes": {
        "clustering": {"td_timing": "before", "td_trace_floor": 0.5},
        "actor_critic": {"epsilon_decay_episodes": 300.0}},
    "cart_pole preset's learner (epsilon over 500 episodes)": {
        "clustering": {"td_timing": "before", "td_trace_floor": 0.5},
        "actor_critic": {"epsilon_decay_episodes": 500.0}},
}


def measure(overrides: dict[str, dict[str, object]], seeds: range, episodes: int) -> dict:
    preset = load_preset("robot_example", overrides).with_seed(seeds.start)
    m = train(preset, episodes, len(seeds), workers=2).matrix()
    first, last = m[:, :50].mean(axis=1), m[:, -50:].mean(axis=1)
    ratio = last / first
    return {"overrides": overrides, "first_50": round(float(first.mean()), 1),
            "last_50": round(float(last.mean()), 1), "seeds_2x": int((ratio >= 2).sum()),
            "seeds": len(seeds), "lowest_ratio": round(float(ratio.min()), 2),
            "ratios": [round(float(r), 2) for r in ratio]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "robot_settings.json")
    args = ap.parse_args()
    first, count, _ = BLOCKS["robot_settings"]
    seeds = seed_range(first, count)
    check_selection(seeds, "the robot example's learner settings")
    out = {"block": f"robot_settings {seeds.start}-{seeds.stop - 1}", "episodes": args.episodes,
           "candidates": {}}
    for name, overrides in CANDIDATES.items():
        r = measure(overrides, seeds, args.episodes)
        out["candidates"][name] = r
        print(f"{name}: first 50 {r['first_50']}, last 50 {r['last_50']}, last >= 2 x first in"
              f" {r['seeds_2x']} of {r['seeds']} seeds, lowest ratio {r['lowest_ratio']}",
              flush=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    best = max(out["candidates"].items(), key=lambda kv: (kv[1]["seeds_2x"],
                                                          np.float64(kv[1]["lowest_ratio"])))
    print(f"most seeds at 2x: {best[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
