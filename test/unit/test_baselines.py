"""Baselines on tiny environments with known answers."""

import gymnasium as gym
import numpy as np
import pytest

from feast_rl_ros.config import load_preset
from feast_rl_ros.core.actor_critic import ActorCriticConfig
from feast_rl_ros.experiments.baselines.tac import TabularAgent
from feast_rl_ros.experiments.runner import train
from feast_rl_ros.settings.baselines import TabularConfig


class Corridor(gym.Env):
    """Positions 0..4; action 1 moves right, 0 left; reaching 4 ends the episode with reward 1.
    The shortest episode is 4 steps."""

    observation_space = gym.spaces.Box(0.0, 4.0, (1,), np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = 0
        return np.array([0.0]), {}

    def step(self, action):
        self.pos = max(0, self.pos + (1 if action == 1 else -1))
        done = self.pos == 4
        return np.array([float(self.pos)]), float(done), done, False, {}


gym.register("FeastCorridor-v0", entry_point=Corridor, max_episode_steps=50)


def test_discretize_bins_and_clips():
    agent = TabularAgent(TabularConfig(bins=10, obs_low=[0.0, -1.0], obs_high=[1.0, 1.0]),
                         ActorCriticConfig(), obs_dim=2, n_actions=[2], batch=1)
    assert agent.n_states == 100
    states = agent.discretize(np.array([[0.0, -1.0], [0.999, 0.999], [0.55, 0.0], [5.0, -9.0]]))
    assert states.tolist() == [0, 99, 5 + 10 * 5, 9]


CORRIDOR = {
    "tac": "tac:\n  ros__parameters:\n    bins: 5\n    obs_low: [0.0]\n    obs_high: [5.0]\n",
    "proposed": "clustering:\n  ros__parameters:\n    n_neurons: [5]\n    obs_low: [0.0]\n"
                "    obs_high: [4.0]\n    theta_open: 0.05\n    eta_td: 0.0\n",
}


def corridor(tmp_path, algo, eps_min=0.0, decay=100.0):
    preset = tmp_path / f"corridor_{algo}.yaml"
    preset.write_text(
        "env_bridge:\n  ros__parameters:\n    env_id: FeastCorridor-v0\n" + CORRIDOR[algo] +
        "actor_critic:\n  ros__parameters:\n    gamma: 0.9\n    actor_lr: 0.1\n    critic_lr: 0.1\n"
        f"    tau_a: 1.0\n    tau_c: 5.0\n    epsilon_min: {eps_min}\n"
        f"    epsilon_decay_episodes: {decay}\n")
    return load_preset(preset)


@pytest.mark.parametrize("algo", ["tac", "proposed"])
def test_learns_the_corridor(tmp_path, algo):
    r = train(corridor(tmp_path, algo), 200, seeds=2)  # the algorithm is the preset's own
    assert np.all(r.matrix()[:, -20:] == 4)  # the shortest path, every time


def test_a_tac_preset_runs_tac_and_nothing_else(tmp_path):
    p = corridor(tmp_path, "tac")
    with pytest.raises(ValueError, match="TAC preset"):
        train(p, 5, algo="proposed")
    with pytest.raises(ValueError, match="needs a 'tac' section"):
        train(corridor(tmp_path, "proposed"), 5, algo="tac")


@pytest.mark.parametrize("env", ["cart_pole", "acrobot"])
def test_tac_exploring_always_is_the_random_agent(env):
    """With epsilon fixed at 1 TAC acts exactly as the random agent (the same draws): its
    episodes must be the random agent's, step for step."""
    tac = load_preset(f"tac_{env}", {"actor_critic": {"epsilon_min": 1.0,
                                                      "epsilon_decay_episodes": 0.0}})
    r_tac = train(tac, 30, seeds=3)
    r_rand = train(load_preset(env), 30, seeds=3, algo="random")
    assert r_tac.lengths == r_rand.lengths


def test_random_agent_does_not_learn():
    r = train(load_preset("cart_pole"), 200, seeds=2, algo="random")
    assert 15 < r.matrix().mean() < 30
    assert abs(r.matrix()[:, :100].mean() - r.matrix()[:, 100:].mean()) < 5


def test_ppo_learns_the_corridor():
    pytest.importorskip("stable_baselines3")
    from feast_rl_ros.envs import EnvConfig
    from feast_rl_ros.experiments.baselines.ppo import train_ppo
    from feast_rl_ros.settings.baselines import PPOConfig

    cfg = PPOConfig(n_steps=128, batch_size=32, learning_rate=3e-3, gamma=0.9, n_epochs=10)
    run = train_ppo(EnvConfig(env_id="FeastCorridor-v0"), cfg, episodes=300, seed=0)
    assert len(run.lengths) == 300
    assert np.mean(run.lengths[:20]) > 6
    assert np.mean(run.lengths[-20:]) < 5
