"""mjtraj: reduced-parameter trajectory optimization of fixed-contact phases, checked in MuJoCo.

The method is that of Miossec, Yokoi, Kheddar, "A Method for Trajectory Optimization of Robots
having Contacts or Motion Constraints"; equation numbers in docstrings refer to that paper.
"""

__version__ = "0.1.0"
