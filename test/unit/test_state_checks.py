"""Learner state is never made non-finite, and a checkpoint is checked before a kernel reads it."""

import numpy as np
import pytest

from feast_rl_ros.config import load_preset
from feast_rl_ros.core.checkpoint import (
    CheckpointError,
    actor_critic_state,
    clustering_state,
    restore_actor_critic,
    restore_clustering,
)
from feast_rl_ros.core.stages import ActorCriticStage, ClusteringStage, StateError

F = np.zeros(1, dtype=bool)


def stages(guard=True, overrides=None):
    p = load_preset("cart_pole", overrides)
    cs = ClusteringStage(p.clustering, 4, 1)
    ac = ActorCriticStage(p.actor_critic, cs.n_hidden, [2], 1)
    cs.guard = ac.guard = guard
    rng = np.random.default_rng(0)
    for t in range(50):
        w = cs.step(rng.uniform(-0.1, 0.1, size=(1, 4)))
        d, _ = ac.step(w, np.ones(1) * (t > 0), F, F)
        cs.modulate(d)
    return cs, ac


def copy(stage):
    return {k: v.copy() for k, v in stage.state_arrays().items()}


def same(a, b):
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_an_absurd_reward_is_refused_and_the_state_kept():
    _, ac = stages(overrides={"actor_critic": {"critic_lr": 10.0}})
    before = copy(ac)
    with pytest.raises(StateError, match="non-finite"):
        ac.step(np.array([3]), np.array([1e308]), F, F)  # w_v += 10 * 1e308
    assert same(before, copy(ac))
    ac.step(np.array([3]), np.ones(1), F, F)  # and it goes on
    assert not same(before, copy(ac))


def test_an_absurd_td_error_is_refused_and_the_clusters_kept():
    p = load_preset("cart_pole", {"clustering": {"td_clip": False, "eta_td": 100.0,
                                                 "td_timing": "after"}})  # this step's trace
    cs = ClusteringStage(p.clustering, 4, 1)
    cs.guard = True
    cs.layers[0].theta[...] = 10.0  # every neuron eligible: the winner gets a trace
    cs.step(np.zeros((1, 4)))
    assert cs.layers[0].trace.max() == 1.0
    before = copy(cs)
    with pytest.raises(StateError):
        cs.modulate(np.array([1e307]))
    assert same(before, copy(cs))


def test_without_the_guard_nothing_is_checked():
    _, ac = stages(guard=False, overrides={"actor_critic": {"critic_lr": 10.0}})
    ac.step(np.array([3]), np.array([1e308]), F, F)
    assert not np.isfinite(ac.state.w_v).all()


KINDS = {  # what makes a stage's state, and how it is loaded back
    "clustering": (lambda: stages()[0], clustering_state, restore_clustering),
    "actor_critic": (lambda: stages()[1], actor_critic_state, restore_actor_critic),
}


@pytest.mark.parametrize("kind, key, value, match", [
    ("clustering", "layer0.w", np.nan, "NaN or infinity"),
    ("clustering", "layer0.theta", np.inf, "NaN or infinity"),
    ("clustering", "layer0.trace", 2.0, "outside"),
    ("clustering", "layer0.winner", 10**9, "outside"),
    ("actor_critic", "ac.prev_j", 10**9, "outside"),
    ("actor_critic", "ac.prev_j", -1, "outside"),
    ("actor_critic", "ac.w_v", np.nan, "NaN"),
    ("actor_critic", "ac.prev_a", 5, "action outside"),
    ("actor_critic", "ac.noise_pos", 10**6, "outside"),
    ("actor_critic", "ac.live", 10**7, "outside the hidden layer"),
    ("actor_critic", "ac.slot", 3, "does not match"),
    ("actor_critic", "ac.n_live", 10**6, "outside"),
])
def test_a_checkpoint_with_bad_values_or_indices_is_refused(kind, key, value, match):
    make, state_of, restore = KINDS[kind]
    arrays, meta = state_of(make())
    arrays = {k: v.copy() for k, v in arrays.items()}
    arrays[key].flat[0] = value
    fresh = make()
    before = copy(fresh)
    with pytest.raises(CheckpointError, match=match):
        restore(fresh, arrays, meta)
    assert same(before, copy(fresh))


def test_a_checkpoint_of_another_number_type_is_refused():
    _, ac = stages()
    arrays, meta = actor_critic_state(ac)
    arrays = {**arrays, "ac.prev_j": arrays["ac.prev_j"].astype(np.float64)}
    with pytest.raises(CheckpointError, match="holds float64"):
        restore_actor_critic(stages()[1], arrays, meta)


def test_a_forged_rng_state_is_refused():
    _, ac = stages()
    arrays, meta = actor_critic_state(ac)
    with pytest.raises(CheckpointError, match="generator state"):
        restore_actor_critic(stages()[1], arrays, {**meta, "rng": [{"bit_generator": "MT19937"}]})
