"""The paper's illustrations (Figs. 3-4 and 7) as checks with known answers."""

import numpy as np

from feast_rl_ros.experiments.toy import GAUSSIAN_MEANS, gaussian_clusters, linear_track


def test_three_neurons_settle_on_the_three_gaussian_means():
    for seed in range(3):
        r = gaussian_clusters(3, seed=seed)
        np.testing.assert_allclose(np.sort(r.w_after), GAUSSIAN_MEANS, atol=0.03)


def test_ten_neurons_give_a_denser_representation_with_smaller_thresholds():
    r3, r10 = gaussian_clusters(3, seed=0), gaussian_clusters(10, seed=0)
    assert np.median(r10.theta_after) < np.median(r3.theta_after)
    # every Gaussian is covered by at least two of the ten neurons
    for m in GAUSSIAN_MEANS:
        assert (np.abs(r10.w_after - m) < 0.1).sum() >= 2


def test_td_modulation_gathers_neurons_near_the_reward_and_improves_the_value():
    for seed in range(2):
        plain, modulated = linear_track(0.0, seed=seed), linear_track(0.5, seed=seed)
        assert modulated.mean_distance_to_reward() < 0.6 * plain.mean_distance_to_reward()
        assert modulated.value_error() < plain.value_error()
        # without modulation the neurons spread evenly over the track
        assert np.ptp(plain.neuron_position) > 80
