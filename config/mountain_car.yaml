# Preset (a) of the paper's Table 3: MountainCar-v0, one fully connected clustering layer of 100
# neurons.  ROS parameter-file form (see cart_pole.yaml).  "reading" marks what the paper leaves open.
/**/env_bridge:
  ros__parameters:
    env_id: MountainCar-v0
    seed: 0
    max_episode_steps: 0            # the env's own limit (200)
    replace_terminal_reward: false
    terminal_reward: 0.0
/**/clustering:
  ros__parameters:
    seed: 0
    n_neurons: [100]                # Table 3 (a)
    per_dimension: false
    obs_low: [-1.2, -0.07]          # the env's bounds
    obs_high: [0.6, 0.07]
    clip_obs: true
    eta: 1.0e-5                     # Table 3 (a)
    eta_th: -1.0                    # reading: same as eta
    eta_decay_factor: 0.1           # Table 3 (a)
    eta_decay_episodes: 1000.0      # Table 3 (a)
    theta_open: 1.0e-2              # Table 3 (a)
    theta_open_decay_factor: 0.1    # Table 3 (a)
    theta_open_decay_episodes: 1000.0  # Table 3 (a)
    decay_mode: linear              # reading
    eta_td: 1.0e-3                  # Table 3 (a)
    tau_i: 10.0                     # reading
    trace_on: winner                # reading
    td_input: stored                # reading
    td_clip: true                   # reading
    theta_init: 0.0                 # reading
    w_init: uniform                 # reading
    plasticity: true
/**/actor_critic:
  ros__parameters:
    seed: 0
    gamma: 0.99                     # Table 3 (a)
    actor_lr: 0.1                   # Table 3 (a)
    critic_lr: 0.1                  # Table 3 (a)
    tau_a: 5.0                      # Table 3 (a)
    tau_c: 5.0                      # Table 3 (a)
    trace_gamma: false              # reading
    epsilon_min: 0.01               # Table 3 (a)
    epsilon_decay_episodes: 500.0   # Table 3 (a)
    epsilon_decay_mode: linear      # reading
