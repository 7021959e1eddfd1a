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
    assert main(["report", "--results", str(tmp_path), "--out", str(tmp_path / "docs" / "results.md"),
                 "--readme", ""]) == 0
    report = (tmp_path / "docs" / "results.md").read_text()
    assert f"## {name}" in report


def test_report_fills_the_readme_blocks(tmp_path):
    from feast_rl_ros.experiments.report import update_block

    readme = tmp_path / "README.md"
    readme.write_text("top\n<!-- readings:begin -->\nold\n<!-- readings:end -->\nbottom\n")
    assert update_block(readme, "readings", "| new | table |")
    want = "top\n<!-- readings:begin -->\n| new | table |\n<!-- readings:end -->\nbottom\n"
    assert readme.read_text() == want


def test_stored_runs_keep_their_compute_time(tmp_path):
    import json

    assert main(["experiment", "ablation_cart_pole", "--quick", "--out", str(tmp_path)]) == 0
    first = json.loads((tmp_path / "ablation_cart_pole.json").read_text())
    assert first["run_seconds"] and all(v >= 0 for v in first["run_seconds"].values())
    assert sorted(p.stem for p in (tmp_path / "runs").glob("*.json")) == sorted(first["run_seconds"])
    # again from the stored runs: the same runs, with the seconds they took to compute
    assert main(["experiment", "ablation_cart_pole", "--quick", "--out", str(tmp_path)]) == 0
    again = json.loads((tmp_path / "ablation_cart_pole.json").read_text())
    assert again["run_seconds"] == first["run_seconds"]


def test_report_has_the_tuning_studies_and_their_validation(tmp_path):
    import json

    from feast_rl_ros.experiments.report import tuning_text

    assert "not run yet" in tuning_text(tmp_path)
    d = tmp_path / "tune_cart_pole"
    d.mkdir()
    (d / "summary.json").write_text(json.dumps({
        "study": "feast_cart_pole", "complete": 3, "pruned": 1, "best_value": 480.0,
        "episodes_run": 3500, "episodes_without_pruning": 4000}))
    (d / "validation.md").write_text("| candidate | x |\n")
    text = tuning_text(tmp_path)
    assert "4 trials (3 complete, 1 pruned" in text and "saved 12%" in text
    assert "| candidate | x |" in text
