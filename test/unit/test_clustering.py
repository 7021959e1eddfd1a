"""Eqs. 1-6 on hand-computed examples (one agent, one group)."""

import numpy as np
import pytest

from feast_rl_ros.core import hyper
from feast_rl_ros.core.clustering import ClusteringConfig, init_layer, layer_step, multi_hot
from feast_rl_ros.core.params import ParamError


def make_layer(w, theta):
    w = np.asarray(w, dtype=np.float64)[None, None]  # (1, 1, n, d)
    layer = init_layer(np.random.default_rng(0), 1, 1, w.shape[2], w.shape[3], 1.0, 0.0)
    layer.w[...] = w
    layer.theta[...] = np.asarray(theta, dtype=np.float64)[None, None]
    return layer


def step(layer, x, eta=0.1, eta_th=0.2, theta_open=0.05, tau_i=4.0, all_eligible=False, plastic=True,
         nearest=False, update=True):
    hp = hyper.new_record()
    hp[0]["inv_tau_i"], hp[0]["trace_on_eligible"] = 1.0 / tau_i, all_eligible
    hp[0]["nearest_wins"], hp[0]["plasticity"], hp[0]["update"] = nearest, plastic, update
    layer_step(layer.w, layer.theta, layer.trace, layer.x_trace, layer.wins, layer.winner,
               layer.eligible, layer.trace_prev, layer.x_trace_prev,
               np.asarray(x, dtype=np.float64)[None, None], np.array([eta]),
               np.array([eta_th]), np.array([theta_open]), hp, np.ones(1, dtype=np.bool_))


def test_eligible_winner_adapts_weights_and_threshold():
    # v0 = ||(0,0)-(0.3,0.4)|| = 0.5, not < theta0 = 0.5; v1 = sqrt(0.85) < theta1 = 2: neuron 1 wins.
    layer = make_layer([[0.0, 0.0], [1.0, 1.0]], [0.5, 2.0])
    step(layer, [0.3, 0.4])
    v1 = np.sqrt(0.85)
    assert layer.winner[0, 0] == 1 and layer.eligible[0, 0]
    assert layer.theta[0, 0, 1] == pytest.approx(2.0 + 0.2 * (v1 - 2.0))  # eqs. 3, 5
    np.testing.assert_allclose(layer.w[0, 0, 1], [1.0 + 0.1 * (0.3 - 1.0), 1.0 + 0.1 * (0.4 - 1.0)])
    np.testing.assert_array_equal(layer.w[0, 0, 0], [0.0, 0.0])  # the loser does not move
    assert layer.theta[0, 0, 0] == 0.5
    assert layer.trace[0, 0].tolist() == [0.0, 1.0]
    np.testing.assert_array_equal(layer.x_trace[0, 0, 1], [0.3, 0.4])
    assert layer.wins[0, 0].tolist() == [0, 1]


def test_winner_is_least_distance_among_eligible_only():
    # neuron 0 is nearer (0.5) but not eligible; neuron 2 (v=0.707) beats eligible neuron 1 (0.92)
    layer = make_layer([[0.0, 0.0], [1.0, 1.0], [0.8, 0.9]], [0.4, 2.0, 2.0])
    step(layer, [0.3, 0.4])
    assert layer.winner[0, 0] == 2


def test_nearest_wins_reading():
    # neuron 0 is nearest but not eligible: it spikes, nobody adapts, thresholds open
    layer = make_layer([[0.0, 0.0], [1.0, 1.0]], [0.4, 2.0])
    w_before = layer.w.copy()
    step(layer, [0.3, 0.4], nearest=True, theta_open=0.05)
    assert layer.winner[0, 0] == 0 and not layer.eligible[0, 0]
    np.testing.assert_array_equal(layer.w, w_before)
    np.testing.assert_allclose(layer.theta[0, 0], [0.45, 2.05])
    # once the nearest is eligible it adapts as in eqs. 3-6
    layer = make_layer([[0.0, 0.0], [1.0, 1.0]], [0.6, 2.0])
    step(layer, [0.3, 0.4], nearest=True)
    assert layer.winner[0, 0] == 0 and layer.eligible[0, 0]
    np.testing.assert_allclose(layer.w[0, 0, 0], [0.03, 0.04])


def test_no_eligible_neuron_opens_thresholds_without_adapting():
    layer = make_layer([[0.0, 0.0], [1.0, 1.0]], [0.1, 0.1])
    w_before = layer.w.copy()
    step(layer, [0.3, 0.4], theta_open=0.05)
    assert layer.winner[0, 0] == 0 and not layer.eligible[0, 0]  # the nearest spikes
    np.testing.assert_allclose(layer.theta[0, 0], [0.15, 0.15])
    np.testing.assert_array_equal(layer.w, w_before)
    assert layer.trace[0, 0].tolist() == [0.0, 0.0]  # not tagged eligible


def test_neuron_trace_decays_by_one_over_tau():
    layer = make_layer([[0.0, 0.0], [1.0, 1.0]], [0.5, 2.0])
    step(layer, [0.3, 0.4], tau_i=4.0)
    layer.theta[...] = 0.0  # nobody eligible next time
    step(layer, [0.3, 0.4], tau_i=4.0, theta_open=0.0)
    assert layer.trace[0, 0, 1] == pytest.approx(0.75)


def test_trace_on_every_eligible_neuron():
    layer = make_layer([[0.0, 0.0], [1.0, 1.0]], [0.6, 2.0])
    step(layer, [0.3, 0.4], all_eligible=True)
    assert layer.trace[0, 0].tolist() == [1.0, 1.0]
    assert layer.winner[0, 0] == 0


def test_static_layer_never_changes():
    layer = make_layer([[0.0, 0.0], [1.0, 1.0]], [0.1, 2.0])
    before = (layer.w.copy(), layer.theta.copy())
    for x in ([0.3, 0.4], [5.0, 5.0]):
        step(layer, x, plastic=False)
    np.testing.assert_array_equal(layer.w, before[0])
    np.testing.assert_array_equal(layer.theta, before[1])


def test_multi_hot_of_group_winners():
    out = np.zeros((1, 1, 6))
    multi_hot(np.array([[2, 0]]), 3, out)
    assert out[0, 0].tolist() == [0, 0, 1, 1, 0, 0]


def test_config_rejects_per_dimension_without_hidden_layer():
    with pytest.raises(ParamError, match="hidden"):
        ClusteringConfig(n_neurons=[20], per_dimension=True).validate()


def test_config_rejects_inverted_bounds():
    with pytest.raises(ParamError, match="obs_high"):
        ClusteringConfig(obs_low=[1.0], obs_high=[0.0]).validate()


def test_probe_winners_follow_the_layer_rule():
    from feast_rl_ros.core.clustering import probe_winners

    rng = np.random.default_rng(3)
    for nearest in (False, True):
        layer = make_layer(rng.uniform(size=(7, 2)), rng.uniform(0.0, 0.4, size=7))
        xs = rng.uniform(size=(200, 2))
        got = probe_winners(layer.w[0, 0], layer.theta[0, 0], xs, nearest)
        for x, g in zip(xs, got, strict=True):
            step(layer, x, plastic=False, nearest=nearest, update=False)
            assert layer.winner[0, 0] == g


def test_learning_off_only_finds_the_winner():
    layer = make_layer([[0.0, 0.0], [1.0, 1.0]], [0.5, 2.0])
    layer.trace[...] = 0.3
    before = [a.copy() for a in (layer.w, layer.theta, layer.trace, layer.x_trace, layer.wins)]
    step(layer, [0.3, 0.4], update=False)
    assert layer.winner[0, 0] == 1 and layer.eligible[0, 0]
    for a, b in zip(before, (layer.w, layer.theta, layer.trace, layer.x_trace, layer.wins),
                    strict=True):
        np.testing.assert_array_equal(a, b)
