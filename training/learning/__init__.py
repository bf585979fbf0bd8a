"""Learning: the PPO algorithm with the encoder's fit, its callbacks and checkpoints, the envs
and the loop."""
