"""The pose task's tuner (issue 28): the position group and the rotation group together.

Targets: the position group's as ``tuning.problem`` (nominal-mode force threshold F* [N],
reaction stiffness K at F_ref [N/m]) and the rotation group's:

  τ*     the torque threshold [N·m]: the largest torque pulse about any of the hand's axes
         (the columns of R_d) that keeps every rotation axis inside its funnel
         (max_t,i |ξ_o,i| < 1), the minimum over the hand's axes;
  K_rot  the reaction-mode rotational stiffness τ_ref / max_t |θ| [N·m/rad] at the
         reference torque τ_ref (θ = e_o·a, a the pulse's axis), the minimum over the hand's
         axes (the softest one).

The torque pulse has the scenario's timing and tanh edges (``analysis.rotation.
torque_pulse``: no force, ``Impact.torque`` = τ·a), on the same rollouts (``Config.task =
"pose"``) as the position group's.

Algorithm (the two groups couple weakly, so they alternate; ``rounds`` of both):

  1. position group: the existing grid / gradient tuner (``tuning.frontend.tune``) on the
     pose task's rollouts, with the current rotation gains and posture on (the rotation
     funnels stiffen the hand: K(40 N) moved 1,201 → 1,088 N/m when they were added);
     when kv is tuned, its lower bound is raised to ``KV_FLOOR_MARGIN``× the kv at which the
     rotation group's Theorem-1 floor k_min reaches the discretisation limit's k_max
     (τ_bound ∝ K_v), so that the position group cannot make the torque target unreachable;
  2. rotation group (k_rot, k_s,rot, ρ∞,rot), position gains fixed:
       * k_rot: Theorem 1 on the rotation axes (``core.theorem1.torque_bound``, linear in
         k: τ_bound = k·c_i about hand axis i) gives the floor k_min = τ*_target / min_i c_i;
         k_rot is moved by the secant (in log k, log τ*) of the simulated threshold toward
         τ*_target, never below k_min;
       * ρ∞,rot: the smallest value the discretisation limit allows at k_rot,
         r = k·π²·dt/(4ρ∞) ≤ ``RATIO_MARGIN``·limit (at least the default 2 mrad, at most
         ρ0/2): the tightest orientation funnel the loop can resolve;
       * k_s,rot: the secant (log-log) of K_rot toward its target (K_rot ∝ k_s in the
         reaction mode's steady state k_s/(aᵀJ_rK_v⁻¹J_rᵀa));
     the threshold is bisected per hand axis in one batch (``BATCH`` rows per compiled
     call, one program for every candidate).
  3. a final validation of both groups on the final gains (the position group's threshold
     and K by ``tuning.evaluate``; the rotation group's as in 2), each group's active
     constraints named, and for a group that misses its targets its binding ones.

The rotation gains stay inside the discretisation limit by construction; k_rot ≥ k_min
(Theorem 1 holds for the torque target) unless k_min breaks the limit even at ρ∞ = ρ0/2 —
then the group is infeasible with ``theorem1_discretisation_rot`` binding (the largest
torque target reachable in the message).

Units: N, m, s, rad; k_rot [rad/s], k_s,rot and l [1/s], ρ0,rot, ρ∞,rot [rad].
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from .. import engine, robots
from ..analysis import rotation as rot_analysis
from ..core import law
from ..core import theorem1 as core_theorem1
from ..core.types import Config, Posture, Rotation, broadcast, replace
from ..robots import pose_defaults
from .evaluate import stiffness as pos_stiffness
from .evaluate import threshold as pos_threshold
from .frontend import tune as tune_position
from .problem import GAINS, Constraint, Problem, make_problem
from .result import ACCEPT_STIFFNESS_REL, ACCEPT_THRESHOLD_N, log

__all__ = [
    "ROT_TUNED",
    "PoseProblem",
    "PoseResult",
    "make_pose_problem",
    "rotation_eval",
    "tune_pose",
]

ROT_TUNED = ("k_rot", "ks_rot", "rho_inf_rot")
BATCH = 8  # rotation rollouts per compiled call (one program for every candidate)
RATIO_MARGIN = 0.99  # r ≤ 0.99·limit (pose_defaults' margin)
K_ROT_LO = 1e-3  # [rad/s] smallest k_rot tried
KS_ROT_BOX = (0.05, 200.0)  # [1/s]
TOL_TORQUE_REL = 0.05  # acceptance of the rotation targets: ±5 % (threshold, K_rot)
TOL_KROT_REL = 0.05
STOP_REL = 0.02  # the rotation secant stops inside ±2 % of both targets
TORQUE_RESOLUTION_REL = 0.005  # the threshold's bisection width, of the target
REF_TORQUE_FACTOR = 2.0  # default τ_ref = 2 τ*_target (a reaction-mode torque)
KV_FLOOR_MARGIN = 1.25  # kv ≥ 1.25× the kv at which k_min = k_max (room for the k_rot secant)
_HAND_AXES = (0, 1, 2)


@dataclasses.dataclass(frozen=True)
class PoseProblem:
    """A pose tuning problem: the position group's ``Problem`` (``position``; its params
    carry ``rot`` and ``posture``, its cfg ``task="pose"``), the rotation targets
    torque_threshold_Nm, rot_stiffness_Nm_per_rad, ref_torque_Nm, the hand's axes
    ``axes`` (3, 3) (columns of R_d, world frame) and ``axis_index`` (which of them),
    c_bound (len(axis_index),) τ_bound per unit k_rot [N·m per rad/s] (Theorem 1, at q0),
    the rotation ``Config`` and the reduce function of its program."""

    position: Problem
    torque_threshold_Nm: float
    rot_stiffness_Nm_per_rad: float
    ref_torque_Nm: float
    axes: np.ndarray
    axis_index: tuple
    c_bound: np.ndarray
    rot_cfg: Config
    reduce: object

    @property
    def rot_gains(self) -> dict:
        """The current rotation gains {k, k_s, rho0, rho_inf, l} (floats)."""
        g = self.position.params.rot.gains
        return {f: float(getattr(g, f)) for f in g._fields}

    @property
    def targets(self) -> dict:
        return {
            **self.position.targets,
            "torque_threshold_Nm": self.torque_threshold_Nm,
            "K_rot_Nm_per_rad": self.rot_stiffness_Nm_per_rad,
            "ref_torque_Nm": self.ref_torque_Nm,
        }


def _positive(name, v) -> float:
    v = float(v)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v}")
    return v


def _pose_params(params, rb, dt, rot_gains, posture_k_n):
    """``params`` with ``Params.rot`` (the gains, R_d = R_e(q0)) and the posture toward q0."""
    g = {**pose_defaults.rot_gains(rb, dt), **(rot_gains or {})}
    law.validate_gains(law.Gains(**g))
    core_theorem1.check_discretisation(g["k"], g["rho_inf"], dt, core_theorem1.DISCRETISATION_LIMIT)
    q0 = np.asarray(params.q0, dtype=float)
    rd = pose_defaults.site_rotation(rb, q0)
    f64 = jnp.float64
    rot = Rotation(gains=law.Gains(**{k: jnp.asarray(v, f64) for k, v in g.items()}), rd=rd)
    params = params._replace(rot=jax.tree_util.tree_map(lambda x: jnp.asarray(x, f64), rot))
    if posture_k_n is not None:
        k_n = _positive("--posture", posture_k_n) if posture_k_n != 0 else 0.0
        params = params._replace(posture=Posture(jnp.asarray(k_n, f64), jnp.asarray(q0, f64)))
    return params


def make_pose_problem(
    threshold,
    stiffness,
    torque_threshold,
    rot_stiffness,
    *,
    ref_torque=None,
    robot="panda",
    rot_gains: dict | None = None,
    posture_k_n: float | None = None,
    axes=_HAND_AXES,
    **kwargs,
) -> PoseProblem:
    """Validate and build a ``PoseProblem`` (no rollout). ``threshold`` [N], ``stiffness``
    [N/m] and ``kwargs`` as ``tuning.make_problem``; ``torque_threshold`` [N·m] and
    ``rot_stiffness`` [N·m/rad] > 0 at ``ref_torque`` [N·m] (default
    ``REF_TORQUE_FACTOR``·torque_threshold; must exceed it by ``REACTION_MARGIN``);
    ``rot_gains``: the rotation gains to start from (``law.Gains`` fields; default
    ``robots.pose_defaults.rot_gains``); ``posture_k_n`` [1/s] toward q0 (None: none);
    ``axes``: which hand axes (0, 1, 2 = x, y, z) the torque targets read.
    ``ValueError`` naming the flag: an arm with < 6 joints, bad targets, rotation gains
    beyond the discretisation limit."""
    rb = robots.get(robot)
    if rb.load().nv < 6:
        raise ValueError(
            f"--task pose needs an arm with at least 6 joints (a 6-D task), {rb.name} has "
            f"{rb.load().nv}: use --task position"
        )
    tau_t = _positive("--torque-threshold", torque_threshold)
    k_t = _positive("--rot-stiffness", rot_stiffness)
    tau_ref = REF_TORQUE_FACTOR * tau_t if ref_torque is None else float(ref_torque)
    _positive("--ref-torque", tau_ref)
    if tau_t > 0.9 * tau_ref:
        raise ValueError(
            f"--torque-threshold {tau_t:g} N*m must be below --ref-torque {tau_ref:g} N*m by "
            "10 % (K_rot is measured in reaction mode)"
        )
    idx = tuple(sorted({int(i) for i in axes}))
    if not idx or any(i not in _HAND_AXES for i in idx):
        raise ValueError(f"axes must be hand axes among 0, 1, 2, got {axes!r}")
    prob = make_problem(threshold, stiffness, robot=rb, **kwargs)
    dt = prob.dt
    params = _pose_params(prob.params, rb, dt, rot_gains, posture_k_n)
    prob = dataclasses.replace(prob, params=params, cfg=dataclasses.replace(prob.cfg, task="pose"))
    rd = np.asarray(params.rot.rd, dtype=float)
    c = _c_bound(prob, idx)
    rot_cfg = dataclasses.replace(prob.cfg, record="full")
    return PoseProblem(
        position=prob,
        torque_threshold_Nm=tau_t,
        rot_stiffness_Nm_per_rad=k_t,
        ref_torque_Nm=tau_ref,
        axes=rd,
        axis_index=idx,
        c_bound=c,
        rot_cfg=rot_cfg,
        reduce=_make_reduce(rd),
    )


_MODELS: dict = {}


def _c_bound(prob: Problem, idx) -> np.ndarray:
    """Theorem 1's torque bound per unit k_rot about the hand axes ``idx`` at q0 with the
    problem's K_v (len(idx),) [N·m per rad/s] (τ_bound is linear in k)."""
    p = prob.params
    rd = np.asarray(p.rot.rd, dtype=float)
    m = prob_model(prob)
    one = law.Gains(**{f: jnp.float64(1.0) for f in law.Gains._fields})
    site = prob.robot.site
    return np.array(
        [float(rot_analysis.torque_bound(m, site, p.q0, p.kv, one, rd[:, i])) for i in idx]
    )


def prob_model(prob: Problem):
    """The float64 ``mjx.Model`` of the problem's robot at its dt (cached per robot, dt)."""
    key = (prob.robot.name, prob.dt)
    if key not in _MODELS:
        _MODELS[key] = engine.make_model(prob.robot.load(), jnp.float64, dt=prob.dt)
    return _MODELS[key]


def _make_reduce(rd: np.ndarray):
    """The rotation rollouts' in-program reduction: (max_t |ξ_o,i| (3,), max_t |e_o·a_j|
    (3,) along the hand's axes a_j = R_d[:, j] [rad], diverged)."""
    rd = np.asarray(rd, dtype=float)

    def reduce(ro):
        o = ro.obs
        e, xi = o.e[:, 3:6], o.xi[:, 3:6]
        proj = e @ jnp.asarray(rd, e.dtype)
        return jnp.max(jnp.abs(xi), axis=0), jnp.max(jnp.abs(proj), axis=0), ro.summary.diverged

    return reduce


def _with_rot(pp: PoseProblem, rot: dict, pos_gains: dict | None = None) -> PoseProblem:
    """``pp`` with rotation gains ``rot`` ({k, k_s, rho_inf} overrides) and, if given, the
    position gains ``pos_gains`` (tuner names k, ks, rho_inf, kv, l) in its params."""
    from .evaluate import gains_params

    prob = pp.position
    p = prob.params
    g = p.rot.gains._replace(**{k: jnp.float64(v) for k, v in rot.items()})
    p = p._replace(rot=p.rot._replace(gains=g))
    if pos_gains is not None:
        given = {k: float(v) for k, v in pos_gains.items() if k in GAINS}
        p = gains_params(p, given, np.asarray(prob.spec.kv_pattern, dtype=float))
        fixed = np.asarray(prob.spec.fixed, dtype=float).copy()
        for i, n in enumerate(GAINS):
            if n in given:
                fixed[i] = given[n]
        prob = dataclasses.replace(prob, spec=prob.spec._replace(fixed=jnp.asarray(fixed)))
    prob = dataclasses.replace(prob, params=p)
    if pos_gains is not None and "kv" in pos_gains:  # K_v moves Theorem 1's torque bound
        return dataclasses.replace(pp, position=prob, c_bound=_c_bound(prob, pp.axis_index))
    return dataclasses.replace(pp, position=prob)


def rotation_eval(m, pp: PoseProblem, rows: np.ndarray, axis_j, torques):
    """Torque pulses for rotation-gain rows (N, 3) = (k, k_s, ρ∞) about hand axes
    ``axis_j`` (N,) of ``torques`` (N,) [N·m], ``BATCH`` rows per compiled call.
    Returns (max_t,i |ξ_o,i| (N,), max_t |θ| along the pulse's axis (N,) [rad],
    diverged (N,))."""
    rows = np.atleast_2d(np.asarray(rows, dtype=float))
    axis_j = np.asarray(axis_j, dtype=int).reshape(-1)
    torques = np.asarray(torques, dtype=float).reshape(-1)
    N = torques.size
    rows = np.broadcast_to(rows, (N, 3)) if rows.shape[0] == 1 else rows
    base = rot_analysis.torque_pulse(pp.position.params, 0.0, pp.axes[:, 0])
    base = broadcast(base, BATCH)
    xi, th, dv = np.empty(N), np.empty(N), np.empty(N, bool)
    for a in range(0, N, BATCH):
        b = min(a + BATCH, N)
        idx = np.concatenate([np.arange(a, b), np.full(BATCH - (b - a), a)])
        tq = torques[idx][:, None] * pp.axes[:, axis_j[idx]].T
        p = replace(
            base,
            **{
                "rot.gains.k": rows[idx, 0],
                "rot.gains.k_s": rows[idx, 1],
                "rot.gains.rho_inf": rows[idx, 2],
                "impact.torque": tq,
            },
        )
        x, t, d = engine.rollout_batch(m, p, pp.rot_cfg, reduce=pp.reduce)
        x, t, d = np.asarray(x), np.asarray(t), np.asarray(d)
        n = b - a
        xi[a:b] = x.max(axis=1)[:n]
        th[a:b] = t[np.arange(BATCH), axis_j[idx]][:n]
        dv[a:b] = d[:n]
    return xi, th, dv


def _rotation_metrics(m, pp: PoseProblem, row, tol: float):
    """τ* (min over the problem's hand axes, bisected to ``tol`` [N·m]) and K_rot at τ_ref
    (min over them) of one rotation-gain row (3,); (tau_star, K_rot, per-axis dict)."""
    J = np.array(pp.axis_index)
    bound = float(row[0]) * pp.c_bound  # Theorem 1 (plain): nominal below it
    lo, hi = np.zeros(J.size), np.full(J.size, np.nan)
    xi_r, th_r, dv_r = rotation_eval(m, pp, row, J, np.full(J.size, pp.ref_torque_Nm))
    K_rot = pp.ref_torque_Nm / th_r
    width = 0.5 * bound
    for rnd in range(60):
        todo = np.flatnonzero(~(hi - lo <= tol))
        if todo.size == 0:
            break
        per = max(1, BATCH // todo.size)
        cand = []
        for i in todo:
            if rnd == 0:  # around the bound (Theorem 1 is sufficient, and tight here)
                cand.append(bound[i] * np.linspace(0.9, 1.2, per))
            elif np.isnan(hi[i]):
                cand.append(lo[i] + width[i] * np.arange(1, per + 1))
                width[i] *= 2.0
            else:
                cand.append(lo[i] + (hi[i] - lo[i]) * np.arange(1, per + 1) / (per + 1))
        ax = np.concatenate([np.full(c.size, J[i]) for i, c in zip(todo, cand, strict=True)])
        who = np.concatenate([np.full(c.size, i) for i, c in zip(todo, cand, strict=True)])
        tq = np.concatenate(cand)
        x, _, d = rotation_eval(m, pp, row, ax, tq)
        react = (x >= 1.0) | d
        for i in todo:
            sel = who == i
            t_i, r_i = tq[sel], react[sel]
            if r_i.any():
                j = int(np.argmax(r_i))
                hi[i] = t_i[j] if np.isnan(hi[i]) else min(hi[i], t_i[j])
                if j > 0:
                    lo[i] = max(lo[i], t_i[j - 1])
            else:
                lo[i] = max(lo[i], t_i[-1])
            if lo[i] > 100 * bound[i]:
                hi[i] = lo[i]
    per_axis = {
        "xyz"[int(j)]: {
            "threshold_Nm": float(lo[i]),
            "bracket_Nm": [float(lo[i]), float(hi[i])],
            "theorem1_bound_Nm": float(bound[i]),
            "K_rot_Nm_per_rad": float(K_rot[i]),
            "xi_at_ref": float(xi_r[i]),
            "diverged_at_ref": bool(dv_r[i]),
        }
        for i, j in enumerate(J)
    }
    return float(lo.min()), float(K_rot.min()), per_axis


def _rho_inf_for(pp: PoseProblem, k: float) -> float:
    """The smallest ρ∞,rot [rad] with r = kπ²dt/(4ρ∞) ≤ ``RATIO_MARGIN``·limit (≥ the
    default 2 mrad)."""
    dt = pp.position.dt
    need = float(core_theorem1.discretisation_ratio(k, 1.0, dt)) / (
        RATIO_MARGIN * core_theorem1.DISCRETISATION_LIMIT
    )
    return max(pose_defaults.RHO_INF_ROT, need)


def _rot_box(pp: PoseProblem) -> tuple:
    """k_rot's box [k_min (Theorem 1), k_max (discretisation at ρ∞ = ρ0/2)] [rad/s]."""
    rho0 = pp.rot_gains["rho0"]
    dt = pp.position.dt
    r1 = float(core_theorem1.discretisation_ratio(1.0, 0.5 * rho0, dt))
    k_max = RATIO_MARGIN * core_theorem1.DISCRETISATION_LIMIT / r1
    k_min = pp.torque_threshold_Nm / float(np.min(pp.c_bound))
    return k_min, k_max


def _with_rotation_kv_floor(pp: PoseProblem) -> tuple:
    """When the position group tunes kv: its lower bound raised to the kv at which the
    rotation group's Theorem-1 floor k_min fits under the discretisation limit's k_max with
    ``KV_FLOOR_MARGIN`` (τ_bound ∝ kv: K_v = kv·pattern, Δ_rot ∝ K_v⁻¹), so the position
    tuner cannot pick a K_v that makes the torque target unreachable. Returns (pp, the floor
    or None)."""
    prob = pp.position
    if "kv" not in prob.tune:
        return pp, None
    k_min, k_max = _rot_box(pp)
    floor = float(prob.spec.fixed[3]) * k_min / k_max * KV_FLOOR_MARGIN
    lo, hi = float(prob.spec.kv_lo), float(prob.spec.kv_hi)
    if floor <= lo:
        return pp, None
    floor = min(floor, 0.99 * hi)  # above the inner-loop bound: the rotation group binds
    spec = prob.spec._replace(kv_lo=jnp.float64(floor))
    return dataclasses.replace(pp, position=dataclasses.replace(prob, spec=spec)), floor


def _secant(x0, y0, x1, y1, target, slope0=1.0):
    """One log-log secant step toward y = target (slope ``slope0`` when degenerate)."""
    lx0, lx1, ly0, ly1 = map(math.log, (x0, x1, y0, y1))
    s = (ly1 - ly0) / (lx1 - lx0) if abs(lx1 - lx0) > 1e-12 else slope0
    if not (math.isfinite(s) and s > 0.05):
        s = slope0
    return math.exp(lx1 + (math.log(target) - ly1) / s)


def tune_rotation(m, pp: PoseProblem, *, max_iter: int = 8, log_prefix: str = ""):
    """The rotation group (k_rot, k_s,rot, ρ∞,rot) against τ* and K_rot, position gains
    fixed (the module docstring's step 2). Returns (PoseProblem with the gains, record)."""
    k_min, k_max = _rot_box(pp)
    g = pp.rot_gains
    tau_t, K_t = pp.torque_threshold_Nm, pp.rot_stiffness_Nm_per_rad
    tol = TORQUE_RESOLUTION_REL * tau_t
    k = min(max(g["k"] * 1.0, k_min * 1.02), k_max)
    ks = g["k_s"]
    hist = []
    prev = None
    for it in range(max_iter):
        row = np.array([k, ks, _rho_inf_for(pp, k)])
        tau, K, per = _rotation_metrics(m, pp, row, tol)
        hist.append({"k_rot": k, "ks_rot": ks, "rho_inf_rot": row[2], "tau_Nm": tau, "K": K})
        log.info(
            "%srotation %d: k %.4g rad/s, k_s %.4g /s, rho_inf %.4g rad -> tau* %.4g N*m, "
            "K_rot %.4g N*m/rad",
            log_prefix,
            it,
            k,
            ks,
            row[2],
            tau,
            K,
        )
        ok_t = abs(tau / tau_t - 1) <= STOP_REL or (tau >= tau_t and k <= k_min * 1.0001)
        ok_k = abs(K / K_t - 1) <= STOP_REL
        if (ok_t and ok_k) or not (math.isfinite(tau) and math.isfinite(K) and tau > 0):
            break
        if prev is None:
            k_new = k * tau_t / tau  # τ* ∝ k (Theorem 1)
            ks_new = ks * K_t / K  # K_rot ∝ k_s (reaction steady state)
        else:
            k_new = k if ok_t else _secant(prev[0], prev[2], k, tau, tau_t)
            ks_new = ks if ok_k else _secant(prev[1], prev[3], ks, K, K_t)
        prev = (k, ks, tau, K)
        k = float(np.clip(k_new, max(k_min, K_ROT_LO), k_max))
        ks = float(np.clip(ks_new, *KS_ROT_BOX))
        if hist and k == hist[-1]["k_rot"] and ks == hist[-1]["ks_rot"]:
            break
    best = min(hist, key=lambda h: _rot_loss(pp, h["tau_Nm"], h["K"]))
    out = _with_rot(pp, {"k": best["k_rot"], "k_s": best["ks_rot"], "rho_inf": best["rho_inf_rot"]})
    return out, {"iterations": hist, "box_k_rot": [k_min, k_max]}


def _rot_loss(pp, tau, K):
    if not (math.isfinite(tau) and math.isfinite(K) and tau > 0 and K > 0):
        return math.inf
    a = math.log(tau / pp.torque_threshold_Nm)
    b = math.log(K / pp.rot_stiffness_Nm_per_rad)
    return a * a + b * b


def _rot_binding(pp: PoseProblem, g: dict, tau: float, K: float) -> list:
    """The rotation group's binding constraints at gains g (empty when none is active)."""
    k_min, k_max = _rot_box(pp)
    out = []
    if k_min > k_max:
        out.append(
            Constraint(
                "theorem1_discretisation_rot",
                f"Theorem 1 needs k_rot >= {k_min:.4g} rad/s for {pp.torque_threshold_Nm:g} "
                f"N*m, but the discretisation limit with rho_inf_rot <= rho0/2 allows "
                f"k_rot <= {k_max:.4g}: at most {k_max * float(np.min(pp.c_bound)):.3g} N*m "
                "is reachable",
                {"k_min": k_min, "k_max": k_max},
            )
        )
    elif g["k"] >= k_max * 0.999:
        out.append(
            Constraint(
                "discretisation_rot",
                f"k_rot = {g['k']:.4g} rad/s is at the discretisation limit (rho_inf_rot = "
                f"{g['rho_inf']:.4g} rad = rho0/2)",
                {"k_max": k_max},
            )
        )
    elif g["k"] <= k_min * 1.001:
        out.append(
            Constraint(
                "theorem1_rot",
                f"k_rot = {g['k']:.4g} rad/s is at Theorem 1's floor for "
                f"{pp.torque_threshold_Nm:g} N*m (the simulated threshold {tau:.4g} N*m is "
                "above the target: the bound is conservative)",
                {"k_min": k_min},
            )
        )
    for side, lim in zip(("lo", "hi"), KS_ROT_BOX, strict=True):
        if abs(g["k_s"] / lim - 1) < 1e-6:
            out.append(
                Constraint(
                    f"ks_rot_box_{side}",
                    f"k_s,rot = {g['k_s']:g} /s is at its box's end ({lim:g}); K_rot {K:.4g}",
                    {"ks_rot": g["k_s"]},
                )
            )
    return out


@dataclasses.dataclass
class PoseResult:
    """Outcome of ``tune_pose``: ``position`` (the last round's ``TuneResult`` of the
    position group), gains (the position group's, ``TuneResult.gains``), rot_gains {k, k_s,
    rho0, rho_inf, l}, posture_k_n (None: none), achieved (the final validation: threshold_N,
    K_reaction_N_per_m, torque_threshold_Nm, K_rot_Nm_per_rad, per_axis), targets,
    feasible (both groups inside the acceptance), feasible_position, feasible_rotation,
    binding_constraints (of each group, with ``group``; only when that group misses its
    targets, as the position tuner's), active (each group's constraints at their bounds,
    feasible or not: {"position": [...], "rotation": [...]}), rounds (per-round records),
    seconds, method."""

    position: object
    gains: dict
    rot_gains: dict
    posture_k_n: float | None
    achieved: dict
    targets: dict
    feasible: bool
    feasible_position: bool
    feasible_rotation: bool
    binding_constraints: list
    active: dict
    rounds: list
    seconds: float
    method: str

    def to_dict(self) -> dict:
        """The CLI's JSON object (the position tuner's fields plus the rotation group's)."""
        d = self.position.to_dict()
        d.update(
            task="pose",
            gains=self.gains,
            rot_gains=self.rot_gains,
            posture_k_n=self.posture_k_n,
            achieved=self.achieved,
            targets=self.targets,
            feasible=self.feasible,
            feasible_position=self.feasible_position,
            feasible_rotation=self.feasible_rotation,
            binding_constraints=self.binding_constraints,
            binding_constraint=(
                self.binding_constraints[0]["name"] if self.binding_constraints else None
            ),
            active_constraints=self.active,
            rounds=self.rounds,
            seconds=self.seconds,
            method=self.method,
        )
        return d


def _validate_final(m, pp: PoseProblem, pos_gains: dict) -> dict:
    """Both groups on the final gains: the position threshold and K (``tuning.evaluate``,
    the pose rollouts with the final rotation gains) and τ*, K_rot."""
    prob = pp.position
    g = {k: pos_gains[k] for k in GAINS}
    lo, hi = pos_threshold(m, prob, g)
    K = pos_stiffness(m, prob, g)
    rg = pp.rot_gains
    row = np.array([rg["k"], rg["k_s"], rg["rho_inf"]])
    tau, K_rot, per = _rotation_metrics(m, pp, row, TORQUE_RESOLUTION_REL * pp.torque_threshold_Nm)
    return {
        "threshold_N": float(lo),
        "threshold_bracket_N": [float(lo), float(hi)],
        "K_reaction_N_per_m": float(K),
        "torque_threshold_Nm": tau,
        "K_rot_Nm_per_rad": K_rot,
        "per_axis": per,
    }


def tune_pose(
    m, pp: PoseProblem, method: str = "grid", *, rounds: int = 2, rot_iter: int = 8, **kwargs
) -> PoseResult:
    """Alternate the position group (``tuning.tune(method, **kwargs)`` on the pose task's
    rollouts) and the rotation group (``tune_rotation``) for ``rounds`` rounds, then
    validate both on the final gains (module docstring). ``m``: the float64 mjx model."""
    t0 = time.perf_counter()
    if not (isinstance(rounds, int) and rounds >= 1):
        raise ValueError(f"rounds must be an int >= 1, got {rounds!r}")
    recs, res = [], None
    for r in range(rounds):
        pp, kv_floor = _with_rotation_kv_floor(pp)
        if kv_floor is not None:
            log.info("round %d: kv >= %.4g for the rotation group's Theorem 1", r + 1, kv_floor)
        res = tune_position(m, pp.position, method, **kwargs)
        pp = _with_rot(pp, {}, res.gains)
        log.info(
            "round %d: position group %s -> %.3f N, %.1f N/m",
            r + 1,
            ", ".join(f"{k} {v:.4g}" for k, v in res.gains.items()),
            res.achieved["threshold_N"],
            res.achieved["K_reaction_N_per_m"],
        )
        pp, rrec = tune_rotation(m, pp, max_iter=rot_iter, log_prefix=f"round {r + 1}: ")
        recs.append(
            {"round": r + 1, "kv_floor": kv_floor, "position": res.achieved, "rotation": rrec}
        )
    ach = _validate_final(m, pp, res.gains)
    prob = pp.position
    ok_p = bool(
        abs(ach["threshold_N"] - prob.threshold_N) <= ACCEPT_THRESHOLD_N
        and abs(ach["K_reaction_N_per_m"] / prob.stiffness_N_per_m - 1) <= ACCEPT_STIFFNESS_REL
        and not prob.prior
    )
    ok_r = bool(
        ach["torque_threshold_Nm"] >= (1 - TOL_TORQUE_REL) * pp.torque_threshold_Nm
        and ach["torque_threshold_Nm"] <= (1 + TOL_TORQUE_REL) * pp.torque_threshold_Nm
        and abs(ach["K_rot_Nm_per_rad"] / pp.rot_stiffness_Nm_per_rad - 1) <= TOL_KROT_REL
    )
    binding = [{**c, "group": "position"} for c in (res.binding_constraints if not ok_p else [])]
    if not ok_p and not binding:  # met on the tuner's rollouts, moved by the last rotation step
        binding.append(
            {
                "name": "rotation_coupling",
                "message": "the position group met its targets with the previous rotation "
                "gains and moved with the final ones: more --rounds",
                "detail": {},
                "group": "position",
            }
        )
    rb = _rot_binding(pp, pp.rot_gains, ach["torque_threshold_Nm"], ach["K_rot_Nm_per_rad"])
    active = {
        "position": list(res.checks.get("active_bounds", [])),
        "rotation": [dataclasses.asdict(c) for c in rb],
    }
    if not ok_r and not rb:
        rb = [Constraint("not_converged_rot", "no rotation bound is active; more rounds?", {})]
    binding += [{**dataclasses.asdict(c), "group": "rotation"} for c in (rb if not ok_r else [])]
    k_n = None if prob.params.posture is None else float(prob.params.posture.k_n)
    return PoseResult(
        position=res,
        gains=dict(res.gains),
        rot_gains=pp.rot_gains,
        posture_k_n=k_n,
        achieved=ach,
        targets=pp.targets,
        feasible=ok_p and ok_r,
        feasible_position=ok_p,
        feasible_rotation=ok_r,
        binding_constraints=binding,
        active=active,
        rounds=recs,
        seconds=float(time.perf_counter() - t0),
        method=method,
    )
