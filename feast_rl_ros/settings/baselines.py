"""The baselines' settings (sections ``tac`` and ``ppo`` of a preset file), without their code:
the TAC baseline's discretisation (Table 1) and PPO's network and optimiser (Table 2).  The
code is in ``experiments/baselines/``."""

from __future__ import annotations

from dataclasses import dataclass

from ..core.params import ParamError, param


@dataclass
class TabularConfig:
    """The state discretisation of the TAC baseline (Table 1: "# of bins per dimension")."""

    bins: int = param(10, "uniform bins per observation dimension", low=2, high=1000, live=False)
    obs_low: list = param([], "lower bound of each dimension (empty: the env's bounds)", live=False)
    obs_high: list = param([], "upper bound of each dimension", live=False)

    def validate(self) -> None:
        if len(self.obs_low) != len(self.obs_high):
            raise ParamError("'obs_low' and 'obs_high' need the same length")


@dataclass
class PPOConfig:
    """Table 2 (b = CartPole, c = Acrobot)."""

    n_units: int = param(64, "neurons in each hidden layer", low=1, high=4096)
    n_layers: int = param(1, "hidden layers (1 for CartPole, 2 for Acrobot)", low=1, high=8)
    n_steps: int = param(2048, "buffer size (steps per update)", low=16, high=1_000_000)
    learning_rate: float = param(1e-4, "Adam learning rate", low=1e-8, high=1.0)
    batch_size: int = param(64, "minibatch size", low=1, high=1_000_000)
    gamma: float = param(0.99, "discount factor", low=0.0, high=1.0)
    n_epochs: int = param(10, "surrogate-loss optimisation epochs per update", low=1, high=1000)
    clip_range: float = param(0.2, "clipping parameter epsilon_clip", low=0.0, high=10.0)
