"""Metrics as pure functions of trajectories (``core.types.Obs``) and rollout summaries.

Definitions (the paper's section 4.1):

- *axis*: the impact direction n (the wall normal for a wall); *onset* t_on.
- max |e| and max |ξ| on the axis from the onset on: max_{t ≥ t_on} |e(t)·n|, |ξ(t)·n|.
- apparent stiffness K = F_E / max |e| [N/m].
- mode: "nominal" if max |ξ·n| < 1 from the onset on, else "reaction".
- nominal-mode force threshold F*: the largest F_E that stays nominal, i.e. the root of
  g(F) = max_t |ξ(t; F)·n| − 1, bracketed on a force grid and refined by (batched)
  bisection to a tolerance (0.1 N by default).
- return time: from the end of the disturbance t_off to the last instant any |ξ_i| ≥ 1.

Every function is unbatched unless it says otherwise; arrays of trajectories carry a
leading time axis of length n.
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

__all__ = [
    "MODES",
    "bisect_threshold",
    "first_peak",
    "max_abs_on_axis",
    "mode_name",
    "return_time",
    "threshold_from_grid",
]

MODES = ("nominal", "reaction")


def pct_difference(ours, paper):
    """Relative difference of ``ours`` from ``paper`` in percent (paper ≠ 0)."""
    return 100.0 * (ours - paper) / paper


def max_abs_on_axis(x, t, axis, t_on):
    """max_{t ≥ t_on} |x(t)·axis|.

    Args: x (n, 3) (e [m] or ξ); t (n,) [s]; axis (3,) unit; t_on () [s].
    Returns: () same unit as x.
    """
    proj = jnp.abs(x @ axis)
    return jnp.max(jnp.where(t >= t_on, proj, 0.0))


def mode_name(max_abs_xi) -> str:
    """ "nominal" if max |ξ| < 1 else "reaction" (host-side, for tables)."""
    return MODES[int(float(max_abs_xi) >= 1.0)]


def first_peak(force_mag, t, min_rise: float = 1e-6):
    """First local maximum of a force magnitude signal and its time.

    Args: force_mag (n,) [N]; t (n,) [s]; min_rise: a peak must exceed this [N].
    Returns: (peak [N], time [s]) as numpy floats; (max, argmax time) if there is no
      interior local maximum.
    """
    f = np.asarray(force_mag)
    t = np.asarray(t)
    inner = (f[1:-1] >= f[:-2]) & (f[1:-1] > f[2:]) & (f[1:-1] > min_rise)
    idx = np.flatnonzero(inner)
    i = int(idx[0] + 1) if idx.size else int(np.argmax(f))
    return float(f[i]), float(t[i])


def return_time(xi, t, t_off):
    """Time from t_off until ξ is back inside the funnel for good [s] (0 if never out
    after t_off; inf if still out at the end). Args: xi (n, 3); t (n,); t_off ()."""
    xi = np.asarray(xi)
    t = np.asarray(t)
    out = np.any(np.abs(xi) >= 1.0, axis=-1) & (t >= t_off)
    if not out.any():
        return 0.0
    last = int(np.flatnonzero(out)[-1])
    if last == len(t) - 1:
        return float("inf")
    return float(t[last + 1] - t_off)


def threshold_from_grid(forces, max_abs_xi):
    """Bracket of the nominal-mode threshold on a force grid (host-side).

    Args: forces (n,) increasing [N]; max_abs_xi (n,) max |ξ·n| per force.
    Returns: (lo, hi): lo the largest nominal force below the first reaction force, hi
      that reaction force; (max force, inf) if all are nominal; (0, min force) if none is.
    """
    f = np.asarray(forces, dtype=float)
    x = np.asarray(max_abs_xi, dtype=float)
    react = x >= 1.0
    if not react.any():
        return float(f[-1]), float("inf")
    j = int(np.argmax(react))
    return (float(f[j - 1]) if j > 0 else 0.0), float(f[j])


def bisect_threshold(
    evaluate: Callable[[np.ndarray], np.ndarray],
    lo: float,
    hi: float,
    batch: int,
    tol: float = 0.1,
):
    """Refine a threshold bracket [lo, hi] to width ≤ ``tol`` by batched bisection.

    Each iteration evaluates ``batch`` forces equally spaced inside the bracket in one call
    (``batch = 1`` is plain bisection; larger batches reuse one compiled, vmapped rollout
    and cut the bracket ``batch + 1`` ways).

    Args:
      evaluate: forces (batch,) [N] → max |ξ·n| (batch,), monotone in force.
      lo, hi: nominal and reaction forces bracketing the threshold [N].
      batch: forces per call; tol: final bracket width [N].
    Returns:
      (lo, hi, n_evaluations): the refined bracket (report ``lo`` as the threshold).
    """
    n_eval = 0
    while hi - lo > tol:
        f = lo + (hi - lo) * np.arange(1, batch + 1) / (batch + 1)
        x = np.asarray(evaluate(f))
        n_eval += batch
        react = x >= 1.0
        if react.any():
            j = int(np.argmax(react))
            hi = float(f[j])
            lo = float(f[j - 1]) if j > 0 else lo
        else:
            lo = float(f[-1])
    return lo, hi, n_eval
