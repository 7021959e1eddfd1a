# TAC baseline (c) of the paper's Table 1: Acrobot-v1, 10 bins per dimension (1e6 states).
/**/env_bridge:
  ros__parameters:
    env_id: Acrobot-v1
/**/tac:
  ros__parameters:
    bins: 10                        # Table 1 (c)
    obs_low: [-1.0, -1.0, -1.0, -1.0, -12.566371, -28.274334]
    obs_high: [1.0, 1.0, 1.0, 1.0, 12.566371, 28.274334]
/**/actor_critic:
  ros__parameters:
    gamma: 0.9                      # Table 1 (c)
    actor_lr: 0.01                  # Table 1 (c)
    critic_lr: 0.01                 # Table 1 (c)
    tau_a: 1.0                      # Table 1
    tau_c: 20.0                     # Table 1
    trace_gamma: true
    epsilon_min: 0.05               # Table 1 (c)
    epsilon_decay_episodes: 200.0   # Table 1 (c)
