"""Universal Robots UR5 (6-DOF), from ``example-robot-data``'s ``ur5_robot.urdf``: the
end-effector is ``tool0`` (the tool flange), q0 the usual "home" pose with the upper arm
up and the forearm level (the zero pose is stretched out, at the elbow singularity). Gains,
K_v and the push test are derived (``derive``). Limits (``robots.limits``): torque and
speed from the URDF's ``<limit effort velocity>`` (150/28 N·m, 3.15/3.2 rad/s); no
torque-rate figure."""

from __future__ import annotations

from .loaders import example_robot_data, from_urdf

NAME = "ur5"
URDF = "ur_description/urdf/ur5_robot.urdf"
EE = "tool0"
Q0_DEG = (0.0, -90.0, 90.0, -90.0, -90.0, 0.0)


def build():
    """The ``Robot`` (needs ``example-robot-data``: ``pip install -e ".[robots]"``)."""
    return from_urdf(
        example_robot_data(URDF),
        EE,
        name=NAME,
        q0_deg=Q0_DEG,
        description="Universal Robots UR5 6-DOF (example-robot-data URDF)",
    )
