"""``push``: the stationary push test of section 4.2 — the arm holds p_e(q0) at rest
(e(0) = 0) and is pushed by the robot's stiffness-test pulse. On the LWR4+ this is the
paper's test (hold [−0.431, 0.6, 0.5] m, +y push at 0.5–0.8 s); on any robot it holds the
site where q0 puts it (a robot whose nominal task already holds a point keeps that
point)."""

from __future__ import annotations

import numpy as np

from ..core.types import replace
from .base import Scenario, pulse_end
from .pulse import build as _pulse


def build(robot, dtype, t_on=None, t_off=None, point=None, torque=None):
    """The pulse scenario's Params (with ``point`` [m] / ``torque`` [N·m], as there)
    holding p_e(q0)."""
    p = _pulse(robot, dtype, t_on, t_off, point, torque)
    p0, pf, _ = robot.task
    if p0 is not None and (pf is None or np.allclose(p0, pf)):
        return p  # the nominal task already holds a point from q0
    hold = robot.hold_point()
    return replace(p, **{"task.p0": hold, "task.pf": hold})


SCENARIO = Scenario(
    name="push",
    description="hold p_e(q0) at rest and push with the stiffness-test pulse (section 4.2)",
    build=build,
    duration=lambda robot: robot.stiffness.duration,
    force=True,
    mode_axes=lambda robot: robot.stiffness.mode_axes,
    end=pulse_end,
)
