"""ISO/TS 15066:2016 Annex A: body-region limits and the rigid-robot speed formula.

The numbers come from ``ppcr_jax/data/iso_ts_15066.json`` (every value with its sources;
``ppcr_jax/data/SOURCES.md`` says how they were compiled and how confident they are —
verify against the licensed standard before using them for safety):

  F_qs   Table A.2, maximum permissible quasi-static force of the body region [N]
  F_T    transient force = 2·F_qs (Table A.2 note c); None for skull/forehead and face,
         where transient contact is not permissible (clause A.3.2)
  K      Table A.3, effective spring constant of the body model [N/m]
  m_H    Table A.3, effective mass of the body region [kg]

Annex A's power-and-force-limiting speed for a rigid robot: the robot's kinetic energy
½μv² goes into the body's spring F²/(2K), so

  v_max = F_max / √(μ K),   μ = (1/m_H + 1/m_R)⁻¹                          (A.6)

with m_R the robot's effective mass in the direction of motion (this package takes it
from the arm's operational-space inertia Λ at the contact configuration:
m_R = 1 / (dᵀ Λ⁻¹ d), Λ⁻¹ = J M⁻¹ Jᵀ; see ``analysis.safety.reflected_mass``).

    from ppcr_jax.core import iso15066
    hand = iso15066.region("hand")           # Region(key='hand', F_qs=140, F_T=280, ...)
    iso15066.rigid_speed_limit(hand.F_T, hand.K, hand.m_H, m_R=3.2)   # [m/s]

No MuJoCo, no JAX: plain floats.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import math
from typing import NamedTuple

__all__ = [
    "REGIONS",
    "Region",
    "reduced_mass",
    "region",
    "regions",
    "rigid_peak_force",
    "rigid_speed_limit",
]

# CLI key → Annex A's body-region name (Table A.2/A.3 spelling in the data file).
REGIONS = {
    "skull": "Skull and forehead",
    "face": "Face",
    "neck": "Neck",
    "back": "Back and shoulders",
    "chest": "Chest",
    "abdomen": "Abdomen",
    "pelvis": "Pelvis",
    "upper_arm": "Upper arms and elbow joints",
    "lower_arm": "Lower arms and wrist joints",
    "hand": "Hands and fingers",
    "thigh": "Thighs and knees",
    "lower_leg": "Lower legs",
}


class Region(NamedTuple):
    """One Annex A body region.

    key: the CLI name (``REGIONS``); name: Annex A's; F_qs [N]; F_T [N] or None (transient
    contact not permissible); K [N/m]; m_H [kg].
    """

    key: str
    name: str
    F_qs: float
    F_T: float | None
    K: float
    m_H: float


def _value(entry):
    return entry["value"] if isinstance(entry, dict) else entry


@functools.lru_cache(maxsize=1)
def regions() -> dict:
    """{key: ``Region``} for the 12 regions of Table A.3, in ``REGIONS`` order."""
    path = importlib.resources.files("ppcr_jax") / "data" / "iso_ts_15066.json"
    data = json.loads(path.read_text())
    by_name = {r["body_region"].lower(): r for r in data["body_regions"]}
    out = {}
    for key, name in REGIONS.items():
        r = by_name.get(name.lower())
        if r is None:  # the data file and this table must name the same regions
            raise RuntimeError(f"iso_ts_15066.json has no body region {name!r}")
        F_qs = float(_value(r["max_quasi_static_force_N"]))
        mult = r["transient_contact"]["force_multiplier_F_T"]
        out[key] = Region(
            key=key,
            name=r["body_region"],
            F_qs=F_qs,
            F_T=None if mult is None else float(mult) * F_qs,
            K=1000.0 * float(_value(r["effective_spring_constant_K_N_per_mm"])),
            m_H=float(_value(r["effective_mass_m_H_kg"])),
        )
    return out


def region(key: str) -> Region:
    """The ``Region`` named ``key``; ``ValueError`` naming the allowed keys otherwise."""
    table = regions()
    if key not in table:
        raise ValueError(
            f"--region must be one of {', '.join(table)} (ISO/TS 15066 Annex A body "
            f"regions), got {key!r}"
        )
    return table[key]


def reduced_mass(m_H: float, m_R: float) -> float:
    """μ = (1/m_H + 1/m_R)⁻¹ [kg]; m_H = inf (a clamped body) gives μ = m_R."""
    if not (m_H > 0 and m_R > 0):
        raise ValueError(f"masses must be > 0 kg, got m_H = {m_H}, m_R = {m_R}")
    return 1.0 / (1.0 / m_H + 1.0 / m_R)


def rigid_speed_limit(F_max: float, K: float, m_H: float, m_R: float) -> float:
    """Annex A's v_max = F_max/√(μK) [m/s] for a rigid robot of effective mass m_R [kg]
    hitting a body of spring constant K [N/m] and effective mass m_H [kg]."""
    return float(F_max) / math.sqrt(reduced_mass(m_H, m_R) * float(K))


def rigid_peak_force(v: float, K: float, m_H: float, m_R: float) -> float:
    """The peak force F = v·√(μK) [N] of a rigid robot hitting the body at speed v [m/s]."""
    return float(v) * math.sqrt(reduced_mass(m_H, m_R) * float(K))
