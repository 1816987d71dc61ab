"""``pulse``: the end-effector force pulse of the robot's stiffness test on its nominal task
(the paper's Fig. 6 on arm3: F_E/2·(tanh(100(t − 0.95)) − tanh(100(t − 1.05))) along x
while the arm tracks its quintic). Timing, axis, edges and horizon are the robot's
``StiffnessTest``; runs on any robot."""

from __future__ import annotations

from ..core.types import replace
from .base import Scenario, pulse_end


def build(robot, dtype, t_on=None, t_off=None):
    p = robot.params(dtype)
    upd = {}
    if t_on is not None:
        upd["impact.t_on"] = t_on
    if t_off is not None:
        upd["impact.t_off"] = t_off
    return replace(p, **upd) if upd else p


SCENARIO = Scenario(
    name="pulse",
    description="end-effector force pulse on the nominal task (the robot's stiffness test)",
    build=build,
    duration=lambda robot: robot.stiffness.duration,
    force=True,
    mode_axes=lambda robot: robot.stiffness.mode_axes,
    end=pulse_end,
)
