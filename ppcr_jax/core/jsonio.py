"""Strict JSON for every file and stdout object the package writes: NaN/inf → null."""

from __future__ import annotations

import json
import math

__all__ = ["dumps", "strict"]


def strict(x):
    """``x`` with non-finite floats replaced by None (strict JSON has neither), numpy
    scalars and arrays turned into Python floats/lists."""
    if hasattr(x, "tolist") and not isinstance(x, str):
        x = x.tolist()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: strict(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [strict(v) for v in x]
    return x


def dumps(obj, **kw) -> str:
    """Strict JSON text of ``obj`` (``json.dumps`` keywords pass through)."""
    return json.dumps(strict(obj), allow_nan=False, **kw)
