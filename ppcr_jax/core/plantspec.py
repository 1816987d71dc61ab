"""Plant specs: ranges of ``Plant`` leaves, parsed from text or a file, sampled reproducibly.

A spec says, per key, a fixed value or a uniform range; ``PlantSpec.sample`` draws a batch
of ``Plant`` s from it (pure numpy on the host, then ``jnp.asarray``), ``nominal`` gives the
centre plant, ``bounds`` the worst cases, ``max_delay`` the ``Config.max_delay`` it needs.

Forms (``load`` picks one):

- text: ``key=value,key=value,...`` with value a number (``1.5``, ``1e-3``, ``2**19``), a
  uniform range ``a:b`` (a <= b), or a word (``robot``, ``none``) where allowed. The empty
  string is the empty spec (the ideal plant, with the robot's own limits).
- ``.json`` / ``.toml`` file: one object/table of the same keys; a range is a 2-list
  ``[a, b]`` or ``{"uniform": [a, b]}``, a fixed value a number; a string value is read as
  in the text form; ``payload_com`` may also be a fixed 3-list ``[x, y, z]``.

Keys (units; "range" = fixed or uniform ``a:b``; not given = the ideal plant's value):

==================  =============  ===========================================================
key                 unit           meaning
==================  =============  ===========================================================
payload             kg             payload mass (alias ``payload_mass``), range >= 0
payload_com         m              radius: the com is uniform in the ball ``|c| <= r`` (fixed r)
                                   or the shell ``a <= |c| <= b`` (range), in the site frame;
                                   or a fixed vector ``[x, y, z]`` (files only). Default 0
payload_inertia     kg·m²          principal moments, one value for the 3 axes, range >= 0
payload_known       —              0 (unknown to the controller, default) or 1 (known)
link_mass           fraction       f in [0, 1): each joint's ``link_scale`` is uniform in
                                   [1 − f, 1 + f], independently
armature            kg·m²          per joint, each drawn independently, range >= 0
viscous             N·m·s/rad      per joint, each drawn independently, range >= 0
coulomb             N·m            per joint, each drawn independently, range >= 0
friction_width      rad/s          range > 0 (default ``plant.FRICTION_WIDTH``)
tau_max             N·m            a number > 0 (all joints), ``robot`` (default: the robot's
                                   own limits, ``defaults`` of ``sample``; inf where it has
                                   none) or ``none`` (inf: no limit)
tau_rate            N·m/s          as ``tau_max``
speed_limit         rad/s          as ``tau_max`` (flagged, not enforced)
delay               control        whole numbers >= 0; ``0:2`` is uniform over {0, 1, 2}
                    periods
q_counts            counts/turn    encoder resolution, a whole number > 0 (``2**19`` accepted):
                                   q_step = 2π / counts
q_step              rad            the encoder quantum directly, range >= 0 (not with q_counts)
q_noise             rad            σ of the white noise on q, range >= 0
qd_noise            rad/s          σ of the white noise on q̇, range >= 0
qd_filter_hz        Hz             q̇ low-pass cut-off (0: q̇ measured), range >= 0
seed                —              the base seed of the noise streams, a whole number >= 0
                                   (default 0)
==================  =============  ===========================================================

Sampling (``PlantSpec.sample(n, nv=..., seed=s)``): sample k in 0..n−1 uses its own
generator ``numpy.random.default_rng([s, k])``, so it does not depend on n (fresh plants =
another s). Each sample draws, whatever keys are given (so a key's draws never shift
another's), first ``rng.random(len(SCALAR_DRAWS) + nv·len(JOINT_DRAWS))`` — one uniform u
per entry of ``SCALAR_DRAWS`` in that order, then nv per entry of ``JOINT_DRAWS`` — then
``rng.standard_normal(3)`` (the com direction). A range [a, b] maps u to a + u (b − a);
``delay`` to a + ⌊u (b − a + 1)⌋; ``payload_com`` to the radius
(a³ + u (b³ − a³))^(1/3) (uniform in the shell's volume) along the normalised normal draw;
``link_mass`` to 1 + f (2u − 1). The ``Plant.seed`` leaf of sample k (its noise stream) is
drawn by ``default_rng([spec.seed, s, k]).integers(2**24)``: fresh plants get fresh noise.
"""

from __future__ import annotations

import dataclasses
import json
import math
import operator
import os
import re
import tomllib
from typing import Any

import jax.numpy as jnp
import numpy as np

from ppcr_jax.core import plant as _plant

__all__ = [
    "JOINT_DRAWS",
    "KEYS",
    "SCALAR_DRAWS",
    "PlantSpec",
    "Range",
    "load",
    "parse",
    "parse_file",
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
_FIELD = {k: ("payload_mass" if k == "payload" else k) for k in KEYS}
_KEY = {f: k for k, f in _FIELD.items()}

# The per-sample uniform draws, in order (``sample``): one each, then nv each.
SCALAR_DRAWS = (
    "payload_mass",
    "payload_com",
    "payload_inertia",
    "friction_width",
    "delay",
    "q_step",
    "q_noise",
    "qd_noise",
    "qd_filter_hz",
)
JOINT_DRAWS = ("link_mass", "armature", "viscous", "coulomb")
# The limit keys (a number, "robot" or "none") and the words they take.
LIMITS = ("tau_max", "tau_rate", "speed_limit")
WORDS = ("robot", "none")
# Noise-stream seeds are drawn below ``plant.validate``'s limit (exact in float32 < 2**24).
NOISE_SEED_MOD = 2**24

_POWER = re.compile(r"^\s*(\d+)\s*\*\*\s*(\d+)\s*$")
# The largest exponent of the ``B**N`` form (2**1023 is the largest power of 2 a float holds;
# it keeps a typo such as 2**99999999 from taking seconds to compute).
_MAX_EXPONENT = 1023
_UNITS = {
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


def _g(x) -> str:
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
        raise ValueError(f"{key}: must be finite, got {_g(x)}")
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
        raise ValueError(f"{key}: range {_g(lo)}:{_g(hi)} is reversed (a:b needs a <= b)")
    unit = f" [{_UNITS[key]}]" if key in _UNITS else ""
    if positive and lo <= 0:
        raise ValueError(f"{key}: must be > 0{unit}{what}, got {_g(lo)}")
    if lo < 0:
        raise ValueError(f"{key}: must be >= 0{unit}{what}, got {_g(lo)}")
    return Range(lo, hi)


def _fixed(key: str, v, allowed: str) -> float:
    """A single number (a Range a:a counts as one)."""
    if isinstance(v, Range):
        if not v.fixed:
            raise ValueError(f"{key}: must be {allowed}, got the range {_g(v.lo)}:{_g(v.hi)}")
        v = v.lo
    if isinstance(v, str | tuple):
        raise ValueError(f"{key}: must be {allowed}, got {v!r}")
    return _finite(key, v)


def _whole(key: str, x: float, allowed: str) -> int:
    if not float(x).is_integer():
        raise ValueError(f"{key}: must be {allowed}, got {_g(x)}")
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
        raise ValueError(f"{key}: must be 0 or 1, got {_g(x)}")
    return int(x)


def _norm_link(key, v):
    f = _fixed(key, v, "a number f in [0, 1) (link_scale in [1 - f, 1 + f])")
    if not 0 <= f < 1:
        raise ValueError(f"{key}: must be in [0, 1) (link_scale in [1 - f, 1 + f]), got {_g(f)}")
    return f


def _norm_limit(key, v):
    if isinstance(v, str):
        if v not in WORDS:
            raise ValueError(f"{key}: must be a number > 0, 'robot' or 'none', got {v!r}")
        return v
    x = _fixed(key, v, "a number > 0, 'robot' or 'none'")
    if x <= 0:
        raise ValueError(f"{key}: must be > 0 [{_UNITS[key]}] ('none': no limit), got {_g(x)}")
    return x


def _norm_delay(key, v):
    r = _as_range(key, v, what=" control periods")
    for x in (r.lo, r.hi):
        _whole(key, x, "whole numbers of control periods >= 0")
    return r


def _norm_counts(key, v):
    x = _fixed(key, v, "a whole number of counts per turn > 0")
    if x <= 0:
        raise ValueError(f"{key}: must be > 0 counts per turn, got {_g(x)}")
    return _whole(key, x, "a whole number of counts per turn > 0")


def _norm_seed(key, v):
    x = _fixed(key, v, "a whole number >= 0")
    if x < 0:
        raise ValueError(f"{key}: must be a whole number >= 0, got {_g(x)}")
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


def _unknown(key: str) -> ValueError:
    allowed = ", ".join(KEYS + tuple(ALIASES))
    return ValueError(f"{key}: unknown plant spec key; allowed: {allowed}")


# ---------------------------------------------------------------------------- the spec


@dataclasses.dataclass(frozen=True)
class PlantSpec:
    """Ranges of ``Plant`` leaves (see the module docstring for the keys and units).

    Fields take any accepted value form (a number, ``"a:b"``, ``[a, b]``,
    ``{"uniform": [a, b]}``, a ``Range``, a word where allowed) and hold it normalised:
    None (not given), a ``Range`` (ranged keys; a fixed ``payload_com`` radius r is
    ``Range(0, r)``, a fixed com vector a 3-tuple), a float (``link_mass``, limits) or
    "robot"/"none" (limits), an int (``payload_known``, ``q_counts``, ``seed``).
    """

    payload_mass: Any = None
    payload_com: Any = None
    payload_inertia: Any = None
    payload_known: Any = None
    link_mass: Any = None
    armature: Any = None
    viscous: Any = None
    coulomb: Any = None
    friction_width: Any = None
    tau_max: Any = None
    tau_rate: Any = None
    speed_limit: Any = None
    delay: Any = None
    q_counts: Any = None
    q_step: Any = None
    q_noise: Any = None
    qd_noise: Any = None
    qd_filter_hz: Any = None
    seed: Any = 0

    def __post_init__(self):
        for key in KEYS:
            f = _FIELD[key]
            v = getattr(self, f)
            if v is None:
                continue
            object.__setattr__(self, f, _NORMALISE[key](key, _raw(key, v)))
        if self.q_counts is not None and self.q_step is not None:
            raise ValueError("q_counts, q_step: give one of them, not both (q_step = 2π/q_counts)")

    # -------------------------------------------------------------- constructors

    @classmethod
    def from_dict(cls, d: dict) -> PlantSpec:
        """The spec of a mapping key → value (``to_dict``'s, or a parsed file's)."""
        if not isinstance(d, dict):
            raise ValueError(f"plant spec: must be a mapping of key → value, got {d!r}")
        fields: dict[str, Any] = {}
        for name, v in d.items():
            key = ALIASES.get(str(name).strip().lower(), str(name).strip().lower())
            if key not in _FIELD:
                raise _unknown(str(name))
            if _FIELD[key] in fields:
                raise ValueError(f"{name}: given twice (payload_mass is an alias of payload)")
            fields[_FIELD[key]] = v
        return cls(**fields)

    # -------------------------------------------------------------- views

    def _given(self):
        """(key, value) of the keys given, in ``KEYS`` order (seed when not 0)."""
        for key in KEYS:
            v = getattr(self, _FIELD[key])
            if key == "seed":
                if v:
                    yield key, v
            elif v is not None:
                yield key, v

    def to_dict(self) -> dict:
        """The given keys as JSON-serialisable values (a fixed value a number, a range
        [a, b]); ``PlantSpec.from_dict(spec.to_dict()) == spec``."""
        out = {}
        for key, v in self._given():
            if isinstance(v, Range):
                vals = [int(v.lo), int(v.hi)] if key == "delay" else [v.lo, v.hi]
                out[key] = vals[0] if v.fixed and key != "payload_com" else vals
            elif isinstance(v, tuple):
                out[key] = list(v)
            else:
                out[key] = v
        return out

    @property
    def max_delay(self) -> int:
        """The largest delay the spec can draw [control periods] (0 if not given): the
        ``Config.max_delay`` its plants need."""
        return 0 if self.delay is None else int(self.delay.hi)

    def bounds(self) -> dict[str, tuple[float, float]]:
        """(lo, hi) of each given key's drawn quantity, in its units: ``payload_com`` the
        com radius, ``link_mass`` the link scale (1 − f, 1 + f), a limit its value (inf for
        "none"; "robot" limits are left out: they are the robot's); ``seed`` left out."""
        out = {}
        for key, v in self._given():
            if key == "seed" or v == "robot":
                continue
            if isinstance(v, Range):
                out[key] = (v.lo, v.hi)
            elif isinstance(v, tuple):
                r = float(np.linalg.norm(v))
                out[key] = (r, r)
            elif key == "link_mass":
                out[key] = (1.0 - v, 1.0 + v)
            elif v == "none":
                out[key] = (math.inf, math.inf)
            else:
                out[key] = (float(v), float(v))
        return out

    def describe(self) -> str:
        """One line for reports, e.g. ``payload 0–1.5 kg (com within 0.1 m), link mass
        ±10 %, coulomb 0–0.5 N·m, delay 0–2 periods``."""

        def rng(r: Range, unit: str) -> str:
            s = _g(r.lo) if r.fixed else f"{_g(r.lo)}–{_g(r.hi)}"
            return f"{s} {unit}" if unit else s

        def com(c) -> str:
            if isinstance(c, tuple):
                return f"com at [{', '.join(_g(x) for x in c)}] m"
            if c.lo == 0:
                return f"com within {_g(c.hi)} m"
            return f"com {rng(c, 'm')} from the site"

        parts = []
        for key, v in self._given():
            if key == "payload":
                s = f"payload {rng(v, 'kg')}"
                if self.payload_com is not None:
                    s += f" ({com(self.payload_com)})"
                parts.append(s)
            elif key == "payload_com":
                if self.payload_mass is None:
                    parts.append(f"payload {com(v)}")
            elif key == "payload_known":
                parts.append("payload known" if v else "payload unknown")
            elif key == "link_mass":
                parts.append(f"link mass ±{_g(100 * v)} %")
            elif key in LIMITS:
                if v == "robot":
                    parts.append(f"{key} of the robot")
                elif v == "none":
                    parts.append(f"no {key}")
                else:
                    parts.append(f"{key} {_g(v)} {_UNITS[key]}")
            elif key == "delay":
                parts.append(f"delay {rng(v, '')} period{'' if v.hi == 1 else 's'}")
            elif key == "q_counts":
                parts.append(f"encoder {v} counts/turn")
            elif key == "seed":
                parts.append(f"noise seed {v}")
            else:
                parts.append(f"{key.replace('_', ' ')} {rng(v, _UNITS.get(key, ''))}")
        return ", ".join(parts) if parts else "ideal plant (robot limits)"

    # -------------------------------------------------------------- plants

    def _limits(self, nv: int, defaults: dict | None) -> dict[str, np.ndarray]:
        defaults = {} if defaults is None else dict(defaults)
        unknown = set(defaults) - set(LIMITS)
        if unknown:
            raise ValueError(f"defaults: unknown key(s) {sorted(unknown)}; allowed: {LIMITS}")
        out = {}
        for key in LIMITS:
            v = getattr(self, key)
            if v == "none":
                out[key] = np.full(nv, np.inf)
            elif v is None or v == "robot":
                d = defaults.get(key)
                if d is None:
                    out[key] = np.full(nv, np.inf)
                    continue
                d = np.asarray(d, dtype=float)
                if d.shape not in ((), (nv,)):
                    raise ValueError(
                        f"defaults[{key!r}]: must have {nv} entries (one per joint), "
                        f"got shape {d.shape}"
                    )
                if not np.all(d > 0):  # also rejects NaN; inf (no limit) passes
                    raise ValueError(
                        f"defaults[{key!r}]: must be > 0 (inf: no limit), got {d.tolist()}"
                    )
                out[key] = np.broadcast_to(d, (nv,)).copy()
            else:
                out[key] = np.full(nv, float(v))
        return out

    def _q_step(self):
        if self.q_counts is not None:
            return Range(2 * math.pi / self.q_counts, 2 * math.pi / self.q_counts)
        return self.q_step

    def _build(self, leaves: dict, nv: int, dtype) -> _plant.Plant:
        plant = _plant.Plant(**leaves)
        _plant.validate(plant, nv, self.max_delay)
        dtype = jnp.dtype(dtype or jnp.result_type(float))
        return _plant.Plant(*(jnp.asarray(x, dtype) for x in plant))

    def sample(
        self,
        n: int,
        *,
        nv: int,
        seed: int = 0,
        defaults: dict | None = None,
        dtype=None,
    ) -> _plant.Plant:
        """n plants drawn from the spec: leaves of shape (n,), (n, 3) or (n, nv).

        Reproducible: sample k draws from ``numpy.random.default_rng([seed, k])`` in the
        order of the module docstring, so it depends on (spec, nv, seed, k) only.
        ``defaults``: the robot's limits ``{"tau_max", "tau_rate", "speed_limit"}``, each
        an (nv,) array [N·m, N·m/s, rad/s] or None (no limit), for the keys left at
        "robot" (or not given). ``dtype``: of the leaves (default: JAX's float)."""
        n = _int_arg("n", n, 0)
        nv = _int_arg("nv", nv, 1)
        seed = _int_arg("seed", seed, 0)
        limits = self._limits(nv, defaults)
        m = len(SCALAR_DRAWS) + nv * len(JOINT_DRAWS)
        U = np.empty((n, m))
        Z = np.empty((n, 3))
        for k in range(n):
            g = np.random.default_rng([seed, k])
            U[k] = g.random(m)
            Z[k] = g.standard_normal(3)
        col = {f: U[:, i] for i, f in enumerate(SCALAR_DRAWS)}
        s = len(SCALAR_DRAWS)
        for j, f in enumerate(JOINT_DRAWS):
            col[f] = U[:, s + j * nv : s + (j + 1) * nv]

        def draw(r: Range | None, u, default: float = 0.0):
            if r is None:
                return np.full(u.shape, default)
            return np.clip(r.lo + u * (r.hi - r.lo), r.lo, r.hi)

        com = self.payload_com
        if com is None:
            c = np.zeros((n, 3))
        elif isinstance(com, tuple):
            c = np.broadcast_to(np.asarray(com), (n, 3)).copy()
        else:
            a, b = com.lo, com.hi
            ratio = a / b if b > 0 else 1.0
            u = col["payload_com"]
            radius = np.clip(b * np.cbrt(ratio**3 + u * (1 - ratio**3)), a, b)
            norm = np.linalg.norm(Z, axis=1, keepdims=True)
            direction = np.where(norm > 0, Z / np.where(norm > 0, norm, 1.0), [1.0, 0.0, 0.0])
            c = radius[:, None] * direction
        if self.delay is None:
            delay = np.zeros(n)
        else:
            lo, hi = self.delay.lo, self.delay.hi
            delay = np.minimum(lo + np.floor(col["delay"] * (hi - lo + 1)), hi)
        f = self.link_mass or 0.0
        k = np.arange(n)
        leaves = dict(
            payload_mass=draw(self.payload_mass, col["payload_mass"]),
            payload_com=c,
            payload_inertia=np.repeat(
                draw(self.payload_inertia, col["payload_inertia"])[:, None], 3, axis=1
            ),
            payload_known=np.full(n, float(self.payload_known or 0)),
            link_scale=1.0 + f * (2.0 * col["link_mass"] - 1.0),
            armature=draw(self.armature, col["armature"]),
            viscous=draw(self.viscous, col["viscous"]),
            coulomb=draw(self.coulomb, col["coulomb"]),
            friction_width=draw(self.friction_width, col["friction_width"], _plant.FRICTION_WIDTH),
            **{key: np.broadcast_to(v, (n, nv)) for key, v in limits.items()},
            delay=delay,
            q_step=draw(self._q_step(), col["q_step"]),
            q_noise=draw(self.q_noise, col["q_noise"]),
            qd_noise=draw(self.qd_noise, col["qd_noise"]),
            qd_filter_hz=draw(self.qd_filter_hz, col["qd_filter_hz"]),
            seed=np.array(
                [np.random.default_rng([self.seed, seed, i]).integers(NOISE_SEED_MOD) for i in k],
                float,
            ),
        )
        return self._build(leaves, nv, dtype)

    def nominal(self, nv: int, defaults: dict | None = None, dtype=None) -> _plant.Plant:
        """The centre plant (unbatched): each range at its centre, link scales 1, the
        payload com at the site origin (or the fixed com vector), the delay the centre
        rounded down, the limits as in ``sample``, the noise seed of sample 0."""
        nv = _int_arg("nv", nv, 1)
        limits = self._limits(nv, defaults)

        def centre(r: Range | None, default: float = 0.0) -> float:
            return default if r is None else r.centre

        com = np.asarray(self.payload_com) if isinstance(self.payload_com, tuple) else None
        leaves = dict(
            payload_mass=centre(self.payload_mass),
            payload_com=np.zeros(3) if com is None else com,
            payload_inertia=np.full(3, centre(self.payload_inertia)),
            payload_known=float(self.payload_known or 0),
            link_scale=np.ones(nv),
            armature=np.full(nv, centre(self.armature)),
            viscous=np.full(nv, centre(self.viscous)),
            coulomb=np.full(nv, centre(self.coulomb)),
            friction_width=centre(self.friction_width, _plant.FRICTION_WIDTH),
            **limits,
            delay=0.0 if self.delay is None else float(math.floor(self.delay.centre)),
            q_step=centre(self._q_step()),
            q_noise=centre(self.q_noise),
            qd_noise=centre(self.qd_noise),
            qd_filter_hz=centre(self.qd_filter_hz),
            seed=float(np.random.default_rng([self.seed, 0, 0]).integers(NOISE_SEED_MOD)),
        )
        return self._build({f: np.asarray(v, float) for f, v in leaves.items()}, nv, dtype)


def _int_arg(name: str, v, least: int) -> int:
    try:
        i = operator.index(v)
    except TypeError:
        raise ValueError(f"{name} must be an int >= {least}, got {name} = {v!r}") from None
    if i < least:
        raise ValueError(f"{name} must be an int >= {least}, got {name} = {v!r}")
    return i


# ---------------------------------------------------------------------------- entry points


def parse(text: str) -> PlantSpec:
    """The spec of the text form ``key=value,key=value,...`` ("" → the empty spec)."""
    d: dict[str, str] = {}
    for item in str(text).split(","):
        if not item.strip():
            continue
        name, eq, value = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise ValueError(f"plant spec: expected key=value, got {item.strip()!r}")
        key = ALIASES.get(name.lower(), name.lower())
        if key not in _FIELD:
            raise _unknown(name)
        if any(ALIASES.get(k, k) == key for k in d):
            raise ValueError(f"{name}: given twice (payload_mass is an alias of payload)")
        d[name.lower()] = value
    return PlantSpec.from_dict(d)


def parse_file(path) -> PlantSpec:
    """The spec of a ``.json`` or ``.toml`` file (one object/table of key → value)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".json", ".toml"):
        raise ValueError(f"plant spec file: must end with .json or .toml, got {path!r}")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"plant spec file: {path!r} not found")
    try:
        if ext == ".json":
            with open(path, encoding="utf-8") as fh:
                d = json.load(fh)
        else:
            with open(path, "rb") as fh:
                d = tomllib.load(fh)
    except ValueError as exc:  # JSONDecodeError and TOMLDecodeError are ValueErrors
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"plant spec file {path!r}: not valid {ext[1:].upper()}: {msg}") from None
    if not isinstance(d, dict):
        raise ValueError(f"plant spec file {path!r}: must hold one object of key → value")
    return PlantSpec.from_dict(d)


def load(arg: str) -> PlantSpec:
    """A spec from the command line: a file if ``arg`` names one (or ends with .json or
    .toml), else the text form."""
    s = str(arg).strip()
    if s and (os.path.isfile(s) or s.lower().endswith((".json", ".toml"))):
        return parse_file(s)
    return parse(s)
