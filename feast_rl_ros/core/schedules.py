"""Schedules of the learning rates, threshold opening and exploration (Table 3).

Table 3 gives, for eta and theta_open, a *decay factor* and a *decay time* ("# of episodes"), and
for epsilon a *decay time* from 1 down to epsilon_min.  The paper does not say how the value moves
in between, nor what clock it follows; each is a reading (a setting):

``decay_mode`` / ``epsilon_decay_mode`` (the form, with ``frac = min(clock / T, 1)``):

* ``"linear"`` (default): ``v0 * (1 - (1 - factor) * frac)``, a straight line from ``v0`` to
  ``v0 * factor`` at the decay time ``T``, held there;
* ``"exponential"``: ``v0 * factor ** frac``, geometric, also held at ``v0 * factor`` after ``T``;
* ``"step"``: ``v0`` until the clock reaches ``T``, ``v0 * factor`` from then on.

``decay_unit`` / ``epsilon_decay_unit`` (the clock): ``"episode"`` (default), the agent's count
of finished episodes, so the value changes only between episodes; ``"step"``, the agent's count
of learned steps (observations), so ``T`` is read as a number of steps.

``epsilon_restart``: ``"run"`` (default), one schedule over the whole run; ``"episode"``, epsilon
is 1 again at the first step of every episode and decays over that episode's steps (the clock is
the step within the episode, ``T`` in steps), the other reading of "at the beginning of an
episode epsilon is initialized at a maximum value of 1 and is then gradually decreased".

Every agent of a batch follows its own clocks.  The scheduled values of an agent live in the
stages' ``rates`` (rows :data:`ETA` ...) and ``eps`` arrays; the
schedule parameters are fields of the settings record (:mod:`feast_rl_ros.core.hyper`).
"""

from __future__ import annotations

import numpy as np

from ._jit import kernel

ETA, ETA_TH, THETA_OPEN, ETA_TD = 0, 1, 2, 3
"""Rows of a clustering stage's ``rates`` array (B columns): the scheduled eta (eq. 4), eta_th
(eq. 3), theta_open and eta_td (eqs. 13-14) of each agent."""
LINEAR = 0
EXPONENTIAL = 1
STEP = 2
MODES = {"linear": LINEAR, "exponential": EXPONENTIAL, "step": STEP}
"""The schedule forms by name, as the settings record stores them."""


def mode_code(mode: str) -> int:
    """The record's code of a schedule form (``ValueError`` for an unknown one)."""
    if mode not in MODES:
        raise ValueError(f"unknown decay mode {mode!r}; known: {sorted(MODES)}")
    return MODES[mode]


@kernel
def decayed_value(v0: float, factor: float, decay_time: float, clock: float, mode: int) -> float:
    """``v0`` decayed towards ``v0 * factor`` at ``clock`` (episodes or steps) for a decay time
    ``decay_time`` (Table 3 "decay factor", "decay time"); no decay time: decayed from the start."""
    frac = 1.0 if decay_time <= 0.0 else min(clock / decay_time, 1.0)
    if mode == EXPONENTIAL:
        if factor <= 0.0:  # geometric towards 0: as far as doubles go, 0 at the decay time
            return 0.0 if frac >= 1.0 else v0 * np.exp(np.log(1e-300) * frac)
        return v0 * factor ** frac
    if mode == STEP:
        return v0 * factor if frac >= 1.0 else v0
    return v0 * (1.0 - (1.0 - factor) * frac)


@kernel
def epsilon_value(epsilon_min: float, decay_time: float, clock: float, mode: int) -> float:
    """Exploration probability of eq. (7): 1 at clock 0, ``epsilon_min`` from the decay time on
    (an exponential towards 0 is read as linear)."""
    if epsilon_min <= 0.0 and mode == EXPONENTIAL:
        mode = LINEAR
    return decayed_value(1.0, epsilon_min, decay_time, clock, mode)


@kernel
def fill_rates(rates: np.ndarray, episode: np.ndarray, steps: np.ndarray, hp: np.ndarray,
               active: np.ndarray) -> None:
    """``rates[:, b]`` (eta, eta_th, theta_open, eta_td) of every agent ``b`` with ``active[b]``
    at its clock: finished episodes, or learned steps with ``decay_per_step``."""
    h = hp[0]
    mode = h["decay_mode"]
    for b in range(rates.shape[1]):
        if not active[b]:
            continue
        clock = float(steps[b]) if h["decay_per_step"] else float(episode[b])
        rates[ETA, b] = decayed_value(h["eta"], h["eta_factor"], h["eta_time"], clock, mode)
        rates[ETA_TH, b] = decayed_value(h["eta_th"], h["eta_factor"], h["eta_time"], clock, mode)
        rates[THETA_OPEN, b] = decayed_value(h["theta_open"], h["theta_open_factor"],
                                             h["theta_open_time"], clock, mode)
        rates[ETA_TD, b] = decayed_value(h["eta_td"], h["eta_td_factor"], h["eta_td_time"], clock,
                                         mode)


@kernel
def fill_epsilon(eps: np.ndarray, episode: np.ndarray, steps: np.ndarray,
                 episode_steps: np.ndarray, hp: np.ndarray, active: np.ndarray) -> None:
    """``eps[b]`` of every agent ``b`` with ``active[b]`` at its clock: the step within the
    episode (``epsilon_restart``), learned steps (``epsilon_per_step``) or finished episodes."""
    h = hp[0]
    for b in range(eps.shape[0]):
        if not active[b]:
            continue
        if h["epsilon_restart"]:
            clock = float(episode_steps[b])
        elif h["epsilon_per_step"]:
            clock = float(steps[b])
        else:
            clock = float(episode[b])
        eps[b] = epsilon_value(h["epsilon_min"], h["epsilon_time"], clock, h["epsilon_mode"])


def decayed(v0: float, factor: float, decay_time: float, clock: np.ndarray,
            mode: str = "linear") -> np.ndarray:
    """:func:`decayed_value` for each entry of ``clock`` (an array of episode or step counts)."""
    code = mode_code(mode)
    return np.array([decayed_value(v0, factor, decay_time, float(c), code)
                     for c in np.asarray(clock, dtype=np.float64).ravel()])


def epsilon(epsilon_min: float, decay_time: float, clock: np.ndarray,
            mode: str = "linear") -> np.ndarray:
    """:func:`epsilon_value` for each entry of ``clock``."""
    code = mode_code(mode)
    return np.array([epsilon_value(epsilon_min, decay_time, float(c), code)
                     for c in np.asarray(clock, dtype=np.float64).ravel()])


@kernel
def advance_clocks(steps: np.ndarray, episode_steps: np.ndarray, ended: np.ndarray,
                   active: np.ndarray) -> None:
    """After a learned step of every agent ``b`` with ``active[b]``: one more step, and the step
    within the episode back to 0 where the episode ``ended``."""
    for b in range(steps.shape[0]):
        if active[b]:
            steps[b] += 1
            episode_steps[b] = 0 if ended[b] else episode_steps[b] + 1
