"""Errors raised by lidar_sim.

lidar_sim must not import ``flowmot``, so it has its own error type. It subclasses
``ValueError`` so callers can catch it without importing lidar_sim; the flowmot CLI
wraps it into its own one-line error.
"""


class LidarSimError(ValueError):
    """Bad input to the LiDAR simulator (unknown preset, invalid actor, bad pose, ...)."""
