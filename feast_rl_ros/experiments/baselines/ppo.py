"""PPO baseline through Stable-Baselines3 (paper section 3.2.2, Table 2), counted in episodes.

Optional: ``pip install .[baselines]`` (torch pinned to 2.13.0, stable-baselines3).  The env is
the same gymnasium env as the other agents (SB3 seeds it with the run's seed); training stops after
``episodes`` finished episodes, and every episode's length and return is recorded as for the
proposed agent.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...core.params import param
from ...envs import EnvConfig, make_env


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


@dataclass
class PPORun:
    lengths: list[int]
    returns: list[float]
    steps: int
    seconds: float


def train_ppo(env_cfg: EnvConfig, cfg: PPOConfig, episodes: int, seed: int) -> PPORun:
    """Train PPO until ``episodes`` episodes have ended."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    env = make_env(env_cfg)
    lengths: list[int] = []
    returns: list[float] = []
    counters = {"len": 0, "ret": 0.0}

    class EpisodeCounter(BaseCallback):
        def _on_step(self) -> bool:
            counters["len"] += 1
            counters["ret"] += float(self.locals["rewards"][0])
            if self.locals["dones"][0]:
                lengths.append(counters["len"])
                returns.append(counters["ret"])
                counters["len"], counters["ret"] = 0, 0.0
            return len(lengths) < episodes

    model = PPO("MlpPolicy", env, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
                batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
                clip_range=cfg.clip_range, seed=seed, device="cpu", verbose=0,
                policy_kwargs={"net_arch": [cfg.n_units] * cfg.n_layers})
    t0 = time.perf_counter()
    model.learn(total_timesteps=np.iinfo(np.int64).max // 2, callback=EpisodeCounter())
    return PPORun(lengths, returns, int(model.num_timesteps), time.perf_counter() - t0)
