"""``feast-rl experiment readings_screen``: the readings of eqs. 1-12 not measured yet, together.

With Table 3's values for Acrobot (c) and TD modulation off our runs sit near 400 where the paper
has 163, so the loss is in eqs. 1-12, the input scaling, the schedules or the env's semantics.
Each open point is a setting (:data:`FACTORS`, the first level is what the preset does), and all
of them go into one screen on Table 3's own values: Acrobot (c) as printed (``acrobot_table3``),
(d) (``acrobot_single_layer``) and MountainCar (a), TD modulation on and off.

**Design.**  A regular two-level fraction (:mod:`~feast_rl_ros.experiments.design`) of 256 cells
(16 with ``--quick``), a three-level factor taking two columns: 13 columns for (c) and
MountainCar (resolution V), 12 for (d) (resolution VI), with no word of length 5 holding both
columns of a three-level factor.  So every main effect and every two-factor interaction,
three-level factors included, is estimated apart from every other (uncorrelated estimates; a
test checks it), aliased only with interactions of three or more factors: whether such an
interaction matters, and which of an alias pair it is, the screen cannot tell.  At resolution III
(``--quick``) main effects are aliased with two-factor interactions and only main effects are
fitted.  Each cell
is run on 2 seeds of the screen block (cell i on seeds 200 + 2 (i mod 15) and the next), under
the ablation protocol (2000 episodes, mean of the last 1000; MountainCar 1000, last 500).

**Choice.**  Main effects and two-factor interactions are fitted by least squares; the cells to
confirm are the three run cells of best predicted mean, the predicted best combination of all
levels, the best observed cell and, for the first of these, the same cell with TD modulation
flipped.  Each is run on the 30 seeds of the confirmation block (300-329) beside the preset as
shipped (and with TD modulation off); a cell is adopted only if it is better than the preset
there with p below 0.05 divided by the number of candidates (Student's t-test, Bonferroni).

**Report.**  The preset, its TD-off twin and an adopted cell (with its TD twin) on the reporting
block 2000-2029, which no choice sees.  The screen and confirmation blocks refuse reporting seeds
(:func:`~feast_rl_ros.experiments.seeds.check_selection`).  Runs are stored and resumed like every
experiment's (``results/runs/screen_*``), keyed by settings and learner code; cells run two at a
time (``--workers``), each as one batch of its seeds.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import design
from .runs import ENVS, HIGHER_IS_BETTER, Scale, block_label, run_algo
from .seeds import BLOCKS, REPORTING, check_selection
from .stats import compare, curve_std, run_means

Overrides = dict[str, dict[str, Any]]


@dataclass(frozen=True)
class Factor:
    """An open point as a screen factor: its levels (name, overrides), the preset's first."""

    name: str
    doc: str
    levels: tuple[tuple[str, Overrides], ...]

    @property
    def columns(self) -> int:
        return 1 if len(self.levels) == 2 else 2


def _c(**kv: Any) -> Overrides:
    return {"clustering": kv}


def _a(**kv: Any) -> Overrides:
    return {"actor_critic": kv}


def _e(**kv: Any) -> Overrides:
    return {"env_bridge": kv}


FORMS = ("linear", "exponential", "step")


def _forms(make: Any) -> tuple[tuple[str, Overrides], ...]:
    """The three schedule forms, the first (linear, every preset's) as the preset has it."""
    return tuple((f, make(f) if i else {}) for i, f in enumerate(FORMS))


COMMON = (
    Factor("td", "TD modulation (eqs. 13-14) at Table 3's eta_td, or off (eta_td = 0)",
           (("on", {}), ("off", _c(eta_td=0.0)))),
    Factor("winner_rule", "eq. 2: the nearest eligible neuron (the text), or the nearest neuron",
           (("eligible", {}), ("nearest", _c(winner_rule="nearest")))),
    Factor("theta_init", "initial thresholds 0, or random (\"initialized with random weights and"
           " thresholds\"): uniform up to the layer's input diameter",
           (("0", {}), ("random", _c(theta_init=1.0, theta_init_mode="diameter")))),
    Factor("eta_th", "eta_th (not in Table 3): equal to eta, or 1e-2 (Figs. 3-4's), decaying with"
           " eta", (("eta", {}), ("1e-2", _c(eta_th=1e-2)))),
    Factor("decay_mode", "the form of the eta, theta_open and eta_td decays (Table 3's \"decay"
           " factor\" and \"decay time\")", _forms(lambda f: _c(decay_mode=f))),
    Factor("decay_unit", "their clock: finished episodes, or learned steps",
           (("episode", {}), ("step", _c(decay_unit="step")))),
    Factor("epsilon_decay_mode", "the form of epsilon's decay from 1 to epsilon_min",
           _forms(lambda f: _a(epsilon_decay_mode=f))),
    Factor("epsilon_decay_unit", "its clock: finished episodes, or learned steps",
           (("episode", {}), ("step", _a(epsilon_decay_unit="step")))),
    Factor("epsilon_restart", "epsilon from 1 once per run, or again at every episode's start,"
           " decaying over its steps", (("run", {}), ("episode", _a(epsilon_restart="episode")))),
    Factor("time_limit", "a time limit bootstraps V(t+1) (gymnasium), or is a terminal state (old"
           " Gym)", (("truncate", {}), ("terminal", _e(time_limit="terminal")))),
)
OPEN_SCOPE = Factor("theta_open_scope", "no neuron of a group eligible: open that group's"
                    " thresholds (eq. 2's text) or the layer's (Fig. 4's)",
                    (("group", {}), ("layer", _c(theta_open_scope="layer"))))
TERMINAL_REWARD = Factor("terminal_reward", "the goal step's reward: the env's (-1), or 0 (\"the"
                         " agent receives a reward of 0\")",
                         (("env", {}), ("0", _e(replace_terminal_reward=True, terminal_reward=0.0))))


@dataclass(frozen=True)
class Setup:
    """A configuration of Table 3 in the screen: its env, preset, factors and protocol."""

    env: str
    preset: str
    label: str
    factors: tuple[Factor, ...]
    long: bool  # the ablation protocol (2000 episodes); else the curves' (1000)


SETUPS = (
    Setup("acrobot", "acrobot_table3", "Acrobot (c) as printed", (*COMMON, OPEN_SCOPE), True),
    Setup("acrobot", "acrobot_single_layer", "Acrobot (d)", COMMON, True),  # one group: no scope
    Setup("mountain_car", "mountain_car", "MountainCar (a)", (*COMMON, TERMINAL_REWARD), False),
)
"""Acrobot's goal step already gives 0, and one WTA group has no layer to open beyond itself:
those factors are left out where they change nothing."""
SEEDS_PER_CELL = 2


def protocol(setup: Setup, scale: Scale) -> tuple[int, int]:
    """(episodes, last): the ablation protocol for Acrobot, the curves' for MountainCar."""
    if setup.long:
        return scale.ablation_episodes, scale.ablation_last
    return scale.episodes, max(1, scale.episodes // 2)


def basic_columns(scale: Scale) -> int:
    """log2 of the cells: 256, or 16 with ``--quick``."""
    return 8 if scale.ablation_seeds >= 30 else 4


def fraction(setup: Setup, scale: Scale) -> tuple[np.ndarray, list[int]]:
    """The fraction's columns (two per three-level factor) and generators."""
    pairs, c = [], 0
    for f in setup.factors:
        if f.columns == 2:
            pairs.append((c, c + 1))
        c += f.columns
    return design.fraction(c, basic_columns(scale), tuple(pairs))


def cell_levels(setup: Setup, scale: Scale) -> np.ndarray:
    """(cells, factors) level indices of the fraction."""
    cols, _ = fraction(setup, scale)
    out, c = [], 0
    for f in setup.factors:
        if f.columns == 1:
            out.append(cols[:, c])
        else:
            out.append(np.array([design.COLLAPSE[(int(p), int(q))] for p, q in cols[:, c:c + 2]]))
        c += f.columns
    return np.stack(out, axis=1)


def overrides(setup: Setup, levels: np.ndarray | tuple[int, ...]) -> Overrides:
    """The preset overrides of one combination of levels."""
    out: Overrides = {}
    for f, lv in zip(setup.factors, levels, strict=True):
        for sec, kv in f.levels[int(lv)][1].items():
            out.setdefault(sec, {}).update(kv)
    return out


def describe(setup: Setup, levels: np.ndarray | tuple[int, ...]) -> str:
    """The levels that differ from the preset, ``name=level`` (``preset`` if none)."""
    diff = [f"{f.name}={f.levels[int(lv)][0]}" for f, lv in zip(setup.factors, levels, strict=True)
            if lv]
    return ", ".join(diff) or "the preset"


def _tag(setup: Setup, levels: Any, seeds: int, episodes: int) -> str:
    code = "".join(str(int(lv)) for lv in levels)
    return f"screen_{setup.preset}_{code}_{seeds}x{episodes}"


def _run(job: tuple) -> None:
    """One stored run in a worker process (the parent reads it back from the store)."""
    setup, levels, scale, out, seed, seeds = job
    _cell(setup, levels, scale, out, seed, seeds)


def _cell(setup: Setup, levels: Any, scale: Scale, out: Path, seed: int, seeds: int) -> np.ndarray:
    episodes, _ = protocol(setup, scale)
    return run_algo(setup.env, "proposed", scale, out, seeds=seeds, episodes=episodes,
                    overrides=overrides(setup, levels), preset=setup.preset,
                    tag=_tag(setup, levels, seeds, episodes), seed=seed).matrix()


def _compute(jobs: list[tuple], scale: Scale) -> None:
    """Run the jobs' cells ``scale.workers`` at a time (each as one batch of its seeds)."""
    if scale.workers > 1 and len(jobs) > 1:
        from .parallel import map_in_workers

        map_in_workers(_run, [(*j[:2], dataclasses.replace(scale, workers=1), *j[3:])
                              for j in jobs], scale.workers)


def screen(setup: Setup, scale: Scale, out: Path) -> tuple[np.ndarray, np.ndarray]:
    """Every cell of the fraction on its seeds: (runs, factors) levels and (runs,) means."""
    first, n = BLOCKS["screen"][0], BLOCKS["screen"][1] // SEEDS_PER_CELL
    levels = cell_levels(setup, scale)
    seeds = [first + SEEDS_PER_CELL * (i % n) for i in range(len(levels))]
    check_selection(range(first, first + SEEDS_PER_CELL * n), "the readings screen")
    _compute([(setup, lv, scale, out, s, SEEDS_PER_CELL) for lv, s in zip(levels, seeds,
                                                                           strict=True)], scale)
    _, last = protocol(setup, scale)
    y = [run_means(_cell(setup, lv, scale, out, s, SEEDS_PER_CELL), last)
         for lv, s in zip(levels, seeds, strict=True)]
    return np.repeat(levels, SEEDS_PER_CELL, axis=0), np.concatenate(y)


def candidates(setup: Setup, levels: np.ndarray, y: np.ndarray, model: design.Model,
               higher: bool) -> list[tuple[int, ...]]:
    """The cells to confirm (see the module docstring), each once, in that order."""
    names = model.names
    sign = -1.0 if higher else 1.0
    cells = np.unique(levels, axis=0)
    pred = model.predict(cells)
    picks = [tuple(int(v) for v in cells[i]) for i in np.argsort(sign * pred)[:3]]
    every = np.array(list(itertools.product(*(range(n) for n in model.n_levels))))
    picks.append(tuple(int(v) for v in every[np.argmin(sign * model.predict(every))]))
    observed = [tuple(int(v) for v in c) for c in levels]
    means = {c: float(np.mean([yy for o, yy in zip(observed, y, strict=True) if o == c]))
             for c in set(observed)}
    picks.append(min(means, key=lambda c: sign * means[c]))
    td = names.index("td")
    first = list(picks[0])
    first[td] = 1 - first[td]
    picks.append(tuple(first))
    out: list[tuple[int, ...]] = []
    for p in picks:
        if p not in out and any(p):
            out.append(p)
    return out


def _effects_table(setup: Setup, model: design.Model, levels: np.ndarray, y: np.ndarray) -> str:
    rows = ["| factor | level | mean at this level | effect vs the first level | se | p |",
            "| --- | --- | ---: | ---: | ---: | ---: |"]
    by_name = {e.name: e for e in model.main}
    for f_i, f in enumerate(setup.factors):
        for lv, (name, _) in enumerate(f.levels):
            mean = float(y[levels[:, f_i] == lv].mean())
            e = by_name.get(f"{f.name}[{lv}]")
            eff = "" if e is None else f"{e.estimate:+.1f} | {e.se:.1f} | {e.p:.2g}"
            rows.append(f"| {f.name if lv == 0 else ''} | {name} | {mean:.1f} |"
                        f" {eff or ' | | '} |")
    if not model.with_interactions:
        return "\n".join(rows) + ("\n\nThe runs of this fraction cannot tell its two-factor"
                                   " interactions apart: main effects only.\n")
    top = sorted(model.interactions, key=lambda e: e.p)[:10]
    label = {f"{f.name}[{lv}]": f"{f.name}={name}" for f in setup.factors
             for lv, (name, _) in enumerate(f.levels)}
    rows += ["", "The ten two-factor interactions of least p (the extra change when both levels"
             " are set, beyond the two main effects):", "",
             "| interaction | estimate | se | p |", "| --- | ---: | ---: | ---: |"]
    for e in top:
        a, b = e.name.split(" x ")
        rows.append(f"| {label[a]} x {label[b]} | {e.estimate:+.1f} | {e.se:.1f} | {e.p:.2g} |")
    return "\n".join(rows) + "\n"


def _block_rows(setup: Setup, cells: list[tuple[str, tuple[int, ...]]], scale: Scale, out: Path,
                first: int, higher: bool) -> tuple[str, dict[str, tuple[np.ndarray, float]]]:
    """Each (name, levels) on the 30 seeds from ``first``: mean (std over seeds; curve std) and
    the t-test against the first."""
    n = scale.ablation_seeds
    _, last = protocol(setup, scale)
    got = {}
    for name, lv in cells:
        m = _cell(setup, lv, scale, out, first, n)
        got[name] = (run_means(m, last), curve_std(m, last))
    ref = cells[0][0]
    cmp = compare(got[ref][0], {k: v[0] for k, v in got.items() if k != ref}, reference_name=ref)
    rows = [f"| run | setting | {block_label(first, n)}: mean (std over seeds; curve std) |"
            f" p against {ref} |", "| --- | --- | ---: | ---: |"]
    settings = dict(cells)
    for c in cmp:
        p = "" if c.p_value is None else f"{c.p_value:.2g}"
        rows.append(f"| {c.name} | {describe(setup, settings[c.name])} | {c.mean:.1f} ({c.std:.1f};"
                    f" {got[c.name][1]:.1f}) | {p} |")
    return "\n".join(rows) + "\n", got


def exp_readings_screen(out: Path, scale: Scale) -> str:
    confirm = BLOCKS["confirmation"][0]
    check_selection(range(confirm, confirm + scale.ablation_seeds), "the readings screen's"
                    " confirmation")
    parts = []
    for setup in SETUPS:
        higher = HIGHER_IS_BETTER[setup.env]
        episodes, last = protocol(setup, scale)
        levels, y = screen(setup, scale, out)
        names = [f.name for f in setup.factors]
        model = design.Model(names, [len(f.levels) for f in setup.factors]).fit(levels, y)
        m = basic_columns(scale)
        _, gens = fraction(setup, scale)
        words = ", ".join(f"{c} of length {n}" for n, c in
                          list(design.word_counts(gens, m).items())[:2])
        factors = "\n".join(f"| {f.name} | {', '.join(lv for lv, _ in f.levels)} | {f.doc} |"
                            for f in setup.factors)
        parts.append(
            f"### {setup.label}: preset `{setup.preset}`, {ENVS[setup.env]}\n\n"
            f"{len(levels) // SEEDS_PER_CELL} cells, {SEEDS_PER_CELL} runs each on the screen"
            f" block ({BLOCKS['screen'][0]}-{BLOCKS['screen'][0] + BLOCKS['screen'][1] - 1}),"
            f" {episodes} episodes, mean of the last {last}; a fraction of resolution"
            f" {design.resolution(gens, m)} (its shortest words: {words}).\n\n"
            "| factor | levels (the preset's first) | the open point |\n| --- | --- | --- |\n"
            f"{factors}\n\n" + _effects_table(setup, model, levels, y))
        picks = candidates(setup, levels, y, model, higher)
        base, off = tuple([0] * len(names)), tuple(int(f.name == "td") for f in setup.factors)
        cells = [("preset", base), ("preset, TD off", off)] + [
            (f"candidate {i + 1}", p) for i, p in enumerate(picks) if p != off]
        table, got = _block_rows(setup, cells, scale, out, confirm, higher)
        alpha = 0.05 / max(1, len(cells) - 2)
        ref = got["preset"][0]
        winners = [name for name, _ in cells[2:] if _better(got[name][0], ref, higher, alpha)]
        best = min(winners, key=lambda k: got[k][0].mean() * (-1 if higher else 1), default=None)
        parts.append(f"Confirmation on {block_label(confirm, scale.ablation_seeds)} (Student's"
                     f" t-test against the preset; adopted only with p < {alpha:.3g}):\n\n"
                     + table + "\n" + (f"**{best} wins the confirmation**"
                                       f" ({describe(setup, dict(cells)[best])}): by the rule it"
                                       f" is adopted, in `config/{setup.preset}.yaml` by hand."
                                       if best else "**Nothing adopted**: no candidate beats the"
                                       " preset significantly on the confirmation block.") + "\n")
        report = [("preset", base), ("preset, TD off", off)]
        if best:
            lv = dict(cells)[best]
            td = names.index("td")
            twin = tuple(1 - v if i == td else v for i, v in enumerate(lv))
            report += [(f"adopted ({best})", lv), ("adopted, TD flipped", twin)]
        table, _ = _block_rows(setup, report, scale, out, REPORTING.start, higher)
        parts.append(f"On the reporting block, which no choice sees:\n\n{table}")
    return ("Table 3's values with each open point of eqs. 1-12 a factor (the module docstring"
            " of `experiments/screen.py` gives the design, what it can and cannot estimate, and"
            " the rule of adoption); mean episode length per run, lower is better.  *Curve std*:"
            " the std of the seed-averaged latency curve over the averaged episodes.\n\n"
            + "\n".join(parts))


def _better(x: np.ndarray, ref: np.ndarray, higher: bool, alpha: float) -> bool:
    from scipy.stats import ttest_ind

    p = float(ttest_ind(x, ref, equal_var=True).pvalue)
    return p < alpha and ((x.mean() > ref.mean()) if higher else (x.mean() < ref.mean()))
