"""``wall``: the paper's spring wall (Fig. 8) — 1000 N/m on the half-space x < x_w with
x_w = p_dx(1.0 s) (where the desired path is then), present from t = 0 to 1.5 s, no
impact. Needs a nominal task that moves towards −x through x_w (arm3's quintic)."""

from __future__ import annotations

import numpy as np

from ..core.signals import quintic
from ..core.types import replace
from .base import Scenario

STIFFNESS = 1000.0  # [N/m]
CONTACT_T = 1.0  # the time at which p_d reaches the surface [s]
DURATION = 0.5  # how long the wall stays after CONTACT_T [s]


def wall_params(p):
    """``p`` with the spring wall instead of the pulse (see the module docstring)."""
    x_w = float(quintic(CONTACT_T, p.task)[0][0])
    return replace(
        p,
        **{
            "impact.amplitude": 0.0,
            "wall.stiffness": STIFFNESS,
            "wall.point": np.array([x_w, 0.0, 0.0]),
            "wall.normal": np.array([1.0, 0.0, 0.0]),
            "wall.t_on": 0.0,
            "wall.t_off": CONTACT_T + DURATION,
        },
    )


def _supports(robot):
    p0, pf, duration = robot.task
    if p0 is None or pf is None or not pf[0] < p0[0]:
        return "its nominal task must move towards -x (p_f,x < p_0,x) to meet the wall"
    if not duration > CONTACT_T:
        return f"its nominal task must last longer than {CONTACT_T:g} s"
    return None


SCENARIO = Scenario(
    name="wall",
    description="spring wall of 1000 N/m crossing the path at 1 s, for 0.5 s (paper Fig. 8)",
    build=lambda robot, dtype, t_on=None, t_off=None: wall_params(robot.params(dtype)),
    duration=lambda robot: 3.0,
    force=False,
    mode_axes=lambda robot: "axis",
    end=lambda params, summary=None: CONTACT_T + DURATION,
    supports=_supports,
)
