"""``partial_gravity``: the controller's gravity model is only 0.6·G (the paper's Fig. 7),
no impact; the mode is read from every axis over the whole run. Any robot."""

from __future__ import annotations

from ..core.types import replace
from .base import Scenario

# The paper's partial gravity compensation (Fig. 7): the controller uses 0.6·G.
G_SCALE = 0.6


def build(robot, dtype, t_on=None, t_off=None):
    return replace(robot.params(dtype), **{"impact.amplitude": 0.0, "g_scale": G_SCALE})


SCENARIO = Scenario(
    name="partial_gravity",
    description="controller gravity model 0.6*G, no impact (paper Fig. 7)",
    build=build,
    duration=lambda robot: 3.0,
    force=False,
    mode_axes=lambda robot: "any",
    end=lambda params, summary=None: 0.0,
)
