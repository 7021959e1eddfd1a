# TAC baseline (a) of the paper's Table 1: MountainCar-v0, 20 bins per dimension (4e2 states).
/**/env_bridge:
  ros__parameters:
    env_id: MountainCar-v0
/**/tac:
  ros__parameters:
    bins: 20                        # Table 1 (a)
    obs_low: [-1.2, -0.07]
    obs_high: [0.6, 0.07]
/**/actor_critic:
  ros__parameters:
    gamma: 0.95                     # Table 1 (a)
    actor_lr: 0.1                   # Table 1 (a)
    critic_lr: 0.1                  # Table 1 (a)
    tau_a: 1.0                      # Table 1
    tau_c: 20.0                     # Table 1
    trace_gamma: true               # the TAC text: traces decay with tau and gamma
    epsilon_min: 0.01               # Table 1 (a)
    epsilon_decay_episodes: 500.0   # Table 1 (a)
