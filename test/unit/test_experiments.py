"""Every experiment runs end to end in its quick form, and the report assembles them."""

import pytest

from feast_rl_ros.cli import main
from feast_rl_ros.experiments.suite import EXPERIMENTS


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_quick_experiment_writes_its_table(tmp_path, name):
    if name in ("curves", "compute"):
        pytest.importorskip("stable_baselines3")
    assert main(["experiment", name, "--quick", "--out", str(tmp_path)]) == 0
    text = (tmp_path / f"{name}.md").read_text()
    assert text.startswith(f"## {name}")
    assert "|" in text or "![" in text
    assert main(["report", "--results", str(tmp_path), "--out", str(tmp_path / "docs" / "results.md")]) == 0
    report = (tmp_path / "docs" / "results.md").read_text()
    assert f"## {name}" in report
