"""Gradient tuner, optax style: ``grad_init`` / ``grad_update`` on a ``GradState``."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import optax

from .evaluate import (
    _BRACKET_REL,
    _F_RATIO_GUESS,
    BATCH,
    THRESHOLD_RESOLUTION_N,
    _Counter,
    _evaluate_jvp,
    _simulate,
    _thresholds,
)
from .problem import GAINS, Problem, _closest_problem
from .reparam import _as_dict, _gains5_jac, _gains5_jit, _gains5_rows, to_theta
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

# K(θ) at F_ref is a sawtooth: the funnel crossing takes ~1 control period (ξ moves
# d·dt/ρ∞ ≈ 0.4–0.9 per step at escape), so when the escape shifts by one step, the last
# in-funnel value of k·h(ξ) — and with it max|e| — jumps (measured at k = 0.3, l = 4:
# +0.65 % jumps every ≈ 0.5 % of k, while the slope between jumps, which is what
# jax.jvp returns exactly, has the opposite sign; at k_s ≈ 11, kv ≈ 16, F* = 28 N the
# teeth are −6 % every ≈ 2.5 % of k or 3.5 % of kv). The tuners therefore use secant
# slopes of K over ±15 % gain steps (the teeth then bias an elasticity by ≲ 0.2); the
# threshold (a separatrix property) is smooth and keeps its IFT derivative.
K_FD_REL = 0.15


class GradState(NamedTuple):
    """State of the gradient tuner (optax style: ``grad_init`` / ``grad_update``).

    theta (p,): unconstrained parameters; opt_state: the optax state; iteration;
    gains5 (5,); threshold_N, bracket_hi, K: metrics at theta; loss; grad (p,) ∂loss/∂θ;
    dF_dtheta, dK_dtheta (p,); best: (loss, theta, gains5, F, K) of the best point seen;
    rollouts, tangents: counts so far; history: tuple of per-iteration dicts.
    """

    theta: np.ndarray
    opt_state: optax.OptState
    iteration: int
    gains5: np.ndarray
    threshold_N: float
    bracket_hi: float
    K: float
    loss: float
    grad: np.ndarray
    dF_dtheta: np.ndarray
    dK_dtheta: np.ndarray
    best: tuple
    rollouts: int
    tangents: int
    history: tuple
    jacobian: np.ndarray | None = None
    residual: np.ndarray | None = None
    pred_err: float = float("nan")
    step_scale: float = 1.0


def scale_by_gauss_newton(damping: float = 1e-2) -> optax.GradientTransformationExtraArgs:
    """optax transform: replace the loss gradient 2Jᵀr by the damped least-norm
    Gauss-Newton direction Jᵀ(JJᵀ + λI)⁻¹r, λ = ``damping``·tr(JJᵀ)/m.

    Needs the extra arguments ``jacobian`` (m, p) = ∂r/∂θ and ``residual`` (m,) =
    (log F*/F_t, log K/K_t); without them the update passes through unchanged. The
    threshold and the stiffness are strongly coupled (K rises steeply with F*/F_ref), so
    the plain gradient zig-zags along a curved valley; this direction decouples them.
    """

    def init(params):
        del params
        return optax.EmptyState()

    def update(updates, state, params=None, *, jacobian=None, residual=None, **extra):
        del params, extra
        if jacobian is None or residual is None:
            return updates, state
        J = jnp.atleast_2d(jnp.asarray(jacobian, jnp.float64))
        r = jnp.atleast_1d(jnp.asarray(residual, jnp.float64))
        A = J @ J.T
        lam = damping * jnp.trace(A) / A.shape[0]
        d = J.T @ jnp.linalg.solve(A + lam * jnp.eye(A.shape[0], dtype=A.dtype), r)
        return jnp.reshape(d, jnp.shape(updates)).astype(jnp.asarray(updates).dtype), state

    return optax.GradientTransformationExtraArgs(init, update)


OPTIMIZERS = ("gauss_newton", "adam")


def default_optimizer(
    kind: str = "gauss_newton", learning_rate: float | None = None, max_step: float = 1.0
) -> optax.GradientTransformationExtraArgs:
    """The gradient tuner's optax chain.

    "gauss_newton" (default): ``scale_by_gauss_newton`` → ``clip_by_global_norm(max_step)``
    → ``scale(−lr)`` (lr = 1): a damped Gauss-Newton step in θ with a trust radius.
    "adam": ``clip_by_global_norm(max_step)`` → ``adam(lr)`` (lr = 0.15, b1 = 0.8) on the
    raw loss gradient. Adam normalises every coordinate separately, which turns the tiny
    but consistent components of the coupled problem (K rises ~4× faster with k than
    with k_s once F* nears F_ref) into full steps: measured, it zig-zags (k_s 5 → 2.8 →
    5.1 → 3.5 …) and overshoots F* by 50 %; Gauss-Newton solves the 2 × p system and
    converges in 3–8 steps. ``tune_grad`` adds step-size backtracking to either.
    """
    if kind not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {kind!r}")
    if kind == "adam":
        lr = 0.15 if learning_rate is None else learning_rate
        return optax.chain(optax.clip_by_global_norm(max_step), optax.adam(lr, b1=0.8))
    lr = 1.0 if learning_rate is None else learning_rate
    return optax.chain(
        scale_by_gauss_newton(), optax.clip_by_global_norm(max_step), optax.scale(-lr)
    )


def _warm_theta(problem: Problem) -> np.ndarray:
    """Start: the paper's gains, k scaled so that Theorem 1 with the measured
    conservatism (``_F_RATIO_GUESS``) predicts the target threshold."""
    g = _as_dict(problem.spec.fixed)
    if "k" in problem.tune:
        ratio = _F_RATIO_GUESS[problem.theorem1]
        g["k"] = g["k"] * problem.threshold_N / (ratio * predicted_threshold(problem, g))
    # Theorem 1 is conservative, so the guess usually lies below k_min: start just above
    # it (fraction 0.005) instead of walking there; other gains 3 % inside their boxes.
    return to_theta(problem, g, clip={"k": 0.005, "rho_inf": 0.03, "kv": 0.03})


def _k_fd_steps(problem: Problem, dg, g5):
    """θ-steps that move each tuned gain by ~``K_FD_REL`` in log (capped at 3)."""
    idx = [GAINS.index(n) for n in problem.tune]
    dlog = np.abs(np.array([dg[i, j] / g5[i] for j, i in enumerate(idx)]))
    return np.minimum(K_FD_REL / np.maximum(dlog, 1e-12), 3.0)


def _grad_eval(m, problem, theta, guess, width, counter):
    """Metrics and derivatives at θ: F* by bracketing + bisection, dF*/dθ by the IFT
    (forward mode through the rollout at F_lo), K at F_ref and dK/dθ by central
    differences of macro steps (``K_FD_REL``), all 2p + 1 stiffness rollouts batched."""
    p = len(problem.tune)
    theta = np.asarray(theta, dtype=float)
    g5, dg = _gains5_jac(
        jnp.asarray(theta, jnp.float64), problem.spec, problem.tune, problem.theorem1
    )
    g5, dg = np.asarray(g5), np.asarray(dg)  # (5,), (5, p)
    lo, hi = _thresholds(
        m,
        problem,
        g5[None],
        [guess],
        counter,
        tol=THRESHOLD_RESOLUTION_N,
        per=BATCH,
        rel_width=width / guess,
    )
    lo, hi = float(lo[0]), float(hi[0])
    tangents = np.zeros((p + 1, 6))
    tangents[:p, :5] = dg.T
    tangents[p, 5] = 1.0
    y, dy, _ = _evaluate_jvp(m, problem, g5, lo, tangents, counter)
    xi_lo, dxi = y[0], dy[:, 0]
    dF = -dxi[:p] / dxi[p]
    # stiffness: centre and ±h_j along every θ_j in one batch
    h = _k_fd_steps(problem, dg, g5)
    th_rows = np.repeat(theta[None], 2 * p + 1, axis=0)
    for j in range(p):
        th_rows[1 + 2 * j, j] += h[j]
        th_rows[2 + 2 * j, j] -= h[j]
    g_rows = np.asarray(
        _gains5_rows(jnp.asarray(th_rows), problem.spec, problem.tune, problem.theorem1)
    )
    r = _simulate(m, problem, g_rows, np.full(2 * p + 1, problem.f_ref_N), counter)
    Ks = problem.f_ref_N / r["e"]
    nominal = (r["xi"] < 1.0) | r["diverged"]
    K = float("inf") if nominal[0] else float(Ks[0])
    logK = np.where(nominal, np.nan, np.log(Ks))
    dlogK = np.full(p, np.nan)  # NaN: F_ref nominal on both sides, slope unknown
    for j in range(p):
        up, dn = logK[1 + 2 * j], logK[2 + 2 * j]
        if np.isfinite(up) and np.isfinite(dn):
            dlogK[j] = (up - dn) / (2 * h[j])
        elif np.isfinite(logK[0]) and (np.isfinite(up) or np.isfinite(dn)):
            dlogK[j] = (up - logK[0]) / h[j] if np.isfinite(up) else (logK[0] - dn) / h[j]
    known = bool(np.all(np.isfinite(dlogK)))
    dlogK = np.nan_to_num(dlogK)
    dK = K * dlogK if np.isfinite(K) else np.zeros(p)
    if not np.isfinite(hi):
        K = float("inf")
    F = lo
    rF = math.log(F / problem.threshold_N) if F > 0 else 0.0
    if np.isfinite(K):
        rK = math.log(K / problem.stiffness_N_per_m)
        grad = 2 * rF * dF / F + 2 * rK * dlogK
        jac, res = np.stack([dF / F, dlogK]), np.array([rF, rK])
    else:  # F_ref nominal: push the threshold down until F_ref escapes
        grad = 2 * dF / F
        jac, res = (dF / F)[None, :], np.array([max(rF, 0.1)])
    return dict(
        jac=jac,
        res=res,
        g5=g5,
        dg=dg,
        F=F,
        hi=hi,
        K=K,
        dF=dF,
        dK=dK,
        grad=grad,
        loss=_loss(problem, F, K),
        xi_lo=float(xi_lo),
        dK_known=known,
    )


def _record(it, ev, counter, t0, problem):
    return {
        "iteration": it,
        "loss": ev["loss"],
        "gains": {n: float(ev["g5"][GAINS.index(n)]) for n in GAINS},
        "threshold_N": ev["F"],
        "K_reaction_N_per_m": ev["K"],
        "rollouts": counter.rollouts,
        "seconds": time.perf_counter() - t0,
    }


def _state_at(theta, opt_state, it, ev, counter, history, **extra) -> GradState:
    """The ``GradState`` at an accepted point θ evaluated as ``ev`` (it becomes the best)."""
    return GradState(
        theta=theta,
        opt_state=opt_state,
        iteration=it,
        gains5=ev["g5"],
        threshold_N=ev["F"],
        bracket_hi=ev["hi"],
        K=ev["K"],
        loss=ev["loss"],
        grad=ev["grad"],
        dF_dtheta=ev["dF"],
        dK_dtheta=ev["dK"],
        best=(ev["loss"], theta, ev["g5"], ev["F"], ev["K"], ev["grad"]),
        rollouts=counter.rollouts,
        tangents=counter.tangents,
        history=history,
        jacobian=ev["jac"],
        residual=ev["res"],
        **extra,
    )


def grad_init(
    m, problem: Problem, theta0=None, optimizer=None, *, check=True, callback=None, _t0=None
) -> GradState:
    """Evaluate the start point (threshold, stiffness, IFT/jvp gradient) and init optax.

    Raises ValueError (before any optimisation) if the tuned set cannot move a target.
    """
    t0 = _t0 if _t0 is not None else time.perf_counter()
    optimizer = optax.with_extra_args_support(optimizer or default_optimizer())
    theta = np.asarray(_warm_theta(problem) if theta0 is None else theta0, dtype=float)
    counter = _Counter()
    g5 = np.asarray(_gains5_jit(jnp.asarray(theta), problem.spec, problem.tune, problem.theorem1))
    guess = _F_RATIO_GUESS[problem.theorem1] * predicted_threshold(problem, _as_dict(g5))
    ev = _grad_eval(m, problem, theta, guess, _BRACKET_REL * guess, counter)
    if check:
        # elasticities w.r.t. log gains: D_logg = D_θ (dlog g/dθ)⁻¹ on the tuned gains
        idx = [GAINS.index(n) for n in problem.tune]
        dlogg = ev["dg"][idx, :] / ev["g5"][idx, None]
        inv = np.linalg.inv(dlogg)
        eF = (ev["dF"] / ev["F"]) @ inv
        # (K's row is only judged where every secant was in reaction mode)
        ok_K = np.isfinite(ev["K"]) and ev["dK_known"]
        eK = (ev["dK"] / ev["K"]) @ inv if ok_K else np.ones_like(eF)
        _elasticity_check(problem, ev["g5"], eF, eK)
    rec = _record(0, ev, counter, t0, problem)
    _log_record(rec, callback)
    return _state_at(theta, optimizer.init(jnp.asarray(theta)), 0, ev, counter, (rec,))


def grad_update(
    m, problem: Problem, state: GradState, optimizer=None, *, callback=None, _t0=None
) -> GradState:
    """One optimizer step on θ, then re-evaluate (threshold bracket warm-started at the
    linear prediction F* + dF*/dθ·Δθ). A step that does not lower the loss is rejected:
    the state stays at the old point with ``step_scale`` quartered (backtracking); an
    accepted one doubles it back (≤ 1)."""
    t0 = _t0 if _t0 is not None else time.perf_counter()
    optimizer = optax.with_extra_args_support(optimizer or default_optimizer())
    upd, opt_state = optimizer.update(
        jnp.asarray(state.grad),
        state.opt_state,
        jnp.asarray(state.theta),
        jacobian=state.jacobian,
        residual=state.residual,
    )
    step = state.step_scale * np.asarray(upd)
    theta = state.theta + step
    pred = state.threshold_N + float(state.dF_dtheta @ step)
    if not np.isfinite(pred) or pred <= 0:
        pred = state.threshold_N
    err = state.pred_err if np.isfinite(state.pred_err) else 0.02 * pred
    width = max(3.0 * err, 0.005 * pred, 20 * THRESHOLD_RESOLUTION_N)
    counter = _Counter(state.rollouts, state.tangents)
    ev = _grad_eval(m, problem, theta, pred, width, counter)
    it = state.iteration + 1
    rec = _record(it, ev, counter, t0, problem)
    rec["accepted"] = bool(ev["loss"] < state.loss)
    _log_record(rec, callback)
    if not rec["accepted"]:
        return state._replace(
            iteration=it,
            rollouts=counter.rollouts,
            tangents=counter.tangents,
            history=state.history + (rec,),
            step_scale=0.25 * state.step_scale,
        )
    return _state_at(
        theta,
        opt_state,
        it,
        ev,
        counter,
        state.history + (rec,),
        pred_err=abs(ev["F"] - pred),
        step_scale=min(1.0, 2.0 * state.step_scale),
    )


def tune_grad(
    m,
    problem: Problem,
    *,
    max_iter: int = 40,
    optimizer: optax.GradientTransformation | str | None = None,
    theta0=None,
    patience: int = 3,
    max_seconds: float | None = None,
    callback: Callable[[dict], None] | None = None,
) -> TuneResult:
    """Minimise loss = (log F*/F_t)² + (log K/K_t)² over θ (constraints by construction)
    with an optax optimizer (``default_optimizer``; a name in ``OPTIMIZERS`` or any
    ``optax.GradientTransformation``) and backtracking (``grad_update``).

    Stops when |F* − F_t| ≤ ``TOL_THRESHOLD_N`` and |K/K_t − 1| ≤ ``TOL_STIFFNESS_REL``,
    after ``max_iter`` iterations, after ``patience`` iterations without a 2 % loss
    improvement, or after ``max_seconds``. Returns the best point seen. Infeasible
    requests (``problem.prior``) are tuned towards the closest admissible targets and
    reported with ``feasible=False`` and the binding constraint.
    """
    t0 = time.perf_counter()
    orig = problem
    work = _closest_problem(problem) if problem.prior else problem
    if optimizer is None or isinstance(optimizer, str):
        optimizer = default_optimizer(optimizer or "gauss_newton")
    st = grad_init(m, work, theta0, optimizer, callback=callback, _t0=t0)  # bad input raises
    for c in problem.prior:
        log.info("infeasible: %s (%s)", c.name, c.message)
    stale, best_loss = 0, st.loss
    while st.iteration < max_iter:
        if _within(work, st.best[3], st.best[4], TOL_THRESHOLD_N, TOL_STIFFNESS_REL):
            break
        if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
            break
        st = grad_update(m, work, st, optimizer, callback=callback, _t0=t0)
        if not st.history[-1].get("accepted", True):
            if st.step_scale < 1e-2:
                break  # backtracking found no descent along the optimizer's direction
            continue  # a rejected trial is part of the line search, not a stale step
        if st.best[0] < 0.98 * best_loss:
            best_loss, stale = st.best[0], 0
        else:
            stale += 1
            if stale >= patience:
                break
    _, _, g5, F, K, grad = st.best
    counter = _Counter(st.rollouts, st.tangents)
    return _finish(
        work, orig, "grad", g5, F, K, st.iteration, counter, t0, list(st.history), grad_theta=grad
    )
