"""Property-based checks of the core (hypothesis): any finite input keeps the state finite and
valid; input of the wrong shape is a clear error."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from feast_rl_ros.config import load_preset
from feast_rl_ros.core.agent import Agent

PRESETS = {name: load_preset(name) for name in ("cart_pole", "acrobot", "mountain_car")}
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


def make(name):
    p = PRESETS[name]
    dim = len(p.clustering.obs_low)
    return Agent(p.clustering, p.actor_critic, dim, [3], batch=1), dim


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(PRESETS)), data=st.data())
def test_any_finite_sequence_keeps_the_state_finite_and_valid(name, data):
    agent, dim = make(name)
    steps = data.draw(st.integers(1, 60))
    obs = data.draw(arrays(np.float64, (steps, dim), elements=finite))
    rewards = data.draw(arrays(np.float64, (steps,), elements=finite))
    ends = data.draw(arrays(np.bool_, (steps,)))
    terms = data.draw(arrays(np.bool_, (steps,)))
    for t in range(steps):
        action, delta, winner = agent.step(obs[t:t + 1], rewards[t:t + 1], ends[t:t + 1] & terms[t:t + 1],
                                           ends[t:t + 1] & ~terms[t:t + 1])
        assert np.all(np.isfinite(delta))
        assert 0 <= winner[0] < agent.clustering.n_hidden
        if ends[t]:
            assert action[0, 0] == -1
        else:
            assert 0 <= action[0, 0] < 3
    for layer in agent.clustering.layers:
        for arr in (layer.w, layer.theta, layer.trace):
            assert np.all(np.isfinite(arr))
        assert np.all(layer.theta >= 0)
        assert np.all((layer.trace >= 0) & (layer.trace <= 1))
    s = agent.actor_critic.state
    for arr in (s.w_v, s.w_a, s.c_c, s.c_a):
        assert np.all(np.isfinite(arr))


@given(rows=st.integers(1, 3), cols=st.integers(1, 8))
@settings(max_examples=20, deadline=None)
def test_wrong_shape_is_a_clear_error(rows, cols):
    agent, dim = make("cart_pole")
    if (rows, cols) == (1, dim):
        return
    f = np.zeros(1, dtype=bool)
    with pytest.raises(ValueError, match="shape"):
        agent.step(np.zeros((rows, cols)), np.zeros(1), f, f)


@given(bad=st.sampled_from([np.nan, np.inf, -np.inf]), where=st.integers(0, 3))
@settings(max_examples=12, deadline=None)
def test_non_finite_input_is_rejected_and_nothing_learned(bad, where):
    agent, _ = make("cart_pole")
    f = np.zeros(1, dtype=bool)
    agent.step(np.zeros((1, 4)), np.zeros(1), f, f)
    before = [a.copy() for a in agent.clustering.layers[0]] + [agent.actor_critic.state.w_v.copy()]
    obs = np.zeros((1, 4))
    obs[0, where] = bad
    with pytest.raises(ValueError, match="NaN or infinity"):
        agent.step(obs, np.zeros(1), f, f)
    with pytest.raises(ValueError, match="NaN or infinity"):
        agent.step(np.zeros((1, 4)), np.array([bad]), f, f)
    after = [*agent.clustering.layers[0], agent.actor_critic.state.w_v]
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)
