# Preset (b) of the paper's Table 3: CartPole-v1, one fully connected clustering layer of 100
# neurons feeding the actor-critic.  ROS parameter-file form: the nodes read it with
# `--ros-args --params-file`, `feast-rl train --preset cart_pole` reads the same file.
# Settings the paper leaves open are marked "reading" (see README, "Readings").
/**/env_bridge:
  ros__parameters:
    env_id: CartPole-v1
    seed: 0
    max_episode_steps: 0            # the env's own limit (500)
    replace_terminal_reward: false  # reading: keep gymnasium's reward on the failing step
    terminal_reward: 0.0
/**/clustering:
  ros__parameters:
    seed: 0
    n_neurons: [100]                # Table 3 (b)
    per_dimension: false            # configuration (a) of Fig. 5: one fully connected WTA group
    obs_low: [-2.4, -0.75, -0.2095, -0.75]  # reading: velocities are unbounded; chosen by measurement
    obs_high: [2.4, 0.75, 0.2095, 0.75]     # (README, "Readings")
    clip_obs: true
    eta: 1.0e-3                     # Table 3 (b)
    eta_th: -1.0                    # reading: not in Table 3; -1 = same as eta
    eta_decay_factor: 1.0e-3        # Table 3 (b)
    eta_decay_episodes: 100.0       # Table 3 (b)
    theta_open: 1.0e-3              # Table 3 (b)
    theta_open_decay_factor: 1.0e-3 # Table 3 (b)
    theta_open_decay_episodes: 100.0  # Table 3 (b)
    decay_mode: linear              # reading
    eta_td: 0.1                     # Table 3 (b)
    eta_td_decay_factor: 0.01       # reading: eta_td decays like eta (not in Table 3); measured:
    eta_td_decay_episodes: 500.0    # seeds 10-19, last 500 of 1000 episodes: 448 vs 327 constant
    tau_i: 10.0                     # reading: not in Table 3
    trace_on: winner                # reading
    td_input: stored                # reading
    td_timing: before               # reading, adopted from `feast-rl experiment td_readings`:
    td_trace_floor: 0.5             # best cell on seeds 100-129; held out 1000-1029: 445 vs 342
    td_clip: true                   # reading
    theta_init: 0.0                 # reading
    w_init: uniform                 # reading
    plasticity: true
/**/actor_critic:
  ros__parameters:
    seed: 0
    gamma: 0.95                     # Table 3 (b)
    actor_lr: 0.1                   # Table 3 (b)
    critic_lr: 0.1                  # Table 3 (b)
    tau_a: 50.0                     # Table 3 (b)
    tau_c: 10.0                     # Table 3 (b)
    trace_gamma: false              # reading
    epsilon_min: 0.01               # Table 3 (b)
    epsilon_decay_episodes: 500.0   # Table 3 (b)
    epsilon_decay_mode: linear      # reading
