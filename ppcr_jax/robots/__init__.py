"""Robots: a registry, one module per robot, and the asset contract.

A robot is one ``Robot`` value (``base.py``): its MJCF, end-effector site, start
configuration, the paper's (or derived) gains, the K_v *pattern* with its default scale,
impedance values, nominal task and the defaults of its stiffness test. Register it once
(``register``) and every command accepts it by name; nothing else in the package needs to
know it. Built in: ``arm3`` (the paper's 3-DOF arm, section 4.1), ``lwr4plus`` (the KUKA LWR4+,
section 4.2), and — with the optional package ``example-robot-data``
(``pip install -e ".[robots]"``) — ``panda`` (Franka Emika Panda) and ``ur5``, built from
their URDFs on first use with derived gains. Your own arm: ``from_urdf`` / ``from_mjcf``.
``limits(robot)``: its joint torque, torque-rate and speed limits where known
(``limits.py``; for a simulated plant, the closed loop never clips).

    from ppcr_jax import robots
    r = robots.get("arm3")
    mj = r.load()                    # mujoco.MjModel (contract-checked)
    p = r.params(jnp.float64)        # its default Params
    lim = robots.limits(r)           # JointLimits(tau_max, tau_rate, speed_limit, source)
"""

from __future__ import annotations

from . import arm3, lwr4plus, panda, ur5
from .base import (
    Robot,
    StiffnessTest,
    get,
    load_xml,
    names,
    register,
    register_factory,
    unregister,
)
from .contract import check_contract
from .limits import JointLimits, limits
from .loaders import example_robot_data, from_mjcf, from_urdf

__all__ = [
    "JointLimits",
    "Robot",
    "StiffnessTest",
    "check_contract",
    "example_robot_data",
    "from_mjcf",
    "from_urdf",
    "get",
    "limits",
    "load_xml",
    "names",
    "register",
    "register_factory",
    "unregister",
]

register(arm3.ROBOT)
register(lwr4plus.ROBOT)
register_factory(panda.NAME, panda.build)
register_factory(ur5.NAME, ur5.build)
