"""``feast-rl render``: a PNG of the first clustering layer from a checkpoint or a state message.

The source is a checkpoint ``.npz`` (``feast-rl train``'s per-seed files or the clustering node's
``checkpoint_path``) or a JSON file holding the ``data`` of one ``clustering_state`` message
(``ros2 topic echo --once --field data clustering_state > state.json``).  A fully connected layer
is drawn over two of its input dimensions: each neuron at its weight vector, a circle of its
threshold (the inputs it accepts, eq. 2), coloured by its win count.  With one WTA group per input
dimension each group is a row: the neurons' weights along the scaled input, their thresholds as
bars.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core.checkpoint import load_arrays
from ..files import read_text

STATE_BYTES = 64 * 1024**2


def first_layer(source: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(w (G, n, d), theta (G, n), wins (G, n)) of agent 0's first layer."""
    if source.suffix == ".npz":
        arrays, _ = load_arrays(source)
        if "layer0.w" not in arrays:
            raise ValueError(f"{source}: no clustering layers in this checkpoint")
        return arrays["layer0.w"][0], arrays["layer0.theta"][0], arrays["layer0.wins"][0]
    text = read_text(source, STATE_BYTES, ValueError, "clustering_state message (JSON) or .npz")
    try:
        doc = json.loads(text)
        if isinstance(doc, str):  # the echoed field may be the JSON string itself
            doc = json.loads(doc)
        layer = doc["layers"][0]
        g, n, d = layer["shape"]
        return (np.asarray(layer["w"], float).reshape(g, n, d),
                np.asarray(layer["theta"], float).reshape(g, n),
                np.asarray(layer["wins"], float).reshape(g, n))
    except (ValueError, RecursionError, KeyError, TypeError, IndexError) as exc:
        raise ValueError(f"{source}: not a clustering_state message ({type(exc).__name__}:"
                         f" {str(exc)[:120]})") from None


def render(source: Path, out: Path, dims: tuple[int, int] = (0, 1)) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    w, theta, wins = first_layer(source)
    g, n, d = w.shape
    colours = plt.cm.coolwarm(wins / max(1.0, float(wins.max())))
    fig, ax = plt.subplots(figsize=(6, 5 if d > 1 else 1 + 0.6 * g), dpi=120)
    if d > 1:
        i, j = dims
        if max(i, j) >= d:
            raise ValueError(f"--dims {i} {j}: the layer has {d} input dimensions")
        for k in range(n):
            ax.add_patch(Circle((w[0, k, i], w[0, k, j]), theta[0, k], fill=False,
                                color=colours[0, k], alpha=0.6))
        ax.scatter(w[0, :, i], w[0, :, j], c=colours[0], s=12)
        ax.set_xlabel(f"scaled input {i}")
        ax.set_ylabel(f"scaled input {j}")
        ax.set_aspect("equal")
    else:
        for grp in range(g):
            ax.hlines(np.full(n, grp), w[grp, :, 0] - theta[grp], w[grp, :, 0] + theta[grp],
                      colors=colours[grp], alpha=0.5)
            ax.scatter(w[grp, :, 0], np.full(n, grp), c=colours[grp], s=14)
        ax.set_yticks(range(g))
        ax.set_ylabel("input dimension (WTA group)")
        ax.set_xlabel("scaled input")
    ax.set_xlim(-0.1, 1.1)
    ax.set_title(f"first clustering layer: {g} group(s) x {n} neurons (colour: wins)", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
