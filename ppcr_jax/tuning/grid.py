"""Grid tuner: a coarse grid in log-box fractions, then Gauss-Newton refinement."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .evaluate import _F_RATIO_GUESS, THRESHOLD_RESOLUTION_N, _Counter, _simulate, _thresholds
from .problem import GAINS, Problem, _closest_problem
from .reparam import _as_dict, _gains5_jit, _theta_to_u, _u_to_theta, to_theta
from .result import (
    TOL_STIFFNESS_REL,
    TOL_THRESHOLD_N,
    TuneResult,
    _elasticity_check,
    _finish,
    _log_record,
    _loss,
    _within,
    log,
)
from .theorem1 import predicted_threshold

GRID_LEVELS = {"k": 5, "ks": 5, "rho_inf": 3, "kv": 3, "l": 3}
# Grid levels span the box up to this fraction from its ends: near-target optima sit on
# k's Theorem-1 bound and ρ∞'s discretisation bound (measured: levels at (i + ½)/n start
# (28 N, 1500 N/m) from F* = 33.5 N, k at fraction 0.1, and the sawtooth of K then stalls
# the refinement at F* = 29.0 N).
GRID_EDGE = 0.02
U_CLIP = 1e-4  # grid coordinates (log-box fractions) stay in [U_CLIP, 1 - U_CLIP]
U_EDGE = 2e-3  # a grid coordinate this close to 0 or 1 is on its bound (active set)


def _grid_eval(m, problem, U, counter, tol):
    """Thresholds and stiffnesses at log-box fractions U (P, p)."""
    U = np.atleast_2d(U)
    th = _u_to_theta(problem, U)
    g5 = np.stack(
        [
            np.asarray(_gains5_jit(jnp.asarray(t), problem.spec, problem.tune, problem.theorem1))
            for t in th
        ]
    )
    guess = np.array(
        [_F_RATIO_GUESS[problem.theorem1] * predicted_threshold(problem, _as_dict(g)) for g in g5]
    )
    lo, hi = _thresholds(m, problem, g5, guess, counter, tol=tol, per=1)
    r = _simulate(m, problem, g5, np.full(len(g5), problem.f_ref_N), counter)
    K = problem.f_ref_N / r["e"]
    bad = (r["xi"] < 1.0) | r["diverged"] | ~np.isfinite(hi)
    K = np.where(bad, np.inf, K)
    loss = np.array([_loss(problem, f, k) for f, k in zip(lo, K, strict=True)])
    return g5, lo, K, loss


class _Point(NamedTuple):
    """A candidate: its log-box fractions ``u`` (p,), loss, gains ``g5`` (5,) in ``GAINS``
    order, threshold F [N] and stiffness K [N/m] (∞ while F_ref is still nominal)."""

    u: np.ndarray
    loss: float
    g5: np.ndarray
    F: float
    K: float


def tune_grid(
    m,
    problem: Problem,
    *,
    levels: dict | None = None,
    refine: int = 8,
    step: float | None = None,
    callback: Callable[[dict], None] | None = None,
) -> TuneResult:
    """Coarse grid in log-box fractions of the tuned gains, then local refinement.

    The grid puts ``levels[gain]`` points evenly over fractions [``GRID_EDGE``,
    1 − ``GRID_EDGE``] of each gain's feasible log-box (so every point satisfies the
    constraints, and the bounds, where the Theorem-1 and discretisation constraints bind
    at the optimum, are sampled); each point gets its threshold by
    vectorised bisection (one force per point and round, all points in one batch) and its
    stiffness at F_ref. From the best point, each refinement evaluates a central-difference
    stencil (2p points, step h in fractions), fits the local linear model of
    (log F*, log K), takes the least-norm Gauss-Newton step (gains held on a bound they
    push against; the step scaled to ≤ 2h per coordinate), keeps it if it improves, and
    halves h. Before the grid, the same stencil at the
    paper's gains checks that the tuned set can move both targets (ValueError if not).
    """
    t0 = time.perf_counter()
    work = _closest_problem(problem) if problem.prior else problem
    counter = _Counter()
    levels = {**GRID_LEVELS, **(levels or {})}
    _check_elasticity(m, work, counter)
    for c in problem.prior:
        log.info("infeasible: %s (%s)", c.name, c.message)
    best, n_grid = _coarse_grid(m, work, levels, counter, t0)
    history = [_record(0, best, counter, t0, grid_points=n_grid)]
    if callback:
        callback(history[0])
    h = step if step is not None else 0.5 / max(levels[n] for n in work.tune)
    it, stale = 0, 0
    for it in range(1, refine + 1):
        if _within(work, best.F, best.K, TOL_THRESHOLD_N, TOL_STIFFNESS_REL) or stale >= 2:
            it -= 1
            break
        loss_before = best.loss
        best, h = _refine(m, work, best, h, counter)
        h *= 0.5
        stale = 0 if best.loss < 0.98 * loss_before else stale + 1
        history.append(_record(it, best, counter, t0))
        _log_record(history[-1], callback)
    return _finish(work, problem, "grid", best.g5, best.F, best.K, it, counter, t0, history)


def _stencil(u0, h):
    """(2p + 1, p) central-difference stencil around ``u0``: u0, then u0 ± h·e_j per
    coordinate j (clipped to [``U_CLIP``, 1 − ``U_CLIP``])."""
    U = [u0]
    for j in range(len(u0)):
        for s in (+1, -1):
            u = u0.copy()
            u[j] = np.clip(u[j] + s * h, U_CLIP, 1 - U_CLIP)
            U.append(u)
    return np.array(U)


def _fit(U, F, K):
    """(2, p) central-difference Jacobian of (log F*, log K) w.r.t. fractions on a
    ``_stencil`` (a K row of zeros where K is not finite)."""
    p = U.shape[1]
    J = np.zeros((2, p))
    for j in range(p):
        a, b = 1 + 2 * j, 2 + 2 * j
        du = U[a, j] - U[b, j]
        J[0, j] = (math.log(F[a]) - math.log(F[b])) / du
        J[1, j] = (math.log(K[a]) - math.log(K[b])) / du if np.isfinite(K[a] + K[b]) else 0
    return J


def _check_elasticity(m, work: Problem, counter):
    """The tuned set must move both targets at the paper's gains (projected into the
    boxes; ``result._elasticity_check`` raises ValueError if not)."""
    p = len(work.tune)
    u0 = _theta_to_u(work, to_theta(work, {}, clip=0.1))
    U = _stencil(u0, 0.1)
    g5s, F, K, _ = _grid_eval(m, work, U, counter, tol=1e-2)
    if not np.all(np.isfinite(K)):
        return
    J = _fit(U, F, K)
    # D_logg = D_u (d log g/d u)⁻¹, the latter by central differences (triangular)
    idx = [GAINS.index(n) for n in work.tune]
    logg = np.log(g5s[:, idx])
    dlogg = np.stack(
        [
            (logg[1 + 2 * j] - logg[2 + 2 * j]) / (U[1 + 2 * j, j] - U[2 + 2 * j, j])
            for j in range(p)
        ],
        axis=1,
    )
    inv = np.linalg.inv(dlogg)
    _elasticity_check(work, g5s[0], J[0] @ inv, J[1] @ inv)


def _coarse_grid(m, work: Problem, levels: dict, counter, t0) -> tuple[_Point, int]:
    """The best point of the coarse grid (``levels[gain]`` fractions per tuned gain) and
    the grid's size."""
    axes = [np.linspace(GRID_EDGE, 1.0 - GRID_EDGE, levels[n]) for n in work.tune]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(work.tune), -1).T
    g5, F, K, loss = _grid_eval(m, work, grid, counter, tol=0.05)
    i = int(np.argmin(loss))
    log.info(
        "grid: %d points, best loss %.3e at F* %.3f N, K %.1f N/m (%d rollouts, %.1f s)",
        len(grid),
        loss[i],
        F[i],
        K[i],
        counter.rollouts,
        time.perf_counter() - t0,
    )
    return _Point(grid[i].copy(), float(loss[i]), g5[i], float(F[i]), float(K[i])), len(grid)


def _refine(m, work: Problem, best: _Point, h: float, counter) -> tuple[_Point, float]:
    """One refinement at step ``h``: the stencil's best point, then the Gauss-Newton
    candidate from its fit (kept if better; a kept step widens h to its size)."""
    U = _stencil(best.u, h)
    g5s, Fs, Ks, ls = _grid_eval(m, work, U, counter, tol=THRESHOLD_RESOLUTION_N * 10)
    j = int(np.argmin(ls))
    if ls[j] < best.loss:
        best = _Point(U[j].copy(), float(ls[j]), g5s[j], float(Fs[j]), float(Ks[j]))
    if not (np.all(np.isfinite(Ks)) and np.all(Fs > 0)):
        return best, h
    r = np.array([math.log(Fs[0] / work.threshold_N), math.log(Ks[0] / work.stiffness_N_per_m)])
    du = _gauss_newton_step(_fit(U, Fs, Ks), r, U[0], h)
    uc = np.clip(U[0] + du, U_CLIP, 1 - U_CLIP)
    g5c, Fc, Kc, lc = _grid_eval(m, work, uc[None], counter, tol=THRESHOLD_RESOLUTION_N * 10)
    if lc[0] < best.loss:
        best = _Point(uc, float(lc[0]), g5c[0], float(Fc[0]), float(Kc[0]))
        h = max(h, float(np.max(np.abs(du))))  # the model worked: keep the scale
    return best, h


def _gauss_newton_step(J, r, u0, h):
    """Least-norm step du (p,) solving J·du = −r, gains on a bound they push against held
    (active set), the whole step scaled to ≤ 2h per coordinate (trust region)."""
    p = len(u0)
    # active set: a gain on a bound of its box whose step points outside is held
    # there (its column dropped), so the step goes to the gains that can move
    free = np.ones(p, bool)
    for _ in range(p):
        du = np.zeros(p)
        if free.any():
            du[free] = -np.linalg.lstsq(J[:, free], r, rcond=None)[0]
        held = ((u0 <= U_EDGE) & (du < 0)) | ((u0 >= 1 - U_EDGE) & (du > 0))
        if not (held & free).any():
            break
        free &= ~held
    # trust region: the whole step scaled to ≤ 2h per coordinate (clipping each
    # coordinate alone would break the balance between F* and K that it solves)
    return du * min(1.0, 2 * h / max(float(np.max(np.abs(du))), 1e-300))


def _record(it: int, best: _Point, counter, t0, **extra) -> dict:
    """The history's record of iteration ``it`` (its best point so far)."""
    return {
        "iteration": it,
        "loss": best.loss,
        "gains": _as_dict(best.g5),
        "threshold_N": best.F,
        "K_reaction_N_per_m": best.K,
        "rollouts": counter.rollouts,
        "seconds": time.perf_counter() - t0,
        **extra,
    }
