"""The paper's experiments, one function each: ``feast-rl experiment NAME [--quick] --out DIR``.

Every experiment writes CSV files, PNG figures and a markdown table (``NAME.md``) into its
results folder, plus ``NAME.json`` with its settings and timing.  Finished runs are cached in
``DIR/runs/<tag>.csv`` so an interrupted experiment resumes where it stopped.

=================  ==========================================================================
name               what (paper)
=================  ==========================================================================
``presets``        the four presets of Table 3, 10 seeds each, with the goal rate
``curves``         learning curves, proposed / TAC / PPO / random on the three envs (Figs. 8-10)
``states``         discrete states seen by the actor, proposed vs TAC (Table 4)
``ablation_cart_pole``  CartPole ablation, 30 runs, t-tests (Table 5, Fig. 11)
``ablation_acrobot``    Acrobot ablation, 30 runs, t-tests (Table 6, Fig. 12)
``td_readings``    the readings of eqs. 13-14 against each other (``factorial.py``)
``readings_screen``  the open points of eqs. 1-12 in one fractional factorial (``screen.py``)
``acrobot_split``  why Acrobot (c) seeds fail: when the seeds split by outcome (``split.py``)
``toy``            the 1-D clustering figures (Figs. 3-4) and the linear track (Fig. 7)
``compute``        wall time and floating-point operations per step, proposed vs PPO
=================  ==========================================================================
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..config import load_preset
from . import paper
from .factorial import exp_td_readings
from .parallel import kept_workers
from .plots import learning_curves
from .runner import train
from .runs import _RUN_SECONDS, ENVS, FULL, HIGHER_IS_BETTER, QUICK, Scale, block_label, block_tag, run_algo
from .screen import exp_readings_screen
from .split import exp_acrobot_split
from .stats import compare, mean_std, run_means, with_curve_stds
from .store import RunResult


def _best(x: np.ndarray, env: str) -> float:
    return float(x.max() if HIGHER_IS_BETTER[env] else x.min())


def exp_curves(out: Path, scale: Scale) -> str:
    n = scale.seeds
    heads = " | ".join(f"{block_label(b, n)}: mean (std) | best run" for b in scale.blocks)
    lines = [f"| env | algorithm | {heads} | runs x episodes |",
             "| --- | --- |" + " ---: | ---: |" * len(scale.blocks) + " --- |"]
    for env in ENVS:
        algos = ["proposed", "tac", "random"] + ([] if env == "mountain_car" else ["ppo"])
        curves: dict[int, dict[str, np.ndarray]] = {b: {} for b in scale.blocks}
        for algo in algos:
            cells = []
            for b in scale.blocks:
                m = run_algo(env, algo, scale, out, seed=b).matrix()
                curves[b][algo] = m
                last = m[:, -100:].mean(axis=1)
                cells.append(f"{mean_std(last)} | {_best(last, env):.1f}")
            lines.append(f"| {env} | {algo} | {' | '.join(cells)} | {m.shape[0]} x {m.shape[1]} |")
        for b in scale.blocks:
            learning_curves(curves[b], out / f"curves_{block_tag(env, b)}.png",
                            f"{ENVS[env]}: average latency, {block_label(b, n)}",
                            HIGHER_IS_BETTER[env])
    return ("Mean episode length over the last 100 episodes of each run (std over runs).\n\n"
            + "\n".join(lines) + "\n" + "".join(f"\n![{e}](curves_{e}.png)\n" for e in ENVS)
            + "".join(f"\n![{e} held out](curves_{block_tag(e, scale.blocks[-1])}.png)\n"
                      for e in ENVS if len(scale.blocks) > 1))


PRESETS = {"mountain_car": "mountain_car", "cart_pole": "cart_pole", "acrobot": "acrobot",
           "acrobot_single_layer": "acrobot"}
GOAL_LIMIT = {"mountain_car": 200, "cart_pole": None, "acrobot": 500}


def exp_presets(out: Path, scale: Scale) -> str:
    """The four presets of Table 3, ``scale.seeds`` seeds in each block (shares the curves' runs)."""
    n = scale.seeds
    heads = " | ".join(f"{block_label(b, n)}: mean | lowest seed | highest seed | goal reached"
                       for b in scale.blocks)
    lines = [f"| preset | env | {heads} |", "| --- | --- |" + " ---: | ---: | ---: | ---: |"
             * len(scale.blocks)]
    for preset, env in PRESETS.items():
        tag = None if preset == env else f"preset_{preset}_{scale.seeds}x{scale.episodes}"
        cells = []
        for b in scale.blocks:
            m = run_algo(env, "proposed", scale, out, preset=preset, tag=tag, seed=b).matrix()
            last = m[:, -500:]
            per_seed = last.mean(axis=1)
            limit = GOAL_LIMIT[env]
            goal = "" if limit is None else f"{(last < limit).mean():.0%}"
            cells.append(f"{per_seed.mean():.1f} | {per_seed.min():.1f} | {per_seed.max():.1f} |"
                         f" {goal}")
            if b == scale.blocks[0]:
                learning_curves({preset: m}, out / f"preset_{preset}.png",
                                f"{ENVS[env]}, preset {preset}", HIGHER_IS_BETTER[env])
        lines.append(f"| {preset} | {ENVS[env]} | {' | '.join(cells)} |")
    return ("Mean episode length over the last 500 of "
            f"{scale.episodes} episodes per seed; goal reached: share of those episodes that ended"
            " before the time limit.\n\n" + "\n".join(lines) + "\n"
            + "".join(f"\n![{p}](preset_{p}.png)\n" for p in PRESETS))


def exp_states(out: Path, scale: Scale) -> str:
    from .baselines.tac import n_states

    lines = ["| env | algorithm | states available to the actor | states visited (mean over runs) |"
             " paper |", "| --- | --- | ---: | ---: | ---: |"]
    for env in ENVS:
        p = load_preset(env)
        r = train(p, scale.episodes // 4 or 10, 2, workers=1)
        hidden = r.agent.clustering.n_hidden
        used = (r.agent.clustering.layers[-1].wins.reshape(2, -1) > 0).sum(axis=1).mean()
        lines.append(f"| {env} | proposed | {hidden} | {used:.0f} | {paper.TABLE_4[env]['proposed']:.0e} |")
        t = load_preset(f"tac_{env}")
        rt = train(t, scale.episodes // 4 or 10, 2, workers=1)
        dim = len(t.extra["tac"][0].obs_low)
        visited = 0.0 if rt.agent is None else float(rt.agent.states_seen().mean())
        lines.append(f"| {env} | TAC | {n_states(t.extra['tac'][0].bins, dim)} | {visited:.0f} |"
                     f" {paper.TABLE_4[env]['tac']:.0e} |")
    return "\n".join(lines) + "\n"


ABLATIONS = {
    "cart_pole": {
        "proposed": ("cart_pole", {}),
        "no_td": ("cart_pole", {"clustering": {"eta_td": 0.0}}),
        "no_unsupervised": ("cart_pole", {"clustering": {"eta": 0.0, "eta_th": 0.0}}),
        "static": ("cart_pole", {"clustering": {"plasticity": False}}),
    },
    "acrobot": {
        "proposed": ("acrobot", {}),
        "static": ("acrobot", {"clustering": {"plasticity": False}}),
        "single_layer": ("acrobot_single_layer", {}),
        "no_td": ("acrobot", {"clustering": {"eta_td": 0.0}}),
        "no_unsupervised": ("acrobot", {"clustering": {"eta": 0.0, "eta_th": 0.0}}),
    },
}
CURVE_STD_DOC = ("Beside each mean: the std over seeds (of each run's average, what the t-tests"
                 " use) and the curve std (of the seed-averaged latency curve over those"
                 " episodes, what the captions of the paper's Tables 5-6 name); which of them"
                 " the paper's stds are is discussed under \"Beside the paper\".")
ABLATION_DOC = """Variants, as the paper describes them: *no_td* sets eta_td = 0 (eqs. 13-14 off);
*no_unsupervised* sets eta = eta_th = 0 (eqs. 5-6 off; threshold opening and TD modulation stay);
*static* freezes every weight and threshold at its random initial value (plasticity = false: the
nearest neuron always wins); *single_layer* is preset (d) of Table 3."""


def ablation_runs(env: str, variants: dict[str, tuple[str, dict]], scale: Scale, out: Path,
                  seed: int, prefix: str = "ablation") -> dict[str, RunResult]:
    """Each variant (preset, overrides) under the ablation protocol on seed block ``seed``."""
    return {name: run_algo(env, "proposed", scale, out, seeds=scale.ablation_seeds,
                           episodes=scale.ablation_episodes, overrides=ov, preset=preset,
                           tag=f"{prefix}_{env}_{name}_{scale.ablation_seeds}x"
                               f"{scale.ablation_episodes}", seed=seed)
            for name, (preset, ov) in variants.items()}


def blocks_table(env: str, variants: dict[str, tuple[str, dict]], scale: Scale, out: Path,
                 reference: str, paper_numbers: dict[str, str] | None = None) -> str:
    """One row per variant, for every seed block: mean (std) of the runs' average latency and
    Student's t-test against ``reference``; the paper's number last when given."""
    from .stats import markdown_blocks

    per_block = {}
    for b in scale.blocks:
        runs = ablation_runs(env, variants, scale, out, b)
        means = {k: run_means(r.matrix(), scale.ablation_last) for k, r in runs.items()}
        per_block[block_label(b, scale.ablation_seeds)] = with_curve_stds(compare(
            means[reference], {k: v for k, v in means.items() if k != reference},
            reference_name=reference), {k: r.matrix() for k, r in runs.items()},
            scale.ablation_last)
        if b == scale.blocks[0] and paper_numbers is not None:
            learning_curves({k: r.matrix() for k, r in runs.items()}, out / f"ablation_{env}.png",
                            f"{ENVS[env]}: ablation", HIGHER_IS_BETTER[env], window=50)
    return markdown_blocks(per_block, paper=paper_numbers)


def exp_ablation(env: str, out: Path, scale: Scale) -> str:
    table = paper.TABLE_5 if env == "cart_pole" else paper.TABLE_6
    return (f"Average latency over the last {scale.ablation_last} of {scale.ablation_episodes}"
            f" episodes, {scale.ablation_seeds} runs each; Student's unpaired t-test against"
            " *proposed* at 95 %, on the paper's seeds and on the held-out block.  " + CURVE_STD_DOC
            + "\n\n"
            + blocks_table(env, ABLATIONS[env], scale, out, "proposed", table) + "\n"
            + ABLATION_DOC + f"\n\n![ablation](ablation_{env}.png)\n")


TD_SWEEP = {  # eta_td variants under the ablation protocol; reference: eta_td = 0 (the
    # ablations' own no_td and proposed runs, the same settings under the same cache tags)
    "cart_pole": {
        "no_td": ("cart_pole", ABLATIONS["cart_pole"]["no_td"][1]),
        "td_0.01": ("cart_pole", {"clustering": {"eta_td": 0.01}}),
        "proposed": ("cart_pole", ABLATIONS["cart_pole"]["proposed"][1]),
        "td_0.1_constant": ("cart_pole", {"clustering": {"eta_td_decay_factor": 1.0}}),
    },
    "acrobot": {
        "no_td": ("acrobot", ABLATIONS["acrobot"]["no_td"][1]),
        "proposed": ("acrobot", ABLATIONS["acrobot"]["proposed"][1]),
        "td_0.001": ("acrobot", {"clustering": {"eta_td": 1e-3}}),
        "td_0.01": ("acrobot", {"clustering": {"eta_td": 1e-2}}),
    },
}
TD_LABELS = {"no_td": "eta_td 0", "td_0.01": "eta_td 1e-2", "proposed": "the preset",
             "td_0.1_constant": "eta_td 0.1 constant (Table 3 as printed)", "td_0.001": "eta_td 1e-3"}


def exp_td_modulation(out: Path, scale: Scale) -> str:
    """Does TD modulation (eqs. 13-14) help at any rate?  eta_td variants of the CartPole and
    Acrobot presets under the ablation protocol (the runs of eta_td = 0 and of the preset are the
    ablations' own), each tested against eta_td = 0."""
    parts = ["Average latency over the last"
             f" {scale.ablation_last} of {scale.ablation_episodes} episodes, {scale.ablation_seeds}"
             " runs each; Student's unpaired t-test of each eta_td against eta_td = 0 at 95 %"
             " (higher is better for CartPole, lower for Acrobot).  Preset eta_td: CartPole 0.1"
             " decaying to 1e-3 over 500 episodes; Acrobot 1e-4 (tuned; Table 3: 1e-2).  " +
             "; ".join(f"*{k}*: {v}" for k, v in TD_LABELS.items()) + "."]
    for env, variants in TD_SWEEP.items():
        parts.append(f"### {env}\n\n" + blocks_table(env, variants, scale, out, "no_td"))
    return "\n\n".join(parts) + "\n"


TAC_CHECKS = {  # (label, overrides of the TAC preset)
    "table1": ("Table 1 (c): epsilon 1 -> 0.05 over 200 episodes", {}),
    "epsilon_1": ("epsilon fixed at 1", {"actor_critic": {"epsilon_min": 1.0,
                                                          "epsilon_decay_episodes": 0.0}}),
    "epsilon_0.05": ("epsilon fixed at 0.05 from the start", {"actor_critic": {
        "epsilon_decay_episodes": 0.0}}),
}


def exp_tac_check(out: Path, scale: Scale) -> str:
    """Is the TAC baseline on Acrobot right?  The same code path as ``feast-rl train --preset
    tac_acrobot``; with epsilon fixed at 1 it must be the random agent, step for step; and the
    share of episodes that reach the goal, by phase, shows where its 500s come from."""
    n, e = scale.seeds, scale.episodes
    rnd = run_algo("acrobot", "random", scale, out).matrix()
    rows = ["| TAC variant | goal reached: first 50 episodes | all | last 100 | mean length, last 100"
            " |", "| --- | ---: | ---: | ---: | ---: |"]
    same = None
    for name, (label, ov) in TAC_CHECKS.items():
        tag = "acrobot_tac" if name == "table1" else f"acrobot_tac_{name}"
        m = run_algo("acrobot", "tac", scale, out, overrides=ov, tag=f"{tag}_{n}x{e}").matrix()
        if name == "epsilon_1":
            same = bool(np.array_equal(m, rnd))
        goal = m < 500
        rows.append(f"| {label} | {goal[:, :50].mean():.1%} | {goal.mean():.1%} |"
                    f" {goal[:, -100:].mean():.1%} | {m[:, -100:].mean():.1f} |")
    rows.append(f"| the random agent | {(rnd[:, :50] < 500).mean():.1%} | {(rnd < 500).mean():.1%} |"
                f" {(rnd[:, -100:] < 500).mean():.1%} | {rnd[:, -100:].mean():.1f} |")
    return (f"{n} runs x {e} episodes of Acrobot-v1, seeds 0-{n - 1}.  TAC with epsilon fixed at 1"
            f" {'equals' if same else 'DIFFERS FROM'} the random agent episode for episode (the same"
            " draws: a sanity check of the baseline, also a test).\n\n" + "\n".join(rows) + "\n")


def exp_toy(out: Path, scale: Scale) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .toy import GAUSSIAN_MEANS, gaussian_clusters, linear_track

    lines = []
    for n in (3, 10):
        r = gaussian_clusters(n, n_obs=10_000 if scale is FULL else 2_000)
        fig, axes = plt.subplots(1, 2, figsize=(9, 3), dpi=110, sharey=True)
        for ax, w, th, title in ((axes[0], r.w_before, r.theta_before, "initial position"),
                                 (axes[1], r.w_after, r.theta_after, "after adaptation")):
            ax.hist(r.samples, bins=80, density=True, color="0.85")
            for i, (wi, ti) in enumerate(zip(w, th, strict=True)):
                y = 0.3 + 0.25 * i
                ax.plot([wi], [y], "o", color=f"C{i % 10}")
                ax.plot([wi - ti, wi + ti], [y, y], color=f"C{i % 10}")
            ax.set_title(title)
            ax.set_xlim(0, 1)
        fig.suptitle(f"{n} neurons, 1e4 observations of three Gaussians, eta = eta_th = 1e-2")
        fig.tight_layout()
        fig.savefig(out / f"toy_clusters_{n}.png")
        plt.close(fig)
        lines.append(f"- {n} neurons: weights {np.round(np.sort(r.w_after), 3).tolist()}"
                     f" (Gaussian means {list(GAUSSIAN_MEANS)})")
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), dpi=110, sharex=True)
    for ax, td in zip(axes, (0.0, 0.5), strict=True):
        t = linear_track(td, episodes=500 if scale is FULL else 100)
        ax.plot(t.positions, t.true_value, label="true discounted value")
        ax.plot(t.positions, t.estimate, ":", label="estimate from 10 hidden neurons")
        ax.plot(t.neuron_position, t.neuron_value, "o")
        ax.set_title(f"eta_td = {td}: value error {t.value_error():.3f}, mean distance of the neurons"
                     f" to the reward {t.mean_distance_to_reward():.1f}")
        ax.legend(fontsize=7)
        lines.append(f"- linear track, eta_td = {td}: neurons at"
                     f" {np.round(np.sort(t.neuron_position), 1).tolist()}, value error"
                     f" {t.value_error():.3f}")
    axes[1].set_xlabel("position")
    fig.tight_layout()
    fig.savefig(out / "toy_linear_track.png")
    plt.close(fig)
    return ("\n".join(lines) + "\n\n![3](toy_clusters_3.png)\n\n![10](toy_clusters_10.png)\n\n"
            "![track](toy_linear_track.png)\n")


def exp_compute(out: Path, scale: Scale) -> str:
    from .compute import measure

    rows = measure(steps=20_000 if scale is FULL else 2_000)
    lines = ["| agent | phase | wall time per step (us) | floating-point operations per step |",
             "| --- | --- | ---: | ---: |"]
    for r in rows:
        lines.append(f"| {r['agent']} | {r['phase']} | {r['us']:.1f} | {r['flops']:,.0f} |")
    return "\n".join(lines) + "\n"


EXPERIMENTS: dict[str, Callable[[Path, Scale], str]] = {
    "presets": exp_presets,
    "curves": exp_curves,
    "states": exp_states,
    "ablation_cart_pole": lambda out, s: exp_ablation("cart_pole", out, s),
    "ablation_acrobot": lambda out, s: exp_ablation("acrobot", out, s),
    "td_modulation": exp_td_modulation,
    "td_readings": exp_td_readings,
    "readings_screen": exp_readings_screen,
    "acrobot_split": exp_acrobot_split,
    "tac_check": exp_tac_check,
    "toy": exp_toy,
    "compute": exp_compute,
}


def run_experiment(name: str, out: Path, quick: bool = False, workers: int | None = None) -> Path:
    """Run one experiment; returns its markdown file.  ``workers``: processes per run (default:
    the scale's, 2 on the full scale)."""
    import dataclasses

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {sorted(EXPERIMENTS)}")
    scale = QUICK if quick else FULL
    if workers is not None:
        scale = dataclasses.replace(scale, workers=max(1, workers))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    _RUN_SECONDS.clear()
    with kept_workers():  # the experiment's runs share their worker processes
        body = EXPERIMENTS[name](out, scale)
    seconds = time.perf_counter() - t0
    runs = dict(_RUN_SECONDS)
    md = out / f"{name}.md"
    computed = f"; computing its {len(runs)} stored runs took {sum(runs.values()):.0f} s" \
        if runs and sum(runs.values()) > seconds + 1 else ""
    md.write_text(f"## {name}\n\n{body}\n_{'quick' if quick else 'full'} run, {seconds:.0f} s on this"
                  f" machine{computed}._\n")
    info: dict[str, Any] = {"name": name, "quick": quick, "seconds": round(seconds, 1),
                            "run_seconds": {k: round(v, 1) for k, v in runs.items()},
                            "scale": scale.__dict__}
    (out / f"{name}.json").write_text(json.dumps(info, indent=2) + "\n")
    return md
