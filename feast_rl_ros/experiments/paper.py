"""The paper's reported numbers, for the report and the tests (tables as published)."""

from __future__ import annotations

TABLE_3 = {  # proposed model, Table 3 (a MountainCar, b CartPole, c Acrobot, d Acrobot single layer)
    "mountain_car": {"eta": 1e-5, "eta_decay_factor": 0.1, "eta_decay_episodes": 1000,
                     "theta_open": 1e-2, "theta_open_decay_factor": 0.1,
                     "theta_open_decay_episodes": 1000, "n_neurons": [100], "eta_td": 1e-3,
                     "epsilon_min": 0.01, "epsilon_decay_episodes": 500, "gamma": 0.99,
                     "actor_lr": 0.1, "critic_lr": 0.1, "tau_a": 5, "tau_c": 5},
    "cart_pole": {"eta": 1e-3, "eta_decay_factor": 1e-3, "eta_decay_episodes": 100,
                  "theta_open": 1e-3, "theta_open_decay_factor": 1e-3,
                  "theta_open_decay_episodes": 100, "n_neurons": [100], "eta_td": 0.1,
                  "epsilon_min": 0.01, "epsilon_decay_episodes": 500, "gamma": 0.95,
                  "actor_lr": 0.1, "critic_lr": 0.1, "tau_a": 50, "tau_c": 10},
    "acrobot": {"eta": 1e-3, "eta_decay_factor": 0.1, "eta_decay_episodes": 500,
                "theta_open": 1e-2, "theta_open_decay_factor": 0.1,
                "theta_open_decay_episodes": 1000, "n_neurons": [20, 20], "eta_td": 1e-2,
                "epsilon_min": 0.01, "epsilon_decay_episodes": 500, "gamma": 0.95,
                "actor_lr": 0.1, "critic_lr": 1e-2, "tau_a": 10, "tau_c": 10},
    "acrobot_single_layer": {"eta": 1e-3, "eta_decay_factor": 1e-2, "eta_decay_episodes": 100,
                             "theta_open": 0.1, "theta_open_decay_factor": 0.1,
                             "theta_open_decay_episodes": 100, "n_neurons": [100], "eta_td": 1e-2,
                             "epsilon_min": 0.01, "epsilon_decay_episodes": 500, "gamma": 0.99,
                             "actor_lr": 0.1, "critic_lr": 0.1, "tau_a": 10, "tau_c": 10},
}

TABLE_4 = {  # discrete states seen by the actor
    "mountain_car": {"proposed": 1e2, "tac": 4e2},
    "cart_pole": {"proposed": 1e2, "tac": 1e4},
    "acrobot": {"proposed": 2e1, "tac": 1e6},
}

TABLE_5 = {  # CartPole ablation: average latency (std) over the last 1000 episodes, 30 runs
    "proposed": "460 (52)", "no_td": "332 (134)", "no_unsupervised": "456 (56)",
    "static": "367 (132)",
}

TABLE_6 = {  # Acrobot ablation
    "proposed": "128 (14)", "static": "475 (78)", "single_layer": "183 (29)",
    "no_td": "163 (54)", "no_unsupervised": "488 (29)",
}
