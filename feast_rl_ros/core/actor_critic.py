"""Tabular actor-critic with eligibility traces on the winner spikes (paper section 2.2,
eqs. 7-12).

The hidden state is the index ``j`` of the neuron that won the last clustering layer.  For each
action group ``k`` (independent WTA groups of action neurons, e.g. the components of a
MultiDiscrete action):

* action: ``argmax_i w_a[k, i, j]`` with probability ``1 - epsilon``, else uniform (eq. 7);
  ties are broken uniformly at random;
* traces decay ``c_c -= c_c / tau_c`` and ``c_a -= c_a / tau_a`` (eqs. 8-9); ``c_c[j] = 1`` and
  ``c_a[k, i, j] = 1`` when action neuron ``i`` and hidden neuron ``j`` fire together;
* TD error ``delta = r + gamma V(t+1) - V(t)`` (eq. 10), with ``V(t+1) = 0`` after a true
  terminal state (gymnasium's ``terminated``) but bootstrapped after a time-limit truncation;
* ``w_v += c_c * eta_c * delta`` (eq. 11) and ``w_a += c_a * eta_a * delta`` (eq. 12).

Order within a step: the TD error of the transition that just ended uses the traces as they stood
(set at the previous step, decayed before), then traces decay, then the new action's traces are
set.  With ``tau = 1`` a trace lives for exactly one update (one-step actor-critic).  Traces are
cleared when an episode ends.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._jit import kernel
from .params import param


@dataclass
class ActorCriticConfig:
    """Hyperparameters of the actor-critic layer (Table 3)."""

    gamma: float = param(0.95, "discount factor gamma (eq. 10)", low=0.0, high=1.0)
    actor_lr: float = param(0.1, "actor learning rate eta_a (eq. 12)", low=0.0, high=10.0)
    critic_lr: float = param(0.1, "critic learning rate eta_c (eq. 11)", low=0.0, high=10.0)
    tau_a: float = param(50.0, "actor trace time constant tau_a (eq. 9)", low=1.0, high=1e9)
    tau_c: float = param(10.0, "critic trace time constant tau_c (eq. 8)", low=1.0, high=1e9)
    trace_gamma: bool = param(False, "also multiply the traces by gamma at every step (the TAC text's"
                              " reading; eqs. 8-9 of the proposed model have no gamma)")
    epsilon_min: float = param(0.01, "final exploration probability (eq. 7)", low=0.0, high=1.0)
    epsilon_decay_episodes: float = param(500.0, "episodes over which epsilon falls from 1 to"
                                          " epsilon_min", low=0.0, high=1e9)
    epsilon_decay_mode: str = param("linear", "shape of the epsilon decay (as decay_mode)",
                                    choices=("linear", "exponential", "step"))
    epsilon_decay_unit: str = param("episode", "the clock of the epsilon decay: finished episodes, or"
                                    " learned steps (epsilon_decay_episodes then counts steps)",
                                    choices=("episode", "step"))
    epsilon_restart: str = param("run", "'run': one epsilon schedule over the whole run; 'episode':"
                                 " epsilon is 1 at every episode's first step and decays over that"
                                 " episode's steps (epsilon_decay_episodes counts steps; the unit is"
                                 " then not used)", choices=("run", "episode"))
    init_value: float = param(0.0, "initial critic weights w_v", low=-1e6, high=1e6, live=False)
    seed: int = param(0, "seed of the exploration noise", low=0, high=2**31 - 1, live=False)


class ActorCriticState(NamedTuple):
    """State of the actor-critic layer, batch axis first.

    ``w_v``, ``c_c``: (B, H) critic weights and traces; ``w_a``, ``c_a``: (B, K, A, H) actor weights
    and traces for ``K`` action groups of up to ``A`` actions over ``H`` hidden neurons;
    ``prev_j`` (B,) and ``prev_a`` (B, K): the hidden neuron and actions of the previous step;
    ``has_prev`` (B,): whether a transition is open (false at an episode start); ``live`` (B, C),
    ``n_live`` (B,), ``slot`` (B, H): the hidden states whose traces are nonzero.
    """

    w_v: np.ndarray
    c_c: np.ndarray
    w_a: np.ndarray
    c_a: np.ndarray
    prev_j: np.ndarray
    prev_a: np.ndarray
    has_prev: np.ndarray
    live: np.ndarray
    n_live: np.ndarray
    slot: np.ndarray


def init_actor_critic(batch: int, hidden: int, n_actions: np.ndarray, init_value: float = 0.0
                      ) -> ActorCriticState:
    """Zero actor weights and traces, critic weights at ``init_value``."""
    groups, amax = len(n_actions), int(np.max(n_actions))
    return ActorCriticState(
        w_v=np.full((batch, hidden), float(init_value)), c_c=np.zeros((batch, hidden)),
        w_a=np.zeros((batch, groups, amax, hidden)), c_a=np.zeros((batch, groups, amax, hidden)),
        prev_j=np.zeros(batch, dtype=np.int64), prev_a=np.zeros((batch, groups), dtype=np.int64),
        has_prev=np.zeros(batch, dtype=np.bool_),
        live=np.zeros((batch, min(hidden, LIVE_CAP)), dtype=np.int64),
        n_live=np.zeros(batch, dtype=np.int64), slot=np.full((batch, hidden), -1, dtype=np.int64),
    )


TRACE_FLOOR = 1e-6
"""Traces that fell below this are dropped (set to 0), so a step costs O(recently visited states),
not O(all states): the TAC baseline has up to 10^6 of them."""
LIVE_CAP = 4096
"""Most hidden states with a live trace per agent; when full, the weakest trace is dropped."""


@kernel
def ac_step(w_v: np.ndarray, c_c: np.ndarray, w_a: np.ndarray, c_a: np.ndarray,
            prev_j: np.ndarray, prev_a: np.ndarray, has_prev: np.ndarray, live: np.ndarray,
            n_live: np.ndarray, slot: np.ndarray, j: np.ndarray,
            reward: np.ndarray, terminated: np.ndarray, ended: np.ndarray, hp: np.ndarray,
            eps: np.ndarray, n_actions: np.ndarray, u: np.ndarray, active: np.ndarray,
            delta_out: np.ndarray, action_out: np.ndarray) -> None:
    """One actor-critic step for every agent ``b`` with ``active[b]`` (eqs. 7-12), in place.

    ``j``: (B,) winner of the last clustering layer for the new observation; ``reward``: (B,)
    reward of the transition into it; ``terminated``: true terminal state (``V = 0``); ``ended``:
    terminated or truncated (no action is chosen, traces are cleared).  ``hp``: the settings
    record (gamma, eta_c, eta_a, 1/tau_c, 1/tau_a, trace_gamma, update); ``eps``: (B,) epsilon;
    ``u``: (B, K, 2) uniform draws for exploration and tie-breaking.  Writes ``delta_out`` (B,)
    and ``action_out`` (B, K) (-1 when ``ended``).  ``live[b, :n_live[b]]`` lists the hidden
    states with a nonzero trace (``slot`` is the inverse).

    With ``update`` false (learning off) the TD error is computed but nothing is learned: weights
    and traces stay as they are and the action is greedy; only the open transition
    (``prev_j``, ``prev_a``, ``has_prev``) follows the steps.
    """
    h = hp[0]
    gamma = h["gamma"]
    eta_c = h["eta_c"]
    eta_a = h["eta_a"]
    update = h["update"]
    n_batch, n_groups, amax, _ = w_a.shape
    cap = live.shape[1]
    keep_c = 1.0 - h["inv_tau_c"]
    keep_a = 1.0 - h["inv_tau_a"]
    if h["trace_gamma"]:
        keep_c *= gamma
        keep_a *= gamma
    for b in range(n_batch):
        if not active[b]:
            continue
        jb = j[b]
        delta = 0.0
        if has_prev[b]:
            v_next = 0.0 if terminated[b] else w_v[b, jb]
            delta = reward[b] + gamma * v_next - w_v[b, prev_j[b]]  # eq. (10)
            s = 0
            while update and s < n_live[b]:
                h_s = live[b, s]
                w_v[b, h_s] += c_c[b, h_s] * eta_c * delta  # eq. (11)
                c_c[b, h_s] *= keep_c  # eq. (8)
                strongest = c_c[b, h_s]
                for k in range(n_groups):
                    for i in range(amax):
                        w_a[b, k, i, h_s] += c_a[b, k, i, h_s] * eta_a * delta  # eq. (12)
                        c_a[b, k, i, h_s] *= keep_a  # eq. (9)
                        strongest = max(strongest, c_a[b, k, i, h_s])
                if strongest < TRACE_FLOOR:  # drop a dead trace: swap-remove from the live list
                    _drop(c_c, c_a, live, n_live, slot, b, s)
                else:
                    s += 1
        delta_out[b] = delta
        if ended[b]:
            while update and n_live[b] > 0:
                _drop(c_c, c_a, live, n_live, slot, b, 0)
            for k in range(n_groups):
                action_out[b, k] = -1
            has_prev[b] = False
            continue
        if update:
            if slot[b, jb] < 0:
                if n_live[b] == cap:  # full: drop the weakest critic trace
                    weakest = 0
                    for s in range(1, cap):
                        if c_c[b, live[b, s]] < c_c[b, live[b, weakest]]:
                            weakest = s
                    _drop(c_c, c_a, live, n_live, slot, b, weakest)
                live[b, n_live[b]] = jb
                slot[b, jb] = n_live[b]
                n_live[b] += 1
            c_c[b, jb] = 1.0
        for k in range(n_groups):
            na = n_actions[k]
            if update and u[b, k, 0] < eps[b]:  # explore (eq. 7)
                a = int(u[b, k, 1] * na)
                if a >= na:
                    a = na - 1
            else:  # argmax_i w_a[k, i, j], uniform among ties
                best = -np.inf
                count = 0
                for i in range(na):
                    q = w_a[b, k, i, jb]
                    if q > best:
                        best = q
                        count = 1
                    elif q == best:
                        count += 1
                pick = int(u[b, k, 1] * count)
                if pick >= count:
                    pick = count - 1
                a = 0
                for i in range(na):
                    if w_a[b, k, i, jb] == best:
                        if pick == 0:
                            a = i
                            break
                        pick -= 1
            if update:
                c_a[b, k, a, jb] = 1.0
            prev_a[b, k] = a
            action_out[b, k] = a
        prev_j[b] = jb
        has_prev[b] = True


@kernel
def _drop(c_c: np.ndarray, c_a: np.ndarray, live: np.ndarray, n_live: np.ndarray,
          slot: np.ndarray, b: int, s: int) -> None:
    """Zero the traces of ``live[b, s]`` and remove it from the live list."""
    h = live[b, s]
    c_c[b, h] = 0.0
    for k in range(c_a.shape[1]):
        for i in range(c_a.shape[2]):
            c_a[b, k, i, h] = 0.0
    slot[b, h] = -1
    last = n_live[b] - 1
    if s != last:
        moved = live[b, last]
        live[b, s] = moved
        slot[b, moved] = s
    n_live[b] = last
