"""TD-error modulation of the clustering layers through neuron traces (paper eqs. 13-14).

After the actor-critic layer broadcasts the TD error ``delta`` (eq. 10), every clustering layer
moves each neuron with a trace ``c_i > 0`` as the unsupervised rule would, scaled by
``eta_td * |delta| * c_i``:

* ``theta_i += eta_td * (v_i - theta_i) * |delta| * c_i``  (eq. 13)
* ``w_i += eta_td * (x - w_i) * |delta| * c_i``             (eq. 14)

so neurons gather where the absolute TD error is high.  Which ``x`` (and so which ``v_i``) a
neuron whose trace was set some steps ago should use is not said; ``td_input="stored"`` uses the
input that set its trace (the "recent feature representation" the text says is retained) and
``"current"`` the latest input.  With ``td_clip`` the factor is capped at 1, so one large TD error
moves a neuron at most onto its target.
"""

from __future__ import annotations

import numpy as np

from ._jit import kernel

TRACE_FLOOR = 1e-6
"""Traces below this are treated as zero (they would move a neuron by less than 1e-6 of a step)."""


@kernel
def td_modulate(w: np.ndarray, theta: np.ndarray, trace: np.ndarray, x_trace: np.ndarray,
                x: np.ndarray, delta: np.ndarray, eta_td: np.ndarray, use_stored: bool, clip: bool,
                active: np.ndarray) -> None:
    """Apply eqs. (13)-(14) in place to every neuron of every group of agents with ``active[b]``.

    ``x``: (B, G, d) the latest input (used when ``use_stored`` is false); ``delta``: (B,) TD error;
    ``eta_td``: (B,) each agent's scheduled rate.
    """
    n_batch, n_groups, n_neurons, dim = w.shape
    for b in range(n_batch):
        if not active[b]:
            continue
        s = eta_td[b] * abs(delta[b])
        if s == 0.0:
            continue
        for g in range(n_groups):
            for i in range(n_neurons):
                c = trace[b, g, i]
                if c < TRACE_FLOOR:
                    continue
                f = s * c
                if clip and f > 1.0:
                    f = 1.0
                acc = 0.0
                for k in range(dim):
                    ref = x_trace[b, g, i, k] if use_stored else x[b, g, k]
                    diff = ref - w[b, g, i, k]
                    acc += diff * diff
                v = np.sqrt(acc)
                theta[b, g, i] += f * (v - theta[b, g, i])  # eq. (13)
                for k in range(dim):
                    ref = x_trace[b, g, i, k] if use_stored else x[b, g, k]
                    w[b, g, i, k] += f * (ref - w[b, g, i, k])  # eq. (14)
