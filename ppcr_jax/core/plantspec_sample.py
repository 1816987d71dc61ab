"""Plants drawn from a plant spec: ``sample`` (a batch, reproducible per sample) and
``nominal`` (the centre plant), the bodies of ``PlantSpec.sample``/``PlantSpec.nominal``.

The order of the draws is the one ``core.plantspec``'s docstring states (its "Sampling"
paragraph); ``spec`` is a ``plantspec.PlantSpec`` (read through its normalised fields only,
so this module does not import ``plantspec``). Pure numpy on the host, then ``jnp.asarray``.
"""

from __future__ import annotations

import math
import operator

import jax.numpy as jnp
import numpy as np

from . import plant as _plant
from .plantspec_values import LIMITS, Range

__all__ = ["JOINT_DRAWS", "NOISE_SEED_MOD", "SCALAR_DRAWS", "nominal", "sample"]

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
# Noise-stream seeds are drawn below ``plant.validate``'s limit (exact in float32 < 2**24).
NOISE_SEED_MOD = 2**24


def _limits(spec, nv: int, defaults: dict | None) -> dict[str, np.ndarray]:
    """The (nv,) limits [N·m, N·m/s, rad/s] of each ``LIMITS`` key ("robot": ``defaults``)."""
    defaults = {} if defaults is None else dict(defaults)
    unknown = set(defaults) - set(LIMITS)
    if unknown:
        raise ValueError(f"defaults: unknown key(s) {sorted(unknown)}; allowed: {LIMITS}")
    out = {}
    for key in LIMITS:
        v = getattr(spec, key)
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


def _q_step(spec):
    """The encoder quantum's Range [rad] (from ``q_counts`` if given) or None."""
    if spec.q_counts is not None:
        return Range(2 * math.pi / spec.q_counts, 2 * math.pi / spec.q_counts)
    return spec.q_step


def _build(spec, leaves: dict, nv: int, dtype) -> _plant.Plant:
    """``Plant`` of numpy leaves, validated, as jnp arrays of ``dtype``."""
    plant = _plant.Plant(**leaves)
    _plant.validate(plant, nv, spec.max_delay)
    dtype = jnp.dtype(dtype or jnp.result_type(float))
    return _plant.Plant(*(jnp.asarray(x, dtype) for x in plant))


def sample(
    spec,
    n: int,
    *,
    nv: int,
    seed: int = 0,
    defaults: dict | None = None,
    dtype=None,
) -> _plant.Plant:
    """n plants drawn from the spec: leaves of shape (n,), (n, 3) or (n, nv).

    Reproducible: sample k draws from ``numpy.random.default_rng([seed, k])`` in the
    order of ``core.plantspec``'s docstring, so it depends on (spec, nv, seed, k) only.
    ``defaults``: the robot's limits ``{"tau_max", "tau_rate", "speed_limit"}``, each
    an (nv,) array [N·m, N·m/s, rad/s] or None (no limit), for the keys left at
    "robot" (or not given). ``dtype``: of the leaves (default: JAX's float)."""
    n = _int_arg("n", n, 0)
    nv = _int_arg("nv", nv, 1)
    seed = _int_arg("seed", seed, 0)
    limits = _limits(spec, nv, defaults)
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

    com = spec.payload_com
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
    if spec.delay is None:
        delay = np.zeros(n)
    else:
        lo, hi = spec.delay.lo, spec.delay.hi
        delay = np.minimum(lo + np.floor(col["delay"] * (hi - lo + 1)), hi)
    f = spec.link_mass or 0.0
    k = np.arange(n)
    leaves = dict(
        payload_mass=draw(spec.payload_mass, col["payload_mass"]),
        payload_com=c,
        payload_inertia=np.repeat(
            draw(spec.payload_inertia, col["payload_inertia"])[:, None], 3, axis=1
        ),
        payload_known=np.full(n, float(spec.payload_known or 0)),
        link_scale=1.0 + f * (2.0 * col["link_mass"] - 1.0),
        armature=draw(spec.armature, col["armature"]),
        viscous=draw(spec.viscous, col["viscous"]),
        coulomb=draw(spec.coulomb, col["coulomb"]),
        friction_width=draw(spec.friction_width, col["friction_width"], _plant.FRICTION_WIDTH),
        **{key: np.broadcast_to(v, (n, nv)) for key, v in limits.items()},
        delay=delay,
        q_step=draw(_q_step(spec), col["q_step"]),
        q_noise=draw(spec.q_noise, col["q_noise"]),
        qd_noise=draw(spec.qd_noise, col["qd_noise"]),
        qd_filter_hz=draw(spec.qd_filter_hz, col["qd_filter_hz"]),
        seed=np.array(
            [np.random.default_rng([spec.seed, seed, i]).integers(NOISE_SEED_MOD) for i in k],
            float,
        ),
    )
    return _build(spec, leaves, nv, dtype)


def nominal(spec, nv: int, defaults: dict | None = None, dtype=None) -> _plant.Plant:
    """The centre plant (unbatched): each range at its centre, link scales 1, the
    payload com at the site origin (or the fixed com vector), the delay the centre
    rounded down, the limits as in ``sample``, the noise seed of sample 0."""
    nv = _int_arg("nv", nv, 1)
    limits = _limits(spec, nv, defaults)

    def centre(r: Range | None, default: float = 0.0) -> float:
        return default if r is None else r.centre

    com = np.asarray(spec.payload_com) if isinstance(spec.payload_com, tuple) else None
    leaves = dict(
        payload_mass=centre(spec.payload_mass),
        payload_com=np.zeros(3) if com is None else com,
        payload_inertia=np.full(3, centre(spec.payload_inertia)),
        payload_known=float(spec.payload_known or 0),
        link_scale=np.ones(nv),
        armature=np.full(nv, centre(spec.armature)),
        viscous=np.full(nv, centre(spec.viscous)),
        coulomb=np.full(nv, centre(spec.coulomb)),
        friction_width=centre(spec.friction_width, _plant.FRICTION_WIDTH),
        **limits,
        delay=0.0 if spec.delay is None else float(math.floor(spec.delay.centre)),
        q_step=centre(_q_step(spec)),
        q_noise=centre(spec.q_noise),
        qd_noise=centre(spec.qd_noise),
        qd_filter_hz=centre(spec.qd_filter_hz),
        seed=float(np.random.default_rng([spec.seed, 0, 0]).integers(NOISE_SEED_MOD)),
    )
    return _build(spec, {f: np.asarray(v, float) for f, v in leaves.items()}, nv, dtype)


def _int_arg(name: str, v, least: int) -> int:
    """``v`` as an int >= ``least`` (ValueError naming ``name`` otherwise)."""
    try:
        i = operator.index(v)
    except TypeError:
        raise ValueError(f"{name} must be an int >= {least}, got {name} = {v!r}") from None
    if i < least:
        raise ValueError(f"{name} must be an int >= {least}, got {name} = {v!r}")
    return i
