"""Every experiment runs end to end in its quick form, and the report assembles them."""

import json

import numpy as np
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


def test_a_stored_run_is_reused_only_with_its_settings_and_code(tmp_path, capsys, monkeypatch):
    import json

    from feast_rl_ros.experiments import runs, versions

    def run(overrides=None):
        return runs.run_algo("cart_pole", "proposed", runs.QUICK, tmp_path, overrides=overrides,
                              tag="probe_run")

    first = run()
    meta = json.loads((tmp_path / "runs" / "probe_run.json").read_text())
    assert meta["code_version"] == versions.code_version("proposed")
    assert meta["settings"]["clustering"]["eta"] == 1e-3
    again = run()
    assert again.lengths == first.lengths and "stale" not in capsys.readouterr().err
    run({"clustering": {"timing": "free_running", "state_period": 0.0}})  # the node's own: no
    assert "stale" not in capsys.readouterr().err  # bearing on the numbers, the run is kept
    run({"clustering": {"eta_td": 0.0}})  # same tag, other settings: computed again
    assert "stale (its settings changed)" in capsys.readouterr().err
    assert json.loads((tmp_path / "runs" / "probe_run.json").read_text())["settings"][
        "clustering"]["eta_td"] == 0.0
    monkeypatch.setattr(versions, "code_version", lambda algo="proposed": "another")
    monkeypatch.setattr(runs, "code_version", lambda algo="proposed": "another")
    run({"clustering": {"eta_td": 0.0}})
    assert "stale (the learner code changed)" in capsys.readouterr().err


def test_rekey_moves_only_the_runs_of_that_algorithm_and_version_and_spares_the_kept(tmp_path,
                                                                                   capsys):
    import json

    from feast_rl_ros.experiments import versions
    from feast_rl_ros.experiments.runs import QUICK, run_algo

    for tag in ("a", "b"):
        run_algo("cart_pole", "proposed", QUICK, tmp_path, tag=tag)
    run_algo("cart_pole", "random", QUICK, tmp_path, tag="r")
    runs = tmp_path / "runs"
    for tag in ("a", "b", "r"):  # as if made by an older checkout
        m = json.loads((runs / f"{tag}.json").read_text())
        m["code_version"] = "old"
        (runs / f"{tag}.json").write_text(json.dumps(m) + "\n")
    assert versions.main(["rekey", str(tmp_path), "proposed", "old", "b"]) == 0
    version = {t: json.loads((runs / f"{t}.json").read_text())["code_version"] for t in "abr"}
    assert version == {"a": versions.code_version("proposed"), "b": "old", "r": "old"}
    capsys.readouterr()
    run_algo("cart_pole", "proposed", QUICK, tmp_path, tag="a")  # reused
    run_algo("cart_pole", "proposed", QUICK, tmp_path, tag="b")  # computed again
    err = capsys.readouterr().err
    assert "stored run b is stale (the learner code changed)" in err and "run a is" not in err


def test_the_code_version_ignores_docstrings_and_comments():
    import ast

    from feast_rl_ros.experiments.versions import _strip_docstrings

    def dump(src):
        return ast.dump(_strip_docstrings(ast.parse(src)))

    a = 'def f(x):\n    """Doc."""\n    return x + 1  # note\n'
    b = 'def f(x):\n    """Another doc."""\n    # another note\n    return x + 1\n'
    c = 'def f(x):\n    """Doc."""\n    return x + 2\n'
    assert dump(a) == dump(b) != dump(c)


def test_held_out_seeds_are_refused_for_any_choice(tmp_path):
    from feast_rl_ros.experiments.readings import measure
    from feast_rl_ros.experiments.seeds import HeldOutError, check_selection

    check_selection(range(0, 30), "ok")
    with pytest.raises(HeldOutError, match="held-out seeds 1000-1002"):
        check_selection(range(998, 1003), "tuning")
    with pytest.raises(HeldOutError):
        measure("cart_pole", 1001, 1, tmp_path, only=["preset"])


def test_the_node_settings_table_in_docs_is_the_code_s():
    from pathlib import Path

    from feast_rl_ros.settings.nodes import settings_table

    doc = (Path(__file__).resolve().parents[2] / "docs" / "ros.md").read_text()
    block = doc.split("<!-- node-settings:begin -->\n", 1)[1].split("<!-- node-settings:end -->")[0]
    assert block.strip() == settings_table().strip()  # regenerated by feast-rl report


def test_tac_exploring_always_is_the_random_agent_in_the_experiment_too(tmp_path):
    assert main(["experiment", "tac_check", "--quick", "--out", str(tmp_path)]) == 0
    assert "TAC with epsilon fixed at 1 equals the random agent" in (tmp_path / "tac_check.md").read_text()


def test_a_reading_measured_with_other_settings_is_marked_stale_in_the_report(tmp_path):
    from feast_rl_ros.experiments.readings import measure, stale
    from feast_rl_ros.experiments.report import readings_text

    results = measure("cart_pole", 1, 2, tmp_path, only=["preset", "no_td"], log=lambda _: None)
    assert stale("cart_pole", results) == []
    assert "measured with other settings" not in readings_text(tmp_path)
    results["no_td@1x2"]["settings_hash"] = "0" * 16  # as if the preset had changed since
    (tmp_path / "cart_pole.json").write_text(json.dumps(results))
    assert stale("cart_pole", results) == ["no_td"]
    assert "_1 of these rows were measured with other settings" in readings_text(tmp_path)


def test_rekey_readings_moves_only_the_entries_of_that_version(tmp_path):
    import json

    from feast_rl_ros.experiments import versions

    store = tmp_path / "cart_pole.json"
    store.write_text(json.dumps({"a@5x10": {"code_version": "old"},
                                 "b@5x10": {"code_version": "other"}}))
    assert versions.rekey_readings(store, "old") == ["a@5x10"]
    got = json.loads(store.read_text())
    assert got == {"a@5x10": {"code_version": versions.code_version()},
                   "b@5x10": {"code_version": "other"}}


def test_stored_runs_keep_their_settings_key_when_settings_are_added():
    """A run stored before the ADDED_LATER settings existed has the key of the same preset now;
    any of those settings at another value gives another key."""
    import json
    from pathlib import Path

    from feast_rl_ros.config import load_preset
    from feast_rl_ros.experiments import versions

    meta = json.loads((Path(__file__).resolve().parents[2] / "results" / "runs" /
                       "preset_acrobot_single_layer_10x1000.json").read_text())
    stored = meta["settings"]
    assert "theta_open_scope" not in stored["clustering"]  # stored before it existed
    now = versions.settings_of(load_preset("acrobot_single_layer"), "proposed", stored["seeds"],
                               stored["episodes"])
    assert versions.settings_hash(now) == versions.settings_hash(stored) == meta["settings_hash"]
    for section, neutral in versions.ADDED_LATER.items():
        for key in neutral:
            other = json.loads(json.dumps(now))
            other[section][key] = "something else"
            assert versions.settings_hash(other) != meta["settings_hash"], key


@pytest.mark.parametrize("block", ["held_out", "reporting"])
def test_every_choice_refuses_the_reporting_blocks(tmp_path, monkeypatch, block):
    """feast-rl tune, validate, readings and every factorial refuse the held-out block and the
    reporting block, before any work."""
    from feast_rl_ros.experiments import factorial, screen, seeds, suite
    from feast_rl_ros.experiments.readings import measure
    from feast_rl_ros.experiments.tune import tune
    from feast_rl_ros.experiments.validate import validate

    first = seeds.BLOCKS[block][0]
    what = "held-out" if block == "held_out" else "reporting"
    refused = pytest.raises(seeds.HeldOutError,
                            match=f"would use {what} seeds .*: seeds {first}-{first + 29} are kept")
    with refused:
        tune("cart_pole", 1, episodes=2, seeds=3, out=tmp_path / "t", seed=first - 1, progress=False)
    with refused:
        validate("cart_pole", tmp_path / "v", seeds=3, seed=first)
    with refused:
        validate("cart_pole", tmp_path / "v", seeds=3, seed=10, test_seed=first + 1)
    with pytest.raises(seeds.HeldOutError):  # its seeds start at 0: both blocks are in 0-2000
        measure("cart_pole", first + 1, 1, tmp_path / "r", only=["preset"])
    for name in ("factorial", "screen", "confirmation"):
        monkeypatch.setitem(seeds.BLOCKS, name, (first, 30, "a mistake"))
    with refused:
        factorial.exp_td_readings(tmp_path / "f", suite.QUICK)
    with refused:
        screen.exp_readings_screen(tmp_path / "s", suite.QUICK)
    with refused:
        screen.screen(screen.SETUPS[2], suite.QUICK, tmp_path / "s")
    assert not any((tmp_path / d / "runs").exists() for d in "tvrfs")


def test_the_curve_std_is_the_std_of_the_seed_averaged_curve():
    from feast_rl_ros.experiments.stats import compare, curve_std, markdown_blocks, with_curve_stds

    m = np.array([[1.0, 2.0, 10.0, 20.0], [3.0, 4.0, 30.0, 40.0]])  # curve 2, 3, 20, 30
    assert curve_std(m, 2) == pytest.approx(np.std([20.0, 30.0], ddof=1))
    assert curve_std(m, 4) == pytest.approx(np.std([2.0, 3.0, 20.0, 30.0], ddof=1))
    rows = with_curve_stds(compare(m[:, -2:].mean(axis=1), {"b": np.array([5.0, 6.0])},
                                   reference_name="a"), {"a": m}, 2)
    assert rows[0].curve_std == pytest.approx(7.0710678) and rows[1].curve_std is None
    text = markdown_blocks({"seeds 0-1": rows})
    assert "mean (std over seeds; curve std)" in text and "| a | 25 (14; 7), n=2 |" in text
