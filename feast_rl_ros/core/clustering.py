"""Clustering layers with adaptive selection thresholds (paper section 2.1, eqs. 1-6).

Equation numbers here and in every docstring of this package count the displayed equations of
the paper's LaTeX source in order: (1) v_i, (2) WTA, (3)-(6) threshold and weight adaptation,
(7) action selection, (8)-(9) actor and critic trace decay, (10) TD error, (11)-(12) critic and
actor updates, (13)-(14) TD modulation.

A *layer* is ``G`` winner-take-all groups of ``n`` neurons.  Every group sees a ``d``-dimensional
input: the whole observation (configuration (a), one group, ``d = D``), one scalar of it
(configuration (b), ``G = D`` groups, ``d = 1``), or the multi-hot output of the previous layer (a
hidden layer, one group, ``d = G_prev * n_prev``).  All arrays carry a leading batch axis ``B``
over independent agents, so one call steps ten seeds at once.

For every group, at every step (eqs. 1-6):

* ``v_i = ||w_i - x||`` (eq. 1); neuron ``i`` is *eligible* when ``v_i < theta_i``;
* the eligible neuron of least ``v`` wins (eq. 2) and adapts:
  ``theta_i += eta_th * (v_i - theta_i)`` (eqs. 3, 5), ``w_i += eta * (x - w_i)`` (eqs. 4, 6);
* if no neuron is eligible, the overall nearest neuron spikes without adapting, and every
  threshold of the group (or, with ``theta_open_scope: layer``, of the layer) grows by
  ``theta_open``.

The neuron traces used by the TD modulation (eqs. 13-14, :mod:`feast_rl_ros.core.modulation`)
are decayed and set here, because "eligible" is decided here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._jit import kernel
from .params import ParamError, param


@dataclass
class ClusteringConfig:
    """Hyperparameters of the clustering layers (Table 3 and the readings of the open points).

    Names follow the paper: ``eta`` (eq. 4), ``eta_th`` (eq. 3), ``theta_open``, ``eta_td``
    (eqs. 13-14), ``tau_i`` (the neuron trace time constant of eqs. 13-14).
    """

    n_neurons: list = param([100], "neurons per WTA group, one entry per layer (Table 3: first and"
                            " second clustering layer)", low=1, high=100000, live=False)
    per_dimension: bool = param(False, "first layer: one WTA group per input dimension (configuration"
                                " (b) of Fig. 5) instead of one fully connected group (a)", live=False)
    obs_low: list = param([], "lower bound of each observation dimension, mapped to 0 (empty: inputs"
                          " are already scaled)", live=False)
    obs_high: list = param([], "upper bound of each observation dimension, mapped to 1", live=False)
    clip_obs: bool = param(True, "clip scaled observations to [0, 1]")
    eta: float = param(1e-3, "weight learning rate eta (eq. 4)", low=0.0, high=1.0)
    eta_th: float = param(-1.0, "threshold learning rate eta_th (eq. 3); negative: equal to eta"
                          " (not given in Table 3)", low=-1.0, high=1.0)
    eta_decay_factor: float = param(1.0, "eta (and eta_th) reach eta * factor after eta_decay_episodes"
                                    " (Table 3)", low=0.0, high=1.0)
    eta_decay_episodes: float = param(100.0, "eta decay time in episodes (Table 3)", low=0.0, high=1e9)
    theta_open: float = param(1e-2, "threshold increase when no neuron of a group is eligible",
                              low=0.0, high=100.0)
    theta_open_decay_factor: float = param(1.0, "theta_open decay factor (Table 3)", low=0.0, high=1.0)
    theta_open_decay_episodes: float = param(100.0, "theta_open decay time in episodes (Table 3)",
                                             low=0.0, high=1e9)
    decay_mode: str = param("linear", "how eta, theta_open and eta_td move from their start to their"
                            " decayed value: a straight line, geometrically, or in one step at the"
                            " decay time (core/schedules.py)",
                            choices=("linear", "exponential", "step"))
    decay_unit: str = param("episode", "the clock of those decays: finished episodes (Table 3's '# of"
                            " episodes'), or learned steps (the decay times then count steps)",
                            choices=("episode", "step"))
    eta_td: float = param(1e-2, "TD-modulation rate eta_td (eqs. 13-14); 0 disables TD modulation",
                          low=0.0, high=100.0)
    eta_td_decay_factor: float = param(1.0, "eta_td reaches eta_td * factor after eta_td_decay_episodes"
                                       " (not in Table 3; 1 = constant, the text)", low=0.0, high=1.0)
    eta_td_decay_episodes: float = param(100.0, "eta_td decay time in episodes", low=0.0, high=1e9)
    theta_open_scope: str = param("group", "when no neuron of a WTA group is eligible, the thresholds"
                                  " of that group open (the eq. 2 text: 'all neurons within the"
                                  " group'), or of every neuron of the layer, once per step (the"
                                  " Fig. 4 text: 'all neurons in the layer')",
                                  choices=("group", "layer"))
    tau_i: float = param(10.0, "neuron trace time constant tau_i (eqs. 13-14; not given in Table 3)",
                         low=1.0, high=1e9)
    winner_rule: str = param("eligible", "eq. 2: the nearest *eligible* neuron spikes (the text), or the"
                             " nearest neuron spikes and adapts only when it is eligible (eq. 2 as"
                             " written, a minimum over all neurons)", choices=("eligible", "nearest"))
    trace_on: str = param("winner", "which neurons get their trace set to 1: the eligible winner only,"
                          " or every eligible neuron", choices=("winner", "eligible"))
    td_input: str = param("stored", "input x used by the TD terms of eqs. 13-14: 'stored' is the input"
                          " that set the neuron's trace, 'current' the latest input",
                          choices=("stored", "current"))
    td_layers: str = param("all", "which clustering layers the TD error modulates: every layer (the"
                           " text) or only the last one, whose winner the actor-critic sees",
                           choices=("all", "last"))
    td_clip: bool = param(True, "clip eta_td * |delta| * c_i at 1 so a large TD error cannot"
                          " overshoot the target")
    td_timing: str = param("after", "which neuron traces eqs. 13-14 use for the TD error of the"
                           " transition t -> t+1: 'after' the new observation's winner set its trace"
                           " (c_i(t+1)), or 'before' (c_i(t), as eqs. 11-12 use the synaptic traces)",
                           choices=("after", "before"))
    td_trace_floor: float = param(1e-6, "neuron traces below this are not modulated (eqs. 13-14):"
                                  " 1e-6 keeps each spike modulated for ~130 steps at tau_i = 10,"
                                  " 0.5 for ~7", low=0.0, high=1.0)
    theta_init: float = param(0.0, "initial thresholds are drawn uniformly from [0, theta_init] (0: all"
                              " thresholds start at 0)", low=0.0, high=1e6, live=False)
    theta_init_mode: str = param("absolute", "theta_init as a distance ('absolute'), or as a share of"
                                 " the layer's input diameter ('diameter': sqrt(d) for scaled inputs"
                                 " in [0, 1]^d, sqrt(2 G) for the multi-hot code of G groups)",
                                 choices=("absolute", "diameter"), live=False)
    w_init: str = param("uniform", "initial weights: uniform in [0, 1] of the scaled input, or all at"
                        " its centre 0.5", choices=("uniform", "center"), live=False)
    hidden_w_init: float = param(-1.0, "hidden-layer initial weights are uniform in [0, hidden_w_init];"
                                 " negative: 1 / neurons-per-group of the previous layer", low=-1.0,
                                 high=1.0, live=False)
    plasticity: bool = param(True, "the unsupervised plasticity of eqs. (3)-(6); false freezes weights"
                             " and thresholds (the 'static clusters' ablation; was 'learn')")
    seed: int = param(0, "seed of the initial weights and thresholds", low=0, high=2**31 - 1,
                      live=False)

    def validate(self) -> None:
        if not self.n_neurons:
            raise ParamError("'n_neurons' needs at least one layer")
        if self.per_dimension and len(self.n_neurons) < 2:
            raise ParamError("'per_dimension' gives one winner per input dimension; it needs a hidden"
                             " layer after it ('n_neurons' with two entries, e.g. [20, 20])")
        if len(self.obs_low) != len(self.obs_high):
            raise ParamError(f"'obs_low' has {len(self.obs_low)} values but 'obs_high' has"
                             f" {len(self.obs_high)}")
        for i, (lo, hi) in enumerate(zip(self.obs_low, self.obs_high, strict=True)):
            if not hi > lo:
                raise ParamError(f"'obs_high'[{i}] = {hi} must be greater than 'obs_low'[{i}] = {lo}")

    def eta_th_value(self) -> float:
        """``eta_th``, which the paper does not list: equal to ``eta`` unless set."""
        return self.eta if self.eta_th < 0 else self.eta_th


class LayerState(NamedTuple):
    """State of one clustering layer, batch axis first.

    ``w``: (B, G, n, d) weights; ``theta``: (B, G, n) thresholds; ``trace``: (B, G, n) neuron
    traces c_i; ``x_trace``: (B, G, n, d) the input present when each trace was last set (the
    "stored" reading of eqs. 13-14); ``wins``: (B, G, n) spike counts; ``winner``: (B, G) the
    latest winner of each group; ``eligible``: (B, G) whether it was eligible; ``trace_prev``,
    ``x_trace_prev``: ``trace`` and ``x_trace`` as they stood before the latest step (read by
    eqs. 13-14 with ``td_timing: before``; kept only then).
    """

    w: np.ndarray
    theta: np.ndarray
    trace: np.ndarray
    x_trace: np.ndarray
    wins: np.ndarray
    winner: np.ndarray
    eligible: np.ndarray
    trace_prev: np.ndarray
    x_trace_prev: np.ndarray


def init_layer(rng: np.random.Generator, batch: int, groups: int, neurons: int, dim: int,
               w_high: float, theta_init: float, center: bool = False) -> LayerState:
    """A layer with weights uniform in [0, w_high] (or all at ``w_high / 2``) and thresholds
    uniform in [0, theta_init] (the paper: "initialized with random weights and thresholds")."""
    if center:
        w = np.full((batch, groups, neurons, dim), 0.5 * w_high)
    else:
        w = rng.uniform(0.0, w_high, size=(batch, groups, neurons, dim))
    theta = rng.uniform(0.0, theta_init, size=(batch, groups, neurons)) if theta_init > 0 else \
        np.zeros((batch, groups, neurons))
    return LayerState(
        w=w, theta=theta, trace=np.zeros((batch, groups, neurons)), x_trace=w.copy(),
        wins=np.zeros((batch, groups, neurons), dtype=np.int64),
        winner=np.zeros((batch, groups), dtype=np.int64),
        eligible=np.zeros((batch, groups), dtype=np.bool_),
        trace_prev=np.zeros((batch, groups, neurons)), x_trace_prev=w.copy(),
    )


@kernel
def layer_step(w: np.ndarray, theta: np.ndarray, trace: np.ndarray, x_trace: np.ndarray,
               wins: np.ndarray, winner: np.ndarray, eligible: np.ndarray,
               trace_prev: np.ndarray, x_trace_prev: np.ndarray, x: np.ndarray,
               eta: np.ndarray, eta_th: np.ndarray, theta_open: np.ndarray, hp: np.ndarray,
               active: np.ndarray) -> None:
    """One step of a clustering layer for every agent ``b`` with ``active[b]`` (eqs. 1-6), in place.

    ``x``: (B, G, d) the input of every group; ``eta``, ``eta_th``, ``theta_open``: (B,) the
    scheduled rates of each agent; ``hp``: the settings record (:data:`~feast_rl_ros.core.hyper.HYPER`).
    Writes ``winner`` and ``eligible``; decays every neuron trace by ``c -= c / tau_i`` and sets
    the trace of the eligible winner (or of every eligible neuron) to 1, remembering its input in
    ``x_trace`` (with ``td_before``, first keeping both as they stood in ``trace_prev`` and
    ``x_trace_prev``).

    ``nearest_wins`` selects the reading of eq. 2 in which the overall nearest neuron always
    spikes and adapts only if it is itself eligible (otherwise the group's thresholds open),
    instead of the nearest among the eligible neurons.  ``open_layer``: a group without an
    eligible neuron opens the thresholds of every neuron of the layer instead of its own group's,
    once per step however many groups had none, after every group has chosen its winner.  With
    ``update`` false (learning off) only ``winner`` and ``eligible`` are written.
    """
    h = hp[0]
    update = h["update"]
    plastic = h["plasticity"] and update
    trace_all_eligible = h["trace_on_eligible"]
    nearest_wins = h["nearest_wins"]
    open_layer = h["open_layer"]
    snapshot = h["td_before"] and h["td_on"] and update
    snapshot_x = snapshot and h["td_stored"]
    n_batch, n_groups, n_neurons, dim = w.shape
    keep = 1.0 - h["inv_tau_i"]
    for b in range(n_batch):
        if not active[b]:
            continue
        closed = False  # some group had no eligible neuron (read with open_layer)
        for g in range(n_groups):
            best_all = 0
            v_all = np.inf
            best_el = -1
            v_el = np.inf
            for i in range(n_neurons):
                if snapshot:
                    trace_prev[b, g, i] = trace[b, g, i]
                if snapshot_x:
                    for k in range(dim):
                        x_trace_prev[b, g, i, k] = x_trace[b, g, i, k]
                if update:
                    trace[b, g, i] *= keep
                acc = 0.0
                for k in range(dim):
                    diff = w[b, g, i, k] - x[b, g, k]
                    acc += diff * diff
                v = np.sqrt(acc)  # eq. (1)
                if v < v_all:
                    v_all = v
                    best_all = i
                if v < theta[b, g, i]:  # eligible (eq. 2)
                    if trace_all_eligible and update:
                        trace[b, g, i] = 1.0
                        for k in range(dim):
                            x_trace[b, g, i, k] = x[b, g, k]
                    if v < v_el:
                        v_el = v
                        best_el = i
            if nearest_wins and best_el != best_all:
                best_el = -1  # the nearest neuron is not eligible: nobody adapts
            if best_el >= 0:  # eq. (2): least v among the eligible
                i = best_el
                winner[b, g] = i
                eligible[b, g] = True
                if update and not trace_all_eligible:
                    trace[b, g, i] = 1.0
                    for k in range(dim):
                        x_trace[b, g, i, k] = x[b, g, k]
                if plastic:
                    theta[b, g, i] += eta_th[b] * (v_el - theta[b, g, i])  # eqs. (3), (5)
                    for k in range(dim):
                        w[b, g, i, k] += eta[b] * (x[b, g, k] - w[b, g, i, k])  # eqs. (4), (6)
            else:  # nobody eligible: nearest spikes unadapted, thresholds open
                winner[b, g] = best_all
                eligible[b, g] = False
                if plastic:
                    if open_layer:
                        closed = True
                    else:
                        for i in range(n_neurons):
                            theta[b, g, i] += theta_open[b]
            if update:
                wins[b, g, winner[b, g]] += 1
        if closed:  # open_layer: every threshold of the layer, once
            for g in range(n_groups):
                for i in range(n_neurons):
                    theta[b, g, i] += theta_open[b]


def probe_winners(w: np.ndarray, theta: np.ndarray, x: np.ndarray, nearest_wins: bool
                  ) -> np.ndarray:
    """The winner of one WTA group (eqs. 1-2) for each of ``P`` inputs, without learning.

    ``w``: (n, d) weights, ``theta``: (n,) thresholds, ``x``: (P, d).  The same rule as
    :func:`layer_step` (tested to agree), vectorized over the inputs: the eligible neuron of
    least distance, or the nearest neuron when none is eligible.
    """
    v = np.sqrt(((w[None, :, :] - x[:, None, :]) ** 2).sum(axis=2))  # eq. (1), (P, n)
    nearest = v.argmin(axis=1)
    masked = np.where(v < theta[None, :], v, np.inf)
    best_el = masked.argmin(axis=1)
    has_el = np.isfinite(masked[np.arange(len(x)), best_el])
    if nearest_wins:
        return nearest
    return np.where(has_el, best_el, nearest)


@kernel
def multi_hot(winner: np.ndarray, n_neurons: int, out: np.ndarray) -> None:
    """The multi-hot binary vector of a layer's winners, (B, G) -> out (B, 1, G * n), in place
    (the input of the hidden clustering layer, section 2.1)."""
    n_batch, n_groups = winner.shape
    for b in range(n_batch):
        for j in range(out.shape[2]):
            out[b, 0, j] = 0.0
        for g in range(n_groups):
            out[b, 0, g * n_neurons + winner[b, g]] = 1.0


def scale_observation(x: np.ndarray, low: np.ndarray | None, high: np.ndarray | None,
                      clip: bool) -> np.ndarray:
    """Map each observation dimension from [low, high] to [0, 1] (the paper's "normalized"
    inputs); ``low is None`` passes ``x`` through."""
    if low is None:
        return x
    z = (x - low) / (high - low)
    return np.clip(z, 0.0, 1.0) if clip else z
