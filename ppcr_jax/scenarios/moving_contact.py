"""``moving_contact``: the LWR4+ moves along a 2 s quintic from the paper's start
configuration into a person's back (section 4.2's moving contact).

The back is ISO/TS 15066 Annex A's body model for "back and shoulders" (Table A.3: spring
K = 35,000 N/m, effective mass m_H = 40 kg; ``ppcr_jax/data/iso_ts_15066.json``): a plane
crossing the straight path at ``WALL_FRACTION`` of its length, normal back along the path,
which the person starts to walk away from ``RETREAT_DELAY_S`` after the first contact at
``RETREAT_SPEED``. No pulse; the impedance baseline runs at K_p = ``IMPEDANCE_KP``.
Return times count from the peak contact force. LWR4+ only (its start configuration and
goal are the paper's).
"""

from __future__ import annotations

import functools

import numpy as np

from ..core.types import replace
from .base import Scenario

ROBOT = "lwr4plus"
Q0_DEG = (0.0, 30.0, 9.0, -60.0, -14.0, 22.0, -9.0)  # the paper's q(0) [deg]
P0_PAPER = (-0.668, -0.058, 0.626)  # the paper's p(0) [m] (FK(q(0)) here differs slightly)
P_F = (-0.431, 0.6, 0.5)  # the goal [m]
DURATION = 2.0  # of the quintic [s]
HORIZON_S = 3.0
BACK_STIFFNESS_N_PER_M = 35_000.0
BACK_MASS_KG = 40.0
WALL_FRACTION = 0.45  # where the back's plane crosses the straight path
RETREAT_DELAY_S = 0.3
RETREAT_SPEED = 0.5  # [m/s]
IMPEDANCE_KP = 10_073.0  # [N/m]


@functools.lru_cache(maxsize=1)
def start() -> np.ndarray:
    """p(0) = FK(q(0)) [m], (3,) (MuJoCo C kinematics)."""
    from ..robots import get

    return get(ROBOT).hold_point(np.deg2rad(Q0_DEG))


def wall_geometry() -> tuple[np.ndarray, np.ndarray, float]:
    """(point [m] (3,), unit normal (3,), time [s] at which p_d reaches the plane).

    The plane crosses the straight path p(0) → p_f at ``WALL_FRACTION`` of its length;
    its normal points back along the path (into free space, towards the arm)."""
    p0 = start()
    d = np.asarray(P_F) - p0
    point = p0 + WALL_FRACTION * d
    normal = -d / np.linalg.norm(d)
    # Quintic fraction 10s³ − 15s⁴ + 6s⁵ = WALL_FRACTION, solved by bisection.
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if 10 * mid**3 - 15 * mid**4 + 6 * mid**5 < WALL_FRACTION:
            lo = mid
        else:
            hi = mid
    return point, normal, 0.5 * (lo + hi) * DURATION


def peak_speed() -> float:
    """max_t ‖ṗ_d(t)‖ of the quintic [m/s] (= 1.875·L/T)."""
    return 1.875 * float(np.linalg.norm(np.asarray(P_F) - start())) / DURATION


def build(robot, dtype, t_on=None, t_off=None, with_person: bool = True):
    """The moving contact's ``Params`` (``with_person=False``: free motion)."""
    point, normal, _ = wall_geometry()
    return replace(
        robot.params(dtype),
        **{
            "q0": np.deg2rad(Q0_DEG),
            "task.p0": start(),
            "task.pf": np.asarray(P_F),
            "task.duration": DURATION,
            "impact.amplitude": 0.0,
            "wall.stiffness": BACK_STIFFNESS_N_PER_M if with_person else 0.0,
            "wall.point": point,
            "wall.normal": normal,
            "wall.t_on": 0.0,
            "wall.t_off": np.inf,
            "wall.mass": BACK_MASS_KG,
            "wall.retreat_delay": RETREAT_DELAY_S,
            "wall.retreat_speed": RETREAT_SPEED,
            "impedance.kp_high": IMPEDANCE_KP,
            "impedance.delay": 1e9,
        },
    )


SCENARIO = Scenario(
    name="moving_contact",
    description="LWR4+ 2 s path into a person's back (spring-mass, retreating; section 4.2)",
    build=build,
    duration=lambda robot: HORIZON_S,
    force=False,
    mode_axes=lambda robot: "any",
    end=lambda params, summary: summary["t_peak_force"],
    supports=lambda robot: None if robot.name == ROBOT else f"it is defined for {ROBOT!r} only",
)
