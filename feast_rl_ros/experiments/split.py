"""``feast-rl experiment acrobot_split``: why Acrobot (c) seeds fail.

The shipped Acrobot (c) preset is bimodal over seeds: some reach the paper's range, others stay
above 300 steps for good.  This experiment splits the seeds of its runs by outcome (the mean
length over the last ``ablation_last`` episodes: at most 150, above 300, between) and asks when
the split happens and what the representation looked like on each side:

* the mean length of each group per window of episodes (``episodes / 20``), and for each seed
  the first window whose mean is under 200 steps ("found the swing-up");
* the episodes at which the preset's schedules reach their floors (epsilon, eta, theta_open,
  Table 3's "decay time"), beside the episode by which the outcome is decided;
* on the runs with representation diagnostics (:mod:`~feast_rl_ros.experiments.representation`):
  active hidden neurons and the share of probe states whose winner changed, per group, and
  their rank correlation with the outcome.

It makes no choice: the runs are the shipped preset's on the paper's seeds and the held-out
block (the ablation's), and the shipped cell of the eqs. 13-14 factorial on its own block
(with diagnostics); all are stored runs shared with those experiments.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..config import load_preset
from .factorial import SETUPS, _ships, cells, run_cell
from .runs import Scale, block_label, run_algo
from .seeds import BLOCKS, HELD_OUT

GOOD, STUCK, FOUND = 150.0, 300.0, 200.0
"""Outcome groups (last-episodes mean at most GOOD, above STUCK) and the window mean under which
a seed has found the swing-up."""


def groups(last: np.ndarray) -> dict[str, np.ndarray]:
    return {f"<= {GOOD:g}": last <= GOOD, "between": (last > GOOD) & (last <= STUCK),
            f"> {STUCK:g}": last > STUCK}


def first_found(m: np.ndarray, window: int) -> np.ndarray:
    """Per seed, the first episode of the first ``window``-episode window with a mean under
    :data:`FOUND` (-1: never)."""
    n = m.shape[1] // window
    w = m[:, :n * window].reshape(m.shape[0], n, window).mean(axis=2)
    hit = w < FOUND
    return np.where(hit.any(axis=1), hit.argmax(axis=1) * window, -1)


def _runs(scale: Scale, out: Path) -> list[tuple[str, np.ndarray, list[dict[str, Any]] | None]]:
    n, episodes = scale.ablation_seeds, scale.ablation_episodes
    found = []
    for first in (0, HELD_OUT.start):
        r = run_algo("acrobot", "proposed", scale, out, seeds=n, episodes=episodes,
                     preset="acrobot", tag=f"ablation_acrobot_proposed_{n}x{episodes}", seed=first)
        found.append((f"preset acrobot, {block_label(first, n)}", r.matrix(), None))
    setup = SETUPS[1]
    shipped = next(c for c in cells() if _ships(setup, c))
    first = BLOCKS["factorial"][0]
    m, diag = run_cell(setup, setup.levels[-1][0], shipped, scale, out, first)
    found.append((f"its factorial cell, {block_label(first, n)} (with diagnostics)", m, diag))
    return found


def _figure(runs: list, window: int, last_n: int, floors: dict[str, float], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(4.2 * len(runs), 3.6), dpi=110, sharey=True)
    for ax, (label, m, _) in zip(np.atleast_1d(axes), runs, strict=True):
        last = m[:, -last_n:].mean(axis=1)
        n = m.shape[1] // window
        w = m[:, :n * window].reshape(m.shape[0], n, window).mean(axis=2)
        x = np.arange(n) * window + window / 2
        for i, (g, mask) in enumerate(groups(last).items()):
            if mask.any():
                ax.plot(x, w[mask].mean(axis=0), color=f"C{i}", label=f"{g} ({mask.sum()} seeds)")
        for k, (name, ep) in enumerate(floors.items()):
            if ep < m.shape[1]:
                ax.axvline(ep, color="grey", linestyle=(0, (1, 1 + k)), linewidth=1)
                ax.text(ep, 0.98, name, transform=ax.get_xaxis_transform(), fontsize=7,
                        rotation=90, va="top", ha="right")
        ax.set_title(label, fontsize=8)
        ax.set_xlabel("episode")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel(f"mean length per {window} episodes")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def exp_acrobot_split(out: Path, scale: Scale) -> str:
    from scipy.stats import spearmanr

    last_n = scale.ablation_last
    window = max(1, scale.ablation_episodes // 20)
    p = load_preset("acrobot")
    floors = {"epsilon floor": p.actor_critic.epsilon_decay_episodes,
              "eta floor": p.clustering.eta_decay_episodes,
              "theta_open floor": p.clustering.theta_open_decay_episodes}
    runs = _runs(scale, out)
    lines = [f"Seeds of the shipped Acrobot (c) preset grouped by the mean length of their last"
             f" {last_n} of {scale.ablation_episodes} episodes.  *Found*: the first {window}-episode"
             f" window with a mean under {FOUND:g} steps.  The preset's schedules reach their floors"
             f" at episode {floors['epsilon floor']:g} (epsilon), {floors['eta floor']:g} (eta) and"
             f" {floors['theta_open floor']:g} (theta_open).", "",
             "| run | group | seeds | last mean | found by episode (median) | found, share |",
             "| --- | --- | ---: | ---: | ---: | ---: |"]
    decided, stuck_found = [], [0, 0]
    for label, m, _ in runs:
        last = m[:, -last_n:].mean(axis=1)
        found = first_found(m, window)
        for g, mask in groups(last).items():
            if not mask.any():
                continue
            f = found[mask]
            med = f"{np.median(f[f >= 0]):.0f}" if (f >= 0).any() else "never"
            lines.append(f"| {label} | {g} | {mask.sum()} | {last[mask].mean():.1f} | {med} |"
                         f" {(f >= 0).mean():.0%} |")
        stuck = last > STUCK
        stuck_found[0] += int((found[stuck] >= 0).sum())
        stuck_found[1] += int(stuck.sum())
        early = (found >= 0) & (found < floors["epsilon floor"] + window)
        decided.append((label, int(early.sum()), float(last[early].mean()) if early.any() else
                        float("nan"), int((~early).sum()), float(last[~early].mean())
                        if (~early).any() else float("nan")))
    lines += ["", "| run | found by the epsilon floor (+1 window): seeds | their last mean |"
              " not found by then: seeds | their last mean |", "| --- | ---: | ---: | ---: | ---: |"]
    lines += [f"| {a} | {b} | {c:.1f} | {d} | {e:.1f} |" for a, b, c, d, e in decided]
    lines += ["", f"Of the {stuck_found[1]} seeds that end above {STUCK:g}, {stuck_found[0]} ever had"
              f" a {window}-episode window under {FOUND:g}"
              + (": a seed that fails never found the swing-up, rather than losing it." if
                 stuck_found[0] == 0 else ": some found the swing-up and lost it.")
              + "  Seeds that found it by the epsilon floor (+1 window) end at "
              + ", ".join(f"{c:.1f}" for _, _, c, _, _ in decided) + "; the others at "
              + ", ".join(f"{e:.1f}" for _, _, _, _, e in decided) + "."]
    label, m, diag = runs[-1]
    last = m[:, -last_n:].mean(axis=1)
    looks = np.asarray(diag[0]["episode"]) if diag else np.zeros(0)
    if diag and looks.size:
        active = np.array([d["active"] for d in diag], dtype=float)
        changed = np.array([d["changed"] for d in diag], dtype=float)
        picks = sorted({int(i) for i in np.searchsorted(looks, [window, 2 * window, 5 * window])
                        if i < looks.size})
        lines += ["", f"Representation ({label}): active hidden neurons (of"
                  f" {p.clustering.n_neurons[-1]}) and the share of probe states whose winner"
                  " changed since the previous look, mean per group.", "",
                  "| group | " + " | ".join(f"active @ {looks[i]} | changed @ {looks[i]}"
                                            for i in picks) + " |",
                  "| --- |" + " ---: | ---: |" * len(picks)]
        for g, mask in groups(last).items():
            if mask.any():
                cells_ = [f"{active[mask, i].mean():.1f} | {np.nanmean(changed[mask, i]):.3f}"
                          for i in picks]
                lines.append(f"| {g} ({mask.sum()}) | " + " | ".join(cells_) + " |")
        def rank(x: np.ndarray) -> float:  # undefined for a constant or incomplete column
            ok = np.isfinite(x).all() and np.ptp(x) > 0 and np.ptp(last) > 0
            return float(spearmanr(x, last).statistic) if ok else float("nan")

        for i in picks:
            ra, rc = rank(active[:, i]), rank(changed[:, i])
            lines.append(f"\nAt episode {looks[i]}: rank correlation with the last mean, active"
                         f" neurons {ra:+.2f}, probe changes {rc:+.2f} ({m.shape[0]} seeds).")
    fig = out / "acrobot_split.png"
    _figure(runs, window, last_n, floors, fig)
    lines += ["", f"![Acrobot (c): seeds by outcome]({fig.name})"]
    return "\n".join(lines) + "\n"
