"""Franka Emika Panda (7-DOF), from ``example-robot-data``'s ``panda.urdf`` (identified
inertials): the end-effector is ``panda_hand``'s origin (the flange side of the hand),
the fingers are locked, q0 is Franka's "ready" pose. Gains, K_v and the push test are
derived (``derive``; ``ppcr stiffness --robot panda`` prints them with their reasons)."""

from __future__ import annotations

from .loaders import example_robot_data, from_urdf

NAME = "panda"
URDF = "panda_description/urdf/panda.urdf"
EE = "panda_hand"
Q0_DEG = (0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0)  # Franka's "ready" pose


def build():
    """The ``Robot`` (needs ``example-robot-data``: ``pip install -e ".[robots]"``)."""
    return from_urdf(
        example_robot_data(URDF),
        EE,
        name=NAME,
        q0_deg=Q0_DEG,
        description="Franka Emika Panda 7-DOF (example-robot-data URDF, fingers locked)",
    )
