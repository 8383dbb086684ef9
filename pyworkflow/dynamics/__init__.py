"""Particle dynamics runs and time-averaged fields from trajectories."""
