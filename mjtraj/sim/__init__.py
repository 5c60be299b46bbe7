"""Checking plans in MuJoCo (DESIGN §6): the same MJCF, a torque controller, simulated contact forces."""

from mjtraj.sim.simulation import SimResult, simulate

__all__ = ["SimResult", "simulate"]
