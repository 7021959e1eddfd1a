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
``toy``            the 1-D clustering figures (Figs. 3-4) and the linear track (Fig. 7)
``compute``        wall time and floating-point operations per step, proposed vs PPO
=================  ==========================================================================
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import load_preset
from . import paper
from .plots import learning_curves
from .runner import RunResult, read_csv, train, write_csv
from .stats import compare, markdown, run_means


@dataclass
class Scale:
    """How big an experiment is: the paper's sizes, or ``--quick`` for the test suite."""

    seeds: int
    episodes: int
    ablation_seeds: int
    ablation_episodes: int
    ablation_last: int
    workers: int = 2


FULL = Scale(seeds=10, episodes=1000, ablation_seeds=30, ablation_episodes=2000, ablation_last=1000)
QUICK = Scale(seeds=2, episodes=10, ablation_seeds=3, ablation_episodes=20, ablation_last=10,
              workers=1)

ENVS = {"mountain_car": "MountainCar-v0", "cart_pole": "CartPole-v1", "acrobot": "Acrobot-v1"}
HIGHER_IS_BETTER = {"mountain_car": False, "cart_pole": True, "acrobot": False}


_RUN_SECONDS: dict[str, float] = {}  # the runs an experiment used -> seconds they took to compute


def _cached(out: Path, tag: str, run: Callable[[], RunResult]) -> RunResult:
    """The run ``tag`` from ``out/runs/<tag>.csv``, or computed and stored there (with the
    seconds it took in ``<tag>.json``, so an experiment built from stored runs still reports
    what computing them cost)."""
    path = out / "runs" / f"{tag}.csv"
    meta = path.with_suffix(".json")
    if path.exists():
        result = read_csv(path)
        if meta.exists():
            result.seconds = float(json.loads(meta.read_text())["seconds"])
            _RUN_SECONDS[tag] = result.seconds
        return result
    path.parent.mkdir(parents=True, exist_ok=True)
    result = run()
    write_csv(path, result)
    meta.write_text(json.dumps({"seconds": round(result.seconds, 1), "steps": result.steps}) + "\n")
    _RUN_SECONDS[tag] = result.seconds
    return result


def run_algo(env: str, algo: str, scale: Scale, out: Path, seeds: int | None = None,
             episodes: int | None = None, overrides: dict | None = None, tag: str | None = None,
             preset: str | None = None) -> RunResult:
    """One algorithm on one env, cached as ``out/runs/<tag>.csv``."""
    seeds = seeds or scale.seeds
    episodes = episodes or scale.episodes
    tag = tag or f"{env}_{algo}_{seeds}x{episodes}"
    if algo == "ppo":
        return _cached(out, tag, lambda: _ppo(env, seeds, episodes, scale.workers))
    name = preset or {"proposed": env, "tac": f"tac_{env}", "random": env}[algo]

    def run() -> RunResult:
        return train(load_preset(name, overrides), episodes, seeds, workers=scale.workers, algo=algo)

    return _cached(out, tag, run)


def _ppo_one(args: tuple[str, int, int]) -> tuple[list[int], list[float], int]:
    from .baselines.ppo import train_ppo

    env, episodes, seed = args
    preset = load_preset(f"ppo_{env}")
    r = train_ppo(preset.env, preset.extra["ppo"][0], episodes, seed)
    return r.lengths, r.returns, r.steps


def _ppo(env: str, seeds: int, episodes: int, workers: int = 2) -> RunResult:
    """PPO runs, one process per seed at a time on ``workers`` cores."""
    import multiprocessing as mp

    res = RunResult(seeds=list(range(seeds)))
    t0 = time.perf_counter()
    jobs = [(env, episodes, s) for s in range(seeds)]
    if workers > 1 and seeds > 1:
        with mp.get_context("fork").Pool(min(workers, seeds)) as pool:
            parts = pool.map(_ppo_one, jobs)
    else:
        parts = [_ppo_one(j) for j in jobs]
    for lengths, returns, steps in parts:
        res.lengths.append(lengths)
        res.returns.append(returns)
        res.steps += steps
    res.seconds = time.perf_counter() - t0
    return res


def exp_curves(out: Path, scale: Scale) -> str:
    lines = ["| env | algorithm | mean length, last 100 episodes | best run | runs x episodes |",
             "| --- | --- | ---: | ---: | --- |"]
    for env in ENVS:
        algos = ["proposed", "tac", "random"] + ([] if env == "mountain_car" else ["ppo"])
        curves = {}
        for algo in algos:
            r = run_algo(env, algo, scale, out)
            m = r.matrix()
            curves[algo] = m
            last = m[:, -100:].mean(axis=1)
            best = last.max() if HIGHER_IS_BETTER[env] else last.min()
            lines.append(f"| {env} | {algo} | {last.mean():.1f} ({last.std():.1f}) | {best:.1f} |"
                         f" {m.shape[0]} x {m.shape[1]} |")
        learning_curves(curves, out / f"curves_{env}.png", f"{ENVS[env]}: average latency",
                        HIGHER_IS_BETTER[env])
    return "\n".join(lines) + "\n" + "".join(f"\n![{e}](curves_{e}.png)\n" for e in ENVS)


PRESETS = {"mountain_car": "mountain_car", "cart_pole": "cart_pole", "acrobot": "acrobot",
           "acrobot_single_layer": "acrobot"}


def exp_presets(out: Path, scale: Scale) -> str:
    """The four presets of Table 3, ``scale.seeds`` seeds each (shares the curves' runs)."""
    lines = ["| preset | env | seeds | mean length, last 500 episodes | lowest seed | highest seed |"
             " goal reached, last 500 |", "| --- | --- | --- | ---: | ---: | ---: | ---: |"]
    for preset, env in PRESETS.items():
        tag = None if preset == env else f"preset_{preset}_{scale.seeds}x{scale.episodes}"
        r = run_algo(env, "proposed", scale, out, preset=preset, tag=tag)
        m = r.matrix()
        last = m[:, -500:]
        per_seed = last.mean(axis=1)
        limit = {"mountain_car": 200, "cart_pole": None, "acrobot": 500}[env]
        goal = "" if limit is None else f"{(last < limit).mean():.0%}"
        lines.append(f"| {preset} | {ENVS[env]} | {r.seeds[0]}-{r.seeds[-1]} | {per_seed.mean():.1f} |"
                     f" {per_seed.min():.1f} | {per_seed.max():.1f} | {goal} |")
        learning_curves({preset: m}, out / f"preset_{preset}.png", f"{ENVS[env]}, preset {preset}",
                        HIGHER_IS_BETTER[env])
    return "\n".join(lines) + "\n" + "".join(f"\n![{p}](preset_{p}.png)\n" for p in PRESETS)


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
        rt = train(t, scale.episodes // 4 or 10, 2, workers=1, algo="tac")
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
        "static": ("cart_pole", {"clustering": {"learn": False}}),
    },
    "acrobot": {
        "proposed": ("acrobot", {}),
        "static": ("acrobot", {"clustering": {"learn": False}}),
        "single_layer": ("acrobot_single_layer", {}),
        "no_td": ("acrobot", {"clustering": {"eta_td": 0.0}}),
        "no_unsupervised": ("acrobot", {"clustering": {"eta": 0.0, "eta_th": 0.0}}),
    },
}
ABLATION_DOC = """Variants, as the paper describes them: *no_td* sets eta_td = 0 (eqs. 13-14 off);
*no_unsupervised* sets eta = eta_th = 0 (eqs. 5-6 off; threshold opening and TD modulation stay);
*static* freezes every weight and threshold at its random initial value (learn = false: the
nearest neuron always wins); *single_layer* is preset (d) of Table 3."""


def exp_ablation(env: str, out: Path, scale: Scale) -> str:
    table = paper.TABLE_5 if env == "cart_pole" else paper.TABLE_6
    runs: dict[str, np.ndarray] = {}
    curves = {}
    for name, (preset, ov) in ABLATIONS[env].items():
        r = run_algo(env, "proposed", scale, out, seeds=scale.ablation_seeds,
                     episodes=scale.ablation_episodes, overrides=ov, preset=preset,
                     tag=f"ablation_{env}_{name}_{scale.ablation_seeds}x{scale.ablation_episodes}")
        m = r.matrix()
        curves[name] = m
        runs[name] = run_means(m, scale.ablation_last)
    rows = compare(runs["proposed"], {k: v for k, v in runs.items() if k != "proposed"})
    learning_curves(curves, out / f"ablation_{env}.png", f"{ENVS[env]}: ablation",
                    HIGHER_IS_BETTER[env], window=50)
    return (f"Average latency over the last {scale.ablation_last} of {scale.ablation_episodes}"
            f" episodes, {scale.ablation_seeds} runs each; Student's unpaired t-test against"
            f" *proposed* at 95 %.\n\n" + markdown(rows, paper=table) + "\n" + ABLATION_DOC
            + f"\n\n![ablation](ablation_{env}.png)\n")


TD_SWEEP = {  # eta_td variants under the ablation protocol; reference: eta_td = 0 (the
    # ablations' own no_td and proposed runs, the same settings under the same cache tags)
    "cart_pole": {
        "eta_td 0 (no_td)": ("no_td", ABLATIONS["cart_pole"]["no_td"][1]),
        "eta_td 0.01, decaying": ("td_0.01", {"clustering": {"eta_td": 0.01}}),
        "eta_td 0.1, decaying (preset)": ("proposed", ABLATIONS["cart_pole"]["proposed"][1]),
        "eta_td 0.1, constant (Table 3 as printed)": (
            "td_0.1_constant", {"clustering": {"eta_td_decay_factor": 1.0}}),
    },
    "acrobot": {
        "eta_td 0 (no_td)": ("no_td", ABLATIONS["acrobot"]["no_td"][1]),
        "eta_td 1e-4 (preset)": ("proposed", ABLATIONS["acrobot"]["proposed"][1]),
        "eta_td 1e-3": ("td_0.001", {"clustering": {"eta_td": 1e-3}}),
        "eta_td 1e-2 (Table 3)": ("td_0.01", {"clustering": {"eta_td": 1e-2}}),
    },
}


def exp_td_modulation(out: Path, scale: Scale) -> str:
    """Does TD modulation (eqs. 13-14) help at any rate?  eta_td variants of the CartPole and
    Acrobot presets, 30 runs x 2000 episodes each (the ablations' protocol; the runs of eta_td =
    0 and of the preset are the ablations' own), each tested against eta_td = 0."""
    parts = ["Average latency over the last"
             f" {scale.ablation_last} of {scale.ablation_episodes} episodes, {scale.ablation_seeds}"
             " runs each (seeds from 0); Student's unpaired t-test of each eta_td against eta_td ="
             " 0 at 95 % (higher is better for CartPole, lower for Acrobot)."]
    for env, variants in TD_SWEEP.items():
        runs = {}
        for label, (name, ov) in variants.items():
            r = run_algo(env, "proposed", scale, out, seeds=scale.ablation_seeds,
                         episodes=scale.ablation_episodes, overrides=ov, preset=env,
                         tag=f"ablation_{env}_{name}_{scale.ablation_seeds}x{scale.ablation_episodes}")
            runs[label] = run_means(r.matrix(), scale.ablation_last)
        ref, *others = runs
        rows = compare(runs[ref], {k: runs[k] for k in others}, reference_name=ref)
        parts.append(f"### {env}\n\n" + markdown(rows))
    return "\n\n".join(parts) + "\n"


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
    "toy": exp_toy,
    "compute": exp_compute,
}


def run_experiment(name: str, out: Path, quick: bool = False) -> Path:
    """Run one experiment; returns its markdown file."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {sorted(EXPERIMENTS)}")
    scale = QUICK if quick else FULL
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    _RUN_SECONDS.clear()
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
