# PPO baseline (b) of the paper's Table 2: CartPole-v1.
/**/env_bridge:
  ros__parameters:
    env_id: CartPole-v1
/**/ppo:
  ros__parameters:
    n_units: 64
    n_layers: 1
    n_steps: 2048
    learning_rate: 1.0e-4
    batch_size: 64
    gamma: 0.99
    n_epochs: 10
    clip_range: 0.2
