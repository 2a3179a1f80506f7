"""Simulated vehicles: the world of the paper, its sensors, scenarios, MAVLink vehicles and RL envs."""
