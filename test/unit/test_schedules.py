import numpy as np
import pytest

from feast_rl_ros.core import schedules


def test_linear_decay_reaches_factor_and_holds():
    e = np.array([0, 50, 100, 1000])
    np.testing.assert_allclose(schedules.decayed(1.0, 0.1, 100, e, "linear"), [1.0, 0.55, 0.1, 0.1])


def test_exponential_decay():
    e = np.array([0, 50, 100, 200])
    np.testing.assert_allclose(schedules.decayed(1.0, 0.01, 100, e, "exponential"),
                               [1.0, 0.1, 0.01, 0.01])


def test_epsilon_from_one_to_min():
    np.testing.assert_allclose(schedules.epsilon(0.01, 500, np.array([0, 250, 500, 900])),
                               [1.0, 0.505, 0.01, 0.01])


def test_unknown_mode():
    with pytest.raises(ValueError):
        schedules.decayed(1.0, 0.5, 10, np.array([1]), "cosine")
