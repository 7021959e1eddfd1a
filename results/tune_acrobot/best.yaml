# Best of study 'feast_acrobot' (107 complete trials): mean length over the last 500 of 1000 episodes = 141.1
# seeds 0..2; base preset acrobot; trial 174
env_bridge:
  ros__parameters:
    env_id: Acrobot-v1
    seed: 0
    max_episode_steps: 0
    terminal_reward: 0.0
    replace_terminal_reward: false
    timing: lock_step
    checkpoint_path: ''
    checkpoint_every: 0
    diagnostics_period: 1.0
    executor: single_threaded
    source: gym
    max_episodes: 0
    action_timeout: 2.0
    rate_hz: 50.0
    observation_topics: ''
    reward_topic: ''
    reward_adapter: float64
    terminal_topic: ''
    action_topic: ''
    action_adapter: ''
    reset_topic: ''
clustering:
  ros__parameters:
    n_neurons: [50, 20]
    per_dimension: true
    obs_low: [-1.0, -1.0, -1.0, -1.0, -12.566371, -28.274334]
    obs_high: [1.0, 1.0, 1.0, 1.0, 12.566371, 28.274334]
    clip_obs: true
    eta: 0.0001
    eta_th: -1.0
    eta_decay_factor: 0.01
    eta_decay_episodes: 500.0
    theta_open: 0.003
    theta_open_decay_factor: 0.01
    theta_open_decay_episodes: 1000.0
    decay_mode: linear
    eta_td: 0.0001
    eta_td_decay_factor: 1.0
    eta_td_decay_episodes: 100.0
    tau_i: 5.0
    winner_rule: eligible
    trace_on: winner
    td_input: stored
    td_layers: all
    td_clip: true
    theta_init: 0.0
    w_init: uniform
    hidden_w_init: -1.0
    plasticity: true
    seed: 0
    timing: lock_step
    checkpoint_path: ''
    checkpoint_every: 0
    diagnostics_period: 1.0
    executor: single_threaded
    state_period: 2.0
    marker_dims: [0, 1]
    out_of_range: clip
    out_of_range_margin: 1.0
actor_critic:
  ros__parameters:
    gamma: 0.9
    actor_lr: 0.01
    critic_lr: 0.01
    tau_a: 1.0
    tau_c: 1.0
    trace_gamma: false
    epsilon_min: 0.05
    epsilon_decay_episodes: 500.0
    epsilon_decay_mode: linear
    init_value: 0.0
    seed: 0
    timing: lock_step
    checkpoint_path: ''
    checkpoint_every: 0
    diagnostics_period: 1.0
    executor: single_threaded
