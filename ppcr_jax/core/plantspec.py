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

Modules: this one holds ``PlantSpec`` (its constructors and views) and the entry points
``parse``/``parse_file``/``load``; the keys and one value's forms and checks are in
``plantspec_values``, the drawing of plants in ``plantspec_sample`` (both re-exported here
where public).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
from typing import Any

import numpy as np

from . import plant as _plant
from . import plantspec_sample as _sample
from .plantspec_sample import JOINT_DRAWS, SCALAR_DRAWS
from .plantspec_values import (
    ALIASES,
    FIELD,
    KEYS,
    LIMITS,
    UNITS,
    Range,
    fmt,
    normalise,
    unknown_key,
)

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
            f = FIELD[key]
            v = getattr(self, f)
            if v is None:
                continue
            object.__setattr__(self, f, normalise(key, v))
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
            if key not in FIELD:
                raise unknown_key(str(name))
            if FIELD[key] in fields:
                raise ValueError(f"{name}: given twice (payload_mass is an alias of payload)")
            fields[FIELD[key]] = v
        return cls(**fields)

    # -------------------------------------------------------------- views

    def _given(self):
        """(key, value) of the keys given, in ``KEYS`` order (seed when not 0)."""
        for key in KEYS:
            v = getattr(self, FIELD[key])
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
            s = fmt(r.lo) if r.fixed else f"{fmt(r.lo)}–{fmt(r.hi)}"
            return f"{s} {unit}" if unit else s

        def com(c) -> str:
            if isinstance(c, tuple):
                return f"com at [{', '.join(fmt(x) for x in c)}] m"
            if c.lo == 0:
                return f"com within {fmt(c.hi)} m"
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
                parts.append(f"link mass ±{fmt(100 * v)} %")
            elif key in LIMITS:
                if v == "robot":
                    parts.append(f"{key} of the robot")
                elif v == "none":
                    parts.append(f"no {key}")
                else:
                    parts.append(f"{key} {fmt(v)} {UNITS[key]}")
            elif key == "delay":
                parts.append(f"delay {rng(v, '')} period{'' if v.hi == 1 else 's'}")
            elif key == "q_counts":
                parts.append(f"encoder {v} counts/turn")
            elif key == "seed":
                parts.append(f"noise seed {v}")
            else:
                parts.append(f"{key.replace('_', ' ')} {rng(v, UNITS.get(key, ''))}")
        return ", ".join(parts) if parts else "ideal plant (robot limits)"

    # -------------------------------------------------------------- plants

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
        return _sample.sample(self, n, nv=nv, seed=seed, defaults=defaults, dtype=dtype)

    def nominal(self, nv: int, defaults: dict | None = None, dtype=None) -> _plant.Plant:
        """The centre plant (unbatched): each range at its centre, link scales 1, the
        payload com at the site origin (or the fixed com vector), the delay the centre
        rounded down, the limits as in ``sample``, the noise seed of sample 0."""
        return _sample.nominal(self, nv, defaults, dtype)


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
        if key not in FIELD:
            raise unknown_key(name)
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
