"""Checking plans in MuJoCo (docs/validation.md): the same MJCF, a torque controller, simulated contact forces."""

from mjtraj.sim.simulation import SimResult, simulate

__all__ = ["SimResult", "simulate"]
