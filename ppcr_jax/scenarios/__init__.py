"""Scenarios: one module per disturbance, and their registry.

``pulse``            the robot's stiffness-test force pulse on its nominal task (Fig. 6)
``push``             hold p_e(q0) at rest and push (section 4.2's push test)
``wall``             the spring wall crossing the path (Fig. 8)
``partial_gravity``  the controller's gravity model 0.6·G (Fig. 7)
``moving_contact``   the LWR4+ path into a person's back (section 4.2)
``collision``        any arm's path into an ISO/TS 15066 body region (clamped or free)
``clamping``         a body region clamped while the path goes on through it (Remark 5)

    from ppcr_jax import scenarios
    p = scenarios.params("push", "lwr4plus", jnp.float64)
    scenarios.get("wall").check("lwr4plus")   # ValueError: ... does not support ...
"""

from __future__ import annotations

from . import clamping, collision, moving_contact, partial_gravity, pulse, push, wall
from .base import Scenario, get, names, params, register, unregister

__all__ = ["Scenario", "get", "names", "params", "register", "unregister"]

for _m in (pulse, push, wall, partial_gravity, moving_contact, collision, clamping):
    register(_m.SCENARIO)
