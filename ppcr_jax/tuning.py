"""Gain tuners: hit a nominal-mode force threshold and a reaction-mode stiffness.

A user states how large an impact the robot must absorb while keeping its prescribed
performance — the nominal-mode force threshold F* [N] — and how soft it must be once it is
pushed out of the funnel — the apparent stiffness K = F_ref / max_t |e·n| [N/m] at a
reference impact F_ref (default 40 N) — and gets gains (k, k_s, ρ∞ and optionally K_v, l).

Targets (scenario "pulse", the paper's Fig. 6 experiment, section 4.1)
  F*  the largest pulse amplitude F_E with max_t |ξ(t)·n| < 1 (``metrics``' threshold).
  K   F_ref / max_t |e(t)·n| at F_E = F_ref, which must be a reaction-mode impact.

Constraints, enforced by construction (a reparametrisation θ ∈ R^p → gains, never a
penalty), in the order kv → k → ρ∞:
  kv  K_v = kv·S (S the robot's default K_v over its largest entry; arm3: K_v = kv·I),
      KV_MIN ≤ kv ≤ kv_max: the inner loop is explicit in K_v (the torque is computed
      from the velocity at the start of the period), so dt·λ_max(M⁻¹K_v) along the path
      must stay ≤ ``sim.DISCRETISATION_LIMIT`` (kv_max ≈ 18 for arm3 at 1 kHz; measured:
      kv = 25 chatters, kv ≥ 60 diverges).
  k   Theorem 1 (17): Δ(F_target) < h_M·k, Δ(F) = F·δ(kv) the velocity-level disturbance
      of (38)-(40) on the impact axis (see ``THEOREM1_MODELS``), so k > k_min(kv) =
      F_target·δ(kv)/h_M; with the −k_s·ξ term of (16) kept (the default "dynamic-ks"),
      k > k_min(kv, k_s) = F_target·δ(kv)/b(k_s·c), ρ∞ ≥ c·k the discretisation bound
      (``_b_ks``); and k ≤ k_max = 4·L·ρ∞_max/(π²·dt) so that the discretisation
      limit can be met with ρ∞ ≤ ρ∞_max. Order: kv → k_s → k → ρ∞.
  ρ∞  discretisation k·π²·dt/(4ρ∞) ≤ L ⇒ ρ∞ ≥ ρ∞_min(k); ρ∞ ≤ ρ∞_max = ρ0/2 (< ρ0).
  k_s, l  positive: g = exp(θ).
Every bounded gain is g = exp(log lo + (log hi − log lo)·sigmoid(θ)) with its (possibly
gain-dependent) bounds [lo, hi]: any θ lands in the feasible set. Remark 2
(ρ0 ≥ |e(0)|/ζ2) is checked and reported (ρ0 is not tuned).

Outcome constraints checked before any simulation (``Problem.prior``):
  reaction_mode_at_f_ref   K is measured in reaction mode, so F_target must stay below
                           F_ref by ``REACTION_MARGIN``.
  stiffness_floor          in reaction mode ė ≤ d, so max|e| ≤ ρ(t_on) + F_ref∫δ_t dt and
                           K ≥ K_floor for every admissible gain (K_v fixed ⇒ a floor).
  theorem1_discretisation  k_min(kv) ≥ k_max: Theorem 1 and the discretisation limit
                           cannot both hold for F_target.

Gradients (DESIGN.md §4): K(θ) is differentiated through the rollout in forward mode
(``jax.jvp`` of ``sim._rollout``, one tangent per tuned gain). The threshold is not
differentiated through its bisection: g(F, θ) = max_t |ξ·n| is smooth on the nominal
branch F < F*, and its F-slope blows up like 1/(F* − F) as the trajectory approaches the
separatrix, so dF*/dθ = −∂_θ g/∂_F g evaluated at the bracket's lower end F_lo converges
to the true derivative linearly in F* − F_lo (measured: error 1.3 % at 1e-3 N, 0.02 % at
1e-5 N for ρ∞, the worst gain).

Units: N, m, s; k [m/s], k_s, l [1/s], ρ∞ [m], kv [N·m·s/rad]. float64 only (enable
``jax_enable_x64``; the CLI does).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib
import json
import logging
import math
import sys
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np


class _Lazy:
    """A module imported on first attribute access, so that importing ``tuning`` (as
    ``ppcr``'s parser does to register ``ppcr tune``) starts no JAX: XLA flags and
    ``--devices`` must act before JAX does."""

    def __init__(self, name: str):
        self.__dict__["_name"] = name

    def __getattr__(self, attr):
        return getattr(importlib.import_module(self.__dict__["_name"]), attr)


jax = _Lazy("jax")
jnp = _Lazy("jax.numpy")
optax = _Lazy("optax")
experiments = _Lazy("ppcr_jax.experiments")
law = _Lazy("ppcr_jax.law")
robots = _Lazy("ppcr_jax.robots")
sim = _Lazy("ppcr_jax.sim")
ik = _Lazy("ppcr_jax.robots.ik")


def _jit(**jit_kwargs):
    """``jax.jit`` applied on the first call (see ``_Lazy``)."""

    def deco(f):
        compiled = []

        @functools.wraps(f)
        def wrapper(*args, **kwargs):
            if not compiled:
                compiled.append(jax.jit(f, **jit_kwargs))
            return compiled[0](*args, **kwargs)

        return wrapper

    return deco


__all__ = [
    "DEFAULT_TUNE",
    "GAINS",
    "GRID_LEVELS",
    "GradState",
    "METHODS",
    "Problem",
    "SCENARIOS",
    "THEOREM1_MODELS",
    "TuneResult",
    "add_parser",
    "check_gains",
    "cmd_tune",
    "default_optimizer",
    "OPTIMIZERS",
    "grad_init",
    "grad_update",
    "make_problem",
    "predicted_threshold",
    "resimulate",
    "scale_by_gauss_newton",
    "sensitivities",
    "setup",
    "stiffness",
    "threshold",
    "to_gains",
    "to_theta",
    "tune",
    "tune_grad",
    "tune_grid",
]

log = logging.getLogger(__name__)

GAINS = ("k", "ks", "rho_inf", "kv", "l")
DEFAULT_TUNE = ("k", "ks", "rho_inf")
METHODS = ("grad", "grid")
SCENARIOS = ("pulse",)
# How Δ(F) = F·δ(kv), the axis component of the velocity-level disturbance J d_p of (40),
# is computed along the nominal path (arm at the IK of p_d(t)) for the scenario's pulse:
#   "static"  the paper's steady state d_p ≈ K_v⁻¹ Jᵀ F(t) of (38)-(40):
#             δ = max_t |F(t)|/F_E · nᵀ J K_v⁻¹ Jᵀ n  (the definition);
#   "dynamic" d_p from the linearised inner loop (29), M ḋ_p = −K_v d_p + Jᵀ F(t),
#             integrated with the simulator's explicit step (the actual d of (40));
#   "off"     no Theorem-1 constraint; k only has a search box k ≥ K_OFF_FRACTION·k_min
#             (static δ), i.e. F_pred ≥ F_target/4. F_pred is still reported.
# "static-ks" and "dynamic-ks" take the same Δ but keep the −k_s·ξ term of (16) that the
# proof of Theorem 1 drops: at |ξ| = ζ, ρ·ξ̇ = −k·h(ζ) − k_s·ρ·ζ + d with ρ ≥ ρ∞, so
# {|ξ| ≤ ζ} is invariant whenever Δ ≤ k·h(ζ) + k_s·ρ∞·ζ, and the condition becomes
#             Δ < max_ζ [k·h(ζ) + k_s·ρ∞·ζ] = k·b(k_s·ρ∞/k)      (b(0) = h_M: (17)),
# a sufficient condition of the same proof, never weaker than (17). It matters once k_s
# is large (1500 N/m needs k_s ≈ 20 1/s, where plain (17) is ≈ 5 % conservative).
THEOREM1_MODELS = ("static", "dynamic", "static-ks", "dynamic-ks", "off")
# The linearised inner loop (no C(q, q̇)·d_p, nominal path) under-predicts the closed
# loop's measured peak axis disturbance (J s_q)·n by 0.4 % (paper gains, 10.7 N:
# 0.022389 vs 0.022487 m/s per N); "dynamic" inflates δ by 1 % to stay on the safe side.
DYNAMIC_MARGIN = 1.01
DEFAULT_THEOREM1 = "dynamic-ks"
# iterations of k ← F·δ/b(k_s·ρ∞/k) from k = F·δ/h_M when ρ∞ is fixed: every iterate is
# an upper bound of the exact k_min (the map is monotone), 6 reach it to < 1e-6.
KS_FIXED_POINT_ITERS = 6
F_REF_DEFAULT = 40.0
# K is measured at F_ref in reaction mode; with F* close to F_ref the escape comes late in
# the pulse and max|e| is a few ρ∞ (K at 11 N for F* = 10.8 N is 1577 N/m vs 654 at 40 N),
# so the target threshold must stay 10 % below F_ref.
REACTION_MARGIN = 0.1
RHO_INF_MAX_FRACTION = 0.5  # ρ∞ ≤ ρ0/2 keeps ρ0 > ρ∞ with room for the funnel to shrink
# k_s and l are only constrained to be positive (g = exp θ, one unit of θ = a factor e);
# the grid tuner spans these log ranges for them [1/s]:
GRID_RANGE = {"ks": (0.3, 60.0), "l": (2.0, 100.0)}
_EXP = ("ks", "l")
KS_TINY = 1e-2  # k_s below this [1/s] counts as pushing against positivity
KV_MIN = 1.0  # [N·m·s/rad]
K_OFF_FRACTION = 0.25  # lower end of k's search box when Theorem 1 is off
BOUND_EPS = 1e-9  # relative slack so that rounding never crosses a ≤ constraint
# A tuned set "cannot move" a target when every elasticity |∂log target/∂log g| is below
# this: a 10 % change of any tuned gain moves the target by < 0.5 %. Measured at the
# paper's gains: ∂log F*/∂log k ≈ 0.97, ∂log F*/∂log k_s ≈ 0.01, ∂log K/∂log k_s ≈ 0.26,
# and l has ≈ 0 on both at l = 20 (e^{−l·t_on} = 6e-9).
MIN_ELASTICITY = 0.05
# Stop tolerances, tighter than the acceptance so that a fresh 3-s re-simulation lands
# inside it: its threshold is the lower end of a 0.1 N bracket (0.8 + 0.1 < 1 N), and its
# K at F_ref comes from the same pulse as the tuner's (half the ±5 % band left for the
# longer horizon and for F_ref's own rounding).
TOL_THRESHOLD_N = 0.8
TOL_STIFFNESS_REL = 0.025
ACCEPT_THRESHOLD_N = 1.0  # a result counts as feasible inside these
ACCEPT_STIFFNESS_REL = 0.05
# Bracket width of F* while tuning; the IFT gradient at F_lo is then within ~1 % and the
# threshold within 1e-3 N.
THRESHOLD_RESOLUTION_N = 1e-3
# K(θ) at F_ref is a sawtooth: the funnel crossing takes ~1 control period (ξ moves
# d·dt/ρ∞ ≈ 0.4–0.9 per step at escape), so when the escape shifts by one step, the last
# in-funnel value of k·h(ξ) — and with it max|e| — jumps (measured at k = 0.3, l = 4:
# +0.65 % jumps every ≈ 0.5 % of k, while the slope between jumps, which is what
# jax.jvp returns exactly, has the opposite sign; at k_s ≈ 11, kv ≈ 16, F* = 28 N the
# teeth are −6 % every ≈ 2.5 % of k or 3.5 % of kv). The tuners therefore use secant
# slopes of K over ±15 % gain steps (the teeth then bias an elasticity by ≲ 0.2); the
# threshold (a separatrix property) is smooth and keeps its IFT derivative.
K_FD_REL = 0.15
BATCH = 8  # rollouts per compiled primal call (one program for every tuner and test)
HORIZON_AFTER_PULSE_S = 0.3  # max|e| and max|ξ| peak by t_off + 0.1 s in every case seen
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
SATURATION = 0.02  # a gain within 2 % (in log-box fraction) of a bound "touches" it
# Loss of a point whose F_ref impact stays nominal (no reaction stiffness to measure):
# above any reaction-mode point (100 ↔ K off by a factor e^10), finite so that the
# backtracking accepts steps that lower F* (measured: with ∞, a start at k = 2, where
# F* = 71 N > F_ref, rejected every step).
LOSS_NOMINAL = 100.0
GRID_LEVELS = {"k": 5, "ks": 5, "rho_inf": 3, "kv": 3, "l": 3}
# Grid levels span the box up to this fraction from its ends: near-target optima sit on
# k's Theorem-1 bound and ρ∞'s discretisation bound (measured: levels at (i + ½)/n start
# (28 N, 1500 N/m) from F* = 33.5 N, k at fraction 0.1, and the sawtooth of K then stalls
# the refinement at F* = 29.0 N).
GRID_EDGE = 0.02
U_CLIP = 1e-4  # grid coordinates (log-box fractions) stay in [U_CLIP, 1 - U_CLIP]
U_EDGE = 2e-3  # a grid coordinate this close to 0 or 1 is on its bound (active set)
_BINDING_NAMES = {  # (gain, side) → constraint that the bound stands for
    ("k", "lo"): "theorem1",
    ("k", "hi"): "discretisation",
    ("rho_inf", "lo"): "discretisation",
    ("rho_inf", "hi"): "rho_inf_box",
    ("kv", "lo"): "kv_box",
    ("kv", "hi"): "inner_loop_discretisation",
    ("ks", "lo"): "ks_positivity",
}


# ----------------------------------------------------------------------------- problem


class _Spec(NamedTuple):
    """Dynamic data of the reparametrisation (float array leaves)."""

    f_guard: jax.Array  # force that Theorem 1 must cover (= target threshold) [N]
    dt: jax.Array
    limit: jax.Array
    rho0: jax.Array
    rho_inf_hi: jax.Array
    k_hi: jax.Array
    kv_lo: jax.Array
    kv_hi: jax.Array
    fixed: jax.Array  # (5,) values of GAINS used when not tuned (kv: scale)
    kv_shape: jax.Array  # (nv,) K_v = kv·kv_shape
    jtn: jax.Array  # (W, nv) J(q_t)ᵀ n over the pulse window
    minv: jax.Array  # (W, nv, nv) M(q_t)⁻¹
    pulse: jax.Array  # (W,) |F(t)| / F_E
    h_m: jax.Array


@dataclasses.dataclass(frozen=True)
class Constraint:
    """A violated or binding constraint: ``name`` (see module doc), a one-line
    ``message`` with the numbers, and the numbers in ``detail``."""

    name: str
    message: str
    detail: dict


@dataclasses.dataclass(frozen=True)
class Problem:
    """A tuning problem (host data; the ``mjx.Model`` is passed separately).

    Attributes:
      threshold_N, stiffness_N_per_m, f_ref_N: targets F*, K and the reference impact.
      tune: tuned gains (subset of ``GAINS``, in ``GAINS`` order).
      scenario, robot, dt, theorem1: as given to ``make_problem``.
      params: the scenario's ``sim.Params`` (paper gains for the fixed ones).
      cfg: ``sim.Config`` of the tuner's rollouts (summary, short horizon).
      spec: ``_Spec`` of the reparametrisation.
      e0: e(0) = p_e(q0) − p_d(0) [m]; lam_min_M: min eigenvalue of M along the path.
      prior: constraints violated before any simulation (empty: none).
    """

    threshold_N: float
    stiffness_N_per_m: float
    f_ref_N: float
    tune: tuple
    scenario: str
    robot: str
    dt: float
    theorem1: str
    params: sim.Params
    cfg: sim.Config
    spec: _Spec
    e0: np.ndarray
    lam_min_M: float
    prior: tuple

    @property
    def targets(self) -> dict:
        return {
            "threshold_N": self.threshold_N,
            "K_reaction_N_per_m": self.stiffness_N_per_m,
            "f_ref_N": self.f_ref_N,
        }


def setup(robot: str = "arm3", dt: float = 1e-3):
    """The float64 ``mjx.Model`` the tuners run on (``experiments.setup``)."""
    _require_x64()
    return experiments.setup(robot, dt=dt, dtype=jnp.float64)[0]


def _require_x64():
    if not jax.config.jax_enable_x64:
        raise ValueError(
            "tuning needs float64: call jax.config.update('jax_enable_x64', True) first"
        )


def _parse_tune(tune) -> tuple:
    if isinstance(tune, str):
        names = [t.strip() for t in tune.split(",") if t.strip()]
    else:
        names = [str(t) for t in tune]
    if not names:
        raise ValueError(f"--tune must name at least one of {', '.join(GAINS)}")
    bad = [n for n in names if n not in GAINS]
    if bad:
        raise ValueError(f"--tune: unknown gain {bad[0]!r}; choose from {', '.join(GAINS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--tune lists a gain twice: {','.join(names)}")
    return tuple(g for g in GAINS if g in names)


def _positive_target(name, value):
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return v


def _pulse_profile(t, imp) -> np.ndarray:
    s = float(imp.steepness)
    return 0.5 * (np.tanh(s * (t - float(imp.t_on))) - np.tanh(s * (t - float(imp.t_off))))


def _path(robot, site, params, dt, duration):
    """Nominal path (IK of p_d(t)): J(q)ᵀn, M⁻¹ over the pulse window, min eig(M)."""
    import mujoco

    model = robots.load(robot)
    data = mujoco.MjData(model)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    task = jax.tree_util.tree_map(np.asarray, params.task)
    imp = jax.tree_util.tree_map(np.asarray, params.impact)
    n = np.asarray(imp.direction, dtype=float)
    t_all = np.arange(int(round(duration / dt))) * dt
    t0w, t1w = float(imp.t_on) - 0.1, float(imp.t_off) + 0.3
    q = np.asarray(params.q0, dtype=float)
    jtn, minv, pulse, lam = [], [], [], []
    nv = model.nv
    for i, t in enumerate(t_all):
        in_win = t0w <= t <= t1w
        if not (in_win or i % 10 == 0):
            continue
        pd = np.asarray(sim.quintic(t, task)[0])
        q = ik.ik_position(model, site, pd, q).q
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        M = np.zeros((nv, nv))
        mujoco.mj_fullM(model, data, M)  # signature (m, d, dst) in 3.17
        lam.append(np.linalg.eigvalsh(M)[0])
        if in_win:
            jacp = np.zeros((3, nv))
            mujoco.mj_jacSite(model, data, jacp, None, sid)
            jtn.append(jacp.T @ n)
            minv.append(np.linalg.inv(M))
            pulse.append(abs(_pulse_profile(t, imp)))
    data.qpos[:] = np.asarray(params.q0)
    mujoco.mj_kinematics(model, data)
    e0 = data.site_xpos[sid] - np.asarray(sim.quintic(0.0, task)[0])
    return (np.array(jtn), np.array(minv), np.array(pulse), float(min(lam)), e0)


def make_problem(
    threshold,
    stiffness,
    *,
    tune=DEFAULT_TUNE,
    f_ref=F_REF_DEFAULT,
    scenario: str = "pulse",
    robot: str = "arm3",
    dt: float = 1e-3,
    theorem1: str = DEFAULT_THEOREM1,
    duration: float = 3.0,
) -> Problem:
    """Validate the request and build the ``Problem`` (no rollout; ~1 s of IK on host).

    Args:
      threshold: target nominal-mode threshold F* [N] > 0.
      stiffness: target reaction stiffness K at ``f_ref`` [N/m] > 0.
      tune: gains to tune, a subset of ``GAINS`` (list or "k,ks,rho_inf").
      f_ref: reference impact of the stiffness [N] > 0.
      scenario: "pulse" (the paper's x-pulse at 0.95-1.05 s).
      theorem1: Theorem-1 disturbance model, one of ``THEOREM1_MODELS``.
      duration: the trajectory's simulated span used for path checks [s].
    Raises:
      ValueError: non-positive targets, unknown gain/scenario/model, or fixed gains that
        violate the discretisation limits (naming the parameter).
    """
    _require_x64()
    F_t = _positive_target("--threshold", threshold)
    K_t = _positive_target("--stiffness", stiffness)
    f_ref = _positive_target("--f-ref", f_ref)
    names = _parse_tune(tune)
    if scenario not in SCENARIOS:
        raise ValueError(f"--scenario must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
    if theorem1 not in THEOREM1_MODELS:
        raise ValueError(
            f"--theorem1 must be one of {', '.join(THEOREM1_MODELS)}, got {theorem1!r}"
        )
    _positive_target("dt", dt)
    rspec = robots.spec(robot)
    params = sim.default_params(robot, jnp.float64)
    params = sim.replace(params, **{"impact.direction": np.array(experiments.AXES["x"])})
    imp = params.impact
    n_steps = int(round((float(imp.t_off) + HORIZON_AFTER_PULSE_S) / dt))
    cfg = sim.Config(n_steps=n_steps, record="summary", site=rspec.site)
    jtn, minv, pulse, lam_min, e0 = _path(robot, rspec.site, params, dt, duration)

    g = params.gains
    kv_def = np.asarray(params.kv, dtype=float)
    kv_scale = float(kv_def.max())
    kv_shape = kv_def / kv_scale
    limit = float(sim.DISCRETISATION_LIMIT)
    rho0 = float(g.rho0)
    fixed = np.array([float(g.k), float(g.k_s), float(g.rho_inf), kv_scale, float(g.l)])
    rho_inf_hi = RHO_INF_MAX_FRACTION * rho0 if "rho_inf" in names else fixed[2]
    k_hi = 4.0 * limit * rho_inf_hi / (math.pi**2 * dt) / (1.0 + BOUND_EPS)
    # inner loop: dt·kv·λ_max(S^½ M⁻¹ S^½) ≤ L along the path
    sq = np.sqrt(kv_shape)
    lam_inv = max(np.linalg.eigvalsh(sq[:, None] * mi * sq[None, :])[-1] for mi in minv)
    lam_inv = max(lam_inv, 1.0 / lam_min)  # the whole path, not only the pulse window
    kv_hi = limit / (dt * lam_inv) / (1.0 + BOUND_EPS)
    spec = _Spec(
        f_guard=F_t,
        dt=dt,
        limit=limit,
        rho0=rho0,
        rho_inf_hi=rho_inf_hi,
        k_hi=k_hi,
        kv_lo=KV_MIN,
        kv_hi=kv_hi,
        fixed=fixed,
        kv_shape=kv_shape,
        jtn=jtn,
        minv=minv,
        pulse=pulse,
        h_m=law.h_max("sine"),
    )
    spec = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), spec)
    prob = Problem(
        threshold_N=F_t,
        stiffness_N_per_m=K_t,
        f_ref_N=f_ref,
        tune=names,
        scenario=scenario,
        robot=robot,
        dt=float(dt),
        theorem1=theorem1,
        params=params,
        cfg=cfg,
        spec=spec,
        e0=np.asarray(e0),
        lam_min_M=lam_min,
        prior=(),
    )
    _check_fixed(prob)
    if "kv" in names and ("k" in names or theorem1 != "off"):
        # k_min(kv) grows as kv shrinks: bound kv from below so that k's box
        # [k_min(kv), k_cap] is never empty (k fixed: Theorem 1 bounds kv instead of k)
        k_cap = 0.999 * k_hi if "k" in names else fixed[0]
        model, factor = ("static", K_OFF_FRACTION) if theorem1 == "off" else (theorem1, 1.0)
        kv_lo = _kv_for_theorem1(prob, k_cap, model, factor)
        prob = dataclasses.replace(prob, spec=prob.spec._replace(kv_lo=jnp.float64(kv_lo)))
    return dataclasses.replace(prob, prior=tuple(_prior_constraints(prob)))


def _check_fixed(prob: Problem):
    """Fixed gains must themselves respect the discretisation limits (bad input)."""
    fx = np.asarray(prob.spec.fixed)
    L, dt = float(prob.spec.limit), prob.dt
    if "kv" not in prob.tune and fx[3] > float(prob.spec.kv_hi) * (1 + 2 * BOUND_EPS):
        raise ValueError(
            f"fixed kv = {fx[3]:g} breaks the inner-loop limit dt*kv/lambda_min(M) <= {L:g} "
            f"(kv <= {float(prob.spec.kv_hi):.3g}); tune kv or lower it"
        )
    if "k" not in prob.tune and "rho_inf" not in prob.tune:
        sim.check_discretisation(fx[0], fx[2], dt, L)


# ---------------------------------------------------------------- reparametrisation


def _logbox(th, lo, hi):
    a, b = jnp.log(lo), jnp.log(hi)
    return jnp.exp(a + (b - a) * jax.nn.sigmoid(th))


def _delta_model(theorem1: str) -> str:
    """The Δ model ("static"/"dynamic") of a ``THEOREM1_MODELS`` name ("off": static)."""
    return "dynamic" if theorem1.startswith("dynamic") else "static"


def _keeps_ks(theorem1: str) -> bool:
    return theorem1.endswith("-ks")


def _b_ks(a):
    """b(a) = max over ζ ∈ [0, 1] of h(ζ) + a·ζ for the sine h; b(0) = h_M = π/4.

    The maximiser solves h'(ζ) = −a: ζ* = arccos(−4a/π²)/π (clipped a hair inside
    [−1, 1] so the derivative stays finite; clipping only lowers b, i.e. is safe)."""
    c = jnp.clip(-4.0 * a / jnp.pi**2, -1.0 + 1e-9, 1.0)
    z = jnp.arccos(c) / jnp.pi
    return jnp.pi / 4.0 * jnp.sin(jnp.pi * z) + a * z


def _k_lo(spec: _Spec, names: tuple, theorem1: str, kv, ks):
    """Lower end of k's box: Theorem 1 at the target force (see ``THEOREM1_MODELS``)."""
    if theorem1 == "off":
        delta = _delta_unit(kv * spec.kv_shape, spec, "static")
        return K_OFF_FRACTION * spec.f_guard * delta / spec.h_m
    need = spec.f_guard * _delta_unit(kv * spec.kv_shape, spec, _delta_model(theorem1))
    if not _keeps_ks(theorem1):
        return need / spec.h_m * (1.0 + BOUND_EPS)
    if "rho_inf" in names:  # ρ∞ ≥ c·k (discretisation): worst case ρ∞ = c·k
        c = jnp.pi**2 * spec.dt / (4.0 * spec.limit) * (1.0 + BOUND_EPS)
        return need / _b_ks(ks * c) * (1.0 + BOUND_EPS)
    k = need / spec.h_m
    for _ in range(KS_FIXED_POINT_ITERS):
        k = need / _b_ks(ks * spec.fixed[2] / k)
    return k * (1.0 + BOUND_EPS)


@_jit(static_argnames=("names", "theorem1"))
def _k_lo_jit(spec, names, theorem1, kv, ks):
    return _k_lo(spec, names, theorem1, kv, ks)


def _delta_unit(kv_vec, spec: _Spec, model: str):
    """δ(kv) = Δ(F)/F: max over the window of the axis disturbance per newton."""
    if _delta_model(model) == "dynamic":

        def step(s, inp):
            jtn, minv, f = inp
            d = jnp.dot(jtn, s)
            return s + spec.dt * (minv @ (jtn * f - kv_vec * s)), d

        s0 = jnp.zeros_like(kv_vec)
        _, d = jax.lax.scan(step, s0, (spec.jtn, spec.minv, spec.pulse))
        return DYNAMIC_MARGIN * jnp.max(jnp.abs(d))
    return jnp.max(spec.pulse * jnp.sum(spec.jtn**2 / kv_vec, axis=-1))


def _gains5(theta, spec: _Spec, names: tuple, theorem1: str):
    """θ (p,) → (k, k_s, ρ∞, kv, l) (5,), inside the feasible set for every θ."""
    th = dict(zip(names, [theta[i] for i in range(len(names))], strict=True))
    fx = spec.fixed
    kv = _logbox(th["kv"], spec.kv_lo, spec.kv_hi) if "kv" in th else fx[3]
    ks = jnp.exp(th["ks"]) if "ks" in th else fx[1]
    if "k" in th:
        # k_lo ≤ the plain (17) bound < k_hi whenever make_problem found k's box non-empty
        k_lo = jnp.minimum(_k_lo(spec, names, theorem1, kv, ks), spec.k_hi * (1 - 1e-6))
        k = _logbox(th["k"], k_lo, spec.k_hi)
    else:
        k = fx[0]
    if "rho_inf" in th:
        r_lo = k * jnp.pi**2 * spec.dt / (4.0 * spec.limit) * (1.0 + BOUND_EPS)
        rho_inf = _logbox(th["rho_inf"], r_lo, spec.rho_inf_hi)
    else:
        rho_inf = fx[2]
    l = jnp.exp(th["l"]) if "l" in th else fx[4]
    return jnp.stack([k, ks, rho_inf, kv, l])


@_jit(static_argnames=("names", "theorem1"))
def _gains5_jit(theta, spec, names, theorem1):
    return _gains5(theta, spec, names, theorem1)


@_jit(static_argnames=("names", "theorem1"))
def _gains5_rows(thetas, spec, names, theorem1):
    return jax.vmap(lambda th: _gains5(th, spec, names, theorem1))(thetas)


@_jit(static_argnames=("names", "theorem1"))
def _gains5_jac(theta, spec, names, theorem1):
    f = lambda th: _gains5(th, spec, names, theorem1)  # noqa: E731
    return f(theta), jax.jacfwd(f)(theta)


@_jit(static_argnames=("model",))
def _delta_program(kv_vec, spec, model):
    return _delta_unit(kv_vec, spec, model)


def _delta_jit(kv_vec, spec, model):
    """Jitted ``_delta_unit``; ``model`` is normalised first, so that each Δ model
    compiles once whatever Theorem-1 name a caller passes."""
    return _delta_program(kv_vec, spec, _delta_model(model))


def _as_dict(g5) -> dict:
    return {name: float(v) for name, v in zip(GAINS, np.asarray(g5), strict=True)}


def to_gains(problem: Problem, theta) -> dict:
    """Map unconstrained ``theta`` (p,) to the gains dict {k, ks, rho_inf, kv, l}."""
    th = jnp.asarray(theta, jnp.float64).reshape(len(problem.tune))
    return _as_dict(_gains5_jit(th, problem.spec, problem.tune, problem.theorem1))


def _bounds(problem: Problem, g: dict) -> dict:
    """{gain: (lo, hi)} of each tuned bounded gain at the gains ``g`` (host); k_s and l
    (positive, unbounded) get their ``GRID_RANGE``."""
    sp = problem.spec
    out = {}
    for name in problem.tune:
        if name == "kv":
            out[name] = (float(sp.kv_lo), float(sp.kv_hi))
        elif name == "k":
            lo = _k_lo_jit(
                sp, problem.tune, problem.theorem1, jnp.float64(g["kv"]), jnp.float64(g["ks"])
            )
            lo = min(float(lo), float(sp.k_hi) * (1 - 1e-6))
            out[name] = (lo, float(sp.k_hi))
        elif name == "rho_inf":
            lo = g["k"] * math.pi**2 * problem.dt / (4 * float(sp.limit)) * (1 + BOUND_EPS)
            out[name] = (lo, float(sp.rho_inf_hi))
        else:
            out[name] = GRID_RANGE[name]
    return out


def _fractions(problem: Problem, g: dict) -> dict:
    """Log-box fraction u ∈ [0, 1] of each tuned gain (0: at its lower bound)."""
    out = {}
    for name, (lo, hi) in _bounds(problem, g).items():
        out[name] = (math.log(g[name]) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return out


def to_theta(problem: Problem, gains: dict, clip: float = 1e-4) -> np.ndarray:
    """Inverse of ``to_gains`` (bounded gains: box fractions clipped to [clip, 1 − clip],
    so a gain outside its box is projected onto it; k_s, l: θ = log g). Gains not given
    take the problem's fixed (paper) values; ``clip`` may be a {gain: clip} dict."""
    g = _as_dict(problem.spec.fixed)
    g.update({k: float(v) for k, v in gains.items()})
    theta = []
    for name in problem.tune:  # in order: the bounds of later gains use earlier ones
        if name in _EXP:
            theta.append(math.log(g[name]))
            continue
        c = clip.get(name, 1e-4) if isinstance(clip, dict) else clip
        lo, hi = _bounds(problem, g)[name]
        u = (math.log(g[name]) - math.log(lo)) / (math.log(hi) - math.log(lo))
        u = min(max(u, c), 1.0 - c)
        g[name] = math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
        theta.append(math.log(u / (1.0 - u)))
    return np.array(theta)


def _u_to_theta(problem: Problem, U):
    """Grid coordinates U (..., p) in [0, 1] → θ: logit for bounded gains, the log of
    ``GRID_RANGE`` for k_s and l."""
    U = np.asarray(U, dtype=float)
    th = np.empty_like(U)
    for j, name in enumerate(problem.tune):
        if name in _EXP:
            lo, hi = GRID_RANGE[name]
            th[..., j] = math.log(lo) + U[..., j] * (math.log(hi) - math.log(lo))
        else:
            u = np.clip(U[..., j], 1e-6, 1 - 1e-6)
            th[..., j] = np.log(u / (1.0 - u))
    return th


def _theta_to_u(problem: Problem, theta):
    theta = np.asarray(theta, dtype=float)
    U = np.empty_like(theta)
    for j, name in enumerate(problem.tune):
        if name in _EXP:
            lo, hi = GRID_RANGE[name]
            U[..., j] = (theta[..., j] - math.log(lo)) / (math.log(hi) - math.log(lo))
        else:
            U[..., j] = 1.0 / (1.0 + np.exp(-theta[..., j]))
    return U


def predicted_threshold(problem: Problem, g: dict, model: str | None = None) -> float:
    """Theorem 1's threshold [N] for ``model`` (default: the problem's; "off": static):
    F_pred = h_M·k/δ(kv), or k·b(k_s·ρ∞/k)/δ(kv) for the "-ks" models."""
    model = model or ("static" if problem.theorem1 == "off" else problem.theorem1)
    kv_vec = jnp.asarray(g["kv"] * np.asarray(problem.spec.kv_shape))
    d = float(_delta_jit(kv_vec, problem.spec, model))
    if _keeps_ks(model):
        return g["k"] * float(_b_ks(g["ks"] * g["rho_inf"] / g["k"])) / d
    return float(problem.spec.h_m) * g["k"] / d


def _kv_for_theorem1(problem: Problem, k: float, model=None, factor: float = 1.0) -> float:
    """Smallest kv with factor·F_target·δ(kv) < h_M·k (δ decreases with kv); bisection."""
    sp = problem.spec
    model = model or problem.theorem1
    need = float(sp.h_m) * k / (factor * float(sp.f_guard))

    def delta(kv):
        return float(_delta_jit(jnp.asarray(kv * np.asarray(sp.kv_shape)), sp, model))

    lo, hi = KV_MIN, float(sp.kv_hi)
    if delta(lo) < need:
        return lo
    if delta(hi) >= need:
        return hi  # empty box: reported by _prior_constraints
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if delta(mid) < need else (mid, hi)
    return hi * (1 + BOUND_EPS)


# ------------------------------------------------------------ a-priori feasibility


def _prior_constraints(prob: Problem) -> list:
    out = []
    sp = prob.spec
    F_t, K_t, f_ref = prob.threshold_N, prob.stiffness_N_per_m, prob.f_ref_N
    f_cap = (1.0 - REACTION_MARGIN) * f_ref
    if F_t > f_cap:
        out.append(
            Constraint(
                "reaction_mode_at_f_ref",
                f"target threshold {F_t:g} N is not below F_ref = {f_ref:g} N by "
                f"{REACTION_MARGIN:.0%} (<= {f_cap:g} N): the stiffness at F_ref would not be "
                "measured in reaction mode",
                {"threshold_N": F_t, "f_ref_N": f_ref, "max_threshold_N": f_cap},
            )
        )
    fx = np.asarray(sp.fixed)
    tuned = prob.tune
    kv_best = float(sp.kv_hi) if "kv" in tuned else fx[3]
    if prob.theorem1 != "off":
        d = float(_delta_jit(jnp.asarray(kv_best * np.asarray(sp.kv_shape)), sp, prob.theorem1))
        k_min = F_t * d / float(sp.h_m)
        k_cap = float(sp.k_hi) if "k" in tuned else fx[0]
        if k_min >= k_cap:
            f_max = float(sp.h_m) * k_cap / d
            what = (
                f"the discretisation limit with rho_inf <= {float(sp.rho_inf_hi):g} m needs "
                f"k <= {float(sp.k_hi):.4g}"
                if "k" in tuned
                else f"k is fixed at {fx[0]:g}"
            )
            out.append(
                Constraint(
                    "theorem1_discretisation" if "k" in tuned else "theorem1",
                    f"Theorem 1 needs k > F*delta/h_M = {k_min:.4g} m/s for {F_t:g} N "
                    f"(delta = {d:.4g} m/s/N at kv = {kv_best:.3g}), but {what}: "
                    f"at most {f_max:.3g} N is reachable",
                    {"k_min": k_min, "k_max": k_cap, "max_threshold_N": f_max},
                )
            )
    # stiffness floor: in reaction mode ė <= d, so max e <= rho(t_on) + F_ref ∫ δ_t dt
    kv_low = float(sp.kv_lo) if "kv" in tuned else fx[3]
    kvv = kv_low * np.asarray(sp.kv_shape)
    impulse = prob.dt * float(
        np.sum(np.asarray(sp.pulse) * np.sum(np.asarray(sp.jtn) ** 2 / kvv, axis=-1))
    )
    rho_hi = float(sp.rho_inf_hi) if "rho_inf" in tuned else fx[2]
    t_on = float(prob.params.impact.t_on)
    decay = 1.0 if "l" in tuned else math.exp(-fx[4] * t_on)  # l → 0 keeps ρ at ρ0
    rho_on = rho_hi + (float(sp.rho0) - rho_hi) * decay
    K_floor = f_ref / (rho_on + f_ref * impulse)
    if K_t < K_floor:
        out.append(
            Constraint(
                "stiffness_floor",
                f"target stiffness {K_t:g} N/m is below the floor {K_floor:.4g} N/m: in "
                f"reaction mode max|e| <= rho(t_on) + F_ref*int(delta dt) = {rho_on:.3g} + "
                f"{f_ref * impulse:.4g} m for every admissible gain with kv >= {kv_low:.3g}",
                {"K_floor_N_per_m": K_floor, "rho_on_m": rho_on, "impulse_m_per_N": impulse},
            )
        )
    return out


def _closest_problem(prob: Problem) -> Problem:
    """The same problem with targets moved onto what the prior constraints allow."""
    F_t, K_t = prob.threshold_N, prob.stiffness_N_per_m
    for c in prob.prior:
        if "max_threshold_N" in c.detail:
            F_t = min(F_t, 0.95 * c.detail["max_threshold_N"])  # room for conservatism
        if c.name == "stiffness_floor":
            K_t = max(K_t, 1.02 * c.detail["K_floor_N_per_m"])
    spec = prob.spec._replace(f_guard=jnp.float64(F_t))
    return dataclasses.replace(prob, threshold_N=F_t, stiffness_N_per_m=K_t, spec=spec, prior=())


# ------------------------------------------------------------------- simulation


@dataclasses.dataclass
class _Counter:
    rollouts: int = 0
    tangents: int = 0


def _params_rows(problem: Problem, g5: np.ndarray, forces: np.ndarray) -> sim.Params:
    """Batch of ``sim.Params``: one row per (gains, force)."""
    n = forces.shape[0]
    kv = g5[:, 3:4] * np.asarray(problem.spec.kv_shape)[None, :]
    b = sim.broadcast(problem.params, n)
    return sim.replace(
        b,
        **{
            "gains.k": g5[:, 0],
            "gains.k_s": g5[:, 1],
            "gains.rho_inf": g5[:, 2],
            "kv": kv,
            "gains.l": g5[:, 4],
            "impact.amplitude": forces,
        },
    )


def _simulate(m, problem: Problem, g5, forces, counter: _Counter):
    """Rollouts of rows (g5 (N, 5), forces (N,)) in chunks of ``BATCH``.

    Returns dict of (N,) arrays: xi (max|ξ·n|), e (max|e·n|), diverged.
    """
    g5 = np.atleast_2d(np.asarray(g5, dtype=float))
    forces = np.asarray(forces, dtype=float).reshape(-1)
    N = forces.shape[0]
    if g5.shape[0] == 1 and N > 1:
        g5 = np.repeat(g5, N, axis=0)
    xi, e, dv = np.empty(N), np.empty(N), np.empty(N, bool)
    for a in range(0, N, BATCH):
        b = min(a + BATCH, N)
        idx = np.concatenate([np.arange(a, b), np.full(BATCH - (b - a), a)])
        s = sim.rollout_batch(m, _params_rows(problem, g5[idx], forces[idx]), problem.cfg).summary
        xi[a:b] = np.asarray(s.max_abs_xi)[: b - a]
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


def _core(m, x, base: sim.Params, kv_shape, cfg):
    """x = (k, k_s, ρ∞, kv, l, F) → (max|ξ·n|, max|e·n|) of one rollout, aux = diverged."""
    p = sim.replace(
        base,
        **{
            "gains.k": x[0],
            "gains.k_s": x[1],
            "gains.rho_inf": x[2],
            "kv": x[3] * kv_shape,
            "gains.l": x[4],
            "impact.amplitude": x[5],
        },
    )
    s = sim._rollout(m, p, cfg).summary
    return jnp.stack([s.max_abs_xi, s.max_abs_e]), s.diverged.astype(x.dtype)


N_TANGENTS = 6  # one compiled forward-mode program for every tuned set (padded tangents)


# Forward-mode programs, one per (model, cfg), the model closed over as in
# ``sim._compiled`` (a traced model measured 1.7x slower on arm3); the entry keeps the
# model alive so that its id is never reused.
_JVP_PROGRAMS: dict = {}


def _jvp(m, x, tangents, base, kv_shape, cfg):
    """``_core`` at x (6,) and its derivatives along each row of ``tangents`` (6, 6)."""
    key = (id(m), cfg)
    hit = _JVP_PROGRAMS.get(key)
    if hit is None or hit[0] is not m:

        def program(x, tangents, base, kv_shape):
            f = functools.partial(_core, m, base=base, kv_shape=kv_shape, cfg=cfg)

            def one(v):
                return jax.jvp(f, (x,), (v,), has_aux=True)

            return jax.vmap(one, out_axes=(None, 0, None))(tangents)

        hit = (m, jax.jit(program))
        _JVP_PROGRAMS[key] = hit
    return hit[1](x, tangents, base, kv_shape)


def _evaluate_jvp(m, problem, g5, force, tangents, counter):
    """(max|ξ|, max|e|) (2,), their derivatives along ``tangents`` rows (T, 2), aux."""
    T = tangents.shape[0]
    if T > N_TANGENTS:
        raise ValueError(f"at most {N_TANGENTS} tangents, got {T}")
    pad = np.zeros((N_TANGENTS, 6))
    pad[:T] = tangents
    x = jnp.asarray(np.append(g5, force), jnp.float64)
    y, dy, aux = _jvp(m, x, jnp.asarray(pad), problem.params, problem.spec.kv_shape, problem.cfg)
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
    kv_vec = jnp.asarray(g["kv"] * np.asarray(sp.kv_shape))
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
    ratio = g["k"] * math.pi**2 * problem.dt / (4 * g["rho_inf"])
    out["discretisation"] = {"ratio": ratio, "limit": L, "holds": bool(ratio <= L * (1 + 1e-6))}
    inner = g["kv"] / float(sp.kv_hi) * L
    out["inner_loop"] = {"ratio": inner, "limit": L, "holds": bool(inner <= L * (1 + 1e-6))}
    rho0 = float(sp.rho0)
    e0 = float(np.max(np.abs(problem.e0)))
    model = "static" if problem.theorem1 == "off" else problem.theorem1
    d = F_t * float(_delta_jit(kv_vec, sp, model))
    if _keeps_ks(model):  # largest ζ with k·h(ζ) + k_s·ρ∞·ζ ≥ Δ (on a fine grid)
        z = np.linspace(0.0, 1.0, 100001)
        ok = g["k"] * math.pi / 4 * np.sin(math.pi * z) + g["ks"] * g["rho_inf"] * z >= d
        z2 = float(z[ok].max()) if ok.any() else float("nan")
    else:
        try:
            _, z2 = law.invariant_set(d, g["k"])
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


@dataclasses.dataclass
class TuneResult:
    """Outcome of a tuner. ``to_dict()`` is the CLI's JSON object.

    gains: all gains {k, ks, rho_inf, kv, l, rho0}; achieved: {threshold_N,
    K_reaction_N_per_m} (tuner's own rollouts, short horizon); targets; feasible;
    binding_constraint (None when feasible) and binding_constraints (all, with
    messages); theorem1_predicted_threshold_N; iterations; rollouts; seconds; method;
    tune; checks (``check_gains``); history (per-iteration records).
    """

    gains: dict
    achieved: dict
    targets: dict
    feasible: bool
    converged: bool
    binding_constraint: str | None
    binding_constraints: list
    theorem1_predicted_threshold_N: float
    iterations: int
    rollouts: int
    seconds: float
    method: str
    tune: tuple
    checks: dict
    history: list = dataclasses.field(default_factory=list)

    def to_dict(self, history: bool = False) -> dict:
        d = {
            "gains": self.gains,
            "achieved": self.achieved,
            "targets": self.targets,
            "feasible": self.feasible,
            "converged": self.converged,
            "binding_constraint": self.binding_constraint,
            "binding_constraints": self.binding_constraints,
            "theorem1_predicted_threshold_N": self.theorem1_predicted_threshold_N,
            "iterations": self.iterations,
            "rollouts": self.rollouts,
            "seconds": self.seconds,
            "method": self.method,
            "tune": list(self.tune),
            "checks": self.checks,
        }
        if history:
            d["history"] = self.history
        return d


def _within(problem: Problem, F, K, tol_F, tol_K) -> bool:
    return bool(
        np.isfinite(F)
        and np.isfinite(K)
        and abs(F - problem.threshold_N) <= tol_F
        and abs(K / problem.stiffness_N_per_m - 1.0) <= tol_K
    )


def _loss(problem: Problem, F, K) -> float:
    """(log F*/F_t)² + (log K/K_t)²; ``LOSS_NOMINAL`` + (log F*/F_t)² while F_ref is still
    nominal (K = ∞), so that lowering F* towards F_ref counts as descent."""
    if not (np.isfinite(F) and F > 0):
        return float("inf")
    if not (np.isfinite(K) and K > 0):
        return LOSS_NOMINAL + math.log(F / problem.threshold_N) ** 2
    return math.log(F / problem.threshold_N) ** 2 + math.log(K / problem.stiffness_N_per_m) ** 2


def _binding(problem: Problem, g: dict, grad_theta=None) -> list:
    """Bounds that the final point sits on (and, with a gradient, pushes against)."""
    out = []
    fr = _fractions(problem, g)
    for i, name in enumerate(problem.tune):
        u = fr[name]
        if name in _EXP:  # unbounded: only k_s → 0 (positivity) can bind
            side = "lo" if (name == "ks" and g[name] < KS_TINY) else None
        else:
            side = "lo" if u < SATURATION else "hi" if u > 1 - SATURATION else None
        if side is None:
            continue
        if grad_theta is not None:
            gi = float(grad_theta[i])
            if (side == "lo" and gi <= 0) or (side == "hi" and gi >= 0):
                continue  # descent would move it inside: not binding
        cname = _BINDING_NAMES[(name, side)]
        if name == "k" and side == "lo" and problem.theorem1 == "off":
            cname = "k_box"
        lo, hi = (0.0, math.inf) if name in _EXP else _bounds(problem, g)[name]
        out.append(
            Constraint(
                cname,
                f"{name} = {g[name]:.5g} sits on its {'lower' if side == 'lo' else 'upper'} "
                f"bound {lo if side == 'lo' else hi:.5g} ({cname})",
                {"gain": name, "value": g[name], "bound": lo if side == "lo" else hi},
            )
        )
    return out


def _finish(problem, orig, method, g5, F, K, it, counter, t0, history, grad_theta=None):
    g = _as_dict(g5)
    converged = _within(orig, F, K, TOL_THRESHOLD_N, TOL_STIFFNESS_REL)
    inside = _within(orig, F, K, ACCEPT_THRESHOLD_N, ACCEPT_STIFFNESS_REL)
    feasible = inside and not orig.prior
    active = _binding(problem, g, grad_theta)
    binding = []
    if not feasible:
        binding = list(orig.prior) + active
        if not binding:
            if len(problem.tune) < 2:
                binding.append(
                    Constraint(
                        "tuned_set",
                        f"one tuned gain ({problem.tune[0]}) cannot meet two targets",
                        {},
                    )
                )
            else:
                binding.append(
                    Constraint("not_converged", "no constraint is active; more iterations?", {})
                )
    gains = dict(g)
    gains["rho0"] = float(problem.spec.rho0)
    checks = check_gains(orig, g)
    checks["active_bounds"] = [dataclasses.asdict(c) for c in active]
    return TuneResult(
        gains=gains,
        achieved={"threshold_N": float(F), "K_reaction_N_per_m": float(K)},
        targets=orig.targets,
        feasible=bool(feasible),
        converged=bool(converged and not orig.prior),
        binding_constraint=binding[0].name if binding else None,
        binding_constraints=[dataclasses.asdict(c) for c in binding],
        theorem1_predicted_threshold_N=predicted_threshold(problem, g),
        iterations=int(it),
        rollouts=int(counter.rollouts),
        seconds=float(time.perf_counter() - t0),
        method=method,
        tune=problem.tune,
        checks=checks,
        history=history,
    )


def _elasticity_check(problem: Problem, g5, dlogF_dlogg, dlogK_dlogg):
    """Raise ValueError if a target has a ~zero row in ∂(log F*, log K)/∂ log g."""
    names = problem.tune
    for row, what, hint in (
        (dlogF_dlogg, "the threshold", "k or kv"),
        (dlogK_dlogg, "the stiffness", "ks or kv"),
    ):
        if np.max(np.abs(row)) < MIN_ELASTICITY:
            vals = ", ".join(f"{n}: {v:+.3f}" for n, v in zip(names, row, strict=True))
            raise ValueError(
                f"--tune {','.join(names)} cannot move {what}: every |d log target / d log "
                f"gain| < {MIN_ELASTICITY} ({vals}); tune {hint}"
            )


# -------------------------------------------------------------------- gradient tuner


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


def _log_record(r, callback):
    g = r["gains"]
    log.info(
        "iter %3d  loss %.3e  F* %8.3f N  K %9.1f N/m  k %.4g ks %.4g rho_inf %.4g kv %.4g "
        "l %.4g  (%d rollouts, %.1f s)",
        r["iteration"],
        r["loss"],
        r["threshold_N"],
        r["K_reaction_N_per_m"],
        g["k"],
        g["ks"],
        g["rho_inf"],
        g["kv"],
        g["l"],
        r["rollouts"],
        r["seconds"],
    )
    if callback is not None:
        callback(r)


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


# ------------------------------------------------------------------------ grid tuner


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
    orig = problem
    work = _closest_problem(problem) if problem.prior else problem
    names = work.tune
    p = len(names)
    counter = _Counter()
    levels = {**GRID_LEVELS, **(levels or {})}
    history = []

    def stencil(u0, h):
        U = [u0]
        for j in range(p):
            for s in (+1, -1):
                u = u0.copy()
                u[j] = np.clip(u[j] + s * h, U_CLIP, 1 - U_CLIP)
                U.append(u)
        return np.array(U)

    def fit(U, F, K):
        """Central-difference Jacobian of (log F*, log K) w.r.t. fractions."""
        J = np.zeros((2, p))
        for j in range(p):
            a, b = 1 + 2 * j, 2 + 2 * j
            du = U[a, j] - U[b, j]
            J[0, j] = (math.log(F[a]) - math.log(F[b])) / du
            J[1, j] = (math.log(K[a]) - math.log(K[b])) / du if np.isfinite(K[a] + K[b]) else 0
        return J

    # --- bad-input check at the paper's gains (projected into the boxes)
    u0 = _theta_to_u(work, to_theta(work, {}, clip=0.1))
    U = stencil(u0, 0.1)
    g5s, F, K, _ = _grid_eval(m, work, U, counter, tol=1e-2)
    if np.all(np.isfinite(K)):
        J = fit(U, F, K)
        # D_logg = D_u (d log g/d u)⁻¹, the latter by central differences (triangular)
        idx = [GAINS.index(n) for n in names]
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
    for c in problem.prior:
        log.info("infeasible: %s (%s)", c.name, c.message)

    # --- coarse grid
    axes = [np.linspace(GRID_EDGE, 1.0 - GRID_EDGE, levels[n]) for n in names]
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(p, -1).T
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
    rec = {
        "iteration": 0,
        "loss": float(loss[i]),
        "gains": _as_dict(g5[i]),
        "threshold_N": float(F[i]),
        "K_reaction_N_per_m": float(K[i]),
        "rollouts": counter.rollouts,
        "seconds": time.perf_counter() - t0,
        "grid_points": int(len(grid)),
    }
    history.append(rec)
    if callback:
        callback(rec)
    best_u, best = grid[i].copy(), (float(loss[i]), g5[i], float(F[i]), float(K[i]))
    h = step if step is not None else 0.5 / max(levels[n] for n in names)
    it, stale = 0, 0
    for it in range(1, refine + 1):
        if _within(work, best[2], best[3], TOL_THRESHOLD_N, TOL_STIFFNESS_REL) or stale >= 2:
            it -= 1
            break
        loss_before = best[0]
        U = stencil(best_u, h)
        g5s, Fs, Ks, ls = _grid_eval(m, work, U, counter, tol=THRESHOLD_RESOLUTION_N * 10)
        j = int(np.argmin(ls))
        if ls[j] < best[0]:
            best_u, best = U[j].copy(), (float(ls[j]), g5s[j], float(Fs[j]), float(Ks[j]))
        if np.all(np.isfinite(Ks)) and np.all(Fs > 0):
            J = fit(U, Fs, Ks)
            r = np.array(
                [math.log(Fs[0] / work.threshold_N), math.log(Ks[0] / work.stiffness_N_per_m)]
            )
            # active set: a gain on a bound of its box whose step points outside is held
            # there (its column dropped), so the step goes to the gains that can move
            free = np.ones(p, bool)
            for _ in range(p):
                du = np.zeros(p)
                if free.any():
                    du[free] = -np.linalg.lstsq(J[:, free], r, rcond=None)[0]
                held = ((U[0] <= U_EDGE) & (du < 0)) | ((U[0] >= 1 - U_EDGE) & (du > 0))
                if not (held & free).any():
                    break
                free &= ~held
            # trust region: the whole step scaled to ≤ 2h per coordinate (clipping each
            # coordinate alone would break the balance between F* and K that it solves)
            du = du * min(1.0, 2 * h / max(float(np.max(np.abs(du))), 1e-300))
            uc = np.clip(U[0] + du, U_CLIP, 1 - U_CLIP)
            g5c, Fc, Kc, lc = _grid_eval(
                m, work, uc[None], counter, tol=THRESHOLD_RESOLUTION_N * 10
            )
            if lc[0] < best[0]:
                best_u, best = uc, (float(lc[0]), g5c[0], float(Fc[0]), float(Kc[0]))
                h = max(h, float(np.max(np.abs(du))))  # the model worked: keep the scale
        h *= 0.5
        stale = 0 if best[0] < 0.98 * loss_before else stale + 1
        rec = {
            "iteration": it,
            "loss": best[0],
            "gains": _as_dict(best[1]),
            "threshold_N": best[2],
            "K_reaction_N_per_m": best[3],
            "rollouts": counter.rollouts,
            "seconds": time.perf_counter() - t0,
        }
        _log_record(rec, callback)
        history.append(rec)
    return _finish(work, orig, "grid", best[1], best[2], best[3], it, counter, t0, history)


# ------------------------------------------------------------------------- front end


def resimulate(
    gains: dict,
    *,
    f_ref: float = F_REF_DEFAULT,
    forces=None,
    robot: str = "arm3",
    dt: float = 1e-3,
    duration: float = 3.0,
    m=None,
):
    """Independent check of tuned gains: a fresh ``experiments.stiffness_curve`` sweep.

    Runs the paper's Fig. 6 experiment (full ``duration``, forces 5:61:1 N plus ``f_ref``
    unless given, threshold refined to 0.1 N) with ``gains`` ({k, ks, rho_inf, kv, l},
    kv uniform). Returns (threshold_N, K at f_ref [N/m], ``StiffnessResult``).
    """
    m_, params, site = experiments.setup(robot, dt=dt, dtype=jnp.float64)
    m = m_ if m is None else m
    upd = {"gains.k": "k", "gains.k_s": "ks", "gains.rho_inf": "rho_inf", "gains.l": "l"}
    params = sim.replace(params, **{p: float(gains[k]) for p, k in upd.items() if k in gains})
    if "kv" in gains:
        kv = np.asarray(params.kv, dtype=float)
        params = sim.replace(params, kv=float(gains["kv"]) * kv / kv.max())
    if forces is None:
        forces = experiments.parse_range(experiments.STIFFNESS_DEFAULTS[robot]["forces"])
    forces = np.union1d(np.asarray(forces, dtype=float), [f_ref])
    res = experiments.stiffness_curve(m, params, forces, "x", site=site, duration=duration)
    i = int(np.flatnonzero(forces == f_ref)[0])
    return float(res.threshold_N), float(res.stiffness[i]), res


def tune(m, problem: Problem, method: str = "grad", **kwargs) -> TuneResult:
    """Run ``tune_grad`` or ``tune_grid`` (``method`` in ``METHODS``)."""
    if method not in METHODS:
        raise ValueError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    return (tune_grad if method == "grad" else tune_grid)(m, problem, **kwargs)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``ppcr tune`` on an argparse sub-parsers object (func = ``cmd_tune``)."""
    p = subparsers.add_parser(
        "tune",
        help="gains for a target force threshold and reaction stiffness",
        description="Tune the PMPCR gains so that the nominal-mode force threshold and the "
        "reaction-mode stiffness at F_ref hit the targets (Theorem 1 and the "
        "discretisation limits hold by construction). Exit status: 0 feasible, 1 "
        "infeasible (closest point and binding constraints printed), 2 bad input.",
    )
    p.add_argument(
        "--threshold",
        type=float,
        required=True,
        metavar="N",
        help="target nominal-mode force threshold [N]",
    )
    p.add_argument(
        "--stiffness",
        type=float,
        required=True,
        metavar="N_PER_M",
        help="target reaction stiffness at F_ref [N/m]",
    )
    p.add_argument(
        "--tune",
        default=",".join(DEFAULT_TUNE),
        help=f"gains to tune, from {','.join(GAINS)} (default k,ks,rho_inf)",
    )
    p.add_argument(
        "--method",
        default="grad",
        help="grad (optax, implicit-function gradient of the threshold) or grid",
    )
    p.add_argument(
        "--optimizer",
        default="gauss_newton",
        help=f"grad's optax chain: {', '.join(OPTIMIZERS)} (see default_optimizer)",
    )
    p.add_argument(
        "--f-ref",
        type=float,
        default=F_REF_DEFAULT,
        metavar="N",
        help="reference impact of the stiffness [N] (40)",
    )
    p.add_argument("--scenario", default="pulse", help="pulse (the paper's x-pulse)")
    p.add_argument(
        "--theorem1",
        default=DEFAULT_THEOREM1,
        help=f"Theorem-1 disturbance model: {', '.join(THEOREM1_MODELS)}",
    )
    p.add_argument("--max-iter", type=int, default=40, help="gradient iterations (40)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no per-iteration log on stderr")
    p.set_defaults(func=cmd_tune)
    return p


class _StderrHandler(logging.StreamHandler):
    """Writes to the current ``sys.stderr`` (looked up at each record)."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


def cmd_tune(args) -> int:
    """``ppcr tune``: validate, tune, print. Exit status 0 when feasible, 1 when reported
    infeasible (result still printed), 2 on bad input (ValueError, via the CLI)."""
    from .cli import _jax_setup

    _jax_setup("float64")
    if args.method not in METHODS:
        raise ValueError(f"--method must be one of {', '.join(METHODS)}, got {args.method!r}")
    if args.max_iter < 0:
        raise ValueError(f"--max-iter must be >= 0, got {args.max_iter}")
    if not args.quiet and not any(isinstance(h, _StderrHandler) for h in log.handlers):
        handler = _StderrHandler()
        handler.setFormatter(logging.Formatter("ppcr tune: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        log.propagate = False  # mjx's logging.info gives the root logger a handler too
    problem = make_problem(
        args.threshold,
        args.stiffness,
        tune=args.tune,
        f_ref=args.f_ref,
        scenario=args.scenario,
        theorem1=args.theorem1,
    )
    m = setup(problem.robot, problem.dt)
    if args.optimizer not in OPTIMIZERS:
        raise ValueError(
            f"--optimizer must be one of {', '.join(OPTIMIZERS)}, got {args.optimizer!r}"
        )
    kw = {"max_iter": args.max_iter, "optimizer": args.optimizer} if args.method == "grad" else {}
    res = tune(m, problem, args.method, **kw)
    if args.json:
        print(json.dumps(res.to_dict()))
        return 0 if res.feasible else 1
    g = res.gains
    print(
        f"method {res.method}, tuned {','.join(res.tune)}: "
        f"{'FEASIBLE' if res.feasible else 'INFEASIBLE'}"
    )
    print("gains: " + ", ".join(f"{k} = {v:.6g}" for k, v in g.items()))
    a, t = res.achieved, res.targets
    print(
        f"threshold {a['threshold_N']:.3f} N (target {t['threshold_N']:g}); "
        f"K at {t['f_ref_N']:g} N {a['K_reaction_N_per_m']:.1f} N/m "
        f"(target {t['K_reaction_N_per_m']:g}); Theorem 1 predicts "
        f"{res.theorem1_predicted_threshold_N:.3f} N"
    )
    for c in res.binding_constraints:
        print(f"binding: {c['name']}: {c['message']}")
    print(f"{res.iterations} iterations, {res.rollouts} rollouts, {res.seconds:.1f} s")
    return 0 if res.feasible else 1
