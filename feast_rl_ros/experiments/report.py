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


def write_report(results: Path, out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    figures = out.parent / "figures"
    figures.mkdir(exist_ok=True)
    parts = [INTRO.format(results=results)]
    timing = ["| experiment | run | seconds |", "| --- | --- | ---: |"]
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
        timing.append(f"| {name} | {'quick' if info['quick'] else 'full'} | {info['seconds']} |")
    parts.append("## How long each experiment took here\n\n" + "\n".join(timing) + "\n")
    out.write_text("\n".join(parts))
    return out
