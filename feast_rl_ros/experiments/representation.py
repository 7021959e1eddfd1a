"""How the clustering representation moves while the actor-critic learns on it.

Two numbers per agent every ``every`` episodes (``feast-rl experiment td_readings`` records them
for every run):

* **probe changes**: the share of a fixed probe set of observations whose last-layer winner
  changed since the previous look.  The probe set is the same for every run of an env: states a
  random policy visits from a fixed seed.  Near 0, the hidden states the actor-critic learns on
  are stable; high, they keep moving under it (what TD modulation does when it "collapses" a
  run);
* **active neurons**: last-layer neurons that won more than ``share`` (0.5 %) of the steps since
  the previous look, i.e. how many hidden states the actor-critic really uses.

Nothing here changes the agent: winners are computed by
:meth:`~feast_rl_ros.core.stages.ClusteringStage.winners`, a probe without learning.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np

PROBE_SEED = 20261215
"""Seed of the random-policy rollouts that make an env's probe set (not a seed of any run)."""


@cache
def probe_set(env_id: str, n: int = 1000, seed: int = PROBE_SEED) -> np.ndarray:
    """``n`` observations (n, D) a uniformly random policy visits in ``env_id``, from episodes
    seeded ``seed, seed + 1, ...``, taken evenly from the first ``20 n`` steps."""
    import gymnasium as gym

    env = gym.make(env_id)
    rng = np.random.default_rng(seed)
    seen: list[np.ndarray] = []
    episode = 0
    obs, _ = env.reset(seed=seed)
    while len(seen) < 20 * n:
        seen.append(np.asarray(obs, dtype=np.float64).ravel())
        obs, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        if term or trunc:
            episode += 1
            obs, _ = env.reset(seed=seed + episode)
    env.close()
    return np.stack(seen)[:: 20][:n]


class Probe:
    """Called after each finished episode of agent ``b`` (``probe(agent, b, episodes_done)``);
    records every ``every`` episodes.  :meth:`fresh` makes the recorder of one batch of seeds;
    :meth:`results` returns one dict per seed: ``{"seed", "episode": [...], "changed": [...],
    "active": [...]}``."""

    def __init__(self, probes: np.ndarray, every: int = 50, share: float = 0.005) -> None:
        self.probes = np.asarray(probes, dtype=np.float64)
        self.every = int(every)
        self.share = float(share)
        self.seeds: list[int] = []
        self._prev: dict[int, np.ndarray] = {}
        self._wins: dict[int, np.ndarray] = {}
        self._rows: dict[int, dict[str, list[float]]] = {}

    def fresh(self, seeds: list[int]) -> Probe:
        p = Probe(self.probes, self.every, self.share)
        p.seeds = [int(s) for s in seeds]
        return p

    def __call__(self, agent: Any, b: int, episodes_done: int) -> None:
        if episodes_done % self.every or not hasattr(agent, "clustering"):
            return
        cs = agent.clustering
        winners = cs.winners(self.probes, agent=b)
        prev = self._prev.get(b)
        changed = float((winners != prev).mean()) if prev is not None else float("nan")
        self._prev[b] = winners
        wins = cs.layers[-1].wins[b].reshape(-1).astype(np.float64)
        step_wins = wins - self._wins.get(b, 0.0)
        self._wins[b] = wins
        total = step_wins.sum()
        active = int((step_wins > self.share * total).sum()) if total > 0 else 0
        row = self._rows.setdefault(b, {"episode": [], "changed": [], "active": []})
        row["episode"].append(episodes_done)
        row["changed"].append(changed)
        row["active"].append(active)

    def results(self) -> list[dict[str, Any]]:
        return [{"seed": s, **self._rows.get(b, {"episode": [], "changed": [], "active": []})}
                for b, s in enumerate(self.seeds)]


def summary(diag: list[dict[str, Any]], after: int = 0) -> tuple[float, float]:
    """Mean probe-change share and mean active neurons over all seeds, looks after episode
    ``after``."""
    changed = [c for d in diag for e, c in zip(d["episode"], d["changed"], strict=True)
               if e > after and np.isfinite(c)]
    active = [a for d in diag for e, a in zip(d["episode"], d["active"], strict=True) if e > after]
    return (float(np.mean(changed)) if changed else float("nan"),
            float(np.mean(active)) if active else float("nan"))


def plot(runs: dict[str, tuple[np.ndarray, list[dict[str, Any]]]], path: Any, title: str,
         higher_is_better: bool) -> None:
    """For each named run (lengths (seeds, episodes), diagnostics): its best and its worst seed
    (by the mean length of its last half), episode length, probe changes and active neurons."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), dpi=110, sharex=True)
    for k, (name, (lengths, diag)) in enumerate(runs.items()):
        last = lengths[:, lengths.shape[1] // 2:].mean(axis=1)
        order = np.argsort(last)
        good, bad = (order[-1], order[0]) if higher_is_better else (order[0], order[-1])
        for which, style in ((good, "-"), (bad, ":")):
            label = f"{name}, {'good' if which == good else 'collapsing'} seed {diag[which]['seed']}"
            color = f"C{k}"
            w = max(1, min(50, lengths.shape[1] // 10))
            smooth = np.convolve(lengths[which], np.ones(w) / w, mode="valid")
            axes[0].plot(np.arange(w - 1, lengths.shape[1]), smooth, style, color=color, label=label)
            axes[1].plot(diag[which]["episode"], diag[which]["changed"], style, color=color)
            axes[2].plot(diag[which]["episode"], diag[which]["active"], style, color=color)
    axes[0].set_ylabel("episode length\n(50-episode mean)")
    axes[1].set_ylabel("probe states whose\nwinner changed")
    axes[2].set_ylabel("neurons winning\n> 0.5 % of steps")
    axes[2].set_xlabel("episode")
    axes[0].legend(fontsize=6)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
