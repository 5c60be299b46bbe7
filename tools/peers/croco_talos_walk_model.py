"""example-robot-data's Talos legs for Crocoddyl (the peers' scripts share it).

talos_legs(): the reduced Talos with its 12 leg joints, the rest locked at the SRDF's half_sitting,
from example-robot-data's loaders, or built from its files where the loaders do not import.
"""

import pinocchio

try:
    import example_robot_data
except Exception:  # noqa: BLE001
    example_robot_data = None


def talos_legs():
    """example-robot-data's talos_legs; built from its files where the loaders do not import."""
    try:
        return example_robot_data.load("talos_legs").model
    except Exception:  # noqa: BLE001
        import glob
        import os
        import sys as _sys

        found = glob.glob(f"{_sys.prefix}/lib/python3*/site-packages/cmeel.prefix/share/example-robot-data/robots")
        root = os.environ.get("ERD_ROBOTS") or found[0]  # .../share/example-robot-data/robots
        full = pinocchio.buildModelFromUrdf(
            f"{root}/talos_data/robots/talos_reduced.urdf", pinocchio.JointModelFreeFlyer()
        )
        pinocchio.loadReferenceConfigurations(full, f"{root}/talos_data/srdf/talos.srdf", False)
        keep = {f"leg_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 7)}
        lock = [j for j in range(2, full.njoints) if full.names[j] not in keep]
        q = full.referenceConfigurations["half_sitting"]
        m = pinocchio.buildReducedModel(full, lock, q)
        m.referenceConfigurations["half_sitting"] = pinocchio.neutral(m)
        ids = [full.idx_qs[full.getJointId(n)] for n in sorted(keep, key=full.getJointId)]
        m.referenceConfigurations["half_sitting"][:7] = q[:7]
        m.referenceConfigurations["half_sitting"][7:] = q[ids]
        return m
