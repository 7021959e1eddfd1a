"""The random agent of the paper's figures: epsilon = 1, every action uniform."""

from __future__ import annotations

import dataclasses

import numpy as np

from ...core.actor_critic import ActorCriticConfig
from ...core.agent import ActorCriticStage


class RandomAgent:
    """Uniform actions through the actor-critic layer with epsilon fixed at 1 (one hidden state,
    so it learns nothing that matters); same step interface and seeding as the other agents."""

    def __init__(self, actor_critic: ActorCriticConfig, n_actions: list[int], batch: int = 1) -> None:
        cfg = dataclasses.replace(actor_critic, epsilon_min=1.0, epsilon_decay_episodes=0.0)
        self.actor_critic = ActorCriticStage(cfg, 1, n_actions, batch)
        self._zero = np.zeros(batch, dtype=np.int64)

    def step(self, obs: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
             truncated: np.ndarray, active: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        delta, action = self.actor_critic.step(self._zero, reward, terminated, truncated, active)
        return action, delta, self._zero
