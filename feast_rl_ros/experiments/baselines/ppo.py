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

from ...envs import EnvConfig, make_env
from ...settings.baselines import PPOConfig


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
