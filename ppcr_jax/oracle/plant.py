"""The perturbed plant on MuJoCo C (no JAX arithmetic): the oracle's own implementation of
``core.plant``'s steps, for ``mjc.rollout`` with ``Params.plant``.

* Inertias: copies of the ``MjModel`` — the plant's with every link's ``body_mass`` and
  ``body_inertia`` scaled, the payload merged into the site body's inertial (mass, com,
  full tensor → principal moments and ``body_iquat`` by ``numpy.linalg.eigh``) and the
  armature added to ``dof_armature``; the controller's with the known part of the payload
  only. ``mj_setConst`` then recomputes the derived constants (subtree masses, ...), so
  every MuJoCo C function sees the perturbed bodies. This is a different route from both
  JAX engines (``engine.plant``: traced link inertias, patched ``cinert`` rows).
* Friction: its torque in numpy, its slope integrated implicitly by MuJoCo C's own
  implicit damping (``Friction``: ``dof_damping`` set to the slope before each
  ``mj_step``, ``eulerdamp`` on); the engines solve (M + h·D_f) q̈ = f themselves.
* Measurement, delay, rate limit and saturation in plain numpy; the noise draws
  are ``core.plant.noise_table`` (the one thing shared: both sides must see the same
  random numbers).
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

__all__ = ["Actuator", "Friction", "Sensor", "friction", "friction_slope", "models"]


def _quat_of(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def _mat_of(q) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, np.float64) / np.linalg.norm(q))
    return R.reshape(3, 3)


def _body_dof(m: mujoco.MjModel) -> np.ndarray:
    out = np.full(m.nbody, -1)
    for b in range(1, m.nbody):
        out[b] = m.jnt_dofadr[m.body_jntadr[b]] if m.body_jntnum[b] else out[m.body_parentid[b]]
    return out


def _add_payload(m: mujoco.MjModel, sid: int, mp: float, cp, Ip) -> None:
    """Merge a rigid payload (mass mp, com cp and principal moments Ip along the site's
    axes, in the site frame) into the inertial of the site's body, in place."""
    if mp == 0.0 and not np.any(Ip):
        return
    b = int(m.site_bodyid[sid])
    Rs = _mat_of(m.site_quat[sid])
    c_p = m.site_pos[sid] + Rs @ np.asarray(cp, float)
    I_p = Rs @ np.diag(np.asarray(Ip, float)) @ Rs.T
    mb, cb = float(m.body_mass[b]), m.body_ipos[b].copy()
    Rb = _mat_of(m.body_iquat[b])
    I_b = Rb @ np.diag(m.body_inertia[b]) @ Rb.T
    M = mb + mp
    c = (mb * cb + mp * c_p) / M

    def shift(mass, d):
        return mass * (d @ d * np.eye(3) - np.outer(d, d))

    I = I_b + shift(mb, cb - c) + I_p + shift(mp, c_p - c)
    w, V = np.linalg.eigh(0.5 * (I + I.T))
    if np.linalg.det(V) < 0:
        V[:, 0] = -V[:, 0]
    m.body_mass[b] = M
    m.body_ipos[b] = c
    m.body_inertia[b] = np.maximum(w, 0.0)
    m.body_iquat[b] = _quat_of(V)


def models(mj_model: mujoco.MjModel, P, sid: int):
    """(controller's model, plant's model): perturbed copies of ``mj_model`` for the
    numpy ``Plant`` P (see the module docstring)."""
    known = float(P.payload_known)
    mp, cp, Ip = float(P.payload_mass), P.payload_com, P.payload_inertia
    ctrl = copy.copy(mj_model)
    _add_payload(ctrl, sid, known * mp, cp, known * np.asarray(Ip))
    plant = copy.copy(mj_model)
    dof = _body_dof(plant)
    for b in range(1, plant.nbody):
        if dof[b] >= 0:
            s = float(P.link_scale[dof[b]])
            plant.body_mass[b] *= s
            plant.body_inertia[b] *= s
    _add_payload(plant, sid, mp, cp, Ip)
    plant.dof_armature[:] = plant.dof_armature + P.armature
    for mm in (ctrl, plant):
        mujoco.mj_setConst(mm, mujoco.MjData(mm))
    return ctrl, plant


def friction(P, qd) -> np.ndarray:
    """τ_f = viscous·q̇ + coulomb·tanh(q̇/w) (nv,) [N·m]."""
    return P.viscous * qd + P.coulomb * np.tanh(qd / float(P.friction_width))


def friction_slope(P, qd) -> np.ndarray:
    """D_f = viscous + (coulomb/w)·(1 − tanh²(q̇/w)) (nv,) [N·m·s/rad]."""
    w = float(P.friction_width)
    return P.viscous + P.coulomb / w * (1.0 - np.tanh(qd / w) ** 2)


class Friction:
    """The plant's friction for one ``mj_step`` of ``model`` (the plant's copy; changed in
    place): ``qfrc = Friction(model, P)(q̇)`` sets ``dof_damping`` to the slope D_f (plus
    the model's own damping where its ``eulerdamp`` was on) and returns the applied joint
    torque that makes the step's explicit force −τ_f(q̇) (nv,) [N·m]: MuJoCo's Euler
    integrator puts −D q̇ in ``qfrc_passive`` and h·D into the matrix it solves, so
    (M + h·D_f) q̈ = u − τ_f(q̇) − b + applied. With ``eulerdamp`` off in the robot file
    its own damping stays explicit (added back here), as in the engines."""

    def __init__(self, model: mujoco.MjModel, P):
        off = int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        self.model, self.P = model, P
        self.base = model.dof_damping.copy()
        self.base_implicit = not int(model.opt.disableflags) & off
        model.opt.disableflags = int(model.opt.disableflags) & ~off

    def __call__(self, qd) -> np.ndarray:
        D = friction_slope(self.P, qd)
        if self.base_implicit:
            self.model.dof_damping[:] = self.base + D
            return D * qd - friction(self.P, qd)
        self.model.dof_damping[:] = D
        return (D - self.base) * qd - friction(self.P, qd)


class Sensor:
    """Encoder quantisation, white noise, and q̇ measured or from a filtered difference."""

    def __init__(self, P, noise: np.ndarray, dt: float):
        self.P, self.noise, self.dt = P, noise, dt
        self.q_prev = None
        self.v = None

    def __call__(self, i: int, q, qd):
        P = self.P
        x = q + float(P.q_noise) * self.noise[i, 0]
        step = float(P.q_step)
        q_m = step * np.round(x / step) if step > 0 else x
        fc = float(P.qd_filter_hz)
        if i == 0:
            raw, v_prev = np.zeros_like(q_m), np.zeros_like(q_m)
        else:
            raw, v_prev = (q_m - self.q_prev) / self.dt, self.v
        a = math.exp(-2.0 * math.pi * fc * self.dt)
        self.v = a * v_prev + (1.0 - a) * raw
        self.q_prev = q_m
        qd_m = self.v.copy() if fc > 0 else qd + float(P.qd_noise) * self.noise[i, 1]
        return q_m, qd_m


class Actuator:
    """Delay (a FIFO of commands), torque-rate limit and saturation."""

    def __init__(self, P, dt: float):
        self.P, self.dt = P, dt
        self.delay = int(round(float(P.delay)))
        self.history: list[np.ndarray] = []
        self.u_prev = None
        self.saturated = self.rate_limited = False

    def __call__(self, u_cmd):
        if not self.history:
            self.history = [u_cmd.copy()] * self.delay  # the arm was held by the first one
        self.history.append(u_cmd.copy())
        u_del = self.history.pop(0)
        if self.u_prev is None:
            self.u_prev = u_del
        step = self.P.tau_rate * self.dt
        u_r = np.minimum(np.maximum(u_del, self.u_prev - step), self.u_prev + step)
        u = np.minimum(np.maximum(u_r, -self.P.tau_max), self.P.tau_max)
        self.rate_limited = bool(np.any(u_r != u_del))
        self.saturated = bool(np.any(np.abs(u_r) > self.P.tau_max))
        self.u_prev = u
        return u
