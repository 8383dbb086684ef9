"""Figures of a path file."""
