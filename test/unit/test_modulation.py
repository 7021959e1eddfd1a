"""Eqs. 13-14 on hand-computed examples."""

import numpy as np
import pytest

from feast_rl_ros.core import hyper
from feast_rl_ros.core.modulation import td_modulate


def state(theta=0.5, trace=0.5):
    w = np.zeros((1, 1, 1, 2))
    th = np.full((1, 1, 1), theta)
    tr = np.full((1, 1, 1), trace)
    x_trace = np.array([1.0, 0.0]).reshape(1, 1, 1, 2)
    return w, th, tr, x_trace


def run(w, th, tr, xt, delta, eta_td=0.1, stored=True, clip=True, x=(0.0, 2.0), floor=1e-6,
        before=False, prev=None):
    hp = hyper.new_record()
    hp[0]["td_stored"], hp[0]["td_clip"], hp[0]["td_floor"] = stored, clip, floor
    hp[0]["td_before"], hp[0]["td_on"] = before, True
    tr_prev, xt_prev = prev if prev is not None else (np.zeros_like(tr), np.zeros_like(xt))
    td_modulate(w, th, tr, xt, tr_prev, xt_prev, np.asarray(x, dtype=float).reshape(1, 1, 2),
                np.array([delta]), np.array([eta_td]), hp, np.ones(1, dtype=np.bool_))


def test_nonzero_delta_moves_towards_the_stored_input():
    w, th, tr, xt = state()
    run(w, th, tr, xt, delta=-2.0)  # |delta| is used: f = 0.1 * 2 * 0.5 = 0.1
    assert th[0, 0, 0] == pytest.approx(0.5 + 0.1 * (1.0 - 0.5))  # eq. 13, v = ||(1,0) - 0||
    np.testing.assert_allclose(w[0, 0, 0], [0.1, 0.0])  # eq. 14


def test_current_input_reading():
    w, th, tr, xt = state()
    run(w, th, tr, xt, delta=2.0, stored=False)  # x = (0, 2): v = 2
    assert th[0, 0, 0] == pytest.approx(0.5 + 0.1 * (2.0 - 0.5))
    np.testing.assert_allclose(w[0, 0, 0], [0.0, 0.2])


def test_zero_delta_changes_nothing():
    w, th, tr, xt = state()
    run(w, th, tr, xt, delta=0.0)
    assert th[0, 0, 0] == 0.5 and not w.any()


def test_no_trace_no_change():
    w, th, tr, xt = state(trace=0.0)
    run(w, th, tr, xt, delta=5.0)
    assert th[0, 0, 0] == 0.5 and not w.any()


def test_clip_caps_the_step_at_the_target():
    w, th, tr, xt = state(trace=1.0)
    run(w, th, tr, xt, delta=100.0, eta_td=1.0, clip=True)
    np.testing.assert_allclose(w[0, 0, 0], [1.0, 0.0])
    w, th, tr, xt = state(trace=1.0)
    run(w, th, tr, xt, delta=3.0, eta_td=1.0, clip=False)  # f = 3 overshoots
    np.testing.assert_allclose(w[0, 0, 0], [3.0, 0.0])


def test_before_timing_reads_the_traces_as_they_stood():
    w, th, tr, xt = state(trace=1.0)  # c(t+1) = 1: this step's winner
    prev = (np.zeros_like(tr), np.array([0.0, 3.0]).reshape(1, 1, 1, 2))  # c(t) = 0: not modulated
    run(w, th, tr, xt, delta=2.0, before=True, prev=prev)
    assert th[0, 0, 0] == 0.5 and not w.any()
    prev = (np.full_like(tr, 0.5), np.array([0.0, 3.0]).reshape(1, 1, 1, 2))
    run(w, th, tr, xt, delta=2.0, before=True, prev=prev)  # f = 0.1 * 2 * 0.5, towards x(t)
    np.testing.assert_allclose(w[0, 0, 0], [0.0, 0.3])


def test_trace_floor_cuts_old_spikes():
    w, th, tr, xt = state(trace=0.4)
    run(w, th, tr, xt, delta=2.0, floor=0.5)
    assert th[0, 0, 0] == 0.5 and not w.any()
    run(w, th, tr, xt, delta=2.0, floor=0.3)
    assert w.any()
