"""Learning-curve figures in the paper's style (Figs. 8-10): mean over runs, best run dotted,
one standard deviation shaded."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or y.shape[-1] < window:
        return y
    kernel = np.ones(window) / window
    return np.apply_along_axis(lambda r: np.convolve(r, kernel, mode="valid"), -1, y)


def best_run(lengths: np.ndarray, higher_is_better: bool) -> int:
    """Index of the run with the best mean latency."""
    means = lengths.mean(axis=1)
    return int(np.argmax(means) if higher_is_better else np.argmin(means))


def learning_curves(curves: Mapping[str, np.ndarray], path: Path, title: str,
                    higher_is_better: bool, window: int = 10, ylabel: str = "latency (steps)"
                    ) -> Path:
    """One line per algorithm: ``curves[name]`` is a (runs, episodes) array of episode lengths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    for i, (name, m) in enumerate(curves.items()):
        colour = f"C{i}"
        mean, std = _smooth(m.mean(axis=0), window), _smooth(m.std(axis=0), window)
        x = np.arange(mean.size) + (window - 1 if m.shape[1] >= window else 0)
        ax.plot(x, mean, color=colour, label=f"{name} (mean of {m.shape[0]})")
        ax.fill_between(x, mean - std, mean + std, color=colour, alpha=0.2, linewidth=0)
        if m.shape[0] > 1:
            best = _smooth(m[best_run(m, higher_is_better)], window)
            ax.plot(x, best, color=colour, linestyle=":", label=f"{name} (best run)")
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    ax.set_title(title + (f" ({window}-episode moving average)" if window > 1 else ""))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
