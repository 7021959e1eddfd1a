"""The compiled CartPole and Acrobot batches reproduce gymnasium's envs step for step."""

import gymnasium as gym
import numpy as np

from feast_rl_ros.compiled_envs import CompiledAcrobot, CompiledCartPole


def _step_for_step(env_id, fast_cls, n_env, dim, seed0, steps, policy, after_reset):
    """Run ``n_env`` gymnasium envs and the compiled batch on the same actions; every
    observation, reward and end must be equal, also after each reset (``after_reset(e, fast, b)``
    adds its checks).  Returns the number of episodes that ended."""
    envs = [gym.make(env_id) for _ in range(n_env)]
    fast = fast_cls(n_env)
    obs_f = np.zeros((n_env, dim))
    rew, term, trunc = np.zeros(n_env), np.zeros(n_env, bool), np.zeros(n_env, bool)
    for b, e in enumerate(envs):
        o, _ = e.reset(seed=seed0 + b)
        fast.reset(b, seed0 + b, obs_f)
        assert np.array_equal(o.astype(np.float64), obs_f[b])
    episodes = 0
    for t in range(steps):
        acts = policy(obs_f)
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
                after_reset(e, fast, b)
    return episodes


def test_same_observations_rewards_and_ends_as_gymnasium():
    rng = np.random.default_rng(0)

    def policy(obs):  # a biased policy sometimes balances long enough to reach the time limit
        acts = rng.integers(0, 2, len(obs))
        return np.where(rng.random(len(obs)) < 0.5, (obs[:, 2] + 0.5 * obs[:, 3] > 0).astype(int),
                        acts)

    def same_state(e, fast, b):
        assert np.array_equal(e.unwrapped.state, fast.state[b])

    assert _step_for_step("CartPole-v1", CompiledCartPole, 4, 4, 10, 20000, policy,
                          same_state) > 200


def test_acrobot_same_observations_rewards_and_ends_as_gymnasium():
    rng = np.random.default_rng(1)

    def policy(obs):  # swing with the velocity half of the time: episodes end both ways
        return np.where(rng.random(len(obs)) < 0.6, np.where(obs[:, 4] > 0, 2, 0),
                        rng.integers(0, 3, len(obs)))

    assert _step_for_step("Acrobot-v1", CompiledAcrobot, 3, 6, 20, 6000, policy,
                          lambda e, fast, b: None) > 20
