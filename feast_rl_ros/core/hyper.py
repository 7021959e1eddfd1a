"""The scalar settings every compiled kernel reads, as one record with named fields.

Each kernel of the learner (:func:`~feast_rl_ros.core.clustering.layer_step`,
:func:`~feast_rl_ros.core.modulation.td_modulate`, :func:`~feast_rl_ros.core.actor_critic.ac_step`
and the fused :func:`~feast_rl_ros.core.agent.fused_step`) takes a one-element structured array of
dtype :data:`HYPER` and reads ``hp[0]["field"]``.  The stages fill it from their configs with
:func:`fill_clustering` and :func:`fill_actor_critic`; the fused step of an
:class:`~feast_rl_ros.core.agent.Agent` reads the very record its two stages fill, so the fused
and the stage-by-stage paths cannot drift apart.  Adding a reading of the paper is: a config
field, a field here and its line in ``fill_*``, and the kernel line that reads it.

Per-agent scheduled values (eta, eta_th, theta_open, eta_td, epsilon) are not here: they change
with each agent's clock and live in the stages' ``rates`` (rows ``schedules.ETA`` ...) and ``eps``
arrays; the record holds the schedules' start values, factors, decay times, forms and clocks
(:mod:`feast_rl_ros.core.schedules`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .schedules import mode_code

HYPER = np.dtype([
    # -- clustering layers (eqs. 1-6)
    ("clip_obs", np.bool_),            # clip scaled observations to [0, 1]
    ("n_layers", np.int64),            # clustering layers (the fused step handles 1 or 2)
    ("n0", np.int64),                  # neurons per WTA group of the first layer
    ("inv_tau_i", np.float64),         # 1 / tau_i: neuron-trace decay (eqs. 13-14)
    ("trace_on_eligible", np.bool_),   # every eligible neuron gets its trace set, not just the winner
    ("nearest_wins", np.bool_),        # eq. 2 as a minimum over all neurons
    ("plasticity", np.bool_),          # unsupervised plasticity (eqs. 3-6); false: static clusters
    ("open_layer", np.bool_),          # no neuron eligible: open every threshold of the layer
    # -- their schedules (Table 3): start value, decay factor, decay time
    ("eta", np.float64),
    ("eta_th", np.float64),            # decays with eta's factor and time
    ("eta_factor", np.float64),
    ("eta_time", np.float64),
    ("theta_open", np.float64),
    ("theta_open_factor", np.float64),
    ("theta_open_time", np.float64),
    ("eta_td", np.float64),
    ("eta_td_factor", np.float64),
    ("eta_td_time", np.float64),
    ("decay_mode", np.int64),          # schedules.LINEAR, EXPONENTIAL or STEP
    ("decay_per_step", np.bool_),      # the clock counts learned steps, not finished episodes
    # -- TD modulation (eqs. 13-14)
    ("td_on", np.bool_),               # eta_td > 0 and plasticity
    ("td_stored", np.bool_),           # x of eqs. 13-14: the input that set the trace (else latest)
    ("td_clip", np.bool_),             # cap eta_td * |delta| * c_i at 1
    ("td_last_only", np.bool_),        # modulate only the last clustering layer
    ("td_before", np.bool_),           # modulate with the traces as they stood before this step
    ("td_floor", np.float64),          # neuron traces below this are not modulated
    # -- actor-critic (eqs. 7-12)
    ("gamma", np.float64),             # discount (eq. 10)
    ("eta_c", np.float64),             # critic learning rate (eq. 11)
    ("eta_a", np.float64),             # actor learning rate (eq. 12)
    ("inv_tau_c", np.float64),         # 1 / tau_c (eq. 8)
    ("inv_tau_a", np.float64),         # 1 / tau_a (eq. 9)
    ("trace_gamma", np.bool_),         # gamma also enters the trace decay (the TAC text)
    ("epsilon_min", np.float64),       # eq. 7: epsilon from 1 to epsilon_min over epsilon_time
    ("epsilon_time", np.float64),
    ("epsilon_mode", np.int64),        # schedules.LINEAR, EXPONENTIAL or STEP
    ("epsilon_per_step", np.bool_),    # the clock counts learned steps, not finished episodes
    ("epsilon_restart", np.bool_),     # 1 again at every episode start, decaying over its steps
    # -- both
    ("update", np.bool_),              # learning on; false: greedy actions, no state changes
])
"""Field names, types and meaning of the record (``hp[0]["gamma"]`` in a kernel)."""


def new_record() -> np.ndarray:
    """A one-element record with learning on and everything else zero."""
    rec = np.zeros(1, dtype=HYPER)
    rec[0]["update"] = True
    return rec


def fill_clustering(rec: np.ndarray, cfg: Any, n_layers: int, n0: int) -> None:
    """The clustering fields of ``rec`` from a
    :class:`~feast_rl_ros.core.clustering.ClusteringConfig`."""
    r = rec[0]
    r["clip_obs"] = cfg.clip_obs
    r["n_layers"] = n_layers
    r["n0"] = n0
    r["inv_tau_i"] = 1.0 / cfg.tau_i
    r["trace_on_eligible"] = cfg.trace_on == "eligible"
    r["nearest_wins"] = cfg.winner_rule == "nearest"
    r["plasticity"] = cfg.plasticity
    r["td_on"] = cfg.eta_td > 0.0 and cfg.plasticity
    r["td_stored"] = cfg.td_input == "stored"
    r["td_clip"] = cfg.td_clip
    r["td_last_only"] = cfg.td_layers == "last"
    r["td_before"] = cfg.td_timing == "before"
    r["td_floor"] = cfg.td_trace_floor
    r["open_layer"] = cfg.theta_open_scope == "layer"
    r["eta"] = cfg.eta
    r["eta_th"] = cfg.eta_th_value()
    r["eta_factor"] = cfg.eta_decay_factor
    r["eta_time"] = cfg.eta_decay_episodes
    r["theta_open"] = cfg.theta_open
    r["theta_open_factor"] = cfg.theta_open_decay_factor
    r["theta_open_time"] = cfg.theta_open_decay_episodes
    r["eta_td"] = cfg.eta_td
    r["eta_td_factor"] = cfg.eta_td_decay_factor
    r["eta_td_time"] = cfg.eta_td_decay_episodes
    r["decay_mode"] = mode_code(cfg.decay_mode)
    r["decay_per_step"] = cfg.decay_unit == "step"


def fill_actor_critic(rec: np.ndarray, cfg: Any) -> None:
    """The actor-critic fields of ``rec`` from an
    :class:`~feast_rl_ros.core.actor_critic.ActorCriticConfig`."""
    r = rec[0]
    r["gamma"] = cfg.gamma
    r["eta_c"] = cfg.critic_lr
    r["eta_a"] = cfg.actor_lr
    r["inv_tau_c"] = 1.0 / cfg.tau_c
    r["inv_tau_a"] = 1.0 / cfg.tau_a
    r["trace_gamma"] = cfg.trace_gamma
    r["epsilon_min"] = cfg.epsilon_min
    r["epsilon_time"] = cfg.epsilon_decay_episodes
    r["epsilon_mode"] = mode_code(cfg.epsilon_decay_mode)
    r["epsilon_per_step"] = cfg.epsilon_decay_unit == "step"
    r["epsilon_restart"] = cfg.epsilon_restart == "episode"
