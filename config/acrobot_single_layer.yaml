# Preset (d) of the paper's Table 3: Acrobot-v1 with a single fully connected clustering layer of
# 100 neurons (the "single clustering layer" ablation).  ROS parameter-file form (see cart_pole.yaml).
/**/env_bridge:
  ros__parameters:
    env_id: Acrobot-v1
    seed: 0
    max_episode_steps: 0
    replace_terminal_reward: false
    terminal_reward: 0.0
/**/clustering:
  ros__parameters:
    seed: 0
    n_neurons: [100]                # Table 3 (d)
    per_dimension: false
    obs_low: [-1.0, -1.0, -1.0, -1.0, -12.566371, -28.274334]
    obs_high: [1.0, 1.0, 1.0, 1.0, 12.566371, 28.274334]
    clip_obs: true
    eta: 1.0e-3                     # Table 3 (d)
    eta_th: -1.0                    # reading
    eta_decay_factor: 1.0e-2        # Table 3 (d)
    eta_decay_episodes: 100.0       # Table 3 (d)
    theta_open: 0.1                 # Table 3 (d)
    theta_open_decay_factor: 0.1    # Table 3 (d)
    theta_open_decay_episodes: 100.0  # Table 3 (d)
    decay_mode: linear              # reading
    eta_td: 1.0e-2                  # Table 3 (d)
    tau_i: 10.0                     # reading
    trace_on: winner                # reading
    td_input: stored                # reading
    td_timing: before               # reading, adopted from `feast-rl experiment td_readings`:
    td_trace_floor: 0.5             # best cell on seeds 100-129; held out 1000-1029: 426 vs 448
    td_clip: true                   # reading
    theta_init: 0.0                 # reading
    w_init: uniform                 # reading
    plasticity: true
/**/actor_critic:
  ros__parameters:
    seed: 0
    gamma: 0.99                     # Table 3 (d)
    actor_lr: 0.1                   # Table 3 (d)
    critic_lr: 0.1                  # Table 3 (d)
    tau_a: 10.0                     # Table 3 (d)
    tau_c: 10.0                     # Table 3 (d)
    trace_gamma: false              # reading
    epsilon_min: 0.01               # Table 3 (d)
    epsilon_decay_episodes: 500.0   # Table 3 (d)
    epsilon_decay_mode: linear      # reading
