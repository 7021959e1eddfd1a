"""Compute per decision: wall time and floating-point operations per environment step of the
proposed agent and of PPO (the paper's claim of a favourable trade-off, section 3.4).

FLOPs are counted analytically from the layer shapes (a multiply-add is 2 operations):

* proposed, per step: each clustering layer computes N distances over d inputs (3 N d) and
  adapts one winner (about 4 d + 4); the actor-critic updates and decays every live trace
  (4 per critic trace, 4 K A per actor trace) and reads A weights per group; TD modulation
  moves every live neuron trace (about 6 d + 6 each).  Live-trace counts are measured.
* PPO (Stable-Baselines3 MlpPolicy, separate policy and value networks): acting is one forward
  pass of both networks (2 x weights); learning is ``n_epochs`` passes over every stored step,
  forward + backward (about 3 x forward), plus Adam's update of every parameter (about 10 per
  parameter) once per minibatch.
"""

from __future__ import annotations

import time
from itertools import pairwise

import gymnasium as gym
import numpy as np

from ..config import load_preset
from ..core.agent import Agent


def _mlp_weights(sizes: list[int]) -> int:
    return sum(a * b + b for a, b in pairwise(sizes))


def proposed_flops(agent: Agent, live_neurons: float, live_states: float) -> float:
    cs, acs = agent.clustering, agent.actor_critic
    flops = 0.0
    for g, n, d in cs.shapes:
        flops += g * (3 * n * d + n + 4 * d + 4)
        flops += live_neurons * (6 * d + 6) / len(cs.shapes)
    k, a = acs.n_actions.size, int(acs.n_actions.max())
    flops += live_states * (4 + 4 * k * a) + 2 * k * a + 8
    return flops


def measure(steps: int = 20_000, env: str = "cart_pole") -> list[dict]:
    preset = load_preset(env)
    gym_env = gym.make(preset.env.env_id)
    obs_dim = int(np.prod(gym_env.observation_space.shape))
    n_act = int(gym_env.action_space.n)
    agent = Agent(preset.clustering, preset.actor_critic, obs_dim, [n_act])
    obs, _ = gym_env.reset(seed=0)
    rows: list[dict] = []
    f = np.zeros(1, dtype=np.bool_)
    reward = np.zeros(1)
    term = np.zeros(1, dtype=np.bool_)
    total, live_n, live_s = 0.0, 0.0, 0.0
    warmup = 100  # the first calls compile (or load) the kernels
    for i in range(steps + warmup):
        x = np.asarray(obs, dtype=np.float64).reshape(1, -1)
        t = time.perf_counter()
        action, _, _ = agent.step(x, reward, term, f)
        if i >= warmup:
            total += time.perf_counter() - t
        live_n += sum(float((layer.trace > 1e-6).sum()) for layer in agent.clustering.layers)
        live_s += float(agent.actor_critic.state.n_live[0])
        if action[0, 0] < 0:
            obs, _ = gym_env.reset()
            reward[:], term[:] = 0.0, False
            continue
        obs, r, te, tr, _ = gym_env.step(int(action[0, 0]))
        reward[:], term[:] = r, te
        if tr:
            agent.step(np.asarray(obs, dtype=np.float64).reshape(1, -1), reward, term,
                       np.ones(1, dtype=np.bool_))
            obs, _ = gym_env.reset()
            reward[:], term[:] = 0.0, False
    rows.append({"agent": "proposed (preset b)", "phase": "acting + learning",
                 "us": total / steps * 1e6,
                 "flops": proposed_flops(agent, live_n / (steps + warmup), live_s / (steps + warmup))})
    rows.extend(_ppo_rows(preset.env.env_id, obs_dim, n_act, steps))
    return rows


def _ppo_rows(env_id: str, obs_dim: int, n_act: int, steps: int) -> list[dict]:
    try:
        import torch
        from stable_baselines3 import PPO
    except ImportError:
        return []
    from ..config import load_preset as _load

    cfg = _load("ppo_cart_pole").extra["ppo"][0]
    torch.set_num_threads(1)
    model = PPO("MlpPolicy", gym.make(env_id), n_steps=cfg.n_steps, batch_size=cfg.batch_size,
                n_epochs=cfg.n_epochs, learning_rate=cfg.learning_rate, gamma=cfg.gamma,
                device="cpu", seed=0, policy_kwargs={"net_arch": [cfg.n_units] * cfg.n_layers})
    obs = np.zeros(obs_dim, dtype=np.float32)
    model.predict(obs)
    n = min(steps, 5000)
    t = time.perf_counter()
    for _ in range(n):
        model.predict(obs, deterministic=False)
    act_us = (time.perf_counter() - t) / n * 1e6
    learn_steps = max(cfg.n_steps * 2, steps // cfg.n_steps * cfg.n_steps)
    t = time.perf_counter()
    model.learn(total_timesteps=learn_steps)
    all_us = (time.perf_counter() - t) / learn_steps * 1e6
    sizes_pi = [obs_dim] + [cfg.n_units] * cfg.n_layers + [n_act]
    sizes_v = [obs_dim] + [cfg.n_units] * cfg.n_layers + [1]
    weights = _mlp_weights(sizes_pi) + _mlp_weights(sizes_v)
    forward = 2 * weights
    learn = cfg.n_epochs * 3 * forward + 10 * weights * cfg.n_epochs / cfg.batch_size
    return [{"agent": "PPO (Table 2 b)", "phase": "acting", "us": act_us, "flops": forward},
            {"agent": "PPO (Table 2 b)", "phase": "acting + learning (with env steps)",
             "us": all_us, "flops": forward + learn}]
