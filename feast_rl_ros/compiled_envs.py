"""Compiled, batched CartPole-v1 and Acrobot-v1 that reproduce gymnasium's episodes exactly.

Stepping ten gymnasium envs one after another costs ten Python ``env.step`` calls, more than the
whole batched learner; this module steps ``B`` cart-poles in one compiled call.  It integrates the
cart-pole equations of motion (Barto, Sutton and Anderson 1983, as corrected by Florian 2005) with
gymnasium's constants, Euler integration, float64 state and float32 observations, the same
termination bounds, reward and 500-step time limit, and it draws each reset from that env's own
``gymnasium.utils.seeding`` generator.  Acrobot-v1 likewise: the "book" dynamics of Sutton and
Barto, one fourth-order Runge-Kutta step of 0.2 s, angle wrapping, velocity bounds, float32 reset
states.  Every arithmetic operation is written in gymnasium's order, so every rounding is the
same.  ``test/unit/test_compiled_envs.py`` checks both step for step against ``gymnasium.make``;
:class:`feast_rl_ros.envs.EnvBatch` uses them for batches (``compiled=True``).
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


# -- Acrobot-v1 ----------------------------------------------------------------------------------
PI = math.pi
MAX_VEL_1, MAX_VEL_2 = 4 * math.pi, 9 * math.pi
DT = 0.2


@kernel
def _acrobot_dsdt(s0: float, s1: float, s2: float, s3: float, a: float, two: float) -> tuple:
    """Gymnasium's squares are ``x**2``, i.e. libm's ``pow(x, 2)``, which is not always ``x * x``;
    ``two`` is a run-time 2.0 so the compiler cannot turn ``pow`` into a multiplication."""
    m1, m2, l1, lc1, lc2, i1, i2, g = 1.0, 1.0, 1.0, 0.5, 0.5, 1.0, 1.0, 9.8
    theta1, theta2, dtheta1, dtheta2 = s0, s1, s2, s3
    d1 = m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2 + 2 * l1 * lc2 * np.cos(theta2)) + i1 + i2
    d2 = m2 * (lc2 ** 2 + l1 * lc2 * np.cos(theta2)) + i2
    phi2 = m2 * lc2 * g * np.cos(theta1 + theta2 - PI / 2.0)
    phi1 = (-m2 * l1 * lc2 * math.pow(dtheta2, two) * np.sin(theta2)
            - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * np.sin(theta2)
            + (m1 * lc1 + m2 * l1) * g * np.cos(theta1 - PI / 2) + phi2)
    ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * math.pow(dtheta1, two) * np.sin(theta2)
                - phi2) / (m2 * lc2 ** 2 + i2 - math.pow(d2, two) / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return dtheta1, dtheta2, ddtheta1, ddtheta2


@kernel
def _wrap(x: float, m: float, big: float) -> float:
    diff = big - m
    while x > big:
        x = x - diff
    while x < m:
        x = x + diff
    return x


@kernel
def acrobot_step(state: np.ndarray, actions: np.ndarray, stepping: np.ndarray,
                 elapsed: np.ndarray, max_steps: int, obs: np.ndarray, reward: np.ndarray,
                 terminated: np.ndarray, truncated: np.ndarray, two: float) -> None:
    """One Runge-Kutta step of every acrobot ``b`` with ``stepping[b]`` (torque -1, 0 or +1)."""
    dt = DT - 0.0
    dt2 = dt / 2.0
    for b in range(state.shape[0]):
        if not stepping[b]:
            continue
        a = float(actions[b] - 1)
        y = state[b]
        k1 = _acrobot_dsdt(y[0], y[1], y[2], y[3], a, two)
        k2 = _acrobot_dsdt(y[0] + dt2 * k1[0], y[1] + dt2 * k1[1], y[2] + dt2 * k1[2],
                           y[3] + dt2 * k1[3], a + dt2 * 0.0, two)
        k3 = _acrobot_dsdt(y[0] + dt2 * k2[0], y[1] + dt2 * k2[1], y[2] + dt2 * k2[2],
                           y[3] + dt2 * k2[3], a + dt2 * 0.0, two)
        k4 = _acrobot_dsdt(y[0] + dt * k3[0], y[1] + dt * k3[1], y[2] + dt * k3[2],
                           y[3] + dt * k3[3], a + dt * 0.0, two)
        ns = np.empty(4)
        for k in range(4):
            ns[k] = y[k] + dt / 6.0 * (k1[k] + 2 * k2[k] + 2 * k3[k] + k4[k])
        ns[0] = _wrap(ns[0], -PI, PI)
        ns[1] = _wrap(ns[1], -PI, PI)
        ns[2] = min(max(ns[2], -MAX_VEL_1), MAX_VEL_1)
        ns[3] = min(max(ns[3], -MAX_VEL_2), MAX_VEL_2)
        for k in range(4):
            state[b, k] = ns[k]
        obs[b, 0] = np.float64(np.float32(np.cos(ns[0])))
        obs[b, 1] = np.float64(np.float32(np.sin(ns[0])))
        obs[b, 2] = np.float64(np.float32(np.cos(ns[1])))
        obs[b, 3] = np.float64(np.float32(np.sin(ns[1])))
        obs[b, 4] = np.float64(np.float32(ns[2]))
        obs[b, 5] = np.float64(np.float32(ns[3]))
        elapsed[b] += 1
        terminated[b] = -np.cos(ns[0]) - np.cos(ns[1] + ns[0]) > 1.0
        truncated[b] = elapsed[b] >= max_steps
        reward[b] = 0.0 if terminated[b] else -1.0


class CompiledAcrobot(CompiledCartPole):
    """``B`` Acrobot-v1 envs (three actions: torque -1, 0, +1)."""

    def __init__(self, batch: int, max_steps: int = 500) -> None:
        super().__init__(batch, max_steps or 500)
        self._two = float(np.float64(2.0))

    def reset(self, b: int, seed: int | None, obs: np.ndarray) -> None:
        if seed is not None or self.rngs[b] is None:
            self.rngs[b], _ = seeding.np_random(seed)
        s = self.rngs[b].uniform(low=-0.1, high=0.1, size=(4,)).astype(np.float32)
        self.state[b] = s
        self.elapsed[b] = 0
        # the first observation in numpy's own float32 arithmetic, as gymnasium computes it
        obs[b] = np.array([np.cos(s[0]), np.sin(s[0]), np.cos(s[1]), np.sin(s[1]), s[2], s[3]],
                          dtype=np.float32)

    def step(self, actions: np.ndarray, stepping: np.ndarray, obs: np.ndarray, reward: np.ndarray,
             terminated: np.ndarray, truncated: np.ndarray) -> None:
        acrobot_step(self.state, actions, stepping, self.elapsed, self.max_steps, obs, reward,
                     terminated, truncated, self._two)


COMPILED = {"CartPole-v1": CompiledCartPole, "Acrobot-v1": CompiledAcrobot}
"""The gymnasium envs with an exact compiled batch."""
