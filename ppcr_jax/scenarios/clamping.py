"""``clamping``: a body region clamped on the path while the task goes on through it.

ISO/TS 15066's most dangerous case: a hand or an arm between the robot and a table while
the task, which does not know about the person, keeps advancing the reference. The
geometry and the body are ``scenarios.collision``'s clamped contact (the region's Annex A
spring K in front of a rigid surface at p_c = p_e(q0); the arm moves along −axis); the
path is a straight quintic from p_c − D·d to p_c + D·d with D = ``through`` (default
0.2 m): first contact at its middle, at the peak speed V, then D more of commanded
penetration while the path decelerates to rest (duration T = 3.75·D/V). The body is
released ``AFTER_END_S`` after the path ends (the hold measured from the first contact,
≈ T/2, is T/2 + ``AFTER_END_S``) and walks away; ``AFTER_RELEASE_S`` more are simulated
for the return to the nominal mode.

Without a post-impact strategy the quasi-static force grows with every millimetre the
reference advances (Remark 5: ≈ the reaction stiffness times D); ``Config.strategy``
"stop"/"retract" (``core.strategy``) abandon the path once the reaction mode has lasted
t_p. Metrics: ``analysis.clamping``.

    from ppcr_jax.scenarios import clamping
    p = clamping.clamping_params("panda", "hand", speed=0.25)      # Params (no strategy)
    n = clamping.n_steps(0.25, dt=1e-3)                            # its horizon
"""

from __future__ import annotations

import math

import numpy as np

from . import collision
from .base import Scenario

__all__ = [
    "AFTER_END_S",
    "AFTER_RELEASE_S",
    "THROUGH_M",
    "check_through",
    "clamping_params",
    "horizon",
    "n_steps",
    "release_time",
]

# The case: the path goes on 0.2 m past the first contact, as a programmed task
# that did not expect a person would (a typical pick-and-place stroke).
THROUGH_M = 0.2
AFTER_END_S = 1.0  # the body stays clamped this long after the path has ended [s]
AFTER_RELEASE_S = 1.0  # simulated after the release, for the return to nominal mode [s]


def check_through(through) -> float:
    """``through`` as a float; ``ValueError`` naming --through unless it is > 0 m."""
    d = float(through)
    if not (math.isfinite(d) and d > 0):
        raise ValueError(f"--through must be a finite distance > 0 m, got {through}")
    return d


def release_time(speed: float, through: float = THROUGH_M) -> float:
    """The hold after first contact [s]: T/2 + ``AFTER_END_S`` (first contact ≈ T/2)."""
    return 0.5 * collision.path_duration(speed, through) + AFTER_END_S


def horizon(speed: float, through: float = THROUGH_M) -> float:
    """Simulated time [s]: the path (T), the hold after it and ``AFTER_RELEASE_S``."""
    return collision.path_duration(speed, through) + AFTER_END_S + AFTER_RELEASE_S


def n_steps(speeds, dt: float, through: float = THROUGH_M) -> int:
    """Control periods that cover the slowest of ``speeds`` [m/s] at period ``dt`` [s]."""
    v = float(np.min(collision.check_speed(speeds)))
    return int(math.ceil(horizon(v, through) / dt))


def clamping_params(
    robot,
    region: str = collision.DEFAULT_REGION,
    speed: float = collision.DEFAULT_SPEED,
    dtype=None,
    *,
    through: float = THROUGH_M,
    base=None,
    axis: str | None = None,
):
    """``Params`` of one clamping (unbatched): ``collision.collision_params(...,
    "clamped", depth=through, hold=release_time(speed, through))``.

    Args:
      robot: name or ``Robot``; region: an ``iso15066.REGIONS`` key; speed: V [m/s] at
      first contact (> 0); through: how far the path goes on past first contact [m] (> 0);
      base: ``Params`` whose gains, K_v, strategy... to keep; axis: see ``collision``.
    Raises:
      ValueError: naming the parameter (region, --speed, --through, a path out of reach).
    """
    (v,) = collision.check_speed(speed)
    d = check_through(through)
    try:
        return collision.collision_params(
            robot,
            region,
            float(v),
            "clamped",
            dtype,
            depth=d,
            base=base,
            axis=axis,
            hold=release_time(float(v), d),
        )
    except ValueError as exc:
        if "cannot reach" not in str(exc):
            raise
        raise ValueError(
            f"--through {d:g} m: {str(exc).replace('collision', 'clamping', 1)} "
            "(the path runs --through before and after the contact point; give a shorter one)"
        ) from None


SCENARIO = Scenario(
    name="clamping",
    description=f"{collision.DEFAULT_REGION} clamped on the path, which goes on "
    f"{THROUGH_M:g} m past first contact at {collision.DEFAULT_SPEED:g} m/s (Remark 5; "
    "--strategy stop|retract)",
    build=lambda robot, dtype, t_on=None, t_off=None: clamping_params(robot, dtype=dtype),
    duration=lambda robot: horizon(collision.DEFAULT_SPEED),
    force=False,
    mode_axes=lambda robot: "any",
    # the body is released AFTER_END_S after the path's end
    end=lambda params, summary=None: float(np.max(np.asarray(params.task.duration))) + AFTER_END_S,
)
