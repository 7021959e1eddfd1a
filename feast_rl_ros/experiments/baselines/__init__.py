"""The paper's baselines (section 3.2): tabular actor-critic (TAC), PPO, and a random agent."""
