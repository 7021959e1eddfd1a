"""The paper's two illustrations of the clustering rules (Figs. 3-4 and Fig. 7).

* :func:`gaussian_clusters`: one 1-D clustering group on samples of three Gaussians
  (10^4 observations, eta = eta_th = 1e-2, 3 or 10 neurons).
* :func:`linear_track`: positions 1..100 visited left to right, reward +1 on reaching 90,
  gamma = 0.9, ten hidden neurons, 500 episodes, with or without TD modulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.actor_critic import ActorCriticConfig
from ..core.agent import Agent, ClusteringStage
from ..core.clustering import ClusteringConfig

GAUSSIAN_MEANS = (0.2, 0.5, 0.8)
GAUSSIAN_STD = 0.04


@dataclass
class ClusterResult:
    w_before: np.ndarray
    theta_before: np.ndarray
    w_after: np.ndarray
    theta_after: np.ndarray
    samples: np.ndarray


def gaussian_clusters(n_neurons: int = 3, n_obs: int = 10_000, seed: int = 0, eta: float = 1e-2,
                      theta_open: float = 1e-2, theta_init: float = 0.1) -> ClusterResult:
    """Cluster samples of three equally likely Gaussians with one group of ``n_neurons``."""
    rng = np.random.default_rng(seed)
    which = rng.integers(0, len(GAUSSIAN_MEANS), n_obs)
    samples = np.clip(np.asarray(GAUSSIAN_MEANS)[which] + rng.normal(0.0, GAUSSIAN_STD, n_obs),
                      0.0, 1.0)
    cfg = ClusteringConfig(n_neurons=[n_neurons], eta=eta, eta_th=eta, theta_open=theta_open,
                           theta_init=theta_init, eta_td=0.0, seed=seed)
    stage = ClusteringStage(cfg, obs_dim=1)
    layer = stage.layers[0]
    w0, th0 = layer.w[0, 0, :, 0].copy(), layer.theta[0, 0].copy()
    for x in samples:
        stage.step(np.array([[x]]))
    layer = stage.layers[0]
    return ClusterResult(w0, th0, layer.w[0, 0, :, 0].copy(), layer.theta[0, 0].copy(), samples)


@dataclass
class TrackResult:
    positions: np.ndarray
    true_value: np.ndarray
    neuron_position: np.ndarray
    neuron_value: np.ndarray
    estimate: np.ndarray

    def value_error(self) -> float:
        """Mean absolute error of the value estimate over the positions before the reward."""
        keep = self.positions < REWARD_AT
        return float(np.abs(self.estimate[keep] - self.true_value[keep]).mean())

    def mean_distance_to_reward(self) -> float:
        return float(np.abs(self.neuron_position - REWARD_AT).mean())


TRACK_LENGTH = 100
REWARD_AT = 90


def true_track_value(gamma: float) -> np.ndarray:
    """V(p) = sum of discounted rewards from position p: gamma^(89 - p) before 90, 0 after."""
    p = np.arange(1, TRACK_LENGTH + 1)
    return np.where(p < REWARD_AT, gamma ** (REWARD_AT - 1 - p).clip(0), 0.0)


def linear_track(eta_td: float, episodes: int = 500, seed: int = 0, gamma: float = 0.9,
                 n_neurons: int = 10, eta: float = 1e-2, critic_lr: float = 0.1, tau_c: float = 1.0,
                 tau_i: float = 10.0, theta_open: float = 1e-2) -> TrackResult:
    """Run the linear track; the single action moves one step right; the episode ends at 100."""
    cfg = ClusteringConfig(n_neurons=[n_neurons], obs_low=[1.0], obs_high=[float(TRACK_LENGTH)],
                           eta=eta, theta_open=theta_open, eta_td=eta_td, tau_i=tau_i,
                           theta_init=0.05, seed=seed)
    ac = ActorCriticConfig(gamma=gamma, critic_lr=critic_lr, actor_lr=0.0, tau_c=tau_c,
                           epsilon_min=0.0, epsilon_decay_episodes=0.0, seed=seed)
    agent = Agent(cfg, ac, obs_dim=1, n_actions=[1])
    f = np.zeros(1, dtype=np.bool_)
    for _ in range(episodes):
        reward = 0.0
        for p in range(1, TRACK_LENGTH + 1):
            end = np.array([p == TRACK_LENGTH])
            agent.step(np.array([[float(p)]]), np.array([reward]), end, f)
            reward = 1.0 if p + 1 == REWARD_AT else 0.0
    positions = np.arange(1, TRACK_LENGTH + 1, dtype=np.float64)
    w = agent.clustering.layers[0].w[0, 0, :, 0] * (TRACK_LENGTH - 1) + 1.0
    values = agent.actor_critic.state.w_v[0]
    # the estimate at p is the value of the neuron nearest to p (eq. 1 with no threshold)
    nearest = np.abs(positions[:, None] - w[None, :]).argmin(axis=1)
    return TrackResult(positions, true_track_value(gamma), w, values.copy(), values[nearest])
