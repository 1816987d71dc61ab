"""The reference velocity and its exact derivative for the pose task and the posture term
(``NumpyController``'s general path; the position task without posture keeps the paper's
path in ``control.controller``, bit for bit).

Task rows m = 6 for task "pose" (J = [J_p; J_r], mj_jacSite's jacp and jacr), 3 for
"position" with a posture term (J = J_p). Per period, at the measured (q, q̇, t):

* position axes, as (27): e_p = p − p_d, ė_p = J_p q̇ − ṗ_d, ν_p = ṗ_d − (α + k_s)e_p −
  k h(ξ_p), ν̇_p = p̈_d − α̇ e_p − (α + k_s)ė_p − k h'(ξ_p)(ė_p + α e_p)/ρ;
* rotation axes (pose): e_o = φ = log(R_e R_dᵀ)∨, ė_o = J_l(φ)⁻¹ω (ω = J_r q̇, ω_d = 0),
  ν_o and ν̇_o by the same per-axis formulas with the rotation gains (ṗ_d = p̈_d = 0),
  then ω_r = J_l(φ)ν_o and ω̇_r = J̇_l(φ)ν_o + J_l(φ)ν̇_o (``control.so3``);
* w = [ν_p; ω_r] (or ν_p), ẇ its derivative; the posture z = k_n(q_n − q), ż = −k_n q̇.

q̇_r = J⁺w + (I − J⁺J)z = J⁺W + z with W = w − Jz and J⁺ = JᵀA⁻¹, A = JJᵀ + λ²I. Its exact
total derivative along (q̇, 1), with J̇ = mj_jacDot at q̇ and
d(J⁺) = J̇ᵀA⁻¹ − JᵀA⁻¹(J̇Jᵀ + JJ̇ᵀ)A⁻¹, Ẇ = ẇ − J̇z − Jż:

  y = A⁻¹W,  q̇_r = Jᵀy + z,
  q̈_r = d(J⁺)W + J⁺Ẇ + ż = J̇ᵀy + JᵀA⁻¹[Ẇ − J̇(Jᵀy) − J(J̇ᵀy)] + ż,

two solves with A's Cholesky factor (m ≤ 6, in scalars) and no J⁺ matrix. (The paper's
J⁺(v̇_r − J̇q̇_r) drops d(J⁺)'s null-space part; for this path it is not used.)

Units: m, rad, s. Shapes: nv joints, m task rows.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from . import so3

__all__ = ["ROT_GAINS", "Reference", "cho_solve", "cholesky", "rot_gains"]

# The rotation gains' names (the position gains' ``controller.GAINS``), [rad/s, 1/s, rad,
# rad, 1/s]: one value, or three (one per rotation axis).
ROT_GAINS = ("k", "ks", "rho0", "rho_inf", "l")


def cholesky(a):
    """The lower Cholesky factor of a symmetric positive definite m×m ``a`` (nested
    lists or an array; lower triangle read), as nested lists of floats."""
    m = len(a)
    L = [[0.0] * m for _ in range(m)]
    for j in range(m):
        Lj = L[j]
        s = a[j][j]
        for k in range(j):
            s -= Lj[k] * Lj[k]
        ljj = math.sqrt(s)
        Lj[j] = ljj
        for i in range(j + 1, m):
            Li = L[i]
            s = a[i][j]
            for k in range(j):
                s -= Li[k] * Lj[k]
            Li[j] = s / ljj
    return L


def cho_solve(L, b, out):
    """x = (LLᵀ)⁻¹b into ``out`` (m,) for the factor L of ``cholesky`` and b (m,)."""
    m = len(L)
    y = [0.0] * m
    for i in range(m):
        Li = L[i]
        s = float(b[i])
        for k in range(i):
            s -= Li[k] * y[k]
        y[i] = s / Li[i]
    for i in range(m - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, m):
            s -= L[k][i] * y[k]
        y[i] = s / L[i][i]
    out[:] = y


def rot_gains(gains: dict):
    """The rotation gains as five 3-tuples of floats (k, ks, ρ0, ρ∞, l per axis), checked:
    finite, k > 0, ks ≥ 0, ρ∞ > 0, ρ0 > ρ∞, l > 0 (ValueError naming the gain)."""
    missing = [k for k in ROT_GAINS if k not in gains]
    if missing:
        raise ValueError(f"rot_gains: missing {', '.join(missing)}")
    vals = []
    for k in ROT_GAINS:
        v = np.broadcast_to(np.asarray(gains[k], float).reshape(-1), (3,))
        if not np.all(np.isfinite(v)):
            raise ValueError(f"rot_gains: {k} must be finite, got {v}")
        vals.append(tuple(float(x) for x in v))
    k, ks, rho0, rho_inf, l = vals
    for name, ok in (
        ("k must be > 0", min(k) > 0),
        ("ks must be >= 0", min(ks) >= 0),
        ("rho_inf must be > 0 [rad]", min(rho_inf) > 0),
        ("rho0 must be > rho_inf [rad]", all(a > b for a, b in zip(rho0, rho_inf, strict=True))),
        ("l must be > 0 [1/s]", min(l) > 0),
    ):
        if not ok:
            raise ValueError(f"rot_gains: {name}, got {dict(zip(ROT_GAINS, vals, strict=True))}")
    return vals


def _axis(t, e, ed, vel, acc, k, ks, rho0, rho_inf, l):
    """(ρ, ξ, ν, ν̇) of one task axis by (3), (13), (27) and its time derivative."""
    a0 = (rho0 - rho_inf) * math.exp(-l * t)
    rho = a0 + rho_inf
    alpha = l * a0 / rho
    alpha_dot = -(l * l * a0 * rho - (l * a0) ** 2) / (rho * rho)
    xi = e / rho
    if -1.0 < xi < 1.0:
        h = 0.25 * math.pi * math.sin(math.pi * xi)
        hp = 0.25 * math.pi * math.pi * math.cos(math.pi * xi)
    else:
        h = hp = 0.0
    ksa = alpha + ks
    nu = vel - ksa * e - k * h
    nud = acc - alpha_dot * e - ksa * ed - k * hp * (ed + alpha * e) / rho
    return rho, xi, nu, nud


class Reference:
    """q̇_r and q̈_r of the general path (module docstring) for one controller.

    Args:
      c: the ``NumpyController`` (its model, data, site, J6/Jd6 buffers, position gains,
        λ², path); pose: task "pose" (else "position" with a posture term);
      rot: ``rot_gains``' five 3-tuples (pose) or None; rd: R_d (3, 3) (pose) or None;
      k_n [1/s], q_n (nv,) [rad]: the posture term, or None (pose without posture).
    After ``compute``: ``e``, ``xi``, ``rho`` (m,), ``phi`` (3-tuple, pose) and the
    controller's ``qr``, ``qrdd`` (full feed-forward only).
    """

    def __init__(self, c, pose: bool, rot, rd, k_n, q_n):
        nv, m = c.nv, (6 if pose else 3)
        self.pose, self.m = pose, m
        self.rot = rot
        self.RdT = None if rd is None else np.ascontiguousarray(np.asarray(rd, float).T)
        self.posture = k_n is not None
        self.k_n = 0.0 if k_n is None else float(k_n)
        self.q_n = None if q_n is None else np.asarray(q_n, float).copy()
        self.J, self.Jd = c.J6[:m], c.Jd6[:m]
        self.JT, self.JdT = self.J.T, self.Jd.T
        self.A, self.Re, self.Rerr = np.zeros((m, m)), np.zeros((3, 3)), np.zeros((3, 3))
        self.w, self.wd, self.y, self.r, self.s, self.Jv = (np.zeros(m) for _ in range(6))
        self.z, self.zd, self.a, self.b = (np.zeros(nv) for _ in range(4))
        self.e, self.xi, self.rho = c.e6[:m], c.xi6[:m], np.zeros(m)
        self.phi = (0.0, 0.0, 0.0)

    def _position_axes(self, c, t, pos, vel, acc):
        """e, ξ, ρ, ν, ν̇ of the three position axes (position gains, J q̇ in ``Jv``)."""
        p, p0, dp, Jv = c.d.site_xpos[c.sid], c.p0, c.dp, self.Jv
        for i in range(3):
            c.pd[i] = p0[i] + dp[i] * pos
            ei = p[i] - c.pd[i]
            edi = Jv[i] - dp[i] * vel
            rho, xi, nu, nud = _axis(
                t, ei, edi, dp[i] * vel, dp[i] * acc, c.k, c.ks, c.rho0, c.rho_inf, c.l
            )
            self.e[i], self.xi[i], self.rho[i], self.w[i], self.wd[i] = ei, xi, rho, nu, nud

    def _rotation_axes(self, c, t):
        """φ, ė_o, ν_o, ν̇_o of the three rotation axes; w[3:] = ω_r, ẇ[3:] = ω̇_r."""
        self.Re[:] = c.d.site_xmat[c.sid].reshape(3, 3)
        np.matmul(self.Re, self.RdT, out=self.Rerr)
        phi, theta = so3.log(self.Rerr)
        co = so3.coefficients(theta)
        omega = (self.Jv[3], self.Jv[4], self.Jv[5])
        phid = so3.jl_inv_apply(phi, omega, co)
        k, ks, rho0, rho_inf, l = self.rot
        nu, nud = [0.0] * 3, [0.0] * 3
        for i in range(3):
            rho, xi, nu[i], nud[i] = _axis(
                t, phi[i], phid[i], 0.0, 0.0, k[i], ks[i], rho0[i], rho_inf[i], l[i]
            )
            self.e[3 + i], self.xi[3 + i], self.rho[3 + i] = phi[i], xi, rho
        wr = so3.jl_apply(phi, nu, co)
        w1 = so3.jl_dot_apply(phi, phid, nu, co)
        w2 = so3.jl_apply(phi, nud, co)
        for i in range(3):
            self.w[3 + i] = wr[i]
            self.wd[3 + i] = w1[i] + w2[i]
        self.phi = phi

    def compute(self, c, t, dq, pos, vel, acc):
        """q̇_r into ``c.qr`` and (full feed-forward) q̈_r into ``c.qrdd`` at the state set
        by ``c._measure`` (kinematics, J6)."""
        d = c.d
        J, JT, A, w, wd, y = self.J, self.JT, self.A, self.w, self.wd, self.y
        np.matmul(J, dq, out=self.Jv)  # [J_p q̇; ω]
        self._position_axes(c, t, pos, vel, acc)
        if self.pose:
            self._rotation_axes(c, t)
        z, zd = self.z, self.zd
        if self.posture:
            np.subtract(self.q_n, d.qpos, out=z)
            z *= self.k_n
            np.multiply(dq, -self.k_n, out=zd)
            np.matmul(J, z, out=self.r)
            w -= self.r  # W = w − Jz
            wd += self.k_n * self.Jv  # − Jż = + k_n J q̇
        np.matmul(J, JT, out=A)
        for i in range(self.m):
            A[i, i] += c.lam2
        L = cholesky(A.tolist())
        cho_solve(L, w, y)
        np.matmul(JT, y, out=c.qr)
        if self.posture:
            c.qr += z
        if not c.full:
            return
        d.qvel[:] = dq
        mujoco_jac_dot(c)
        Jd, r, a, b = self.Jd, self.r, self.a, self.b
        if self.posture:
            np.matmul(Jd, z, out=r)
            wd -= r  # − J̇z
        np.matmul(JT, y, out=a)  # J⁺W
        np.matmul(self.JdT, y, out=b)  # J̇ᵀy
        np.matmul(Jd, a, out=r)
        np.subtract(wd, r, out=r)
        np.matmul(J, b, out=self.s)
        r -= self.s
        cho_solve(L, r, self.s)
        np.matmul(JT, self.s, out=c.qrdd)
        c.qrdd += b
        if self.posture:
            c.qrdd += zd


def mujoco_jac_dot(c):
    """J̇ (m, nv) of the site into ``c.Jd6`` at the velocity in ``c.d.qvel``."""
    m, d = c.m, c.d
    mujoco.mj_comVel(m, d)
    jr = c.Jd6[3:] if c.pose else None
    mujoco.mj_jacDot(m, d, c.Jd6[:3], jr, d.site_xpos[c.sid], m.site_bodyid[c.sid])
