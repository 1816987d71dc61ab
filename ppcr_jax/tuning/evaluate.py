"""Simulation of candidate gain sets: thresholds, stiffnesses, derivatives, checks.

Rollouts: ``engine.rollout_batch`` (primal, ``BATCH`` rows per call) and ``jax.jvp`` of
``engine.simulate`` (one compiled forward-mode program, cached by ``engine.program``).
The mode of a rollout is read as the scenario reads it (``Problem.mode_axes``: |ξ·n| on the
force axis, or any |ξ_i|).

Threshold search: ``_thresholds`` brackets and bisects F* for P candidate gain sets at
once, each with its own bracket, all rows of a round in one batch of rollouts.
``analysis.metrics.bisect_threshold`` refines one bracket of one gain set per call, so it
cannot share a batch across candidate gain sets (the grid tuner bisects 75-225 of them
together); this is the tuner's one threshold search. For one gain set (``per = BATCH``)
its refinement step is the same rule as ``bisect_threshold``'s (``per`` forces equally
spaced inside the bracket).

Gradients: K(θ) is differentiated through the rollout in forward mode (``jax.jvp`` of
``engine.simulate``, one tangent per tuned gain). The threshold is not differentiated
through its bisection: g(F, θ) = max_t |ξ·n| is smooth on the nominal branch F < F*, and
its F-slope blows up like 1/(F* − F) as the trajectory approaches the separatrix, so
dF*/dθ = −∂_θ g/∂_F g evaluated at the bracket's lower end F_lo converges to the true
derivative linearly in F* − F_lo (measured: error 1.3 % at 1e-3 N, 0.02 % at 1e-5 N for
ρ∞, the worst gain).

Units: N, m, s; gains as in ``reparam`` (kv: a scale on the robot's K_v pattern). Shapes:
gains5 (5,) or (N, 5) in ``GAINS`` order.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from .. import engine
from ..core import law
from ..core import theorem1 as core_theorem1
from ..core.types import GAIN_PATHS, Params, broadcast, replace
from .problem import GAINS, Problem
from .reparam import _as_dict, _fractions
from .theorem1 import KIND, _b_ks, _delta_jit, _keeps_ks, predicted_threshold

# Bracket width of F* while tuning; the IFT gradient at F_lo is then within ~1 % and the
# threshold within 1e-3 N.
THRESHOLD_RESOLUTION_N = 1e-3
BATCH = 8  # rollouts per compiled primal call (one program for every tuner and test)
# Theorem 1 is conservative: F*_sim/F_pred ≈ 1.09 (static) / 1.02 (dynamic) at the
# paper's gains; used only to centre the first threshold bracket and the warm start.
_F_RATIO_GUESS = {
    "static": 1.09,
    "dynamic": 1.025,
    "static-ks": 1.08,
    "dynamic-ks": 1.02,
    "off": 1.09,
}
_BRACKET_REL = 0.15


@dataclasses.dataclass
class _Counter:
    rollouts: int = 0
    tangents: int = 0


def gains_params(base: Params, gains: dict, kv_pattern, force=None) -> Params:
    """``base`` with the gains ``gains`` ({name in ``GAINS``: value}; names left out keep
    their value in ``base``) and, if given, the impact amplitude ``force`` [N].

    Values are scalars, or (N,) arrays for a ``base`` broadcast to N rows
    (``core.types.broadcast``); K_v = kv·kv_pattern (the robot's pattern (nv,), so K_v
    (nv,) or (N, nv)). Host or traced arrays alike.
    """
    upd = {path: gains[name] for name, path in GAIN_PATHS.items() if name in gains}
    if "kv" in gains:
        kv = gains["kv"]
        upd["kv"] = kv * kv_pattern if np.ndim(kv) == 0 else kv[:, None] * kv_pattern[None, :]
    if force is not None:
        upd["impact.amplitude"] = force
    return replace(base, **upd)


def _mode_xi(summary, mode_axes: str):
    """The ``Summary`` field that decides the mode: max|ξ·n| ("axis") or max|ξ_i| ("any")."""
    return summary.max_abs_xi if mode_axes == "axis" else summary.max_abs_xi_all


def _simulate(m, problem: Problem, g5, forces, counter: _Counter):
    """Rollouts of rows (g5 (N, 5), forces (N,)) in chunks of ``BATCH``.

    Returns dict of (N,) arrays: xi (max|ξ| of the scenario's mode reading), e (max|e·n|),
    diverged.
    """
    g5 = np.atleast_2d(np.asarray(g5, dtype=float))
    forces = np.asarray(forces, dtype=float).reshape(-1)
    N = forces.shape[0]
    if g5.shape[0] == 1 and N > 1:
        g5 = np.repeat(g5, N, axis=0)
    kv_pattern = np.asarray(problem.spec.kv_pattern)
    xi, e, dv = np.empty(N), np.empty(N), np.empty(N, bool)
    for a in range(0, N, BATCH):
        b = min(a + BATCH, N)
        idx = np.concatenate([np.arange(a, b), np.full(BATCH - (b - a), a)])
        rows = dict(zip(GAINS, g5[idx].T, strict=True))
        p = gains_params(broadcast(problem.params, BATCH), rows, kv_pattern, forces[idx])
        s = engine.rollout_batch(m, p, problem.cfg).summary
        xi[a:b] = np.asarray(_mode_xi(s, problem.mode_axes))[: b - a]
        e[a:b] = np.asarray(s.max_abs_e)[: b - a]
        dv[a:b] = np.asarray(s.diverged)[: b - a]
        counter.rollouts += b - a
    return {"xi": xi, "e": e, "diverged": dv}


def _thresholds(m, problem, g5, guess, counter, *, tol, per=1, rel_width=_BRACKET_REL):
    """Vectorised bracket + bisection of F* for P gain rows (g5 (P, 5)).

    Round 0 evaluates max(per, 2) forces across guess·(1 ± rel_width); a missing side is
    searched by doubling steps; then ``per`` interior forces per round until
    hi − lo ≤ tol. A diverged rollout counts as reaction. Returns (lo, hi) arrays
    (hi = inf if no reaction force was found below 100·guess).
    """
    g5 = np.atleast_2d(np.asarray(g5, dtype=float))
    P = g5.shape[0]
    guess = np.broadcast_to(np.asarray(guess, dtype=float), (P,)).copy()
    lo, hi = np.zeros(P), np.full(P, np.inf)
    width = rel_width * guess
    first = True
    for _ in range(200):
        todo = np.flatnonzero(hi - lo > tol)
        if todo.size == 0:
            break
        cands = []
        for i in todo:
            if first:
                c = guess[i] + width[i] * np.linspace(-1.0, 1.0, max(per, 2))
            elif not np.isfinite(hi[i]):
                if lo[i] > 100 * guess[i]:
                    hi[i] = lo[i]  # give up: marked below
                    c = np.empty(0)
                else:
                    base = max(lo[i], guess[i])
                    c = base + width[i] * np.arange(1, per + 1)
                    width[i] *= 2.0
            elif lo[i] <= 0.0:
                c = hi[i] - width[i] * np.arange(1, per + 1)
                c = c[c > 0]
                if c.size == 0:
                    c = np.array([0.5 * hi[i]])
                width[i] = min(2.0 * width[i], 0.5 * hi[i])
            else:
                c = lo[i] + (hi[i] - lo[i]) * np.arange(1, per + 1) / (per + 1)
            cands.append(np.sort(np.maximum(c, 1e-9)))
        first = False
        rows = np.concatenate([np.full(c.size, i) for i, c in zip(todo, cands, strict=True)])
        fs = np.concatenate(cands)
        if fs.size == 0:
            break
        r = _simulate(m, problem, g5[rows], fs, counter)
        react = (r["xi"] >= 1.0) | r["diverged"]
        for i in todo:
            sel = rows == i
            if not sel.any():
                continue
            f_i, re_i = fs[sel], react[sel]
            if re_i.any():
                j = int(np.argmax(re_i))
                hi[i] = min(hi[i], f_i[j])
                if j > 0:
                    lo[i] = max(lo[i], f_i[j - 1])
            else:
                lo[i] = max(lo[i], f_i[-1])
    hi = np.where(hi <= lo, np.inf, hi)
    return lo, hi


def _core(m, x, base: Params, kv_pattern, cfg, mode_axes):
    """x = (k, k_s, ρ∞, kv, l, F) → (max|ξ| of the mode reading, max|e·n|) of one rollout,
    aux = diverged."""
    p = gains_params(base, {n: x[i] for i, n in enumerate(GAINS)}, kv_pattern, x[5])
    s = engine.simulate(m, p, cfg).summary
    return jnp.stack([_mode_xi(s, mode_axes), s.max_abs_e]), s.diverged.astype(x.dtype)


N_TANGENTS = 6  # one compiled forward-mode program for every tuned set (padded tangents)


def _jvp(m, x, tangents, base, kv_pattern, cfg, mode_axes):
    """``_core`` at x (6,) and its derivatives along each row of ``tangents`` (6, 6); one
    program per (model, cfg, mode reading), cached by ``engine.program``."""

    def make():
        def run(x, tangents, base, kv_pattern):
            f = functools.partial(
                _core, m, base=base, kv_pattern=kv_pattern, cfg=cfg, mode_axes=mode_axes
            )

            def one(v):
                return jax.jvp(f, (x,), (v,), has_aux=True)

            return jax.vmap(one, out_axes=(None, 0, None))(tangents)

        return jax.jit(run)

    return engine.program(m, cfg, f"tuning.jvp.{mode_axes}", make)(x, tangents, base, kv_pattern)


def _evaluate_jvp(m, problem, g5, force, tangents, counter):
    """(max|ξ|, max|e|) (2,), their derivatives along ``tangents`` rows (T, 2), aux."""
    T = tangents.shape[0]
    if T > N_TANGENTS:
        raise ValueError(f"at most {N_TANGENTS} tangents, got {T}")
    pad = np.zeros((N_TANGENTS, 6))
    pad[:T] = tangents
    x = jnp.asarray(np.append(g5, force), jnp.float64)
    y, dy, aux = _jvp(
        m,
        x,
        jnp.asarray(pad),
        problem.params,
        problem.spec.kv_pattern,
        problem.cfg,
        problem.mode_axes,
    )
    counter.rollouts += 1
    counter.tangents += T
    return np.asarray(y), np.asarray(dy)[:T], float(aux)


def _full_gains(problem: Problem, gains: dict) -> np.ndarray:
    g = _as_dict(problem.spec.fixed)
    for k_, v in gains.items():
        if k_ not in GAINS:
            raise ValueError(f"unknown gain {k_!r}; choose from {', '.join(GAINS)}")
        g[k_] = float(v)
    return np.array([g[n] for n in GAINS])


def threshold(m, problem: Problem, gains: dict, tol: float = THRESHOLD_RESOLUTION_N):
    """Nominal-mode threshold bracket (lo, hi) [N] at ``gains`` (others: fixed values)."""
    g5 = _full_gains(problem, gains)
    c = _Counter()
    guess = _F_RATIO_GUESS[problem.theorem1] * predicted_threshold(problem, _as_dict(g5))
    lo, hi = _thresholds(m, problem, g5[None], [guess], c, tol=tol, per=BATCH)
    return float(lo[0]), float(hi[0])


def stiffness(m, problem: Problem, gains: dict) -> float:
    """Apparent stiffness F_ref / max|e·n| at F_ref [N/m] (tuner horizon)."""
    g5 = _full_gains(problem, gains)
    r = _simulate(m, problem, g5[None], [problem.f_ref_N], _Counter())
    return float(problem.f_ref_N / r["e"][0])


def sensitivities(m, problem: Problem, gains: dict, tol: float = THRESHOLD_RESOLUTION_N):
    """F*, K and their derivatives w.r.t. every gain in ``GAINS`` (others held fixed).

    dF*/dg by the implicit-function theorem at the bracket's lower end F_lo (bisected to
    ``tol``); dK/dg by ``jax.jvp`` through the rollout. Returns a dict with
    threshold_N, bracket, K_N_per_m, d_threshold {gain: N per unit}, d_K {gain: N/m per
    unit}, xi_lo (max|ξ| at F_lo), dxi_dF.
    """
    g5 = _full_gains(problem, gains)
    lo, hi = threshold(m, problem, _as_dict(g5), tol)
    if not np.isfinite(hi):
        raise ValueError(f"no threshold found below {lo:g} N for gains {_as_dict(g5)}")
    c = _Counter()
    y, dy, _ = _evaluate_jvp(m, problem, g5, lo, np.eye(6), c)
    dxi_dF = dy[5, 0]
    dF = -dy[:5, 0] / dxi_dF
    y_ref, dy_ref, _ = _evaluate_jvp(m, problem, g5, problem.f_ref_N, np.eye(6), c)
    K = problem.f_ref_N / y_ref[1]
    dK = -problem.f_ref_N / y_ref[1] ** 2 * dy_ref[:5, 1]
    return {
        "threshold_N": lo,
        "bracket": (lo, hi),
        "K_N_per_m": float(K),
        "d_threshold": dict(zip(GAINS, map(float, dF), strict=True)),
        "d_K": dict(zip(GAINS, map(float, dK), strict=True)),
        "xi_lo": float(y[0]),
        "dxi_dF": float(dxi_dF),
    }


# ------------------------------------------------------------------ checks, result


def check_gains(problem: Problem, gains: dict) -> dict:
    """The constraints at ``gains`` (host): Theorem 1 (both Δ models), discretisation
    ratio, inner-loop ratio, Remark 2, box fractions. Returns a JSON-able dict."""
    g = _as_dict(_full_gains(problem, gains))
    sp = problem.spec
    L = float(sp.limit)
    F_t = problem.threshold_N
    out = {}
    kv_vec = jnp.asarray(g["kv"] * np.asarray(sp.kv_pattern))
    a = g["ks"] * g["rho_inf"] / g["k"]
    for model in ("static", "dynamic", "static-ks", "dynamic-ks"):
        d = float(_delta_jit(kv_vec, sp, model))
        bound = g["k"] * (float(_b_ks(a)) if _keeps_ks(model) else float(sp.h_m))
        out[f"theorem1_{model}"] = {
            "delta_at_target_m_per_s": F_t * d,
            "bound_m_per_s": bound,
            "holds": bool(F_t * d < bound),
            "predicted_threshold_N": bound / d,
        }
    ratio = float(core_theorem1.discretisation_ratio(g["k"], g["rho_inf"], problem.dt, KIND))
    out["discretisation"] = {"ratio": ratio, "limit": L, "holds": bool(ratio <= L * (1 + 1e-6))}
    # dt·λ_max(M⁻¹K_v) along the path is linear in kv and equals the limit at kv_hi
    L_in = float(problem.inner_loop_limit)
    inner = g["kv"] / float(sp.kv_hi) * L_in
    out["inner_loop"] = {
        "ratio": inner,
        "limit": L_in,
        "holds": bool(inner <= L_in * (1 + 1e-6)),
    }
    rho0 = float(sp.rho0)
    e0 = float(np.max(np.abs(problem.e0)))
    model = "static" if problem.theorem1 == "off" else problem.theorem1
    d = F_t * float(_delta_jit(kv_vec, sp, model))
    if _keeps_ks(model):  # largest ζ with k·h(ζ) + k_s·ρ∞·ζ ≥ Δ (on a fine grid)
        z = np.linspace(0.0, 1.0, 100001)
        hz = np.asarray(law.h(jnp.asarray(z), KIND))
        ok = g["k"] * hz + g["ks"] * g["rho_inf"] * z >= d
        z2 = float(z[ok].max()) if ok.any() else float("nan")
    else:
        try:
            _, z2 = core_theorem1.invariant_set(d, g["k"], KIND)
            z2 = float(z2)
        except ValueError:
            z2 = float("nan")
    out["remark2"] = {
        "e0_m": e0,
        "zeta2": z2,
        "rho0_min_m": e0 / z2 if z2 == z2 else float("nan"),
        "rho0_m": rho0,
        "holds": bool(z2 == z2 and rho0 >= e0 / z2),
    }
    out["rho_inf_below_rho0"] = bool(g["rho_inf"] < rho0)
    out["fractions"] = _fractions(problem, g)
    return out
