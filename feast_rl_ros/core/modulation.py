"""TD-error modulation of the clustering layers through neuron traces (paper eqs. 13-14).

After the actor-critic layer broadcasts the TD error ``delta`` (eq. 10), every clustering layer
moves each neuron with a trace ``c_i`` at or above ``td_trace_floor`` as the unsupervised rule
would, scaled by ``eta_td * |delta| * c_i``:

* ``theta_i += eta_td * (v_i - theta_i) * |delta| * c_i``  (eq. 13)
* ``w_i += eta_td * (x - w_i) * |delta| * c_i``             (eq. 14)

so neurons gather where the absolute TD error is high.  The open points, each a setting of
:class:`~feast_rl_ros.core.clustering.ClusteringConfig` read here through the settings record:

* which ``x`` (and so which ``v_i``) a neuron whose trace was set some steps ago uses:
  ``td_input="stored"``, the input that set its trace (the "recent feature representation" the
  text says is retained), or ``"current"``, the latest input;
* which traces: ``td_timing="after"``, the traces after the new observation's winner set its
  own (c_i(t+1)), or ``"before"``, as they stood at t (eqs. 11-12 use the synaptic traces so);
* for how long: traces below ``td_trace_floor`` are not modulated;
* ``td_clip`` caps the factor at 1, so one large TD error moves a neuron at most onto its target.
"""

from __future__ import annotations

import numpy as np

from ._jit import kernel


@kernel
def td_modulate(w: np.ndarray, theta: np.ndarray, trace: np.ndarray, x_trace: np.ndarray,
                trace_prev: np.ndarray, x_trace_prev: np.ndarray, x: np.ndarray,
                delta: np.ndarray, eta_td: np.ndarray, hp: np.ndarray, active: np.ndarray) -> None:
    """Apply eqs. (13)-(14) in place to every neuron of every group of agents with ``active[b]``.

    ``x``: (B, G, d) the latest input (used with ``td_input: current``); ``delta``: (B,) TD
    error; ``eta_td``: (B,) each agent's scheduled rate; ``hp``: the settings record.
    """
    h = hp[0]
    if not h["update"]:
        return
    before = h["td_before"]
    use_stored = h["td_stored"]
    clip = h["td_clip"]
    floor = h["td_floor"]
    n_batch, n_groups, n_neurons, dim = w.shape
    for b in range(n_batch):
        if not active[b]:
            continue
        s = eta_td[b] * abs(delta[b])
        if s == 0.0:
            continue
        for g in range(n_groups):
            for i in range(n_neurons):
                c = trace_prev[b, g, i] if before else trace[b, g, i]
                if c < floor or c <= 0.0:
                    continue
                f = s * c
                if clip and f > 1.0:
                    f = 1.0
                acc = 0.0
                for k in range(dim):
                    if use_stored:
                        ref = x_trace_prev[b, g, i, k] if before else x_trace[b, g, i, k]
                    else:
                        ref = x[b, g, k]
                    diff = ref - w[b, g, i, k]
                    acc += diff * diff
                v = np.sqrt(acc)
                theta[b, g, i] += f * (v - theta[b, g, i])  # eq. (13)
                for k in range(dim):
                    if use_stored:
                        ref = x_trace_prev[b, g, i, k] if before else x_trace[b, g, i, k]
                    else:
                        ref = x[b, g, k]
                    w[b, g, i, k] += f * (ref - w[b, g, i, k])  # eq. (14)
