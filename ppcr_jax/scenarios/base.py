"""``Scenario``: how one disturbance fills ``Params`` for a robot, and the registry.

A scenario module builds one ``Scenario`` and the package registers it; a user's own is
registered the same way. Every command (``stiffness``, ``sweep``, ``tune``) takes its
defaults — pulse timing, horizon, which axis a force acts on, how the mode is read — from
the scenario and the robot, never from another scenario's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..core.registry import Registry
from ..core.types import MODE_AXES, Params
from ..robots import Robot
from ..robots import get as get_robot

__all__ = [
    "Scenario",
    "get",
    "names",
    "params",
    "parse_vector",
    "register",
    "unregister",
    "with_wrench",
]


@dataclasses.dataclass(frozen=True)
class Scenario:
    """One disturbance scenario.

    Attributes:
      name: registry key (``--scenario NAME``).
      description: one line for humans.
      build: ``build(robot, dtype, t_on, t_off) -> Params`` (unbatched); t_on/t_off [s]
        are the force pulse's timing for scenarios with a force (None: the scenario's own
        default), ignored otherwise.
      duration: ``duration(robot) -> float``, the default horizon [s].
      force: True when the scenario is driven by the end-effector pulse, so its amplitude
        and direction (``impact.amplitude``, ``impact.direction``) may be swept and an
        apparent stiffness F/max|e| is defined.
      mode_axes: ``mode_axes(robot) -> "axis" | "any"``: the mode is read from |ξ| on the
        disturbance axis after its onset ("axis") or from any |ξ_i| over the whole run.
      end: ``end(params, summary) -> float | (n,)``: when the disturbance is over [s]
        (return times count from it); ``summary`` is a dict of ``Summary`` fields (numpy).
      supports: ``supports(robot) -> str | None``: None if the scenario runs on this robot,
        else the reason it does not (shown to the user).
      feedforward: ``feedforward(robot) -> "full" | "gravity"``, the default variant.
    """

    name: str
    description: str
    build: Callable
    duration: Callable
    force: bool
    mode_axes: Callable
    end: Callable
    supports: Callable = lambda robot: None
    feedforward: Callable = lambda robot: robot.stiffness.feedforward

    def check(self, robot: Robot | str) -> Robot:
        """The ``Robot``; ``ValueError`` naming both if this scenario does not support it."""
        robot = get_robot(robot)
        why = self.supports(robot)
        if why is not None:
            raise ValueError(f"scenario {self.name!r} does not support robot {robot.name!r}: {why}")
        return robot


_REGISTRY: Registry[Scenario] = Registry("scenario", Scenario)
register = _REGISTRY.register
unregister = _REGISTRY.unregister
names = _REGISTRY.names
get = _REGISTRY.get


def params(
    scenario, robot, dtype=None, *, t_on=None, t_off=None, point=None, torque=None
) -> Params:
    """``Params`` of ``scenario`` on ``robot`` (names or objects), checked for support;
    ``t_on``/``t_off`` [s] override the pulse timing of scenarios with a force, ``point``
    (3,) [m] (site frame) and ``torque`` (3,) [N·m] set where it acts (``with_wrench``)."""
    sc = get(scenario)
    rb = sc.check(robot)
    if (t_on is not None or t_off is not None) and not sc.force:
        raise ValueError(f"scenario {sc.name!r} has no force pulse; t_on/t_off do not apply")
    if (point is not None or torque is not None) and not sc.force:
        raise ValueError(f"scenario {sc.name!r} has no force pulse; point/torque do not apply")
    if t_on is not None and t_off is not None and not 0 <= t_on < t_off:
        raise ValueError(f"pulse timing must satisfy 0 <= t_on < t_off, got {t_on:g}, {t_off:g}")
    p = sc.build(rb, dtype, t_on, t_off)
    mode = sc.mode_axes(rb)
    if mode not in MODE_AXES:  # a user scenario's mistake, caught where it is made
        raise ValueError(
            f"scenario {sc.name!r}: mode_axes must be one of {MODE_AXES}, got {mode!r}"
        )
    return with_wrench(p, point=point, torque=torque)


def with_wrench(p: Params, point=None, torque=None) -> Params:
    """``p`` with the pulse applied at ``point`` (3,) [m], an offset from the hand site in
    the SITE frame (a tool tip: the plant then gets the torque r × F too), and with a
    ``torque`` (3,) [N·m] (world frame) of the pulse's profile (``Impact.point``,
    ``Impact.torque``); None leaves a field as it is. ``ValueError`` for a bad shape or a
    non-finite entry."""
    dtype = np.asarray(p.impact.amplitude).dtype
    upd = {}
    for name, val in (("point", point), ("torque", torque)):
        if val is None:
            continue
        v = np.asarray(val, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be 3 finite numbers, got {val!r}")
        upd[name] = _as_leaf(v, dtype)
    return p._replace(impact=p.impact._replace(**upd)) if upd else p


def _as_leaf(v, dtype):
    import jax.numpy as jnp

    return jnp.asarray(v, dtype)


def parse_vector(text: str, flag: str) -> np.ndarray:
    """``X,Y,Z`` → (3,) floats; ``ValueError`` naming ``flag`` otherwise."""
    try:
        v = np.array([float(x) for x in str(text).split(",") if x.strip()])
    except ValueError:
        raise ValueError(f"{flag} must be three comma-separated numbers, got {text!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{flag} must be three finite comma-separated numbers, got {text!r}")
    return v


def pulse_end(params: Params, summary=None):
    """End of the force pulse [s] (t_off), for ``Scenario.end``."""
    return float(np.max(np.asarray(params.impact.t_off)))
