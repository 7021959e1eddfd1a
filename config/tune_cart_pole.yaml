# Search space for `feast-rl tune --preset cart_pole`: the choices of the paper's Table 3 for the
# proposed model, plus the readings of the open points (README, "Readings").  section: {key: [choices]}
clustering:
  eta: [1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]
  eta_decay_factor: [1.0e-3, 1.0e-2, 0.1, 1.0]
  eta_decay_episodes: [100.0, 500.0, 1000.0]
  theta_open: [1.0e-3, 1.0e-2, 0.1]
  theta_open_decay_factor: [1.0e-3, 1.0e-2, 0.1, 1.0]
  theta_open_decay_episodes: [100.0, 500.0, 1000.0]
  n_neurons: [[10], [20], [50], [100]]
  eta_td: [1.0e-3, 1.0e-2, 0.1]
  tau_i: [1.0, 5.0, 10.0, 20.0, 50.0]
  trace_on: [winner, eligible]
  td_input: [stored, current]
  obs_low: [[-2.4, -0.5, -0.2095, -0.5], [-2.4, -0.75, -0.2095, -0.75], [-2.4, -1.0, -0.2095, -1.0]]
actor_critic:
  epsilon_min: [0.01, 0.05, 0.1]
  epsilon_decay_episodes: [100.0, 200.0, 500.0]
  gamma: [0.9, 0.95, 0.99]
  actor_lr: [1.0e-3, 1.0e-2, 0.1]
  critic_lr: [1.0e-3, 1.0e-2, 0.1]
  tau_a: [1.0, 5.0, 10.0, 20.0, 50.0]
  tau_c: [1.0, 5.0, 10.0, 20.0, 50.0]
