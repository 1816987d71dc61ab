"""Franka Emika Panda (7-DOF), from ``example-robot-data``'s ``panda.urdf`` (identified
inertials): the end-effector is ``panda_hand``'s origin (the flange side of the hand),
the fingers are locked, q0 is Franka's "ready" pose. Gains, K_v and the push test are
derived (``derive``; ``ppcr stiffness --robot panda`` prints them with their reasons).
Limits (``robots.limits``): torque and speed from the URDF's ``<limit effort velocity>``
(87/12 N·m, 2.175/2.61 rad/s), torque rate from libfranka (``TAU_RATE``)."""

from __future__ import annotations

from .loaders import example_robot_data, from_urdf

NAME = "panda"
URDF = "panda_description/urdf/panda.urdf"
EE = "panda_hand"
Q0_DEG = (0.0, -45.0, 0.0, -135.0, 0.0, 90.0, 45.0)  # Franka's "ready" pose
# libfranka's torque-rate limit per joint [N·m/s] (include/franka/rate_limiting.h,
# kMaxTorqueRate = 1000 − kLimitEps; the nominal 1000 is kept here).
TAU_RATE = 1000.0
TAU_RATE_SOURCE = "tau_rate: libfranka rate_limiting.h kMaxTorqueRate (1000 N·m/s per joint)"


def build():
    """The ``Robot`` (needs ``example-robot-data``: ``pip install -e ".[robots]"``)."""
    return from_urdf(
        example_robot_data(URDF),
        EE,
        name=NAME,
        q0_deg=Q0_DEG,
        description="Franka Emika Panda 7-DOF (example-robot-data URDF, fingers locked)",
        limits={"tau_rate": (TAU_RATE,) * len(Q0_DEG), "source": TAU_RATE_SOURCE},
    )
