# Configuration (c) of the paper's Table 3, tuned: Acrobot-v1 with two clustering layers, 20 neurons
# per input dimension (6 WTA groups, 120 neurons, configuration (b) of Fig. 5) feeding a hidden
# layer of 20, TD modulation on.  Table 3's values as printed are in acrobot_table3.yaml; with them
# our implementation does not learn while TD modulation is on.  The values marked "tuned" came from
# an Optuna TPE search (16 trials, seeds 0-1, 600 episodes) and won on 10 unseen seeds (10-19,
# 1000 episodes): mean length over the last 500 episodes 213 (TD on) vs 258 (same values, TD off).
/**/env_bridge:
  ros__parameters:
    env_id: Acrobot-v1
    seed: 0
    max_episode_steps: 0            # the env's own limit (500)
    replace_terminal_reward: false
    terminal_reward: 0.0
/**/clustering:
  ros__parameters:
    seed: 0
    n_neurons: [20, 20]             # Table 3 (c): "20(c)" per input dimension, then 20
    per_dimension: true
    obs_low: [-1.0, -1.0, -1.0, -1.0, -12.566371, -28.274334]   # the env's bounds
    obs_high: [1.0, 1.0, 1.0, 1.0, 12.566371, 28.274334]
    clip_obs: true
    eta: 3.0e-4                     # tuned (Table 3: 1e-3)
    eta_th: -1.0                    # reading: same as eta
    eta_decay_factor: 0.1           # Table 3 (c)
    eta_decay_episodes: 500.0       # Table 3 (c)
    theta_open: 1.0e-2              # Table 3 (c)
    theta_open_decay_factor: 0.1    # Table 3 (c)
    theta_open_decay_episodes: 1000.0  # Table 3 (c)
    decay_mode: linear              # reading
    eta_td: 1.0e-4                  # tuned (Table 3: 1e-2, which stops all learning here)
    tau_i: 10.0                     # reading
    winner_rule: eligible           # reading
    trace_on: winner                # reading
    td_input: stored                # reading
    td_layers: last                 # reading, tuned: modulate the hidden layer only
    td_clip: true                   # reading
    theta_init: 0.0                 # reading
    w_init: uniform                 # reading
    hidden_w_init: -1.0             # reading: hidden weights uniform in [0, 1/20]
    plasticity: true
/**/actor_critic:
  ros__parameters:
    seed: 0
    gamma: 0.99                     # tuned (Table 3: 0.95)
    actor_lr: 0.3                   # tuned (Table 3: 0.1)
    critic_lr: 0.1                  # tuned (Table 3: 1e-2)
    tau_a: 5.0                      # tuned (Table 3: 10)
    tau_c: 5.0                      # tuned (Table 3: 10)
    trace_gamma: false              # reading
    epsilon_min: 0.01               # Table 3 (c)
    epsilon_decay_episodes: 200.0   # tuned (Table 3: 500)
    epsilon_decay_mode: linear      # reading
