"""Choosing a tuned configuration that generalises: re-evaluate a study's best trials on seeds the
search never saw, then test the choice against the base preset on yet other seeds.

``feast-rl validate --preset cart_pole --study-dir results/tune_cart_pole --top 10``

A trial's value is the mean of 3 seeds, so the study's best trial is mostly the luckiest one
(the winner's curse: CartPole's best trial scored 484 on seeds 0-2 and 189 on seeds 10-19).
Here the ``top`` trials of the study (each configuration once: TPE proposes its favourites
again) and the base preset are each run on ``seeds`` validation seeds (10-19 by default); the
best of them on validation is then run, with the base preset, on ``seeds`` test seeds (20-29)
that neither the search nor the choice used, and compared with Student's unpaired t-test at
95 % (as the ablation tables).  The chosen configuration is written
to ``<study-dir>/validated.yaml`` with a header that says whether it beat the base preset, and
everything measured to ``validation.json`` / ``validation.md``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..config import load_preset, to_yaml
from .runner import train
from .stats import compare, run_means
from .tune import HIGHER_IS_BETTER, decode


def _means(preset: Any, seed: int, seeds: int, episodes: int, last: int, workers: int
           ) -> np.ndarray:
    return run_means(train(preset.with_seed(seed), episodes, seeds, workers=workers).matrix(), last)


def validate(preset: str, study_dir: Path, top: int = 10, seeds: int = 10, seed: int = 10,
             test_seed: int = 20, episodes: int = 1000, study: str | None = None,
             storage: str | None = None, workers: int = 2, log: Any = print) -> dict[str, Any]:
    """Validate the ``top`` trials of a study (see the module docstring); returns the summary."""
    from .seeds import check_selection

    check_selection(range(seed, seed + seeds), "feast-rl validate (validation seeds)")
    check_selection(range(test_seed, test_seed + seeds), "feast-rl validate (test seeds)")
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    base = load_preset(preset)
    higher = HIGHER_IS_BETTER.get(base.env.env_id, False)
    from .tune import check_storage

    storage = check_storage(storage or f"sqlite:///{(study_dir / 'study.db').resolve()}")
    name = study or f"feast_{Path(preset).stem}"
    st = optuna.load_study(study_name=name, storage=storage)
    complete = [t for t in st.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not complete:
        raise ValueError(f"study '{name}' in {storage} has no complete trial")
    complete.sort(key=lambda t: -t.value if higher else t.value)
    seen: set[tuple] = set()  # TPE repeats its favourites: each configuration once, best first
    unique = []
    for t in complete:
        key = tuple(sorted(t.params.items()))
        if key not in seen:
            seen.add(key)
            unique.append(t)
    complete = unique
    last = min(500, episodes)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    candidates: list[tuple[str, Any, dict[str, Any]]] = [("base preset", base, {})]
    candidates += [(f"trial {t.number}", load_preset(preset, decode(t.params)), t.params)
                   for t in complete[:top]]
    for i, (label, p, params) in enumerate(candidates):
        m = _means(p, seed, seeds, episodes, last, workers)
        trial_value = None if i == 0 else complete[i - 1].value
        rows.append({"candidate": label, "search_value": trial_value,
                     "validation_mean": float(m.mean()), "validation_std": float(m.std(ddof=1)),
                     "params": params})
        log(f"{label}: search {trial_value if trial_value is None else round(trial_value, 1)},"
            f" validation seeds {seed}-{seed + seeds - 1}: {m.mean():.1f} ({m.std(ddof=1):.1f})")
    vals = np.asarray([r["validation_mean"] for r in rows])
    best = int(np.argmax(vals) if higher else np.argmin(vals))
    chosen = rows[best]
    result: dict[str, Any] = {
        "preset": str(preset), "study": name, "top": top, "episodes": episodes, "last": last,
        "validation_seeds": [seed, seed + seeds - 1], "test_seeds": [test_seed, test_seed + seeds - 1],
        "higher_is_better": higher, "candidates": rows, "chosen": chosen["candidate"]}
    if best == 0:
        result.update(adopted=False, reason="no trial beats the base preset on the validation seeds")
    else:
        p_chosen = candidates[best][1]
        test_base = _means(base, test_seed, seeds, episodes, last, workers)
        test_chosen = _means(p_chosen, test_seed, seeds, episodes, last, workers)
        cmp = compare(test_base, {chosen["candidate"]: test_chosen}, reference_name="base preset")
        better = (cmp[1].mean > cmp[0].mean) if higher else (cmp[1].mean < cmp[0].mean)
        adopted = bool(better and cmp[1].significant)
        result.update(test={"base preset": [cmp[0].mean, cmp[0].std], chosen["candidate"]:
                            [cmp[1].mean, cmp[1].std], "p": cmp[1].p_value},
                      adopted=adopted,
                      reason=("beats the base preset significantly on the test seeds" if adopted
                              else "not significantly better than the base preset on the test seeds"))
        log(f"test seeds {test_seed}-{test_seed + seeds - 1}: base {cmp[0].mean:.1f}"
            f" ({cmp[0].std:.1f}) vs {chosen['candidate']} {cmp[1].mean:.1f} ({cmp[1].std:.1f}),"
            f" p = {cmp[1].p_value:.3g}")
        header = (f"# Validated choice of study '{name}': {chosen['candidate']}, best of the top {top}"
                  f" trials on seeds {seed}-{seed + seeds - 1} ({chosen['validation_mean']:.1f});\n"
                  f"# test seeds {test_seed}-{test_seed + seeds - 1}: {cmp[1].mean:.1f} vs the base"
                  f" preset's {cmp[0].mean:.1f}, p = {cmp[1].p_value:.3g}: {result['reason']}\n"
                  f"# base preset {preset}\n")
        (study_dir / "validated.yaml").write_text(to_yaml(p_chosen, header))
    result["seconds"] = round(time.perf_counter() - t0, 1)
    (study_dir / "validation.json").write_text(json.dumps(result, indent=2) + "\n")
    (study_dir / "validation.md").write_text(markdown(result))
    return result


def markdown(r: dict[str, Any]) -> str:
    """The validation as a table: search value, validation mean, and the test of the choice."""
    v0, v1 = r["validation_seeds"]
    lines = [f"Validation of the top {r['top']} trials of study `{r['study']}` (mean episode length"
             f" over the last {r['last']} of {r['episodes']} episodes; "
             f"{'higher' if r['higher_is_better'] else 'lower'} is better)", "",
             f"| candidate | search (seeds 0-2) | validation (seeds {v0}-{v1}) |",
             "| --- | ---: | ---: |"]
    for c in r["candidates"]:
        sv = "" if c["search_value"] is None else f"{c['search_value']:.1f}"
        mark = " **chosen**" if c["candidate"] == r["chosen"] else ""
        lines.append(f"| {c['candidate']}{mark} | {sv} | {c['validation_mean']:.1f}"
                     f" ({c['validation_std']:.1f}) |")
    lines.append("")
    if "test" in r:
        t0, t1 = r["test_seeds"]
        t = r["test"]
        lines.append(f"Test seeds {t0}-{t1}: base preset {t['base preset'][0]:.1f}"
                     f" ({t['base preset'][1]:.1f}) vs {r['chosen']} {t[r['chosen']][0]:.1f}"
                     f" ({t[r['chosen']][1]:.1f}), p = {t['p']:.3g}: {r['reason']}.")
    else:
        lines.append(f"Result: {r['reason']}.")
    lines.append(f"\n({r['seconds']:.0f} s on this machine.)")
    return "\n".join(lines) + "\n"
