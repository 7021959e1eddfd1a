"""Each of the paper's numbers and claims beside ours, with a significance test and a verdict.

Built from the stored runs of ``feast-rl experiment curves`` and ``ablation_*``
(``results/runs/*.csv``), on two blocks of seeds: the paper's protocol (seeds 0-29, on which some
of our readings were chosen) and the held-out block (1000-1029, which no choice saw but the
``td_readings`` adoption for ``cart_pole`` and ``acrobot_single_layer``; see
:mod:`feast_rl_ros.experiments.seeds`).  For each paper table and figure: what we measured, on
which seeds, and whether the difference is significant:

* Tables 5-6 (ablations): our mean (std) of the per-run average over the last 1000 of 2000
  episodes against the paper's mean (std) of 30 runs, Welch's t-test from the summary statistics
  (``scipy.stats.ttest_ind_from_stats``); *no significant difference* when p >= 0.05 (which is
  not a match: it says the data cannot tell them apart), else *better than* or *short of the
  paper*;
* the ablations' effects: is a variant significantly worse than the proposed model, in the paper
  (Student's t-test from its summary statistics, 30 runs each) and in ours (the same test
  between our runs); *reproduced* when both say the same;
* Figs. 11-13 (learning curves, no numbers in the paper): the claims of the text about them,
  tested on the per-run mean of the last 100 of 1000 episodes.

Standard deviations are sample standard deviations (ddof = 1) everywhere.  Beside our mean of the
ablations: the std over seeds (of each run's average: what a t-test over 30 runs needs) and the
curve std (of the seed-averaged latency curve over the last 1000 episodes: what the captions of
Tables 5-6 name, "average and standard deviation of the latency curve");
:func:`which_std` sets both against the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import paper
from .runs import HIGHER_IS_BETTER as HIGHER
from .runs import block_label, block_tag
from .seeds import HELD_OUT
from .stats import curve_std, mean_std, run_means
from .store import read_csv

ALPHA = 0.05
BLOCKS = (0, HELD_OUT.start)
"""The seed blocks every claim is tested on: the paper's protocol and the held-out block."""


@dataclass
class Outcome:
    """A claim tested on one block of seeds."""

    block: str
    ours: str
    p: float | None
    verdict: str


@dataclass
class Claim:
    where: str
    statement: str
    paper: str
    outcomes: list[Outcome] = field(default_factory=list)


def _matrix(runs: Path, tag: str) -> np.ndarray | None:
    path = runs / f"{tag}.csv"
    return read_csv(path).matrix() if path.exists() else None


def _means(runs: Path, tag: str, last: int) -> np.ndarray | None:
    m = _matrix(runs, tag)
    return None if m is None else run_means(m, last)


def _paper_stats(text: str) -> tuple[float, float]:
    mean, std = text.replace("(", " ").replace(")", " ").split()
    return float(mean), float(std)


def _ttest(a: np.ndarray, b: np.ndarray) -> float:
    import warnings

    from scipy.stats import ttest_ind

    with warnings.catch_warnings():  # a run set of constant values (TAC at 500 on Acrobot)
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(ttest_ind(a, b, equal_var=True).pvalue)


def _better(a: float, b: float, higher: bool) -> bool:
    return a > b if higher else a < b


def versus_paper(x: np.ndarray, text: str, higher: bool) -> tuple[float, str]:
    """Welch's t-test of our runs ``x`` against the paper's "mean (std)" of 30 runs."""
    from scipy.stats import ttest_ind_from_stats

    pm, ps = _paper_stats(text)
    p = float(ttest_ind_from_stats(x.mean(), x.std(ddof=1), x.size, pm, ps, 30,
                                   equal_var=False).pvalue)
    if p >= ALPHA:
        return p, "no significant difference"
    return p, "better than the paper" if _better(x.mean(), pm, higher) else "short of the paper"


def ablation_claims(runs: Path) -> list[Claim]:
    from scipy.stats import ttest_ind_from_stats

    out: list[Claim] = []
    for env, table, name in (("cart_pole", paper.TABLE_5, "Table 5"),
                             ("acrobot", paper.TABLE_6, "Table 6")):
        higher = HIGHER[env]
        ours = {(v, b): _means(runs, block_tag(f"ablation_{env}_{v}_30x2000", b), 1000)
                for v in table for b in BLOCKS}
        for variant, text in table.items():
            c = Claim(name, f"{env} {variant}: average latency, last 1000 of 2000 episodes",
                      f"{text}, 30 runs")
            for b in BLOCKS:
                x = ours[(variant, b)]
                if x is not None:
                    p, verdict = versus_paper(x, text, higher)
                    m = _matrix(runs, block_tag(f"ablation_{env}_{variant}_30x2000", b))
                    c.outcomes.append(Outcome(block_label(b, x.size), mean_std(x, 0)[:-1]
                                              + f"; curve {curve_std(m, 1000):.0f})", p, verdict))
            if c.outcomes:
                out.append(c)
        rm, rs = _paper_stats(table["proposed"])
        for variant, text in table.items():
            if variant == "proposed":
                continue
            pm, ps = _paper_stats(text)
            p_paper = float(ttest_ind_from_stats(rm, rs, 30, pm, ps, 30, equal_var=True).pvalue)
            paper_worse = p_paper < ALPHA and _better(rm, pm, higher)
            c = Claim(name, f"{env}: {variant} significantly worse than proposed",
                      f"{'yes' if paper_worse else 'no'} ({pm:.0f} vs {rm:.0f}, p = {p_paper:.2g})")
            for b in BLOCKS:
                ref, x = ours[("proposed", b)], ours[(variant, b)]
                if ref is None or x is None:
                    continue
                p = _ttest(ref, x)
                ours_worse = p < ALPHA and _better(ref.mean(), x.mean(), higher)
                c.outcomes.append(Outcome(
                    block_label(b, x.size),
                    f"{'yes' if ours_worse else 'no'} ({x.mean():.0f} vs {ref.mean():.0f})", p,
                    "reproduced" if ours_worse == paper_worse else "not reproduced"))
            if c.outcomes:
                out.append(c)
    return out


def curve_claims(runs: Path) -> list[Claim]:
    """The text's statements about Figs. 11-13 (section 4), on each block of 10 runs."""
    out: list[Claim] = []

    def get(env: str, algo: str, b: int) -> np.ndarray | None:
        return _means(runs, block_tag(f"{env}_{algo}_10x1000", b), 100)

    def versus(fig: str, env: str, a: str, b_algo: str, statement: str, claim: str) -> None:
        c = Claim(fig, statement, "similar" if claim == "similar" else f"{a} better")
        higher = HIGHER[env]
        for blk in BLOCKS:
            x, y = get(env, a, blk), get(env, b_algo, blk)
            if x is None or y is None:
                continue
            p = _ttest(x, y)
            if claim == "similar":
                verdict = "reproduced: no significant difference" if p >= ALPHA else \
                    "not reproduced: " + (f"{a} better" if _better(x.mean(), y.mean(), higher)
                                          else f"{b_algo} better")
            else:
                verdict = "reproduced" if p < ALPHA and _better(x.mean(), y.mean(), higher) else \
                    "not reproduced"
            c.outcomes.append(Outcome(block_label(blk, x.size),
                                      f"{a} {mean_std(x, 0)} vs {b_algo} {mean_std(y, 0)}", p,
                                      verdict))
        if c.outcomes:
            out.append(c)

    versus("Fig. 11", "mountain_car", "proposed", "tac",
           "MountainCar: proposed and TAC reach similar final latency", "similar")
    versus("Fig. 12", "cart_pole", "proposed", "tac",
           "CartPole: proposed better than TAC on average", "better")
    versus("Fig. 13", "acrobot", "proposed", "tac",
           "Acrobot: proposed significantly better than TAC", "better")
    for fig, env in (("Fig. 11", "mountain_car"), ("Fig. 12", "cart_pole")):
        c = Claim(fig, f"{env}: the best proposed run surpasses the best TAC run", "proposed better")
        higher = HIGHER[env]
        for blk in BLOCKS:
            x, y = get(env, "proposed", blk), get(env, "tac", blk)
            if x is None or y is None:
                continue
            bx, by = (x.max(), y.max()) if higher else (x.min(), y.min())
            c.outcomes.append(Outcome(block_label(blk, x.size), f"{bx:.0f} vs {by:.0f} (best run)",
                                      None, "reproduced" if _better(bx, by, higher) else
                                      "not reproduced"))
        if c.outcomes:
            out.append(c)
    c = Claim("Fig. 12", "CartPole: PPO gives the most stable control over the 10 runs",
              "PPO smallest spread")
    for blk in BLOCKS:
        x = get("cart_pole", "ppo", blk)
        others = {a: get("cart_pole", a, blk) for a in ("proposed", "tac")}
        if x is None or any(v is None for v in others.values()):
            continue
        stds = {a: float(v.std(ddof=1)) for a, v in others.items()}
        stable = all(x.std(ddof=1) < s for s in stds.values())
        c.outcomes.append(Outcome(block_label(blk, x.size), f"std over runs: PPO {x.std(ddof=1):.1f},"
                                  " " + ", ".join(f"{a} {s:.1f}" for a, s in stds.items()), None,
                                  "reproduced" if stable else "not reproduced"))
    if c.outcomes:
        out.append(c)
    return out


def which_std(runs: Path) -> str:
    """The paper's stds of Tables 5-6 beside the range of each of our two stds over the same
    variants (the stored ablation runs of both blocks): which one they are like."""
    paper_stds = [_paper_stats(t)[1] for table in (paper.TABLE_5, paper.TABLE_6)
                  for t in table.values()]
    seeds, curves = [], []
    for env, table in (("cart_pole", paper.TABLE_5), ("acrobot", paper.TABLE_6)):
        for variant in table:
            for b in BLOCKS:
                m = _matrix(runs, block_tag(f"ablation_{env}_{variant}_30x2000", b))
                if m is not None:
                    seeds.append(float(run_means(m, 1000).std(ddof=1)))
                    curves.append(curve_std(m, 1000))
    if not seeds:
        return ""
    return (f"Which std the paper prints: its Tables 5-6 give stds from {min(paper_stds):.0f} to"
            f" {max(paper_stds):.0f}; over the same variants our std over seeds runs from"
            f" {min(seeds):.0f} to {max(seeds):.0f} and our curve std from {min(curves):.0f} to"
            f" {max(curves):.0f}.  A seed-averaged curve of 30 runs cannot vary as much as the"
            " paper's largest stds, and its t-tests over 30 runs need one value per run, so we"
            " read the paper's std as the std over seeds (the Welch tests against the paper use"
            " it) although the captions name the latency curve.  The figures' shaded band is a"
            " third one, the std over the runs at each episode, which our plots shade too.\n")


def markdown(claims: list[Claim]) -> str:
    if not claims:
        return "_no stored runs yet: `feast-rl experiment curves` and `ablation_*`_\n"
    lines = ["| paper | claim | paper's value | seeds | ours | p | verdict |",
             "| --- | --- | --- | --- | --- | ---: | --- |"]
    for c in claims:
        for i, o in enumerate(c.outcomes):
            p = "" if o.p is None else f"{o.p:.2g}"
            head = f"| {c.where} | {c.statement} | {c.paper} |" if i == 0 else "| | | |"
            lines.append(f"{head} {o.block} | {o.ours} | {p} | {o.verdict} |")
    return "\n".join(lines) + "\n"


def claims_text(results: Path) -> str:
    runs = results / "runs"
    claims = ablation_claims(runs) + curve_claims(runs)
    return ("## Beside the paper\n\nEach number and claim of the paper that our experiments"
            " measure, on the paper's seeds and on the held-out block, on which no choice of ours"
            " was made but the td_readings adoption for cart_pole and acrobot_single_layer (see"
            " \"Which seeds chose what\" and the module docstring of"
            " `feast_rl_ros/experiments/claims.py` for the tests);"
            " significance at 95 %.  *No significant difference* means the runs cannot tell the"
            " two apart, not that they match.\n\n" + markdown(claims) + "\n" + which_std(runs))
