"""Learning: adaptive sampling, adaptive reward shaping, PPO teacher, DAgger student."""
