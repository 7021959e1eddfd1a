"""A compiled, batched CartPole-v1 that reproduces gymnasium's episodes exactly.

Stepping ten gymnasium envs one after another costs ten Python ``env.step`` calls, more than the
whole batched learner; this module steps ``B`` cart-poles in one compiled call.  It integrates the
cart-pole equations of motion (Barto, Sutton and Anderson 1983, as corrected by Florian 2005) with
gymnasium's constants, Euler integration, float64 state and float32 observations, the same
termination bounds, reward and 500-step time limit, and it draws each reset from that env's own
``gymnasium.utils.seeding`` generator.  ``test/unit/test_compiled_envs.py`` checks it step for
step against ``gymnasium.make("CartPole-v1")``; :class:`feast_rl_ros.envs.EnvBatch` uses it for
batches only where that check holds (``compiled=True``).
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium.utils import seeding

from .core._jit import kernel

GRAVITY, MASSCART, MASSPOLE, HALF_LENGTH, FORCE_MAG, TAU = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
TOTAL_MASS = MASSPOLE + MASSCART
POLEMASS_LENGTH = MASSPOLE * HALF_LENGTH
THETA_LIMIT = 12 * 2 * math.pi / 360
X_LIMIT = 2.4
MAX_STEPS = 500


@kernel
def cartpole_step(state: np.ndarray, actions: np.ndarray, stepping: np.ndarray,
                  elapsed: np.ndarray, max_steps: int, obs: np.ndarray, reward: np.ndarray,
                  terminated: np.ndarray, truncated: np.ndarray) -> None:
    """Advance every cart-pole ``b`` with ``stepping[b]`` by one Euler step of 0.02 s."""
    for b in range(state.shape[0]):
        if not stepping[b]:
            continue
        # the operations in gymnasium's order, so every rounding is the same
        x, x_dot, theta, theta_dot = state[b, 0], state[b, 1], state[b, 2], state[b, 3]
        force = FORCE_MAG if actions[b] == 1 else -FORCE_MAG
        costheta = np.cos(theta)
        sintheta = np.sin(theta)
        temp = (force + POLEMASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS
        thetaacc = (GRAVITY * sintheta - costheta * temp) / (
            HALF_LENGTH * (4.0 / 3.0 - MASSPOLE * (costheta * costheta) / TOTAL_MASS))
        xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS
        x = x + TAU * x_dot
        x_dot = x_dot + TAU * xacc
        theta = theta + TAU * theta_dot
        theta_dot = theta_dot + TAU * thetaacc
        state[b, 0], state[b, 1], state[b, 2], state[b, 3] = x, x_dot, theta, theta_dot
        for k in range(4):
            obs[b, k] = np.float64(np.float32(state[b, k]))
        elapsed[b] += 1
        terminated[b] = x < -X_LIMIT or x > X_LIMIT or theta < -THETA_LIMIT or theta > THETA_LIMIT
        truncated[b] = elapsed[b] >= max_steps
        reward[b] = 1.0


class CompiledCartPole:
    """``B`` CartPole-v1 envs: ``reset(b, seed)`` and one compiled :meth:`step` for all."""

    def __init__(self, batch: int, max_steps: int = MAX_STEPS) -> None:
        self.batch = batch
        self.max_steps = max_steps or MAX_STEPS
        self.state = np.zeros((batch, 4))
        self.elapsed = np.zeros(batch, dtype=np.int64)
        self.rngs: list[np.random.Generator | None] = [None] * batch

    def reset(self, b: int, seed: int | None, obs: np.ndarray) -> None:
        if seed is not None or self.rngs[b] is None:
            self.rngs[b], _ = seeding.np_random(seed)
        self.state[b] = self.rngs[b].uniform(low=-0.05, high=0.05, size=(4,))
        self.elapsed[b] = 0
        obs[b] = self.state[b].astype(np.float32)

    def step(self, actions: np.ndarray, stepping: np.ndarray, obs: np.ndarray, reward: np.ndarray,
             terminated: np.ndarray, truncated: np.ndarray) -> None:
        cartpole_step(self.state, actions, stepping, self.elapsed, self.max_steps, obs, reward,
                      terminated, truncated)
