"""Simulation: the simulated arm, the simulated learner, trials and their files."""
