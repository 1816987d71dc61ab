"""The desired path in scalars: the paper's quintic and Remark 5's smoothstep ramps.

``quintic`` gives the path parameter s(t) ∈ [0, 1] of p_d = p0 + (pf − p0)·s; ``ramp``
and ``ramp_area`` are the stop/resume/retract ramps of ``core.strategy`` and their time
integral (the time scaling τ(t) = t − ∫S_stop + ∫S_resume). Plain floats, no arrays.

Units: s; ramps and s dimensionless, their derivatives 1/s and 1/s².
"""

from __future__ import annotations

__all__ = ["quintic", "ramp", "ramp_area"]


def quintic(t: float, T: float):
    """(s, ṡ, s̈) of the quintic 10s³ − 15s⁴ + 6s⁵ of s = t/T (T > 0 [s]), held at 0
    before 0 and at 1 after T."""
    s = min(max(t / T, 0.0), 1.0)
    pos = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    if 0.0 <= t <= T:
        vel = 30.0 * s * s * (1.0 - s) * (1.0 - s) / T
        acc = 60.0 * s * (1.0 + s * (-3.0 + 2.0 * s)) / (T * T)
    else:
        vel = acc = 0.0
    return pos, vel, acc


def ramp(t: float, t0: float, T: float):
    """(S, Ṡ, S̈) of the smoothstep 10u³ − 15u⁴ + 6u⁵ of u = (t − t0)/T (0 before t0 and
    while t0 = ∞, 1 after t0 + T)."""
    if not t > t0:
        return 0.0, 0.0, 0.0
    u = (t - t0) / T
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    w = 1.0 - u
    return (
        u * u * u * (10.0 - 15.0 * u + 6.0 * u * u),
        30.0 * u * u * w * w / T,
        (60.0 * u * w * (1.0 - 2.0 * u) / (T * T)),
    )


def ramp_area(t: float, t0: float, T: float) -> float:
    """∫ S dt from t0 to t [s]: T(5u⁴/2 − 3u⁵ + u⁶) on the ramp, T/2 + (t − t0 − T) after."""
    if not t > t0:
        return 0.0
    u = (t - t0) / T
    if u >= 1.0:
        return t - t0 - 0.5 * T
    return T * u**4 * (2.5 + u * (-3.0 + u))
