"""The compiled CartPole batch reproduces gymnasium's CartPole-v1 step for step."""

import gymnasium as gym
import numpy as np

from feast_rl_ros.compiled_envs import CompiledCartPole


def test_same_observations_rewards_and_ends_as_gymnasium():
    rng = np.random.default_rng(0)
    n_env = 4
    envs = [gym.make("CartPole-v1") for _ in range(n_env)]
    fast = CompiledCartPole(n_env)
    obs_f = np.zeros((n_env, 4))
    rew, term, trunc = np.zeros(n_env), np.zeros(n_env, bool), np.zeros(n_env, bool)
    for b, e in enumerate(envs):
        e.reset(seed=10 + b)
    for b in range(n_env):
        fast.reset(b, 10 + b, obs_f)
    episodes = 0
    for _ in range(20000):
        acts = rng.integers(0, 2, n_env)
        # a biased policy sometimes balances long enough to reach the time limit
        acts = np.where(rng.random(n_env) < 0.5, (obs_f[:, 2] + 0.5 * obs_f[:, 3] > 0).astype(int), acts)
        fast.step(acts, np.ones(n_env, bool), obs_f, rew, term, trunc)
        for b, e in enumerate(envs):
            o, r, te, tr, _ = e.step(int(acts[b]))
            assert np.array_equal(o.astype(np.float64), obs_f[b]), (b, o, obs_f[b])
            assert (r, te, tr) == (rew[b], term[b], trunc[b])
            if te or tr:
                episodes += 1
                e.reset()
                fast.reset(b, None, obs_f)
                assert np.array_equal(e.unwrapped.state, fast.state[b])
    assert episodes > 200


def test_acrobot_same_observations_rewards_and_ends_as_gymnasium():
    from feast_rl_ros.compiled_envs import CompiledAcrobot

    rng = np.random.default_rng(1)
    n_env = 3
    envs = [gym.make("Acrobot-v1") for _ in range(n_env)]
    fast = CompiledAcrobot(n_env)
    obs_f = np.zeros((n_env, 6))
    rew, term, trunc = np.zeros(n_env), np.zeros(n_env, bool), np.zeros(n_env, bool)
    for b, e in enumerate(envs):
        o, _ = e.reset(seed=20 + b)
        fast.reset(b, 20 + b, obs_f)
        assert np.array_equal(o.astype(np.float64), obs_f[b])
    episodes = 0
    for t in range(6000):
        # swing with the velocity half of the time: episodes end both ways
        acts = np.where(rng.random(n_env) < 0.6, np.where(obs_f[:, 4] > 0, 2, 0),
                        rng.integers(0, 3, n_env))
        fast.step(acts, np.ones(n_env, bool), obs_f, rew, term, trunc)
        for b, e in enumerate(envs):
            o, r, te, tr, _ = e.step(int(acts[b]))
            assert np.array_equal(o.astype(np.float64), obs_f[b]), (t, b, o, obs_f[b])
            assert (r, te, tr) == (rew[b], term[b], trunc[b])
            if te or tr:
                episodes += 1
                o, _ = e.reset()
                fast.reset(b, None, obs_f)
                assert np.array_equal(o.astype(np.float64), obs_f[b])
    assert episodes > 20
