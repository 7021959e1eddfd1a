"""``feast-rl experiment td_readings``: the readings of eqs. 13-14 against each other.

Why does TD modulation not help here, when the paper finds it the key ingredient?  Four open
points of eqs. 13-14 decide what it does, each a setting of the clustering layers:

=================  ======================  =====================================================
factor             levels                  the open point
=================  ======================  =====================================================
``td_timing``      after, before           which traces: after the new winner set its own, or
                                           as they stood at t (as eqs. 11-12 use theirs)
``trace_on``       winner, eligible        which neurons get a trace ("each time neuron i is
                                           eligible")
``td_input``       stored, current         which x: the input that set the trace, or the latest
``td_trace_floor`` 1e-6, 0.5               how long a spike is modulated (~130 or ~7 steps)
=================  ======================  =====================================================

All 16 cells run under the ablation protocol (30 runs x 2000 episodes, mean of the last 1000) on
the factorial's own seeds (100-129), at Table 3's eta_td and at the preset's, on CartPole and on
Acrobot configurations (c) and (d).  Each run also records the representation diagnostics of
:mod:`~feast_rl_ros.experiments.representation`.  The best cell of each configuration (chosen on
seeds 100-129) is then run on the held-out seeds 1000-1029 with TD modulation on and off
(eta_td = 0), and against the preset as shipped: a reading is adopted only if it is significantly
better there.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import load_preset
from . import representation
from .runs import ENVS, HIGHER_IS_BETTER, Scale, block_label, block_tag, diagnostics, run_algo
from .seeds import BLOCKS, HELD_OUT, check_selection
from .stats import compare, mean_std, run_means

FACTORS: tuple[tuple[str, tuple[Any, ...]], ...] = (
    ("td_timing", ("after", "before")),
    ("trace_on", ("winner", "eligible")),
    ("td_input", ("stored", "current")),
    ("td_trace_floor", (1e-6, 0.5)),
)
"""The four factors and their levels (the first level of each is the current default)."""


@dataclass(frozen=True)
class Setup:
    """One configuration of the paper: its env, its preset and its eta_td levels."""

    env: str
    preset: str
    label: str
    levels: tuple[tuple[str, dict[str, Any]], ...]  # (name, clustering overrides)


SETUPS = (
    Setup("cart_pole", "cart_pole", "CartPole (b)", (
        ("table3", {"eta_td": 0.1, "eta_td_decay_factor": 1.0}),  # Table 3: 0.1, no decay given
        ("preset", {}))),                                          # 0.1 decaying to 1e-3
    Setup("acrobot", "acrobot", "Acrobot (c)", (
        ("table3", {"eta_td": 1e-2}),
        ("preset", {}))),                                          # 1e-4 (tuned)
    Setup("acrobot", "acrobot_single_layer", "Acrobot (d)", (
        ("table3", {}),)),                                         # the preset is Table 3's 1e-2
)


def cells() -> list[dict[str, Any]]:
    """The 16 combinations of the factors' levels, defaults first."""
    names = [f for f, _ in FACTORS]
    return [dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(levels for _, levels in FACTORS))]


def cell_name(cell: dict[str, Any]) -> str:
    return "-".join(f"{v:g}" if isinstance(v, float) else str(v) for v in cell.values())


def _tag(setup: Setup, level: str, cell: dict[str, Any], scale: Scale) -> str:
    return (f"td_readings_{setup.preset}_{level}_{cell_name(cell)}_{scale.ablation_seeds}x"
            f"{scale.ablation_episodes}")


def _probe(setup: Setup, scale: Scale) -> representation.Probe:
    every = 50 if scale.ablation_episodes >= 500 else 5
    return representation.Probe(representation.probe_set(ENVS[setup.env]), every=every)


def run_cell(setup: Setup, level: str, cell: dict[str, Any], scale: Scale, out: Path,
             seed: int, eta_off: bool = False) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """One cell (at eta_td level ``level``, or with eta_td = 0) on seed block ``seed``: the
    per-run means and the representation diagnostics."""
    overrides = {**dict(setup.levels)[level], **cell}
    if eta_off:
        overrides["eta_td"] = 0.0
    tag = _tag(setup, level, cell, scale) + ("_no_td" if eta_off else "")
    r = run_algo(setup.env, "proposed", scale, out, seeds=scale.ablation_seeds,
                 episodes=scale.ablation_episodes, overrides={"clustering": overrides},
                 preset=setup.preset, tag=tag, seed=seed, probe=_probe(setup, scale))
    return r.matrix(), diagnostics(out, block_tag(tag, seed))


def _ships(setup: Setup, cell: dict[str, Any]) -> bool:
    """Does preset ``setup.preset`` as shipped carry the factors' levels of ``cell``?"""
    c = load_preset(setup.preset).clustering
    return all(getattr(c, f) == v for f, v in cell.items())


def _after(scale: Scale) -> int:
    """Diagnostics are summarised after this many episodes (the representation has settled)."""
    return min(500, scale.ablation_episodes // 4)


def _paired_effects(means: dict[str, dict[str, float]], higher: bool) -> list[str]:
    """For each factor: the mean change from its first to its second level over the 8 pairs of
    cells that differ only in it (paired t-test over the pairs), at each eta_td level."""
    from scipy.stats import ttest_rel

    lines = []
    for factor, (a, b) in FACTORS:
        for level, by_cell in means.items():
            pairs = []
            for cell in cells():
                if cell[factor] != a:
                    continue
                other = {**cell, factor: b}
                pairs.append((by_cell[cell_name(cell)], by_cell[cell_name(other)]))
            x, y = np.array(pairs).T
            p = float(ttest_rel(x, y).pvalue) if np.any(x != y) else 1.0
            d = float((y - x).mean())
            better = (d > 0) == higher
            lines.append(f"| {factor} | {a} -> {b} | {level} | {d:+.1f} |"
                         f" {'better' if better else 'worse'} | {p:.2g} |")
    return lines


def exp_td_readings(out: Path, scale: Scale) -> str:
    first = BLOCKS["factorial"][0]
    n = scale.ablation_seeds
    check_selection(range(first, first + n), "the td_readings factorial")
    last = scale.ablation_last
    parts = [f"Mean episode length over the last {last} of {scale.ablation_episodes} episodes,"
             f" {n} runs per cell on the factorial's {block_label(first, n)}; probe: share of"
             " the probe states whose winner changed between looks"
             f" {_probe(SETUPS[0], scale).every} episodes apart (after the first"
             f" {_after(scale)} episodes), active: neurons of the last layer winning > 0.5 % of"
             " the steps (same span).  Effects: the mean change from the first to the second level of a"
             " factor over the 8 pairs of cells that differ only in it, paired t-test.  The best"
             " cell of each configuration (chosen here) is then run on the"
             f" {block_label(HELD_OUT.start, n)}."]
    for setup in SETUPS:
        higher = HIGHER_IS_BETTER[setup.env]
        means: dict[str, dict[str, float]] = {}
        runs: dict[tuple[str, str], np.ndarray] = {}
        rows = []
        for cell in cells():
            cells_out = []
            for level, _ in setup.levels:
                m, diag = run_cell(setup, level, cell, scale, out, first)
                x = run_means(m, last)
                runs[(level, cell_name(cell))] = x
                means.setdefault(level, {})[cell_name(cell)] = float(x.mean())
                ch, act = representation.summary(diag, after=_after(scale))
                cells_out.append(f"{mean_std(x, 0)} | {ch:.2f} | {act:.0f}")
            rows.append(f"| {' | '.join(str(v) for v in cell.values())} | {' | '.join(cells_out)} |")
        levels = [lv for lv, _ in setup.levels]
        head = " | ".join(f"eta_td {lv}: mean (std) | probe | active" for lv in levels)
        parts.append(f"### {setup.label}: preset `{setup.preset}`\n\n"
                     f"| {' | '.join(f for f, _ in FACTORS)} | {head} |\n"
                     f"| {' | '.join('---' for _ in FACTORS)} |" + " ---: | ---: | ---: |"
                     * len(levels) + "\n" + "\n".join(rows) + "\n")
        parts.append("| factor | change | eta_td | effect on the mean | | p |\n"
                     "| --- | --- | --- | ---: | --- | ---: |\n"
                     + "\n".join(_paired_effects(means, higher)) + "\n")
        best_key = max(runs, key=lambda k: runs[k].mean() if higher else -runs[k].mean())
        level, name = best_key
        cell = next(c for c in cells() if cell_name(c) == name)
        held = HELD_OUT.start
        on, _ = run_cell(setup, level, cell, scale, out, held)
        off, _ = run_cell(setup, level, cell, scale, out, held, eta_off=True)
        shipped = run_algo(setup.env, "proposed", scale, out, seeds=n,
                           episodes=scale.ablation_episodes, preset=setup.preset, seed=held,
                           tag=(f"ablation_{setup.env}_"
                                f"{'single_layer' if 'single' in setup.preset else 'proposed'}_"
                                f"{n}x{scale.ablation_episodes}")).matrix()
        ref = run_means(on, last)
        others = {"same cell, eta_td = 0": run_means(off, last),
                  f"preset {setup.preset} as shipped": run_means(shipped, last)}
        default = cells()[0]
        if not _ships(setup, default):  # a reading was adopted: the cell it replaced, held out
            before, _ = run_cell(setup, setup.levels[-1][0], default, scale, out, held)
            others[f"default cell {cell_name(default)} (the preset before adoption)"] = \
                run_means(before, last)
        cmp = compare(ref, others, reference_name=f"best cell {name} at eta_td {level}")
        lines = [f"Best cell on seeds {first}-{first + n - 1}: **{name}** at eta_td {level}"
                 f" ({runs[best_key].mean():.1f}).  On the {block_label(held, n)}:", "",
                 "| run | mean (std) | p against the best cell |", "| --- | ---: | ---: |"]
        for c in cmp:
            p = "" if c.p_value is None else f"{c.p_value:.2g}"
            lines.append(f"| {c.name} | {c.mean:.1f} ({c.std:.1f}) | {p} |")
        if _ships(setup, cell) and level == setup.levels[-1][0]:
            lines += ["", f"The preset `{setup.preset}` now ships this cell (adopted because it"
                      " was significantly better on the held-out block)."]
        parts.append("\n".join(lines) + "\n")
        base, diag_base = run_cell(setup, setup.levels[-1][0], default, scale, out, first)
        best, diag_best = run_cell(setup, level, cell, scale, out, first)
        fig = out / f"td_readings_{setup.preset}.png"
        representation.plot({f"best cell {name}": (best, diag_best),
                             f"default cell, eta_td {setup.levels[-1][0]}": (base, diag_base)},
                            fig, f"{setup.label}: representation of good and collapsing seeds"
                            f" ({block_label(first, n)})",
                            higher)
        parts.append(f"![{setup.label}]({fig.name})\n")
    return "\n\n".join(parts) + "\n"
