import pytest

from feast_rl_ros.config import PresetError, load_preset

optuna = pytest.importorskip("optuna")

from feast_rl_ros.experiments.tune import decode, load_space, tune  # noqa: E402


def test_search_spaces_are_valid_preset_values():
    for preset in ("cart_pole", "acrobot"):
        space = load_space(preset)
        assert "eta_td" in space["clustering"] and "tau_a" in space["actor_critic"]


def test_bad_search_space_is_a_clear_error(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("clustering:\n  eta: [2.0]\n")
    with pytest.raises(PresetError, match=r"'eta' must be <= 1\.0"):
        load_space("cart_pole", str(f))


def test_tune_writes_a_best_preset_the_trainer_accepts(tmp_path):
    st = tune("cart_pole", trials=3, episodes=15, seeds=1, out=tmp_path, prune=True, progress=False)
    assert len(st.trials) == 3
    best = load_preset(tmp_path / "best.yaml")
    want = decode(st.best_trial.params)
    assert best.clustering.eta == want["clustering"]["eta"]
    assert best.clustering.n_neurons == want["clustering"]["n_neurons"]
    assert (tmp_path / "summary.json").exists()


def test_validate_reruns_the_top_trials_on_unseen_seeds(tmp_path):
    import json

    from feast_rl_ros.experiments.validate import validate

    tune("cart_pole", trials=3, episodes=15, seeds=1, out=tmp_path, progress=False)
    r = validate("cart_pole", tmp_path, top=2, seeds=2, episodes=15, workers=1, log=lambda *_: None)
    assert r["candidates"][0]["candidate"] == "base preset"
    assert len(r["candidates"]) == 3
    means = [c["validation_mean"] for c in r["candidates"]]
    assert r["chosen"] == r["candidates"][means.index(max(means))]["candidate"]
    assert json.loads((tmp_path / "validation.json").read_text())["chosen"] == r["chosen"]
    assert "validation (seeds 10-11)" in (tmp_path / "validation.md").read_text()
    if r["chosen"] != "base preset":
        assert "test" in r and load_preset(tmp_path / "validated.yaml")


def test_validate_picks_by_validation_and_adopts_only_a_significant_win(tmp_path, monkeypatch):
    """Known answers with stand-in evaluations: the study's best trial is unlucky on the
    validation seeds, the second best wins there; adopted only when the test says so."""
    import numpy as np

    import feast_rl_ros.experiments.validate as v

    tune("cart_pole", trials=3, episodes=10, seeds=1, out=tmp_path, progress=False)
    st = optuna.load_study(study_name="feast_cart_pole", storage=f"sqlite:///{tmp_path}/study.db")
    ranked = sorted(st.trials, key=lambda t: -t.value)
    presets = [load_preset("cart_pole", decode(t.params)) for t in ranked]
    score = [100.0, 300.0, 50.0]  # validation means of the trials in the study's order

    def fake(gap):
        def means(p, seed, seeds, episodes, last, workers):
            same = [i for i, q in enumerate(presets)
                    if (q.clustering, q.actor_critic) == (p.clustering, p.actor_critic)]
            m = 200.0 if not same else score[same[0]]  # the base preset: 200
            if seed == 20 and m == 300.0:  # the test seeds
                m = 200.0 + gap
            return m + np.linspace(-5, 5, seeds)
        return means

    monkeypatch.setattr(v, "_means", fake(50.0))
    r = v.validate("cart_pole", tmp_path, top=3, seeds=10, episodes=10, log=lambda *_: None)
    assert r["chosen"] == f"trial {ranked[1].number}" and r["adopted"]
    assert load_preset(tmp_path / "validated.yaml").clustering == presets[1].clustering
    monkeypatch.setattr(v, "_means", fake(0.5))  # better on validation, a tie on the test seeds
    r = v.validate("cart_pole", tmp_path, top=3, seeds=10, episodes=10, log=lambda *_: None)
    assert r["chosen"] == f"trial {ranked[1].number}" and not r["adopted"]


def test_a_repeated_configuration_is_not_trained_again(tmp_path):
    space = tmp_path / "one.yaml"
    space.write_text("clustering:\n  eta: [0.001]\n")  # a single configuration
    st = tune("cart_pole", trials=3, episodes=10, seeds=1, out=tmp_path, space_file=str(space),
              progress=False)
    values = [t.value for t in st.trials]
    assert len(set(values)) == 1
    assert [t.user_attrs.get("duplicate_of") for t in st.trials] == [None, 0, 0]
    assert [t.user_attrs["episodes"] for t in st.trials] == [10, 0, 0]
