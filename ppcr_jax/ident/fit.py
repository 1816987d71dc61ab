"""Identify the plant from a log: payload, joint friction and the control delay.

Method: the inverse-dynamics equation error, linear least squares, the delay searched.
The plant's dynamics are the nominal model's plus terms that are *linear* in the unknowns:

  τ_cmd(i − d) − ID₀(q_i, q̇_i, q̈_i) = Y_i π + diag(q̇_i) f_v + diag(tanh(q̇_i/w)) f_c

with ID₀ MuJoCo C's inverse dynamics of the nominal model (``mj_inverse``: M q̈ + bias −
passive, armature included), π = (m, m·c (3), I_o (6)) the payload's ten inertial
parameters in the site frame (I_o about the site point), Y_i its regressor at the site
(the Newton–Euler wrench m(a_o − g) + ω̇×mc + ω×(ω×mc), I_oω̇ + ω×I_oω + mc×(a_o − g)
through J_siteᵀ, with ω, ω̇, a_o from ``mj_jacSite``/``mj_jacDot``), f_v, f_c the viscous
and Coulomb coefficients per joint (w the smooth Coulomb model's width,
``core.plant.FRICTION_WIDTH``), d the delay in control periods. For each d in 0..D the
problem is one linear least-squares solve; the d with the smallest residual wins. Why
this and not simulation error through the differentiable simulator: it is linear, so it
has no starting point to get wrong (the issue's reference stalls at 2.05 kg from a
centre-of-mass guess of exactly zero), its standard errors are exact for the linear
model (σ²(AᵀA)⁻¹), and it costs one pass of MuJoCo C per sample; its price is q̈ from the
log. q̇ and q̈ are the semi-implicit Euler differences of q after a zero-phase low-pass at
``PRE_CUTOFF_HZ`` (Butterworth, order 4; against the differences' noise only); the
regressor is evaluated at every ``REGRESSOR_STEP``-th period, and then τ, ID₀ and every
regressor column pass through the same zero-phase low-pass at ``cutoff_hz`` ("parallel
filtering": the filter commutes with the linear model, filter(Yθ) = filter(Y)θ, where
filtering q alone before the nonlinear Y does not — measured: the Panda's viscous
friction of joint 1 was +11 % that way, within 2.5 % on every joint this way); ``decimate``
keeps every k-th filtered sample for the solve.

The centre of mass is c = mc/m (its standard error by the delta method) and the inertia
about it I_c = I_o − m(|c|²·1 − c cᵀ). A parameter whose standard error exceeds
``UNIDENTIFIED_REL`` of its scale is named as not identifiable from this log, and a joint
whose equation error is over ``MISFIT_REL`` of its torque is named as not described by
the model.

Units: kg, m, kg·m², N·m·s/rad, N·m, control periods, s.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import numpy as np

__all__ = ["FITS", "Identification", "condition", "design", "identify"]

FITS = ("payload", "friction", "delay")
CUTOFF_HZ = 10.0  # the parallel low-pass of τ, ID₀ and the regressor (excitation ≤ 0.5 Hz)
PRE_CUTOFF_HZ = 30.0  # the low-pass of q before it is differentiated (the differences' noise)
REGRESSOR_STEP = 2  # the regressor at every 2nd period of the log (500 Hz for a 1 kHz log)
DECIMATE = 3  # then every 3rd of those samples in the solve (the filtered signals are smooth)
EDGE_S = 0.5  # dropped at each end (the zero-phase filter's edge transient)
UNIDENTIFIED_REL = 0.2  # standard error above 20 % of the scale: not identifiable here
COM_SCALE_M = 0.05  # the scale a centre-of-mass coordinate's standard error is read on
VISCOUS_SCALE = 0.02  # [N·m·s/rad] the smallest scale a viscous coefficient is read on
# A joint whose equation-error RMS exceeds this fraction of its commanded torque's RMS is
# not described by the model's terms (a torque the model has no term for: a cable, a
# joint that chatters): its friction is named as unreliable. Measured on 20 s logs of the
# Panda and the LWR4+ with friction, delay 1 and a 0.5 / 1.7 / 3 kg payload: at most
# 0.0035 on any joint; 0.318 on the LWR4+'s 7th when the plant's friction was explicit and
# that joint chattered (its viscous estimate then off by +630 %).
MISFIT_REL = 0.1


@dataclasses.dataclass
class Identification:
    """The fit. payload_mass [kg] ± se; payload_com (3,) [m] ± se (site frame);
    payload_inertia_com (3, 3) [kg·m²] about the com; viscous, coulomb (n,) ± se; delay
    [periods] and the residual per candidate delay; residual_rms (n,) [N·m] per joint;
    unidentified (list of messages); samples; seconds."""

    robot: str
    fit: tuple
    payload_mass: float | None
    payload_mass_se: float | None
    payload_com: np.ndarray | None
    payload_com_se: np.ndarray | None
    payload_inertia_com: np.ndarray | None
    viscous: np.ndarray | None
    viscous_se: np.ndarray | None
    coulomb: np.ndarray | None
    coulomb_se: np.ndarray | None
    delay: int
    delay_rss: dict
    residual_rms: np.ndarray
    unidentified: list
    samples: int
    seconds: float

    def to_dict(self) -> dict:
        def py(x):
            return None if x is None else np.asarray(x).tolist()

        return {k: py(v) if isinstance(v, np.ndarray) else v for k, v in vars(self).items()}

    def plant_spec(self, n_sigma: float = 2.0) -> dict:
        """A plant file (``core.plantspec``, JSON) from the estimate: the payload's mass
        as a range of ± ``n_sigma`` standard errors, its com as the fixed vector, the
        friction as the range of the joints' estimates, the delay as found."""
        out = {"delay": int(self.delay)}
        if self.payload_mass is not None:
            m, s = self.payload_mass, n_sigma * self.payload_mass_se
            out["payload"] = [max(m - s, 0.0), m + s]
            out["payload_com"] = [float(x) for x in self.payload_com]
        if self.viscous is not None:
            v = np.maximum(self.viscous, 0.0)
            c = np.maximum(self.coulomb, 0.0)
            out["viscous"] = [float(v.min()), float(v.max())]
            out["coulomb"] = [float(c.min()), float(c.max())]
        return out


def _lowpass(x, dt, cutoff_hz):
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, cutoff_hz, btype="low", fs=1.0 / dt, output="sos")
    return sosfiltfilt(sos, x, axis=0)


def design(rb, m, q, dq, ddq, fit=FITS, friction_width: float | None = None):
    """The identification problem at S samples (q, dq, ddq (S, n)) of ``rb`` (a
    ``Robot``; ``m`` its ``MjModel``): (ID₀ (S, n) [N·m], A (S·n, p), the p column names)
    for the unknowns of ``fit`` (the payload's ten parameters, then f_v and f_c per joint)."""
    import mujoco

    from ..core.plant import FRICTION_WIDTH

    w_f = FRICTION_WIDTH if friction_width is None else float(friction_width)
    S, n = q.shape
    d = mujoco.MjData(m)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    bid = int(m.site_bodyid[sid])
    ID0 = np.zeros((S, n))
    Jp, Jr, Jpd, Jrd = (np.zeros((S, 3, n)) for _ in range(4))
    R = np.zeros((S, 3, 3))
    for k in range(S):  # MuJoCo C per sample; the regressor's algebra below, vectorised
        d.qpos[:], d.qvel[:], d.qacc[:] = q[k], dq[k], ddq[k]
        mujoco.mj_inverse(m, d)
        ID0[k] = d.qfrc_inverse
        mujoco.mj_jacSite(m, d, Jp[k], Jr[k], sid)
        mujoco.mj_jacDot(m, d, Jpd[k], Jrd[k], d.site_xpos[sid], bid)
        R[k] = d.site_xmat[sid].reshape(3, 3)
    # the payload's Newton-Euler wrench at the site, linear in (m, m·c, I_o): world frame
    mv = np.einsum
    w = mv("sij,sj->si", Jr, dq)
    wd = mv("sij,sj->si", Jr, ddq) + mv("sij,sj->si", Jrd, dq)
    a = mv("sij,sj->si", Jp, ddq) + mv("sij,sj->si", Jpd, dq) - m.opt.gravity
    Yp = np.zeros((S, n, 10))
    Yp[:, :, 0] = mv("sij,si->sj", Jp, a)
    for k in range(3):
        mc = R[:, :, k]  # the site frame's k-th axis (m·c along it)
        f = np.cross(wd, mc) + np.cross(w, np.cross(w, mc))
        Yp[:, :, 1 + k] = mv("sij,si->sj", Jp, f) + mv("sij,si->sj", Jr, np.cross(mc, a))
    basis = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    for j, (r, c) in enumerate(basis):
        E = np.zeros((3, 3))
        E[r, c] = E[c, r] = 1.0
        Iw = mv("sab,bc,sdc->sad", R, E, R)  # R E Rᵀ
        tq = mv("sab,sb->sa", Iw, wd) + np.cross(w, mv("sab,sb->sa", Iw, w))
        Yp[:, :, 4 + j] = mv("sij,si->sj", Jr, tq)
    blocks, names = [], []
    if "payload" in fit:
        blocks.append(Yp)
        names += ["m", "mcx", "mcy", "mcz", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"]
    if "friction" in fit:
        V = np.zeros((S, n, n))
        C = np.zeros((S, n, n))
        r = np.arange(n)
        V[:, r, r] = dq
        C[:, r, r] = np.tanh(dq / w_f)
        blocks += [V, C]
        names += [f"fv{j + 1}" for j in range(n)] + [f"fc{j + 1}" for j in range(n)]
    return ID0, np.concatenate(blocks, axis=2).reshape(S * n, -1), names


def condition(A) -> float:
    """The condition number of the identification problem ``A`` with its columns scaled
    to unit norm (so that the unknowns' units do not enter): σ_max/σ_min; inf if a column
    is zero or the columns are dependent."""
    norms = np.linalg.norm(A, axis=0)
    if not np.all(norms > 0):
        return math.inf
    sv = np.linalg.svd(A / norms, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


# The fields of ``Identification`` an estimate fills (None where ``fit`` does not ask).
_ESTIMATES = (
    "payload_mass",
    "payload_mass_se",
    "payload_com",
    "payload_com_se",
    "payload_inertia_com",
    "viscous",
    "viscous_se",
    "coulomb",
    "coulomb_se",
)


class _Samples(NamedTuple):
    """The log's differentiated signals and the samples the fit reads."""

    q: np.ndarray  # (T, n) [rad] q low-passed at PRE_CUTOFF_HZ
    dq: np.ndarray  # (T, n) [rad/s] its semi-implicit Euler difference
    ddq: np.ndarray  # (T, n) [rad/s²] the difference of dq
    sub: np.ndarray  # (S,) indices of the log's regressor samples (every REGRESSOR_STEP-th)
    keep: np.ndarray  # (K,) indices into sub kept for the solve (edges dropped, decimated)
    period: float  # [s] the regressor's sample period (log.dt · REGRESSOR_STEP)


class _Problem(NamedTuple):
    """The filtered linear problem τ(i − d) − ID₀ = A θ at the kept samples."""

    A: np.ndarray  # (K·n, p) the regressor, parallel-filtered
    ID0: np.ndarray  # (K, n) [N·m] the nominal model's inverse dynamics, filtered
    names: list  # (p,) the unknowns' names (``design``)


class _Solution(NamedTuple):
    """The least-squares solution at the best delay."""

    delay: int  # [periods] the delay with the smallest residual
    theta: np.ndarray  # (p,) the estimate
    res: np.ndarray  # (K·n,) [N·m] its equation error
    rss: dict  # delay [periods] -> residual sum of squares [N²·m²]
    tau: np.ndarray  # (K, n) [N·m] the filtered commanded torque at that delay
    cov: np.ndarray  # (p, p) σ²(AᵀA)⁻¹
    se: np.ndarray  # (p,) standard errors


def _parse_fit(fit, max_delay) -> tuple:
    """``fit`` as a tuple of ``FITS`` keys; ``ValueError`` for a bad key or ``max_delay``."""
    fit = tuple(fit.split(",")) if isinstance(fit, str) else tuple(fit)
    bad = [f for f in fit if f not in FITS]
    if bad or not fit:
        raise ValueError(f"--fit must name some of {', '.join(FITS)}, got {','.join(fit)!r}")
    if not (isinstance(max_delay, int) and 0 <= max_delay <= 10):
        raise ValueError(f"--max-delay must be a whole number of periods in 0..10, got {max_delay}")
    return fit


def _samples(log, max_delay: int, decimate: int) -> _Samples:
    """q̇, q̈ from q and the regressor's sample indices; ``ValueError`` for a short log."""
    dt = log.dt
    period = dt * REGRESSOR_STEP
    # q̇, q̈: semi-implicit Euler differences (q̇_i = (q_i − q_{i−1})/h, q̈_i = (q̇_{i+1} −
    # q̇_i)/h) of q low-passed at PRE_CUTOFF_HZ, only against the differences' noise
    qf = _lowpass(log.q, dt, min(PRE_CUTOFF_HZ, 0.4 / dt))
    dqf = np.zeros_like(qf)
    dqf[1:] = np.diff(qf, axis=0) / dt
    ddqf = np.zeros_like(qf)
    ddqf[:-1] = np.diff(dqf, axis=0) / dt
    sub = np.arange(0, log.t.size, REGRESSOR_STEP)
    edge = max(int(round(EDGE_S / period)), max_delay + 2)
    keep = np.arange(edge, sub.size - edge, max(int(decimate), 1))
    if keep.size < 50:
        raise ValueError(f"{log.source}: too short once the filter's edges are dropped")
    return _Samples(qf, dqf, ddqf, sub, keep, period)


def _problem(rb, m, sm: _Samples, fit, w_f: float, cutoff_hz: float) -> _Problem:
    """``design`` at the regressor samples, then ID₀ and A through the parallel low-pass."""
    sub, keep, period = sm.sub, sm.keep, sm.period
    ID0s, As, names = design(rb, m, sm.q[sub], sm.dq[sub], sm.ddq[sub], fit, w_f)
    # parallel filtering: τ, ID₀ and every regressor column through the same low-pass, so
    # that filter(Y(q)·θ) = filter(Y(q))·θ holds exactly (filtering q alone and evaluating
    # the nonlinear Y at it does not commute with the filter on τ: that biased viscous
    # friction by up to 11 % at 10 Hz on the Panda)
    S, n, p_cols = sub.size, int(m.nv), As.shape[1]
    A = _lowpass(As.reshape(S, -1), period, cutoff_hz).reshape(S, n, p_cols)[keep]
    A = A.reshape(keep.size * n, p_cols)
    ID0 = _lowpass(ID0s, period, cutoff_hz)[keep]
    return _Problem(A, ID0, names)


def _solve(log, sm: _Samples, pb: _Problem, delays, cutoff_hz: float) -> _Solution:
    """One least-squares solve per candidate delay; the smallest residual wins."""
    A, ID0 = pb.A, pb.ID0
    best = None
    rss, taus = {}, {}
    for dl in delays:
        taus[dl] = _lowpass(log.tau[np.maximum(sm.sub - dl, 0)], sm.period, cutoff_hz)[sm.keep]
        y = (taus[dl] - ID0).reshape(-1)
        theta, *_ = np.linalg.lstsq(A, y, rcond=None)
        res = y - A @ theta
        rss[dl] = float(res @ res)
        if best is None or rss[dl] < rss[best[0]]:
            best = (dl, theta, res)
    dl, theta, res = best
    dof = max(A.shape[0] - A.shape[1], 1)
    sigma2 = rss[dl] / dof
    AtA = A.T @ A
    cov = sigma2 * np.linalg.pinv(AtA)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return _Solution(dl, theta, res, rss, taus[dl], cov, se)


def _payload(sol: _Solution, col: dict) -> tuple[dict, list]:
    """The payload's mass, com (delta-method se) and inertia about the com, and messages
    for what this log does not identify."""
    theta, cov, se = sol.theta, sol.cov, sol.se
    unident = []
    mass = float(theta[col["m"]])
    mc = theta[[col["mcx"], col["mcy"], col["mcz"]]]
    c = mc / mass if mass != 0 else np.full(3, np.nan)
    # delta method: c = mc/m, ∂c/∂mc = 1/m, ∂c/∂m = −mc/m²
    ii = [col["m"], col["mcx"], col["mcy"], col["mcz"]]
    Cm = cov[np.ix_(ii, ii)]
    c_se = np.zeros(3)
    for k in range(3):
        g = np.zeros(4)
        g[0], g[1 + k] = -mc[k] / mass**2, 1.0 / mass
        c_se[k] = math.sqrt(max(g @ Cm @ g, 0.0))
    I6 = theta[col["Ixx"] : col["Iyz"] + 1]
    Io = np.array([[I6[0], I6[3], I6[4]], [I6[3], I6[1], I6[5]], [I6[4], I6[5], I6[2]]])
    Ic = Io - mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
    out = dict(payload_mass=mass, payload_mass_se=float(se[col["m"]]), payload_com=c,
               payload_com_se=c_se, payload_inertia_com=Ic)  # fmt: skip
    scale = max(abs(mass), 0.1)
    if se[col["m"]] > UNIDENTIFIED_REL * scale:
        unident.append(
            f"the payload's mass is not identifiable from this log (± {se[col['m']]:.3g} kg)"
        )
    axes = [a for k, a in enumerate("xyz") if c_se[k] > UNIDENTIFIED_REL * COM_SCALE_M]
    if axes:
        unident.append(
            f"the payload's centre of mass along {','.join(axes)} is not identifiable from "
            f"this log (± {max(c_se):.3g} m): the wrist joints move too little"
        )
    return out, unident


def _friction(sol: _Solution, col: dict, n: int) -> tuple[dict, list]:
    """The joints' viscous and Coulomb coefficients ± se, and messages for the joints whose
    coefficients this log does not identify."""
    theta, se = sol.theta, sol.se
    unident = []
    fv = theta[[col[f"fv{j + 1}"] for j in range(n)]]
    fc = theta[[col[f"fc{j + 1}"] for j in range(n)]]
    fv_se = se[[col[f"fv{j + 1}"] for j in range(n)]]
    fc_se = se[[col[f"fc{j + 1}"] for j in range(n)]]
    out = dict(viscous=fv, viscous_se=fv_se, coulomb=fc, coulomb_se=fc_se)
    bad_j = [j + 1 for j in range(n) if fc_se[j] > UNIDENTIFIED_REL * max(abs(fc[j]), 0.1)]
    if bad_j:
        unident.append(
            f"Coulomb friction of joint(s) {','.join(map(str, bad_j))} is not identifiable "
            "from this log (they rarely change direction or barely move)"
        )
    bad_v = [
        j + 1 for j in range(n) if fv_se[j] > UNIDENTIFIED_REL * max(abs(fv[j]), VISCOUS_SCALE)
    ]
    if bad_v:
        unident.append(
            f"viscous friction of joint(s) {','.join(map(str, bad_v))} is not identifiable "
            "from this log (± more than 20 %: their speed is small against their torque)"
        )
    return out, unident


def _misfit(sol: _Solution, n: int) -> tuple[np.ndarray, list]:
    """The equation error's RMS per joint (n,) [N·m], and a message naming the joints
    whose error is over ``MISFIT_REL`` of their torque."""
    rms = np.sqrt(np.mean(sol.res.reshape(-1, n) ** 2, axis=0))
    tau_rms = np.sqrt(np.mean(sol.tau**2, axis=0))
    misfit = [j + 1 for j in range(n) if rms[j] > MISFIT_REL * max(tau_rms[j], 1e-12)]
    unident = []
    if misfit:
        unident.append(
            f"joint(s) {','.join(map(str, misfit))}: the equation error is over "
            f"{100 * MISFIT_REL:.0f} % of the torque (RMS) — the model does not describe "
            "them (a joint that chatters or sticks?); their friction estimates are unreliable"
        )
    return rms, unident


def identify(
    robot,
    log,
    fit=FITS,
    *,
    max_delay: int = 2,
    cutoff_hz: float = CUTOFF_HZ,
    decimate: int = DECIMATE,
    friction_width: float | None = None,
    progress=None,
) -> Identification:
    """Fit ``fit`` (a subset of ``FITS``) of ``robot``'s plant to ``log`` (a checked
    ``logs.Log``). See the module docstring. Raises ``ValueError`` naming what is wrong
    (an unknown fit key, a log that does not excite what is asked)."""

    from .. import robots
    from ..core.plant import FRICTION_WIDTH
    from .logs import check

    t0 = time.perf_counter()
    fit = _parse_fit(fit, max_delay)
    rb = robots.get(robot)
    m = rb.load()
    m.opt.timestep = log.dt
    check(log, int(m.nv))
    period = log.dt * REGRESSOR_STEP  # the regressor's sample period [s]
    if not 0 < cutoff_hz < 0.5 / period:
        raise ValueError(f"--cutoff must be in (0, {0.5 / period:g}) Hz, got {cutoff_hz}")
    w_f = FRICTION_WIDTH if friction_width is None else float(friction_width)
    n = int(m.nv)
    sm = _samples(log, max_delay, decimate)
    pb = _problem(rb, m, sm, fit, w_f, cutoff_hz)
    if progress:
        progress(f"regressor: {sm.sub.size} samples x {n} joints")
    sol = _solve(log, sm, pb, range(max_delay + 1) if "delay" in fit else (0,), cutoff_hz)
    out = dict.fromkeys(_ESTIMATES)
    unident = []
    col = {nm: i for i, nm in enumerate(pb.names)}
    if "payload" in fit:
        est, msgs = _payload(sol, col)
        out.update(est)
        unident += msgs
    if "friction" in fit:
        est, msgs = _friction(sol, col, n)
        out.update(est)
        unident += msgs
    rms, msgs = _misfit(sol, n)
    return Identification(
        robot=rb.name,
        fit=fit,
        delay=int(sol.delay),
        delay_rss={int(k): v for k, v in sol.rss.items()},
        residual_rms=rms,
        unidentified=unident + msgs,
        samples=int(sm.keep.size),
        seconds=time.perf_counter() - t0,
        **out,
    )
