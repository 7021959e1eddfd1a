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
where the paper gives them.  Missing sections have not been run yet.
"""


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
    return "\n\n".join(t.read_text().strip() for t in tables)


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
        from ..nodes.settings import settings_table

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

    parts = [INTRO.format(results=results), claims_text(results)]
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
