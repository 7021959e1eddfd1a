"""Eqs. 7-12 on hand-computed examples."""

import numpy as np
import pytest

from feast_rl_ros.core.actor_critic import ActorCriticConfig
from feast_rl_ros.core.agent import ActorCriticStage


def stage(**kw):
    cfg = ActorCriticConfig(**{"gamma": 0.5, "critic_lr": 0.1, "actor_lr": 0.2, "tau_c": 2.0,
                               "tau_a": 2.0, "epsilon_min": 0.0, "epsilon_decay_episodes": 0.0, **kw})
    s = ActorCriticStage(cfg, n_hidden=3, n_actions=[2])
    s.state.w_v[0] = [1.0, 2.0, 4.0]
    return s


F = np.zeros(1, dtype=bool)
T = np.ones(1, dtype=bool)


@pytest.mark.parametrize("terminated, expected", [(True, 2.0 - 1.0), (False, 2.0 + 0.5 * 4.0 - 1.0)])
def test_td_error_terminal_vs_truncated(terminated, expected):
    s = stage()
    d0, a0 = s.step([0], [0.0], F, F)
    assert d0[0] == 0.0  # first step of an episode: no transition yet
    a = a0[0, 0]
    d, a1 = s.step([2], [2.0], np.array([terminated]), np.array([not terminated]))
    assert d[0] == pytest.approx(expected)  # eq. 10: V(t+1) = 0 only at a true terminal
    assert s.state.w_v[0, 0] == pytest.approx(1.0 + 0.1 * expected)  # eq. 11, c_c[0] = 1
    assert s.state.w_a[0, 0, a, 0] == pytest.approx(0.2 * expected)  # eq. 12, c_a[a, 0] = 1
    assert a1[0, 0] == -1  # episode over: no action
    assert not s.state.c_c.any() and not s.state.c_a.any()  # traces cleared


def test_traces_decay_and_are_set_for_the_firing_pair():
    s = stage()
    _, a0 = s.step([0], [0.0], F, F)
    d, a1 = s.step([1], [0.0], F, F)  # delta = 0 + 0.5 * 2 - 1 = 0
    assert d[0] == pytest.approx(0.0)
    np.testing.assert_allclose(s.state.c_c[0], [0.5, 1.0, 0.0])  # eq. 8 with tau_c = 2
    assert s.state.c_a[0, 0, a0[0, 0], 0] == pytest.approx(0.5)  # eq. 9
    assert s.state.c_a[0, 0, a1[0, 0], 1] == 1.0


def test_greedy_action_is_argmax_of_the_winner_row():
    s = stage()
    s.state.w_a[0, 0, :, 2] = [0.1, 0.7]
    s.state.w_a[0, 0, :, 1] = [0.9, 0.2]
    assert s.step([2], [0.0], F, F)[1][0, 0] == 1
    assert s.step([1], [0.0], F, F)[1][0, 0] == 0


def test_epsilon_one_explores_uniformly():
    cfg = ActorCriticConfig(epsilon_min=1.0, epsilon_decay_episodes=0.0)
    s = ActorCriticStage(cfg, n_hidden=1, n_actions=[4])
    s.state.w_a[0, 0, 3, 0] = 10.0
    counts = np.bincount([s.step([0], [0.0], F, F)[1][0, 0] for _ in range(4000)], minlength=4)
    assert counts.min() > 850  # about 1000 each


def test_ties_are_broken_at_random():
    s = stage()
    picks = {int(s.step([0], [0.0], F, F)[1][0, 0]) for _ in range(50)}
    assert picks == {0, 1}


def test_several_independent_action_groups():
    cfg = ActorCriticConfig(epsilon_min=0.0, epsilon_decay_episodes=0.0)
    s = ActorCriticStage(cfg, n_hidden=2, n_actions=[3, 2])
    s.state.w_a[0, 0, :3, 1] = [0.0, 0.0, 1.0]
    s.state.w_a[0, 1, :2, 1] = [1.0, 0.0]
    _, a = s.step([1], [0.0], F, F)
    assert a[0].tolist() == [2, 0]
    assert s.state.c_a[0, 0, 2, 1] == 1.0 and s.state.c_a[0, 1, 0, 1] == 1.0


def test_trace_gamma_reading():
    s = stage(trace_gamma=True)
    s.step([0], [0.0], F, F)
    s.step([1], [0.0], F, F)
    assert s.state.c_c[0, 0] == pytest.approx(0.5 * 0.5)  # (1 - 1/tau_c) * gamma


def test_bad_inputs_are_rejected_before_learning():
    s = stage()
    s.step([0], [0.0], F, F)
    before = s.state.w_v.copy()
    with pytest.raises(ValueError, match="outside"):
        s.step([3], [1.0], F, F)
    with pytest.raises(ValueError, match="NaN"):
        s.step([1], [np.nan], F, F)
    np.testing.assert_array_equal(s.state.w_v, before)


def test_sparse_live_traces_match_the_dense_equations():
    """A numpy transcription of eqs. 8-12 over every state agrees with the kernel, which only
    touches states whose trace is still alive."""
    rng = np.random.default_rng(3)
    H, A, gamma, ec, ea, tc, ta = 6, 2, 0.9, 0.1, 0.05, 3.0, 2.0
    cfg = ActorCriticConfig(gamma=gamma, critic_lr=ec, actor_lr=ea, tau_c=tc, tau_a=ta,
                            epsilon_min=0.3, epsilon_decay_episodes=0.0)
    s = ActorCriticStage(cfg, n_hidden=H, n_actions=[A])
    w_v, w_a = np.zeros(H), np.zeros((A, H))
    c_c, c_a = np.zeros(H), np.zeros((A, H))
    prev = None
    for _ in range(2000):
        j = int(rng.integers(H))
        r = float(rng.normal())
        end = bool(rng.random() < 0.05)
        term = end and bool(rng.random() < 0.5)
        d, a = s.step([j], [r], np.array([term]), np.array([end and not term]))
        if prev is not None:
            delta = r + gamma * (0.0 if term else w_v[j]) - w_v[prev]
            assert d[0] == pytest.approx(delta, abs=1e-4)
            w_v += c_c * ec * delta
            w_a += c_a * ea * delta
            c_c *= 1 - 1 / tc
            c_a *= 1 - 1 / ta
        if end:
            c_c[:], c_a[:], prev = 0.0, 0.0, None
            continue
        c_c[j] = 1.0
        c_a[a[0, 0], j] = 1.0
        prev = j
    np.testing.assert_allclose(s.state.w_v[0], w_v, atol=1e-4)
    np.testing.assert_allclose(s.state.w_a[0, 0], w_a, atol=1e-4)
    assert s.state.n_live[0] <= H


def test_live_list_drops_dead_traces_and_keeps_slots_consistent():
    cfg = ActorCriticConfig(tau_c=1.0, tau_a=1.0, epsilon_min=1.0, epsilon_decay_episodes=0.0)
    s = ActorCriticStage(cfg, n_hidden=50, n_actions=[2])
    for j in range(40):
        s.step([j], [0.0], F, F)
    st = s.state
    # with tau = 1 a trace lives for one update: only the latest state is alive
    assert st.n_live[0] == 1 and st.live[0, 0] == 39 and st.slot[0, 39] == 0
    assert (st.slot[0] >= 0).sum() == 1 and np.count_nonzero(st.c_c[0]) == 1
