"""Measurement and pose model: camera, angles, bounds, epochs, measurements, flights."""
