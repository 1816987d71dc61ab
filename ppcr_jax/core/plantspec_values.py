"""Plant spec values: the keys, one key's value from any accepted form, checked and normalised.

The text forms (a number ``1.5``/``1e-3``/``2**19``, a range ``a:b``, a word), the file forms
(``[a, b]``, ``{"uniform": [a, b]}``, ``[x, y, z]``) and each key's rule (>= 0, > 0, whole
numbers, 0 or 1, ...) of ``core.plantspec`` (whose docstring lists the keys and units); the
spec itself, its views and its entry points are in ``plantspec``, the drawing of plants in
``plantspec_sample``. Pure Python/numpy.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

__all__ = [
    "ALIASES",
    "FIELD",
    "KEYS",
    "LIMITS",
    "UNITS",
    "WORDS",
    "Range",
    "fmt",
    "normalise",
    "unknown_key",
]

# The user-facing keys, in the order of ``to_dict``/``describe``, and the alias.
KEYS = (
    "payload",
    "payload_com",
    "payload_inertia",
    "payload_known",
    "link_mass",
    "armature",
    "viscous",
    "coulomb",
    "friction_width",
    "tau_max",
    "tau_rate",
    "speed_limit",
    "delay",
    "q_counts",
    "q_step",
    "q_noise",
    "qd_noise",
    "qd_filter_hz",
    "seed",
)
ALIASES = {"payload_mass": "payload"}
# The spec's dataclass field of each key (the same name, but for the payload mass).
FIELD = {k: ("payload_mass" if k == "payload" else k) for k in KEYS}

# The limit keys (a number, "robot" or "none") and the words they take.
LIMITS = ("tau_max", "tau_rate", "speed_limit")
WORDS = ("robot", "none")
_POWER = re.compile(r"^\s*(\d+)\s*\*\*\s*(\d+)\s*$")
# The largest exponent of the ``B**N`` form (2**1023 is the largest power of 2 a float holds;
# it keeps a typo such as 2**99999999 from taking seconds to compute).
_MAX_EXPONENT = 1023
UNITS = {
    "payload": "kg",
    "payload_com": "m",
    "payload_inertia": "kg·m²",
    "armature": "kg·m²",
    "viscous": "N·m·s/rad",
    "coulomb": "N·m",
    "friction_width": "rad/s",
    "tau_max": "N·m",
    "tau_rate": "N·m/s",
    "speed_limit": "rad/s",
    "q_step": "rad",
    "q_noise": "rad",
    "qd_noise": "rad/s",
    "qd_filter_hz": "Hz",
}


@dataclasses.dataclass(frozen=True)
class Range:
    """A uniform range [lo, hi] (lo == hi: a fixed value)."""

    lo: float
    hi: float

    @property
    def fixed(self) -> bool:
        return self.lo == self.hi

    @property
    def centre(self) -> float:
        return 0.5 * (self.lo + self.hi)


# ---------------------------------------------------------------------------- raw values


def fmt(x) -> str:
    """x in ``%g`` form, as the messages and ``describe`` print it."""
    return f"{x:g}"


def _number(key: str, text: str):
    """A number from text: ``int**int``, an int, or a float."""
    m = _POWER.match(text)
    if m:
        base, exp = int(m.group(1)), int(m.group(2))
        if exp > _MAX_EXPONENT:
            raise ValueError(f"{key}: exponent of {text.strip()!r} must be <= {_MAX_EXPONENT}")
        return base**exp
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{key}: {text.strip()!r} is not a number") from None


def _token(key: str, text: str):
    """A value of the text form: a word, a Range ``a:b``, or a number."""
    s = text.strip()
    if s.lower() in WORDS:
        return s.lower()
    if ":" in s:
        parts = s.split(":")
        if len(parts) != 2:
            raise ValueError(f"{key}: a range is a:b (two numbers), got {s!r}")
        return Range(*(_number(key, p) for p in parts))
    return _number(key, s)


def _element(key: str, v):
    if isinstance(v, str):
        return _number(key, v)
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{key}: {v!r} is not a number")
    return v


def _raw(key: str, v):
    """Any accepted form (text, number, [a, b], {"uniform": [a, b]}, [x, y, z], Range) →
    a word, a number, a Range or a 3-tuple."""
    if isinstance(v, str):
        return _token(key, v)
    if isinstance(v, Range):
        return v
    if isinstance(v, np.generic | np.ndarray):
        v = v.tolist()
    if isinstance(v, bool):
        if key == "payload_known":
            return int(v)
        raise ValueError(f"{key}: {v!r} is not a number")
    if isinstance(v, int | float):
        return v
    if isinstance(v, dict):
        if set(v) != {"uniform"}:
            raise ValueError(f"{key}: a range table is {{'uniform': [a, b]}}, got {v!r}")
        u = v["uniform"]
        if not isinstance(u, list | tuple) or len(u) != 2:
            raise ValueError(f"{key}: 'uniform' needs [a, b], got {u!r}")
        return Range(*(_element(key, x) for x in u))
    if isinstance(v, list | tuple):
        if len(v) == 2:
            return Range(*(_element(key, x) for x in v))
        if len(v) == 3:
            return tuple(_element(key, x) for x in v)
        raise ValueError(f"{key}: a list must be a range [a, b] or a vector [x, y, z], got {v!r}")
    raise ValueError(f"{key}: must be a number or a range a:b, got {v!r}")


# ---------------------------------------------------------------------------- normalisers


def _finite(key: str, x) -> float:
    try:
        x = float(x)
    except OverflowError:  # an int beyond the float range
        x = math.inf
    if not math.isfinite(x):
        raise ValueError(f"{key}: must be finite, got {fmt(x)}")
    return x


def _as_range(key: str, v, *, positive: bool = False, what: str = "") -> Range:
    """A Range checked finite, ordered and >= 0 (> 0 where ``positive``)."""
    if isinstance(v, str):
        raise ValueError(f"{key}: must be a number or a range a:b, got {v!r}")
    if isinstance(v, tuple):
        raise ValueError(f"{key}: must be a number or a range a:b, got the vector {list(v)}")
    r = v if isinstance(v, Range) else Range(v, v)
    lo, hi = _finite(key, r.lo), _finite(key, r.hi)
    if lo > hi:
        raise ValueError(f"{key}: range {fmt(lo)}:{fmt(hi)} is reversed (a:b needs a <= b)")
    unit = f" [{UNITS[key]}]" if key in UNITS else ""
    if positive and lo <= 0:
        raise ValueError(f"{key}: must be > 0{unit}{what}, got {fmt(lo)}")
    if lo < 0:
        raise ValueError(f"{key}: must be >= 0{unit}{what}, got {fmt(lo)}")
    return Range(lo, hi)


def _fixed(key: str, v, allowed: str) -> float:
    """A single number (a Range a:a counts as one)."""
    if isinstance(v, Range):
        if not v.fixed:
            raise ValueError(f"{key}: must be {allowed}, got the range {fmt(v.lo)}:{fmt(v.hi)}")
        v = v.lo
    if isinstance(v, str | tuple):
        raise ValueError(f"{key}: must be {allowed}, got {v!r}")
    return _finite(key, v)


def _whole(key: str, x: float, allowed: str) -> int:
    if not float(x).is_integer():
        raise ValueError(f"{key}: must be {allowed}, got {fmt(x)}")
    return int(x)


def _norm_com(key, v):
    if isinstance(v, tuple):
        return tuple(_finite(key, x) for x in v)
    if not isinstance(v, Range):
        r = _as_range(key, v, what=" (the com radius)")
        return Range(0.0, r.hi)  # a fixed radius r: the ball |c| <= r
    return _as_range(key, v, what=" (the com radius)")


def _norm_known(key, v):
    x = _fixed(key, v, "0 or 1")
    if x not in (0.0, 1.0):
        raise ValueError(f"{key}: must be 0 or 1, got {fmt(x)}")
    return int(x)


def _norm_link(key, v):
    f = _fixed(key, v, "a number f in [0, 1) (link_scale in [1 - f, 1 + f])")
    if not 0 <= f < 1:
        raise ValueError(f"{key}: must be in [0, 1) (link_scale in [1 - f, 1 + f]), got {fmt(f)}")
    return f


def _norm_limit(key, v):
    if isinstance(v, str):
        if v not in WORDS:
            raise ValueError(f"{key}: must be a number > 0, 'robot' or 'none', got {v!r}")
        return v
    x = _fixed(key, v, "a number > 0, 'robot' or 'none'")
    if x <= 0:
        raise ValueError(f"{key}: must be > 0 [{UNITS[key]}] ('none': no limit), got {fmt(x)}")
    return x


def _norm_delay(key, v):
    r = _as_range(key, v, what=" control periods")
    for x in (r.lo, r.hi):
        _whole(key, x, "whole numbers of control periods >= 0")
    return r


def _norm_counts(key, v):
    x = _fixed(key, v, "a whole number of counts per turn > 0")
    if x <= 0:
        raise ValueError(f"{key}: must be > 0 counts per turn, got {fmt(x)}")
    return _whole(key, x, "a whole number of counts per turn > 0")


def _norm_seed(key, v):
    x = _fixed(key, v, "a whole number >= 0")
    if x < 0:
        raise ValueError(f"{key}: must be a whole number >= 0, got {fmt(x)}")
    return _whole(key, x, "a whole number >= 0")


def _norm_nonneg(key, v):
    return _as_range(key, v)


def _norm_positive(key, v):
    return _as_range(key, v, positive=True)


_NORMALISE = {
    "payload": _norm_nonneg,
    "payload_com": _norm_com,
    "payload_inertia": _norm_nonneg,
    "payload_known": _norm_known,
    "link_mass": _norm_link,
    "armature": _norm_nonneg,
    "viscous": _norm_nonneg,
    "coulomb": _norm_nonneg,
    "friction_width": _norm_positive,
    "tau_max": _norm_limit,
    "tau_rate": _norm_limit,
    "speed_limit": _norm_limit,
    "delay": _norm_delay,
    "q_counts": _norm_counts,
    "q_step": _norm_nonneg,
    "q_noise": _norm_nonneg,
    "qd_noise": _norm_nonneg,
    "qd_filter_hz": _norm_nonneg,
    "seed": _norm_seed,
}


def unknown_key(key: str) -> ValueError:
    """The error for a key that is not a plant spec key (it lists the allowed ones)."""
    allowed = ", ".join(KEYS + tuple(ALIASES))
    return ValueError(f"{key}: unknown plant spec key; allowed: {allowed}")


def normalise(key: str, v):
    """Any accepted value form of ``key`` (``_raw``), checked and held normalised (the
    field's value in ``PlantSpec``); raises ValueError with a one-line message."""
    return _NORMALISE[key](key, _raw(key, v))
