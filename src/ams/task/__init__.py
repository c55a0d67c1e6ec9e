"""The tracking task: reference command, observations, rewards, terminations, randomisation."""
