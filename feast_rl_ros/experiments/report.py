"""``feast-rl report``: docs/results.md from the experiments' markdown, figures and timings."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from .suite import EXPERIMENTS

INTRO = """# Results

Every table and figure below was produced by `feast-rl experiment NAME --out {results}` on this
project's 2-core machine and assembled by `feast-rl report`; the paper's numbers stand beside ours
where the paper gives them.  Every experiment runs on the paper's seeds and again on a held-out
block of seeds (1000-1029) on which no tuning, reading or factorial chose, with one exception:
the `td_readings` adoption of `td_timing: before` for `cart_pole` and `acrobot_single_layer`
was decided there.  A new reporting block (2000-2029) that no choice has seen takes its place
for the numbers decided after it (see "Which seeds chose what").  Missing sections have not been
run yet.
"""


def seeds_text() -> str:
    """Which block of seeds chose what (:mod:`feast_rl_ros.experiments.seeds`)."""
    from .seeds import BLOCKS

    lines = ["## Which seeds chose what\n", "| block | seeds | what was chosen on it |",
             "| --- | --- | --- |"]
    for name, (first, n, what) in BLOCKS.items():
        lines.append(f"| {name} | {first}-{first + n - 1} | {what} |")
    return "\n".join(lines) + ("\n\nNo choice is made on the held-out or the reporting block:"
                               " `feast-rl tune`, `validate`, `readings`, `experiment td_readings`"
                               " and `experiment readings_screen` refuse their seeds.  The"
                               " held-out block took part in one adoption (its row says which),"
                               " so it is spent for reporting that adoption.\n")


def stale_text(results: Path) -> str:
    """A warning for stored runs made by other learner code than this checkout's."""
    import json as _json

    from .versions import code_version

    stale = []
    for meta in sorted((results / "runs").glob("*.json")):
        if meta.name.endswith(".diag.json"):
            continue
        try:
            m = _json.loads(meta.read_text())
        except ValueError:
            continue
        algo = (m.get("settings") or {}).get("algo")
        if algo and m.get("code_version") != code_version(algo):
            stale.append(meta.stem)
    if not stale:
        return ""
    return (f"**{len(stale)} stored run(s) were made by other learner code than this checkout's**"
            f" (the next `feast-rl experiment` computes them again): {', '.join(stale[:20])}"
            f"{' ...' if len(stale) > 20 else ''}\n")


def update_block(path: Path, name: str, text: str) -> bool:
    """Replace the text between ``<!-- name:begin -->`` and ``<!-- name:end -->`` in ``path``."""
    if not path.exists():
        return False
    doc = path.read_text()
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    if begin not in doc or end not in doc:
        return False
    head, rest = doc.split(begin, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{begin}\n{text.strip()}\n{end}{tail}")
    return True


def readings_text(readings: Path) -> str:
    tables = sorted(readings.glob("*.md"))
    if not tables:
        return "_not measured yet: `feast-rl readings --preset cart_pole` (and acrobot)_"
    from .readings import stale

    parts = []
    for t in tables:
        text = t.read_text().strip()
        store = t.with_suffix(".json")
        old = stale(t.stem, json.loads(store.read_text())) if store.exists() else []
        if old:
            text += (f"\n\n_{len(old)} of these rows were measured with other settings or learner"
                     f" code than this checkout's ({', '.join(old[:6])}{' ...' if len(old) > 6 else ''});"
                     f" `feast-rl readings --preset {t.stem}` measures them again._")
        parts.append(text)
    return "\n\n".join(parts)


def tuning_text(results: Path) -> str:
    """The tuning studies (``feast-rl tune --out results/tune_<preset>``) and their validation
    (``feast-rl validate``)."""
    parts = ["## tuning\n"]
    studies = sorted(d for d in results.glob("tune_*") if (d / "summary.json").exists())
    if not studies:
        return "## tuning\n\n_not run yet: `feast-rl tune --preset cart_pole --out results/tune_cart_pole`_\n"
    for d in studies:
        sm = json.loads((d / "summary.json").read_text())
        n = sm["complete"] + sm["pruned"]
        saved = 1 - sm["episodes_run"] / max(sm["episodes_without_pruning"], 1)
        parts.append(f"### {sm['study']}\n\n{n} trials ({sm['complete']} complete, {sm['pruned']}"
                     f" pruned; pruning and reused repeats saved {saved:.0%} of the episodes);"
                     f" best value on the search seeds {sm['best_value']:.1f}.\n")
        if (d / "validation.md").exists():
            parts.append((d / "validation.md").read_text())
    return "\n".join(parts)


def write_report(results: Path, out: Path, readme: Path | None = None,
                 readings: Path | None = None) -> Path:
    """``out`` (docs/results.md) from the experiments in ``results``; with ``readme``, also the
    README's generated blocks (the presets table and the readings tables)."""
    ros_doc = out.parent / "ros.md"
    if ros_doc.exists():
        from ..settings.nodes import settings_table

        update_block(ros_doc, "node-settings", settings_table())
    if readme is not None:
        if (results / "presets.md").exists():
            body = (results / "presets.md").read_text().split("\n", 2)[2]
            update_block(readme, "presets", body.split("\n![")[0])
        if readings is not None:
            update_block(readme, "readings", readings_text(readings))
    out.parent.mkdir(parents=True, exist_ok=True)
    figures = out.parent / "figures"
    figures.mkdir(exist_ok=True)
    from .claims import claims_text

    parts = [INTRO.format(results=results), stale_text(results), claims_text(results),
             seeds_text()]
    timing = ["| experiment | run | seconds (this call) | seconds to compute its runs |",
              "| --- | --- | ---: | ---: |"]
    for name in EXPERIMENTS:
        md = results / f"{name}.md"
        if not md.exists():
            parts.append(f"## {name}\n\n_not run yet: `feast-rl experiment {name}`_\n")
            continue
        text = md.read_text()
        for png in results.glob("*.png"):
            if f"]({png.name})" in text:
                shutil.copy(png, figures / png.name)
                rel = os.path.relpath(figures / png.name, out.parent)
                text = text.replace(f"]({png.name})", f"]({rel})")
        parts.append(text)
        info = json.loads((results / f"{name}.json").read_text())
        runs = info.get("run_seconds") or {}
        timing.append(f"| {name} | {'quick' if info['quick'] else 'full'} | {info['seconds']} |"
                      f" {round(sum(runs.values()), 1) if runs else ''} |")
    parts.append(tuning_text(results))
    parts.append("## How long each experiment took here\n\n" + "\n".join(timing) + "\n")
    out.write_text("\n".join(parts))
    return out
