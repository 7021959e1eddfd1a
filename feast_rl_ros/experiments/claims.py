"""Each of the paper's numbers and claims beside ours, with a significance test and a verdict.

Built from the stored runs of ``feast-rl experiment curves`` and ``ablation_*``
(``results/runs/*.csv``), so ``feast-rl report`` can say, for each paper table and figure, what
we measured, on which seeds, and whether the difference is significant:

* Tables 5-6 (ablations): our mean (std) of the per-run average over the last 1000 of 2000
  episodes against the paper's mean (std) of 30 runs, Welch's t-test from the summary statistics
  (``scipy.stats.ttest_ind_from_stats``); *matches* when p >= 0.05, else *better* or *short of*;
* the ablations' effects: is a variant significantly worse than the proposed model, in the paper
  (Student's t-test from its summary statistics, 30 runs each) and in ours (the same test
  between our runs); *reproduced* when both say the same;
* Figs. 11-13 (learning curves, no numbers in the paper): the claims of the text about them,
  tested on the per-run mean of the last 100 of 1000 episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import paper
from .runner import read_csv
from .stats import run_means
from .suite import HIGHER_IS_BETTER as HIGHER

ALPHA = 0.05


@dataclass
class Claim:
    where: str
    statement: str
    paper: str
    ours: str
    p: float | None
    verdict: str


def _means(runs: Path, tag: str, last: int) -> np.ndarray | None:
    path = runs / f"{tag}.csv"
    if not path.exists():
        return None
    return run_means(read_csv(path).matrix(), last)


def _fmt(x: np.ndarray) -> str:
    return f"{x.mean():.0f} ({x.std(ddof=1):.0f})"


def _seeds(x: np.ndarray) -> str:
    return f"{x.size} runs, seeds 0-{x.size - 1}"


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


def ablation_claims(runs: Path) -> list[Claim]:
    from scipy.stats import ttest_ind_from_stats

    out: list[Claim] = []
    for env, table, name in (("cart_pole", paper.TABLE_5, "Table 5"),
                             ("acrobot", paper.TABLE_6, "Table 6")):
        higher = HIGHER[env]
        ours = {v: _means(runs, f"ablation_{env}_{v}_30x2000", 1000) for v in table}
        for variant, text in table.items():
            x = ours[variant]
            if x is None:
                continue
            pm, ps = _paper_stats(text)
            p = float(ttest_ind_from_stats(x.mean(), x.std(ddof=1), x.size, pm, ps, 30,
                                           equal_var=False).pvalue)
            verdict = "matches" if p >= ALPHA else (
                "better" if _better(x.mean(), pm, higher) else "short of the paper")
            out.append(Claim(name, f"{env} {variant}: average latency, last 1000 of 2000 episodes",
                             f"{text}, 30 runs", f"{_fmt(x)}, {_seeds(x)}", p, verdict))
        ref = ours.get("proposed")
        if ref is None:
            continue
        for variant, text in table.items():
            x = ours[variant]
            if variant == "proposed" or x is None:
                continue
            pm, ps = _paper_stats(text)
            rm, rs = _paper_stats(table["proposed"])
            p_paper = float(ttest_ind_from_stats(rm, rs, 30, pm, ps, 30, equal_var=True).pvalue)
            paper_worse = p_paper < ALPHA and _better(rm, pm, higher)
            p = _ttest(ref, x)
            ours_worse = p < ALPHA and _better(ref.mean(), x.mean(), higher)
            verdict = "reproduced" if ours_worse == paper_worse else "not reproduced"
            out.append(Claim(name, f"{env}: {variant} significantly worse than proposed",
                             f"{'yes' if paper_worse else 'no'} ({pm:.0f} vs {rm:.0f},"
                             f" p = {p_paper:.2g})",
                             f"{'yes' if ours_worse else 'no'} ({x.mean():.0f} vs {ref.mean():.0f})",
                             p, verdict))
    return out


def curve_claims(runs: Path) -> list[Claim]:
    """The text's statements about Figs. 11-13 (section 4)."""
    out: list[Claim] = []

    def get(env: str, algo: str) -> np.ndarray | None:
        return _means(runs, f"{env}_{algo}_10x1000", 100)

    def versus(fig: str, env: str, a: str, b: str, statement: str, claim: str) -> None:
        x, y = get(env, a), get(env, b)
        if x is None or y is None:
            return
        p = _ttest(x, y)
        higher = HIGHER[env]
        if claim == "similar":
            verdict = "reproduced" if p >= ALPHA else "not reproduced"
        else:  # a better than b
            verdict = "reproduced" if p < ALPHA and _better(x.mean(), y.mean(), higher) else \
                "not reproduced"
        out.append(Claim(fig, statement, claim if claim == "similar" else f"{a} better",
                         f"{a} {_fmt(x)} vs {b} {_fmt(y)}, {_seeds(x)}", p, verdict))

    versus("Fig. 11", "mountain_car", "proposed", "tac",
           "MountainCar: proposed and TAC reach similar final latency", "similar")
    versus("Fig. 12", "cart_pole", "proposed", "tac",
           "CartPole: proposed better than TAC on average", "better")
    versus("Fig. 13", "acrobot", "proposed", "tac",
           "Acrobot: proposed significantly better than TAC", "better")
    for fig, env in (("Fig. 11", "mountain_car"), ("Fig. 12", "cart_pole")):
        x, y = get(env, "proposed"), get(env, "tac")
        if x is None or y is None:
            continue
        higher = HIGHER[env]
        bx, by = (x.max(), y.max()) if higher else (x.min(), y.min())
        out.append(Claim(fig, f"{env}: the best proposed run surpasses the best TAC run",
                         "proposed better", f"{bx:.0f} vs {by:.0f} (best of 10 runs)", None,
                         "reproduced" if _better(bx, by, higher) else "not reproduced"))
    x = get("cart_pole", "ppo")
    others = {a: get("cart_pole", a) for a in ("proposed", "tac")}
    if x is not None and all(v is not None for v in others.values()):
        stds = {a: float(v.std(ddof=1)) for a, v in others.items()}
        stable = all(x.std(ddof=1) < s for s in stds.values())
        out.append(Claim("Fig. 12", "CartPole: PPO gives the most stable control over the 10 runs",
                         "PPO smallest spread", f"std over runs: PPO {x.std(ddof=1):.1f}, " +
                         ", ".join(f"{a} {s:.1f}" for a, s in stds.items()), None,
                         "reproduced" if stable else "not reproduced"))
    return out


def markdown(claims: list[Claim]) -> str:
    if not claims:
        return "_no stored runs yet: `feast-rl experiment curves` and `ablation_*`_\n"
    lines = ["| paper | claim | paper's value | ours | p | verdict |",
             "| --- | --- | --- | --- | ---: | --- |"]
    for c in claims:
        p = "" if c.p is None else f"{c.p:.2g}"
        lines.append(f"| {c.where} | {c.statement} | {c.paper} | {c.ours} | {p} | {c.verdict} |")
    return "\n".join(lines) + "\n"


def claims_text(results: Path) -> str:
    runs = results / "runs"
    claims = ablation_claims(runs) + curve_claims(runs)
    return ("## Beside the paper\n\nEach number and claim of the paper that our experiments"
            " measure (see the module docstring of `feast_rl_ros/experiments/claims.py` for the"
            " tests); significance at 95 %.\n\n" + markdown(claims))
