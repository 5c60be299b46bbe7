"""Fixed-contact phases: the constraints (5)/(17) a motion keeps, and how q_b follows from z_a."""

from mjtraj.phases.line_path import LinePath

__all__ = ["LinePath"]
