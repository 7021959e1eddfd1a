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
