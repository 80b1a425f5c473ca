"""The weightlifting arm's model: kinematics and recursive Newton-Euler dynamics."""

from dynamics.arm import PlanarArm, rnea
from dynamics.trajectory import Trajectory

__all__ = ["PlanarArm", "Trajectory", "rnea"]
