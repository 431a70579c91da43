"""Simulation: world (ground truth), UAV agents, mission phases, headless runner, outputs."""
