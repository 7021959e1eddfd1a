"""Per-episode schedules of the learning rates, threshold opening and exploration (Table 3).

Table 3 gives, for eta and theta_open, a *decay factor* and a *decay time* in episodes, and for
epsilon a *decay time* from 1 down to epsilon_min.  The paper does not say how the value moves in
between; two readings are offered (``decay_mode``):

* ``"linear"`` (default): the value goes in a straight line from ``v0`` at episode 0 to
  ``v0 * factor`` at episode ``decay_episodes`` and stays there.
* ``"exponential"``: geometric interpolation, ``v0 * factor ** (e / decay_episodes)``, also held
  at ``v0 * factor`` after ``decay_episodes``.

Schedules advance once per finished episode (never per step), for every agent of a batch on its
own episode count, and epsilon is never restarted at the start of an episode.
"""

from __future__ import annotations

import numpy as np


def decayed(v0: float, factor: float, decay_episodes: float, episode: np.ndarray,
            mode: str = "linear") -> np.ndarray:
    """``v0`` decayed to ``v0 * factor`` over ``decay_episodes`` episodes (Table 3 "decay factor",
    "decay time"); ``episode`` is each agent's count of finished episodes."""
    episode = np.asarray(episode, dtype=np.float64)
    # no decay time: the decayed value from the start
    frac = np.ones_like(episode) if decay_episodes <= 0 else np.minimum(episode / decay_episodes, 1.0)
    if mode == "linear":
        return v0 * (1.0 - (1.0 - factor) * frac)
    if mode == "exponential":
        if factor <= 0.0:
            return np.where(frac >= 1.0, 0.0, v0 * np.exp(np.log(1e-300) * frac))
        return v0 * factor ** frac
    raise ValueError(f"unknown decay mode {mode!r}")


def epsilon(epsilon_min: float, decay_episodes: float, episode: np.ndarray,
            mode: str = "linear") -> np.ndarray:
    """Exploration probability of eq. (6): 1 at the first episode, ``epsilon_min`` after
    ``decay_episodes`` episodes."""
    if epsilon_min <= 0.0 and mode == "exponential":
        mode = "linear"
    return decayed(1.0, epsilon_min, decay_episodes, episode, mode)
