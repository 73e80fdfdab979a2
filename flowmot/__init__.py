"""FlowMOT: LiDAR 3D multi-object tracking with learned scene flow."""

__version__ = "0.1.0"
