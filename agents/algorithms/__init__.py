"""Learning algorithms: rsl-rl PPO (runner and configs), DQN (one training loop for every DQN agent), DAgger."""
