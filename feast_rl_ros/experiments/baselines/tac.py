"""Tabular actor-critic with eligibility traces over uniform bins (paper section 3.2.1, Table 1).

Each observation dimension is cut into ``bins`` equal intervals over ``[obs_low, obs_high]``
(values outside fall into the first or last bin); the state is the mixed-radix index of the bins
(``bins ** D`` states: 4e2 for MountainCar, 1e4 for CartPole, 1e6 for Acrobot, Table 4).  The
actor-critic is the very same layer as the proposed model's (eqs. 7-12), with the TAC text's
reading that gamma enters the trace decay (``trace_gamma``).
"""

from __future__ import annotations

import numpy as np

from ...core.actor_critic import ActorCriticConfig
from ...core.agent import ActorCriticStage
from ...core.params import ParamError
from ...settings.baselines import TabularConfig


def n_states(bins: int, dim: int) -> int:
    return int(bins) ** int(dim)


class TabularAgent:
    """A batch of TAC agents with the :class:`feast_rl_ros.core.agent.Agent` step interface."""

    def __init__(self, cfg: TabularConfig, actor_critic: ActorCriticConfig, obs_dim: int,
                 n_actions: list[int], batch: int = 1) -> None:
        cfg.validate()
        if not cfg.obs_low:
            raise ParamError("TAC needs 'obs_low'/'obs_high' (bounded observations)")
        self.cfg = cfg
        self.batch = batch
        self.low = np.asarray(cfg.obs_low, dtype=np.float64)
        self.high = np.asarray(cfg.obs_high, dtype=np.float64)
        self.radix = cfg.bins ** np.arange(obs_dim, dtype=np.int64)
        self.n_states = n_states(cfg.bins, obs_dim)
        self.actor_critic = ActorCriticStage(actor_critic, self.n_states, n_actions, batch)

    def discretize(self, obs: np.ndarray) -> np.ndarray:
        """(B, D) observations -> (B,) state indices."""
        z = (np.asarray(obs, dtype=np.float64) - self.low) / (self.high - self.low)
        idx = np.clip((z * self.cfg.bins).astype(np.int64), 0, self.cfg.bins - 1)
        return idx @ self.radix

    def step(self, obs: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
             truncated: np.ndarray, active: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        state = self.discretize(obs)
        delta, action = self.actor_critic.step(state, reward, terminated, truncated, active)
        return action, delta, state

    def states_seen(self) -> np.ndarray:
        """Distinct states with a nonzero critic weight, per agent."""
        return (self.actor_critic.state.w_v != self.actor_critic.cfg.init_value).sum(axis=1)
