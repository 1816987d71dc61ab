"""``pulse``: the end-effector force pulse of the robot's stiffness test on its nominal task
(the paper's Fig. 6 on arm3: F_E/2·(tanh(100(t − 0.95)) − tanh(100(t − 1.05))) along x
while the arm tracks its quintic). Timing, axis, edges and horizon are the robot's
``StiffnessTest``; runs on any robot. ``point``/``torque``: the pulse off the hand's centre
(a tool tip, site frame [m]) and a torque [N·m] with the same profile (issue 28)."""

from __future__ import annotations

from ..core.types import replace
from .base import Scenario, pulse_end, with_wrench


def build(robot, dtype, t_on=None, t_off=None, point=None, torque=None):
    """The robot's Params with the pulse timing t_on/t_off [s] where given, applied at
    ``point`` (3,) [m, site frame] with a ``torque`` (3,) [N·m] (``base.with_wrench``)."""
    p = robot.params(dtype)
    upd = {}
    if t_on is not None:
        upd["impact.t_on"] = t_on
    if t_off is not None:
        upd["impact.t_off"] = t_off
    p = replace(p, **upd) if upd else p
    return with_wrench(p, point=point, torque=torque)


SCENARIO = Scenario(
    name="pulse",
    description="end-effector force pulse on the nominal task (the robot's stiffness test)",
    build=build,
    duration=lambda robot: robot.stiffness.duration,
    force=True,
    mode_axes=lambda robot: robot.stiffness.mode_axes,
    end=pulse_end,
)
