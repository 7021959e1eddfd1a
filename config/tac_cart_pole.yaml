# TAC baseline (b) of the paper's Table 1: CartPole-v1, 10 bins per dimension (1e4 states).
/**/env_bridge:
  ros__parameters:
    env_id: CartPole-v1
/**/tac:
  ros__parameters:
    bins: 10                        # Table 1 (b)
    obs_low: [-2.4, -0.75, -0.2095, -0.75]   # the bounds of the proposed model's preset
    obs_high: [2.4, 0.75, 0.2095, 0.75]
/**/actor_critic:
  ros__parameters:
    gamma: 0.95                     # Table 1 (b)
    actor_lr: 0.01                  # Table 1 (b)
    critic_lr: 0.01                 # Table 1 (b)
    tau_a: 1.0                      # Table 1
    tau_c: 20.0                     # Table 1
    trace_gamma: true
    init_value: 20.0                # reading: critic starts at 1 / (1 - gamma), the value of never
                                    # failing; from 0 every first action looks good (delta = +1) and the
                                    # greedy actor locks in (4 seeds: 312.8 vs 16.9 over the last 100)
    epsilon_min: 0.05               # Table 1 (b)
    epsilon_decay_episodes: 200.0   # Table 1 (b)
