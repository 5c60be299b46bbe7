"""Inverse geometric models (19) with their existence constraints (20)/(23) and derivatives (22)."""

from mjtraj.ik.inverse import TaskMotion, joint_motion
from mjtraj.ik.planar_two_link import PlanarTwoLink

__all__ = ["PlanarTwoLink", "TaskMotion", "joint_motion"]
