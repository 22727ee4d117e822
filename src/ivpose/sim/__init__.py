"""Simulated flights and rendered camera frames."""
