"""Measure the readings of the paper's open points: one training run per variant of a preset.

``feast-rl readings --preset cart_pole --seeds 5 --episodes 1000 --out docs/readings``
trains the preset and each variant (one setting changed) on the same seeds, and writes
``<out>/<preset>.json`` (resumable: finished variants are kept and skipped) and
``<out>/<preset>.md``, a table of the mean episode length over the last 500 episodes with the
lowest and highest seed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..config import load_preset
from .runner import train

Overrides = dict[str, dict[str, Any]]

COMMON: dict[str, tuple[str, Overrides]] = {
    "no_td": ("without TD modulation (eta_td = 0)", {"clustering": {"eta_td": 0.0}}),
    "static": ("static clusters (plasticity = false)", {"clustering": {"plasticity": False}}),
    "td_input_current": ("td_input: current", {"clustering": {"td_input": "current"}}),
    "trace_on_eligible": ("trace_on: eligible", {"clustering": {"trace_on": "eligible"}}),
    "td_clip_off": ("td_clip: false", {"clustering": {"td_clip": False}}),
    "tau_i_1": ("tau_i = 1", {"clustering": {"tau_i": 1.0}}),
    "tau_i_50": ("tau_i = 50", {"clustering": {"tau_i": 50.0}}),
    "decay_exponential": ("decay_mode: exponential", {"clustering": {"decay_mode": "exponential"}}),
    "epsilon_exponential": ("epsilon_decay_mode: exponential",
                            {"actor_critic": {"epsilon_decay_mode": "exponential"}}),
    "trace_gamma": ("trace_gamma: true", {"actor_critic": {"trace_gamma": True}}),
    "terminal_reward_0": ("terminal reward replaced by 0",
                          {"env_bridge": {"replace_terminal_reward": True, "terminal_reward": 0.0}}),
    "theta_init_0.1": ("theta_init = 0.1", {"clustering": {"theta_init": 0.1}}),
    "td_timing_before": ("td_timing: before", {"clustering": {"td_timing": "before"}}),
    "td_trace_floor_0.5": ("td_trace_floor = 0.5", {"clustering": {"td_trace_floor": 0.5}}),
    "time_limit_terminal": ("time limit as a terminal state (old Gym)",
                            {"env_bridge": {"time_limit": "terminal"}}),
}

PER_PRESET: dict[str, dict[str, tuple[str, Overrides]]] = {
    "cart_pole": {
        "velocity_bounds_3": ("velocity bounds +-3, +-3.5 (wide)", {"clustering": {
            "obs_low": [-2.4, -3.0, -0.2095, -3.5], "obs_high": [2.4, 3.0, 0.2095, 3.5]}}),
        "velocity_bounds_1": ("velocity bounds +-1", {"clustering": {
            "obs_low": [-2.4, -1.0, -0.2095, -1.0], "obs_high": [2.4, 1.0, 0.2095, 1.0]}}),
        "velocity_bounds_0.5": ("velocity bounds +-0.5", {"clustering": {
            "obs_low": [-2.4, -0.5, -0.2095, -0.5], "obs_high": [2.4, 0.5, 0.2095, 0.5]}}),
    },
    "acrobot": {
        "td_layers_all": ("td_layers: all", {"clustering": {"td_layers": "all"}}),
        "td_layers_last": ("td_layers: last", {"clustering": {"td_layers": "last"}}),
    },
}


def variants(preset: str) -> dict[str, tuple[str, Overrides]]:
    return {"preset": ("the preset as shipped", {}), **PER_PRESET.get(preset, {}), **COMMON}


def _version(p: Any, seeds: int, episodes: int) -> dict[str, str]:
    """What a reading of preset ``p`` (resolved) is measured with: its settings' hash and the
    code's."""
    from .versions import code_version, settings_hash, settings_of

    return {"settings_hash": settings_hash(settings_of(p, "proposed", list(range(seeds)), episodes)),
            "code_version": code_version()}


def stale(preset: str, results: dict[str, Any]) -> list[str]:
    """The stored variants of ``preset`` measured with other settings or code than today's (the
    preset or the learner changed since): ``measure`` computes them again."""
    out = []
    for key, r in results.items():
        try:
            now = _version(load_preset(preset, r["overrides"]), len(r["seeds"]), r["episodes"])
        except (KeyError, TypeError, ValueError):
            out.append(key.split("@")[0])
            continue
        if any(r.get(k) != v for k, v in now.items()):
            out.append(r.get("variant", key))
    return out


def measure(preset: str, seeds: int, episodes: int, out: Path, workers: int = 1,
            only: list[str] | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run every variant not yet in ``out/<preset>.json``; returns all results."""
    from .seeds import check_selection

    check_selection(range(seeds), "feast-rl readings")
    out.mkdir(parents=True, exist_ok=True)
    store = out / f"{preset}.json"
    results: dict[str, Any] = json.loads(store.read_text()) if store.exists() else {}
    for name, (label, overrides) in variants(preset).items():
        if only and name not in only:
            continue
        key = f"{name}@{seeds}x{episodes}"
        p = load_preset(preset, overrides)
        version = _version(p, seeds, episodes)
        if key in results and all(results[key].get(k) == v for k, v in version.items()):
            continue
        t0 = time.perf_counter()
        r = train(p, episodes, seeds, workers=workers)
        per_seed = r.per_seed_last_mean(500)
        results[key] = {"variant": name, "label": label, "overrides": overrides, "seeds": r.seeds,
                        "episodes": episodes, "mean_last_500": float(per_seed.mean()),
                        "min_seed": float(per_seed.min()), "max_seed": float(per_seed.max()),
                        "per_seed_last_500": per_seed.tolist(),
                        "seconds": round(time.perf_counter() - t0, 1), **version}
        store.write_text(json.dumps(results, indent=1) + "\n")
        log(f"{preset} {name:24s} {per_seed.mean():7.1f} (seeds {per_seed.min():.0f}-{per_seed.max():.0f})")
    write_table(preset, results, out / f"{preset}.md")
    return results


def write_table(preset: str, results: dict[str, Any], path: Path) -> None:
    lines = [f"### {preset}: mean episode length over the last 500 episodes", "",
             "| variant | setting | mean | lowest seed | highest seed | seeds x episodes |",
             "| --- | --- | ---: | ---: | ---: | --- |"]
    for r in results.values():
        lines.append(f"| {r['variant']} | {r['label']} | {r['mean_last_500']:.1f} | {r['min_seed']:.1f}"
                     f" | {r['max_seed']:.1f} | {len(r['seeds'])} x {r['episodes']} |")
    path.write_text("\n".join(lines) + "\n")
