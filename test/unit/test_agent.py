"""The composed agent: reproducible, batch = single runs, fused kernel = stage-by-stage path."""

import dataclasses

import numpy as np
import pytest

from feast_rl_ros.config import load_preset
from feast_rl_ros.core.agent import Agent
from feast_rl_ros.experiments.runner import train


def drive(agent, steps, seed=0):
    """Feed a fixed random stream (with episode ends) and record actions, TD errors, winners."""
    rng = np.random.default_rng(seed)
    B = agent.batch
    log = []
    term = np.zeros(B, dtype=bool)
    for t in range(steps):
        obs = rng.normal(size=(B, agent.clustering.obs_dim))
        reward = rng.normal(size=B) if t else np.zeros(B)
        end = rng.random(B) < 0.05
        a, d, w = agent.step(obs, reward, end & term, end & ~term)
        term = rng.random(B) < 0.5
        log.append((a.copy(), d.copy(), w.copy()))
    return log


def agent_for(preset, batch=1, overrides=None):
    p = load_preset(preset, overrides)
    dim = len(p.clustering.obs_low) or 2
    return Agent(p.clustering, p.actor_critic, dim, [3], batch)


@pytest.mark.parametrize("preset, overrides", [
    ("cart_pole", None), ("acrobot", None), ("acrobot", {"clustering": {"td_layers": "last"}}),
    ("cart_pole", {"clustering": {"trace_on": "eligible", "td_input": "current"}}),
    ("acrobot", {"clustering": {"winner_rule": "nearest"}}),
    ("cart_pole", {"clustering": {"td_timing": "before", "td_trace_floor": 0.5}}),
    ("acrobot", {"clustering": {"td_timing": "before", "trace_on": "eligible"}}),
    ("acrobot_single_layer", {"clustering": {"td_timing": "before", "td_input": "current"}})])
@pytest.mark.parametrize("pause", [False, True])
def test_fused_kernel_matches_stage_by_stage(preset, overrides, pause):
    fast, slow = agent_for(preset, overrides=overrides), agent_for(preset, overrides=overrides)
    slow._fused = False
    if pause:  # learning off for the second hundred steps: both paths must agree on that too
        def log(agent):
            out = drive(agent, 100)
            agent.learning = False
            out += drive(agent, 100, seed=1)
            agent.learning = True
            return out + drive(agent, 200, seed=2)
    else:
        def log(agent):
            return drive(agent, 400)
    for (a1, d1, w1), (a2, d2, w2) in zip(log(fast), log(slow), strict=True):
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_array_equal(d1, d2)
        np.testing.assert_array_equal(w1, w2)
    for l1, l2 in zip(fast.clustering.layers, slow.clustering.layers, strict=True):
        np.testing.assert_array_equal(l1.w, l2.w)
        np.testing.assert_array_equal(l1.theta, l2.theta)


def test_batched_agent_equals_single_agents():
    p = load_preset("cart_pole")
    res_batch = train(p, episodes=15, seeds=3)
    res_pool = train(p, episodes=15, seeds=3, workers=2)
    for b in range(3):
        single = train(p.with_seed(b), episodes=15, seeds=1)
        assert single.lengths[0] == res_batch.lengths[b] == res_pool.lengths[b]


def test_seeded_run_is_reproducible_and_seeds_differ():
    p = load_preset("cart_pole")
    r1 = train(p, episodes=30, seeds=1)
    r2 = train(p, episodes=30, seeds=1)
    r3 = train(p.with_seed(1), episodes=30, seeds=1)
    assert r1.lengths == r2.lengths
    assert r1.lengths != r3.lengths


def test_wrong_observation_shape_is_a_clear_error():
    agent = agent_for("cart_pole")
    f = np.zeros(1, dtype=bool)
    with pytest.raises(ValueError, match="shape"):
        agent.step(np.zeros((1, 3)), np.zeros(1), f, f)
    before = agent.clustering.layers[0].w.copy()
    with pytest.raises(ValueError, match="NaN"):
        agent.step(np.array([[0.0, np.nan, 0.0, 0.0]]), np.zeros(1), f, f)
    np.testing.assert_array_equal(agent.clustering.layers[0].w, before)


def test_static_clusters_keep_their_initial_weights():
    p = load_preset("cart_pole")
    p = dataclasses.replace(p, clustering=dataclasses.replace(p.clustering, plasticity=False))
    agent = train(p, episodes=5, seeds=1).agent
    fresh = Agent(p.clustering, p.actor_critic, 4, [2])
    np.testing.assert_array_equal(agent.clustering.layers[0].w, fresh.clustering.layers[0].w)


def test_compiled_acrobot_batch_equals_single_gymnasium_runs():
    p = load_preset("acrobot")
    batch = train(p, episodes=4, seeds=2)  # a compiled Acrobot batch
    for b in range(2):
        single = train(p.with_seed(b), episodes=4, seeds=1)  # gymnasium's env
        assert single.lengths[0] == batch.lengths[b]


def test_warm_up_leaves_the_stages_as_they_were():
    from feast_rl_ros.config import load_preset
    from feast_rl_ros.core.agent import ActorCriticStage, ClusteringStage

    p = load_preset("acrobot")
    cs = ClusteringStage(p.clustering, 6, 1)
    ac = ActorCriticStage(p.actor_critic, cs.n_hidden, [3], 1)
    before = ({k: v.copy() for k, v in cs.state_arrays().items()},
              {k: v.copy() for k, v in ac.state_arrays().items()})
    cs.warm_up()
    ac.warm_up()
    for old, stage in zip(before, (cs, ac), strict=True):
        now = stage.state_arrays()
        assert old.keys() == now.keys() and all(np.array_equal(old[k], now[k]) for k in old)


@pytest.mark.parametrize("preset", ["cart_pole", "acrobot"])
def test_learning_off_changes_nothing_and_acts_greedily(preset):
    agent = agent_for(preset)
    drive(agent, 300)
    agent.learning = False
    fixed = ("w", "theta", "trace", "x_trace", "wins", "trace_prev", "x_trace_prev")
    before = {k: v.copy() for k, v in {**agent.clustering.state_arrays(),
                                         **agent.actor_critic.state_arrays()}.items()
              if k.split(".")[-1] in fixed or (k.startswith("ac.") and k.split(".")[-1] in
              ("w_v", "w_a", "c_c", "c_a", "episode", "live", "n_live", "slot"))}
    episodes = agent.clustering.episode.copy()
    for a, _, w in drive(agent, 300, seed=5):
        s = agent.actor_critic.state
        if a[0, 0] >= 0:  # greedy: the action of highest actor weight for this winner
            q = s.w_a[0, 0, :, w[0]][:agent.actor_critic.n_actions[0]]
            assert q[a[0, 0]] == q.max()
    now = {**agent.clustering.state_arrays(), **agent.actor_critic.state_arrays()}
    for k, v in before.items():
        np.testing.assert_array_equal(now[k], v, err_msg=k)
    np.testing.assert_array_equal(agent.clustering.episode, episodes)
    agent.learning = True  # resumes: learning changes the weights again
    drive(agent, 100, seed=6)
    assert not np.array_equal(agent.actor_critic.state.w_v, before["ac.w_v"])


@pytest.mark.parametrize("preset", ["cart_pole", "acrobot"])
def test_probe_winners_equal_a_step_with_learning_off(preset):
    agent = agent_for(preset, batch=2)
    drive(agent, 500)
    rng = np.random.default_rng(9)
    probes = rng.normal(size=(50, agent.clustering.obs_dim))
    cs = agent.clustering
    for b in (0, 1):
        got = cs.winners(probes, agent=b)
        cs.learning = False
        for x, g in zip(probes, got, strict=True):
            assert cs.step(np.stack([x, x]))[b] == g
        cs.learning = True
