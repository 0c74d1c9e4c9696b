"""Pure maths of the rig, controllers and trajectories: numpy, scipy and numba only, no clock."""

JOINTS = ("boom", "arm")
"""Joint names, in the order of every two-element array in lab: index 0 boom, 1 arm."""
