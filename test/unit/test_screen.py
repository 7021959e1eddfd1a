"""The readings screen: its fractional design, the fitted effects, the seeds it may use."""

import itertools

import numpy as np
import pytest

from feast_rl_ros.experiments import design, screen, seeds
from feast_rl_ros.experiments.suite import FULL, QUICK


@pytest.mark.parametrize("k, m, res", [(13, 8, 5), (12, 8, 6), (13, 4, 3)])
def test_the_fraction_has_its_resolution_and_is_orthogonal(k, m, res):
    cols, gens = design.fraction(k, m)
    assert cols.shape == (2 ** m, k) and design.resolution(gens, m) == res
    assert len({tuple(r) for r in cols}) == 2 ** m  # every cell once
    x = 2 * cols - 1
    terms = [x[:, i] for i in range(k)]
    if res >= 5:  # main effects and two-factor interactions all mutually orthogonal
        terms += [x[:, i] * x[:, j] for i, j in itertools.combinations(range(k), 2)]
    g = np.stack(terms, axis=1)
    gram = g.T @ g
    assert np.array_equal(gram, np.diag(np.diag(gram)))


def test_the_model_recovers_main_effects_and_an_interaction():
    cols, _ = design.fraction(13, 8)
    levels = np.stack([cols[:, 0], cols[:, 1], [design.COLLAPSE[(p, q)] for p, q in cols[:, 2:4]]],
                      axis=1)
    rng = np.random.default_rng(3)
    y = 100 + 10 * levels[:, 0] - 6 * (levels[:, 2] == 2) + 8 * levels[:, 0] * levels[:, 1] + \
        rng.normal(0, 0.5, len(levels))
    model = design.Model(["a", "b", "c"], [2, 2, 3]).fit(levels, y)
    main = {e.name: e.estimate for e in model.main}
    inter = {e.name: e.estimate for e in model.interactions}
    # a: 10 plus the interaction at b's average level (1/2); b: 8 at a's average level
    assert main["a[1]"] == pytest.approx(14, abs=0.3) and main["b[1]"] == pytest.approx(4, abs=0.3)
    assert main["c[2]"] == pytest.approx(-6, abs=0.3) and main["c[1]"] == pytest.approx(0, abs=0.3)
    assert inter["a[1] x b[1]"] == pytest.approx(8, abs=0.4)
    assert all(abs(v) < 0.5 for k, v in inter.items() if k != "a[1] x b[1]")
    assert model.predict(np.array([[1, 1, 2]]))[0] == pytest.approx(100 + 10 - 6 + 8, abs=0.5)


def test_every_setup_has_the_preset_as_its_first_cell_and_distinct_settings():
    for setup in screen.SETUPS:
        for scale in (FULL, QUICK):
            levels = screen.cell_levels(setup, scale)
            assert len({tuple(r) for r in levels}) == len(levels)
            assert levels.max(axis=0).tolist() == [len(f.levels) - 1 for f in setup.factors]
        assert screen.overrides(setup, [0] * len(setup.factors)) == {}
        keys = [(s, k) for f in setup.factors for _, ov in f.levels[1:] for s, kv in ov.items()
                for k in kv]
        names = [f.name for f in setup.factors]
        assert len(set(names)) == len(names)
        assert len(set(keys)) >= len(names)  # each factor sets its own keys


def test_a_cell_is_the_preset_with_its_levels(tmp_path):
    from feast_rl_ros.config import load_preset

    setup = screen.SETUPS[0]
    lv = [0] * len(setup.factors)
    lv[[f.name for f in setup.factors].index("decay_mode")] = 2
    lv[[f.name for f in setup.factors].index("theta_open_scope")] = 1
    p = load_preset(setup.preset, screen.overrides(setup, lv))
    assert p.clustering.decay_mode == "step" and p.clustering.theta_open_scope == "layer"
    assert screen.describe(setup, lv) == "decay_mode=step, theta_open_scope=layer"


def test_the_screen_and_its_confirmation_refuse_reporting_seeds(tmp_path, monkeypatch):
    monkeypatch.setitem(seeds.BLOCKS, "screen", (2000, 30, "a mistake"))
    with pytest.raises(seeds.HeldOutError, match="reporting seeds 2000-"):
        screen.screen(screen.SETUPS[0], QUICK, tmp_path)
    monkeypatch.setitem(seeds.BLOCKS, "screen", (200, 30, "as it is"))
    monkeypatch.setitem(seeds.BLOCKS, "confirmation", (1000, 30, "a mistake"))
    with pytest.raises(seeds.HeldOutError, match="held-out seeds 1000-"):
        screen.exp_readings_screen(tmp_path, QUICK)
    assert not (tmp_path / "runs").exists()  # refused before anything ran


def test_a_fraction_too_small_for_interactions_fits_main_effects_only():
    cols, _ = design.fraction(13, 4)
    y = 5.0 * cols[:, 0] + np.arange(16) * 0.01
    model = design.Model([f"f{i}" for i in range(13)], [2] * 13).fit(cols, y)
    assert not model.with_interactions and model.interactions == []
    assert {e.name: e.estimate for e in model.main}["f0[1]"] == pytest.approx(5.0, abs=0.1)
    full = design.Model([f"f{i}" for i in range(13)], [2] * 13).fit(*_full(13, 8))
    assert full.with_interactions and len(full.interactions) == 78


def _full(k, m):
    cols, _ = design.fraction(k, m)
    return cols, cols[:, 0] * 3.0 + cols[:, 1] * cols[:, 2] + np.random.default_rng(0).normal(
        0, 0.1, len(cols))


@pytest.mark.parametrize("setup", screen.SETUPS, ids=lambda s: s.preset)
def test_every_effect_of_the_full_screen_is_estimated_apart_from_the_others(setup):
    """No two terms of the model (main effects, two-factor interactions, three-level factors
    included) that concern different factors share information: their estimates are
    uncorrelated, so each is aliased only with interactions of three or more factors."""
    levels = np.repeat(screen.cell_levels(setup, FULL), screen.SEEDS_PER_CELL, axis=0)
    model = design.Model([f.name for f in setup.factors], [len(f.levels) for f in setup.factors])
    model.fit(levels, np.random.default_rng(0).normal(size=len(levels)))
    assert model.with_interactions
    x, terms, _ = model._matrix(model._indicators(levels))
    cov = np.linalg.inv(x.T @ x)
    corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))

    def factors(term):
        return frozenset(t.split("[")[0] for t in term.split(" x "))

    for i, j in itertools.combinations(range(1, len(terms)), 2):
        if factors(terms[i]) != factors(terms[j]):
            assert abs(corr[i, j]) < 1e-9, (terms[i], terms[j])
