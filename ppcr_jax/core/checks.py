"""Host-side validation helpers shared by the library (the first of three layers of bad-input
handling: a clear ValueError on the host, shape checks at trace time, status flags in jit)."""

from __future__ import annotations

import jax
import numpy as np


def is_concrete(*trees) -> bool:
    """True when no leaf of ``trees`` is a JAX tracer (so values can be checked on host)."""
    leaves = jax.tree_util.tree_leaves(trees)
    return not any(isinstance(x, jax.core.Tracer) for x in leaves)


def require(cond, name: str, allowed: str, value) -> None:
    """Raise ``ValueError("<name> must be <allowed>, got <value>")`` unless ``cond`` holds."""
    if not np.all(cond):
        raise ValueError(f"{name} must be {allowed}, got {name} = {value}")


def positive(name: str, value, strict: bool = True) -> np.ndarray:
    """Check a finite positive (or non-negative) array; return it as float numpy."""
    v = np.asarray(value, dtype=float)
    require(np.isfinite(v), name, "finite", value)
    require(v > 0 if strict else v >= 0, name, "> 0" if strict else ">= 0", value)
    return v


def parse_range(text: str, name: str = "range") -> np.ndarray:
    """Parse ``start:stop:step`` (stop exclusive, like ``numpy.arange``) or ``a,b,c``.

    Raises ``ValueError`` naming ``name`` for malformed or empty ranges.
    """
    text = str(text).strip()
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if step <= 0:
                raise ValueError(f"{name}: step must be > 0 in {text!r}")
            vals = np.arange(start, stop - 1e-9 * step, step)
        else:
            vals = np.array([float(p) for p in text.split(",") if p.strip()])
    except ValueError as exc:
        if str(exc).startswith(name):
            raise
        raise ValueError(
            f"{name} must be start:stop:step or a comma list of numbers, got {text!r}"
        ) from None
    if vals.size == 0:
        raise ValueError(f"{name} is empty: {text!r}")
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"{name} must be finite, got {text!r}")
    return vals
