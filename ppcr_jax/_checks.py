"""Host-side validation helpers shared by the library (first layer of DESIGN.md §6)."""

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
