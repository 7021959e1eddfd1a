"""Checks of a state loaded from a checkpoint, before any compiled kernel touches it.

A checkpoint's SHA-256 catches damage, not edits: a file can be rewritten with a valid checksum
and NaN weights, or an index that would make a compiled kernel write outside its arrays.  Every
array is checked here for its type, finiteness and range; a bad one raises ``ValueError`` naming
it, and the caller leaves its state as it was.
"""

from __future__ import annotations

import numpy as np


def check_shapes(targets: dict[str, np.ndarray], arrays: dict[str, np.ndarray]) -> None:
    """Every array of ``targets`` is in ``arrays`` with the same shape and kind of number."""
    for key, arr in targets.items():
        if key not in arrays:
            raise ValueError(f"checkpoint has no '{key}'")
        got = arrays[key]
        if got.shape != arr.shape:
            raise ValueError(f"checkpoint '{key}' has shape {got.shape}, this state needs"
                             f" {arr.shape} (another preset or batch size?)")
        if got.dtype.kind != arr.dtype.kind:
            raise ValueError(f"checkpoint '{key}' holds {got.dtype}, this state needs {arr.dtype}")


def _finite(arrays: dict[str, np.ndarray], key: str) -> None:
    a = arrays[key]
    if not np.isfinite(a).all():
        raise ValueError(f"checkpoint '{key}' contains NaN or infinity"
                         f" ({int((~np.isfinite(a)).sum())} of {a.size} values)")


def _within(arrays: dict[str, np.ndarray], key: str, low: float, high: float) -> None:
    a = arrays[key]
    if a.size and (a.min() < low or a.max() > high):
        raise ValueError(f"checkpoint '{key}' has values in [{a.min()}, {a.max()}], outside"
                         f" [{low}, {high}]")


def check_clustering_state(arrays: dict[str, np.ndarray], shapes: list[tuple[int, int, int]]) -> None:
    """Weights, thresholds and inputs finite, traces in [0, 1], winners inside their group."""
    _within(arrays, "episode", 0, 2**62)
    _within(arrays, "steps", 0, 2**62)
    for i, (_, n, _) in enumerate(shapes):
        for name in ("w", "theta", "x_trace", "x_trace_prev"):
            _finite(arrays, f"layer{i}.{name}")
        for name in ("trace", "trace_prev"):
            _finite(arrays, f"layer{i}.{name}")
            _within(arrays, f"layer{i}.{name}", 0.0, 1.0)
        _within(arrays, f"layer{i}.winner", 0, n - 1)
        _within(arrays, f"layer{i}.wins", 0, 2**62)


def check_actor_critic_state(arrays: dict[str, np.ndarray], n_hidden: int, n_actions: np.ndarray,
                             noise_block: int, live_cap: int) -> None:
    """Weights finite, traces in [0, 1], indices inside the hidden layer and the action groups,
    the live-trace list consistent with its inverse, the noise position inside its block."""
    for name in ("ac.w_v", "ac.w_a", "ac.noise"):
        _finite(arrays, name)
    for name in ("ac.c_c", "ac.c_a"):
        _finite(arrays, name)
        _within(arrays, name, 0.0, 1.0)
    _within(arrays, "ac.noise", 0.0, 1.0)
    for name in ("ac.episode", "ac.steps", "ac.episode_steps"):
        _within(arrays, name, 0, 2**62)
    _within(arrays, "ac.prev_j", 0, n_hidden - 1)
    _within(arrays, "ac.noise_pos", 0, noise_block)
    prev_a = arrays["ac.prev_a"]
    for k, n in enumerate(np.asarray(n_actions).tolist()):
        col = prev_a[:, k]
        if col.size and (col.min() < 0 or col.max() >= n):
            raise ValueError(f"checkpoint 'ac.prev_a' has an action outside [0, {n - 1}] in"
                             f" group {k}")
    _within(arrays, "ac.n_live", 0, live_cap)
    live, slot, n_live = arrays["ac.live"], arrays["ac.slot"], arrays["ac.n_live"]
    for b in range(len(n_live)):
        listed = live[b, :int(n_live[b])]
        if listed.size and (listed.min() < 0 or listed.max() >= n_hidden
                            or len(np.unique(listed)) != listed.size):
            raise ValueError(f"checkpoint 'ac.live' of agent {b} lists states outside the hidden"
                             f" layer of {n_hidden} or twice")
        expect = np.full(n_hidden, -1, dtype=np.int64)
        expect[listed] = np.arange(listed.size)
        if not np.array_equal(slot[b], expect):
            raise ValueError(f"checkpoint 'ac.slot' of agent {b} does not match 'ac.live'")
