"""Statistics of the ablation tables (paper Tables 5-6): mean (std) of each run's average
latency, and an unpaired two-sample t-test at 95 % against the proposed configuration.

Two standard deviations are printed beside a mean.  The *std over seeds* is that of each run's
average latency (ddof = 1): the spread the t-tests use.  The *curve std* is that of the latency
curve (the per-episode mean over the runs) over the averaged episodes: what the captions of the
paper's Tables 5-6 name ("average and standard deviation of the latency curve").  The paper's
figures shade yet another one, the std over the runs at each episode ("the shaded region
indicates standard deviation, also relative to the episode"), which our plots shade too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Comparison:
    name: str
    mean: float
    std: float
    n: int
    p_value: float | None
    significant: bool | None
    curve_std: float | None = None


def run_means(lengths: np.ndarray, last: int) -> np.ndarray:
    """(runs, episodes) -> each run's mean episode length over its last ``last`` episodes."""
    return lengths[:, -last:].mean(axis=1)


def curve_std(lengths: np.ndarray, last: int) -> float:
    """(runs, episodes) -> the std (ddof = 1) over the last ``last`` episodes of the latency
    curve, the mean over the runs at each episode (the paper's "standard deviation of the
    latency curve")."""
    curve = np.asarray(lengths, dtype=np.float64)[:, -last:].mean(axis=0)
    return float(curve.std(ddof=1)) if curve.size > 1 else 0.0


def with_curve_stds(rows: list[Comparison], matrices: dict[str, np.ndarray], last: int
                    ) -> list[Comparison]:
    """``rows`` with the curve std of each configuration's runs (``matrices[name]``)."""
    for r in rows:
        if r.name in matrices:
            r.curve_std = curve_std(matrices[r.name], last)
    return rows


def compare(reference: np.ndarray, others: dict[str, np.ndarray], alpha: float = 0.05,
            reference_name: str = "proposed") -> list[Comparison]:
    """Mean (sample std) per configuration and Student's unpaired t-test of each against
    ``reference`` (per-run averages)."""
    from scipy.stats import ttest_ind

    out = [Comparison(reference_name, float(reference.mean()), float(reference.std(ddof=1))
                      if reference.size > 1 else 0.0, int(reference.size), None, None)]
    for name, values in others.items():
        p = float(ttest_ind(reference, values, equal_var=True).pvalue) if min(
            reference.size, values.size) > 1 else float("nan")
        out.append(Comparison(name, float(values.mean()),
                              float(values.std(ddof=1)) if values.size > 1 else 0.0,
                              int(values.size), p, bool(p < alpha) if np.isfinite(p) else None))
    return out


def markdown(rows: list[Comparison], paper: dict[str, str] | None = None) -> str:
    """The ablation table as markdown, with the paper's numbers beside ours when given."""
    head = "| configuration | ours: average latency (std) | significant change? | p |"
    sep = "| --- | ---: | :---: | ---: |"
    if paper is not None:
        head += " paper |"
        sep += " ---: |"
    lines = [head, sep]
    for r in rows:
        mark = "" if r.significant is None else ("✓" if r.significant else "")
        p = "" if r.p_value is None else f"{r.p_value:.3g}"
        line = f"| {r.name} | {r.mean:.0f} ({r.std:.0f}), n={r.n} | {mark} | {p} |"
        if paper is not None:
            line += f" {paper.get(r.name, '')} |"
        lines.append(line)
    return "\n".join(lines) + "\n"


def mean_std(x: np.ndarray, digits: int = 1) -> str:
    """``"mean (std)"`` with the sample standard deviation (ddof = 1), as every table here."""
    x = np.asarray(x, dtype=np.float64)
    std = float(x.std(ddof=1)) if x.size > 1 else 0.0
    return f"{x.mean():.{digits}f} ({std:.{digits}f})"


def markdown_blocks(blocks: dict[str, list[Comparison]], paper: dict[str, str] | None = None,
                    alpha: float = 0.05) -> str:
    """A comparison table with one group of columns per seed block (e.g. ``seeds 0-29`` and
    ``held out 1000-1029``): mean (std) over runs, n, and p of the t-test against the first row;
    a p below ``alpha`` is marked as a significant difference.  Rows with a curve std show it
    after the std over seeds: ``mean (std over seeds; curve std)``.  The paper's numbers last."""
    names = [r.name for r in next(iter(blocks.values()))]
    curves = any(r.curve_std is not None for rows in blocks.values() for r in rows)
    what = "mean (std over seeds; curve std), n" if curves else "mean (std), n"
    head = "| configuration | " + " | ".join(f"{b}: {what} | p" for b in blocks) + " |"
    sep = "| --- |" + " ---: | ---: |" * len(blocks)
    if paper is not None:
        head += " paper |"
        sep += " ---: |"
    lines = [head, sep]
    for i, name in enumerate(names):
        cells = []
        for rows in blocks.values():
            r = rows[i]
            p = "" if r.p_value is None else f"{r.p_value:.2g}" + (
                " (significant)" if r.significant else "")
            spread = f"{r.std:.0f}" if r.curve_std is None else f"{r.std:.0f}; {r.curve_std:.0f}"
            cells.append(f"{r.mean:.0f} ({spread}), n={r.n} | {p}")
        line = f"| {name} | " + " | ".join(cells) + " |"
        if paper is not None:
            line += f" {paper.get(name, '')} |"
        lines.append(line)
    return "\n".join(lines) + "\n"
