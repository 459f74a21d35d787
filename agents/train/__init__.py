"""Training recipes: phase 1 (the local policy), phase 2a (the coordinator, DQN or continuous PPO), phase 2b (the
local policy fine-tuned under a coordinator), the flat baselines and the multi-agent ones (MAPPO, IPPO)."""
