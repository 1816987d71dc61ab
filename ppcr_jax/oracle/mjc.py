"""The closed loop of ``engine.rollout`` in plain numpy + MuJoCo C (no JAX, no MJX).

Two uses: the oracle that tests the MJX closed loop step by step, and the speed peer of
the benchmarks ("MuJoCo C stepping the same closed loop from a Python loop with a numpy
controller"). Everything the controller needs comes from MuJoCo C's own
functions, at the state at the start of each control period:

* ``mj_fwdPosition`` + ``mj_fwdVelocity``: kinematics, com, M, com velocities, RNE bias;
* p = ``d.site_xpos``; J = ``mj_jacSite`` (translational rows); M = ``mj_fullM``;
* C(q, q̇)·v by polarisation ¼[b(q, q̇ + v) − b(q, q̇ − v)] of the RNE bias
  b(q, w) = C(q, w)w + G(q) (``mj_comVel`` + ``mj_rne(m, d, 0, ·)`` at the modified
  velocity; exact, because b is quadratic in w with symmetric Christoffel coefficients);
* G = b(q, 0); J̇·v = ``mj_jacDot`` (with cvel at the real q̇) times v.

Then ``d.ctrl = u``, ``d.qfrc_applied = Jᵀ F_ext`` and ``mj_step`` (held for the period).
The law (27)-(28), the desired quintic and ρ(t) are re-implemented here in numpy, with
v̇_r in closed form, so that nothing is shared with ``core.law``/``engine`` but the ``Params``
container. The timing is the engine's: the state at the start of period i has t = i·dt; what is
recorded is that state and the control computed from it.

Units: m, s, N, N·m, rad. Shapes: nq = nv = nu (hinge arms), task space 3.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np

__all__ = [
    "CONTROLLERS",
    "MAX_JOINT_SPEED",
    "Oracle",
    "rollout",
    "steps_per_second",
]

# The divergence rule and controller names are the engine's (the data types are shared;
# the arithmetic is not).
from ..core.plant import noise_table  # noqa: E402
from ..core.strategy import STRATEGIES  # noqa: E402
from ..core.types import CONTROLLERS, FEEDFORWARDS, MAX_JOINT_SPEED  # noqa: E402
from . import plant as _plant  # noqa: E402

# ----------------------------------------------------------------- law, numpy re-write


def _quintic(t, p0, pf, T):
    """p_d, ṗ_d, p̈_d [m, m/s, m/s²], each (3,): p0 + (pf − p0)(10s³ − 15s⁴ + 6s⁵), s = t/T,
    held at pf after T (and at p0 before 0)."""
    T = max(T, 1e-12)
    s = min(max(t / T, 0.0), 1.0)
    dp = pf - p0
    pos = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    if 0.0 <= t <= T:
        vel = 30.0 * s * s * (1.0 - 2.0 * s + s * s) / T
        acc = 60.0 * s * (1.0 - 3.0 * s + 2.0 * s * s) / (T * T)
    else:
        vel = acc = 0.0
    return p0 + dp * pos, dp * vel, dp * acc


def _ramp(t, t0, T):
    """(S, Ṡ, S̈) of the smoothstep 10u³ − 15u⁴ + 6u⁵, u = (t − t0)/T, held at 0 before
    t0 (and while t0 = ∞) and at 1 after t0 + T."""
    if not t > t0:
        return 0.0, 0.0, 0.0
    u = (t - t0) / T
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    return (
        u**3 * (10.0 - 15.0 * u + 6.0 * u * u),
        30.0 * u * u * (1.0 - u) ** 2 / T,
        60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (T * T),
    )


def _ramp_area(t, t0, T):
    """∫_{t0}^{t} S dt' [s] of ``_ramp``: T(5u⁴/2 − 3u⁵ + u⁶) on the ramp, T/2 + (t − t0 − T)
    after it, 0 before."""
    if not t > t0:
        return 0.0
    u = (t - t0) / T
    if u >= 1.0:
        return 0.5 * T + (t - t0 - T)
    return T * u**4 * (2.5 - 3.0 * u + u * u)


class _Strategy:
    """Remark 5's post-impact strategy (``core.strategy``) re-written in scalar Python:
    the path's time τ(t) = t − ∫S_stop + ∫S_resume slows with σ = 1 − S_stop + S_resume,
    and ``retract`` backs p_d off along the path by d_r·(R_stop − R_resume)."""

    def __init__(self, name, sp, p0, pf, T, dt):
        self.name, self.dt = name, dt
        self.t_p, self.t_s, self.d_r, self.t_r, self.t_n = (
            float(sp.t_p),
            float(sp.t_s),
            float(sp.d_r),
            float(sp.t_r),
            float(sp.t_n),
        )
        self.p0, self.pf, self.T = p0, pf, T
        n = float(np.linalg.norm(pf - p0))
        self.u_hat = (pf - p0) / n if n > 0 else np.zeros(3)
        self.n_react = self.n_nominal = 0
        self.e2_prev = math.inf
        self.t_stop = self.t_resume = math.inf

    def desired(self, t):
        """p_d, ṗ_d, p̈_d at t [s]."""
        if self.t_stop == math.inf:
            return _quintic(t, self.p0, self.pf, self.T)
        Ts = self.t_s
        tau = t - _ramp_area(t, self.t_stop, Ts) + _ramp_area(t, self.t_resume, Ts)
        s1, ds1, _ = _ramp(t, self.t_stop, Ts)
        s2, ds2, _ = _ramp(t, self.t_resume, Ts)
        sigma, sigma_dot = 1.0 - s1 + s2, ds2 - ds1
        pos, vel, acc = _quintic(tau, self.p0, self.pf, self.T)
        pd, pd_dot, pd_ddot = pos, vel * sigma, acc * sigma * sigma + vel * sigma_dot
        if self.name == "retract":
            r1 = _ramp(t, self.t_stop + Ts, self.t_r)
            r2 = _ramp(t, self.t_resume, self.t_r)
            pd = pd - self.d_r * (r1[0] - r2[0]) * self.u_hat
            pd_dot = pd_dot - self.d_r * (r1[1] - r2[1]) * self.u_hat
            pd_ddot = pd_ddot - self.d_r * (r1[2] - r2[2]) * self.u_hat
        return pd, pd_dot, pd_ddot

    def update(self, t, react, e):
        """After the period at t whose mode was ``react`` (max |ξ_i| ≥ 1) and error e:
        the count runs while in reaction mode with ‖e‖ not receding."""
        dt = self.dt
        e2 = float(e @ e)
        self.n_react = self.n_react + 1 if react and e2 >= self.e2_prev else 0
        self.e2_prev = e2
        if self.t_stop == math.inf and self.n_react * dt >= self.t_p - 0.5 * dt:
            self.t_stop = t + dt
        done = self.t_stop + self.t_s + (self.t_r if self.name == "retract" else 0.0)
        if t >= done and self.t_resume == math.inf:
            self.n_nominal = 0 if react else self.n_nominal + 1
            if self.n_nominal * dt >= self.t_n - 0.5 * dt:
                self.t_resume = t + dt
        else:
            self.n_nominal = 0


def _rho_terms(t, rho0, rho_inf, l):
    """ρ [m], α = −ρ̇/ρ [1/s], α̇ [1/s²] of ρ(t) = (ρ0 − ρ∞)e^{−lt} + ρ∞ (3)."""
    a0 = (rho0 - rho_inf) * np.exp(-l * t)
    rho = a0 + rho_inf
    rd = -l * a0
    rdd = l * l * a0
    alpha = -rd / rho
    alpha_dot = -(rdd * rho - rd * rd) / (rho * rho)
    return rho, alpha, alpha_dot


def _h_sine(xi):
    """h(ξ) = (π/4) sin(πξ) for |ξ| < 1, 0 outside (13); and h'(ξ) = (π²/4) cos(πξ)."""
    inside = np.abs(xi) < 1.0
    x = np.clip(xi, -1.0, 1.0)
    h = np.where(inside, 0.25 * np.pi * np.sin(np.pi * x), 0.0)
    hp = np.where(inside, 0.25 * np.pi**2 * np.cos(np.pi * x), 0.0)
    return h, hp


def _vr(t, e, e_dot, pd_dot, pd_ddot, g):
    """v_r (27) and its closed-form time derivative, (3,) each [m/s, m/s²]:

    v_r = ṗ_d − (α + k_s) e − k h(ξ);
    v̇_r = p̈_d − α̇ e − (α + k_s) ė − k h'(ξ) ξ̇,  ξ = e/ρ,  ξ̇ = (ė + α e)/ρ.
    ``g`` = (k, k_s, rho0, rho_inf, l), numpy leaves scalar or (3,).
    """
    k, k_s, rho0, rho_inf, l = g
    rho, a, ad = _rho_terms(t, rho0, rho_inf, l)
    xi = e / rho
    h, hp = _h_sine(xi)
    vr = pd_dot - (a + k_s) * e - k * h
    xi_dot = (e_dot + a * e) / rho
    vr_dot = pd_ddot - ad * e - (a + k_s) * e_dot - k * hp * xi_dot
    return vr, vr_dot, rho


def _pinv(J, lam):
    """Damped pseudo-inverse J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹, (nv, 3)."""
    A = J @ J.T
    if lam != 0.0:
        A = A + (lam * lam) * np.eye(3)
    return np.linalg.solve(A, J).T


# --------------------------------------------------------------------- MuJoCo C oracle


def _np_params(params):
    """``core.types.Params`` (or anything of that shape) → the same NamedTuple of float64 numpy."""
    import jax  # only for tree_map over the NamedTuple; no JAX computation here

    return jax.tree_util.tree_map(lambda x: np.asarray(x, dtype=np.float64), params)


class Oracle:
    """MuJoCo C quantities of one model at one state, with preallocated buffers.

    Args:
      mj_model: MuJoCo C model (not modified).
      site: end-effector site name.
    Attributes: ``model``, ``data`` (an ``MjData`` owned by the oracle), ``sid``, ``bid``.
    """

    def __init__(self, mj_model: mujoco.MjModel, site: str = "ee"):
        self.model = mj_model
        self.data = mujoco.MjData(mj_model)
        sid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, site)
        if sid < 0:
            raise ValueError(f"site {site!r} not found in the model")
        self.sid = sid
        self.bid = int(mj_model.site_bodyid[sid])
        nv = mj_model.nv
        self._jacp = np.zeros((3, nv))
        self._jacd = np.zeros((3, nv))
        self._M = np.zeros((nv, nv))
        self._b = np.zeros(nv)

    # -- state-level quantities (valid after ``stages``) --------------------------------
    def set_state(self, q, qd):
        """Set qpos (nq,) [rad], qvel (nv,) [rad/s] and run ``stages``."""
        self.data.qpos[:] = q
        self.data.qvel[:] = qd
        self.stages()

    def stages(self):
        """Position and velocity stages of the forward pass at the current state."""
        mujoco.mj_fwdPosition(self.model, self.data)
        mujoco.mj_fwdVelocity(self.model, self.data)

    def site(self):
        """(p (3,) [m], J (3, nv)) of the site: ``site_xpos`` and ``mj_jacSite``."""
        mujoco.mj_jacSite(self.model, self.data, self._jacp, None, self.sid)
        return self.data.site_xpos[self.sid].copy(), self._jacp.copy()

    def mass(self):
        """M(q) (nv, nv) by ``mj_fullM``."""
        mujoco.mj_fullM(self.model, self.data, self._M)
        return self._M.copy()

    def jdot(self, v):
        """J̇(q, q̇)·v (3,) [m/s²] by ``mj_jacDot`` at the site point (cvel at the real q̇)."""
        d = self.data
        mujoco.mj_jacDot(self.model, d, self._jacd, None, d.site_xpos[self.sid], self.bid)
        return self._jacd @ v

    def bias(self, w):
        """RNE bias b(q, w) = C(q, w)w + G(q) (nv,) at an arbitrary velocity w.

        Sets qvel = w, ``mj_comVel``, ``mj_rne(flg_acc=0)``; call ``restore`` afterwards.
        """
        d = self.data
        d.qvel[:] = w
        mujoco.mj_comVel(self.model, d)
        mujoco.mj_rne(self.model, d, 0, self._b)
        return self._b.copy()

    def restore(self, qd):
        """Put back the real q̇ and its com velocities after ``bias`` calls."""
        self.data.qvel[:] = qd
        mujoco.mj_comVel(self.model, self.data)

    def coriolis(self, qd, v):
        """C(q, q̇)·v (nv,) by polarisation ¼[b(q, q̇ + v) − b(q, q̇ − v)] (restores q̇)."""
        c = 0.25 * (self.bias(qd + v) - self.bias(qd - v))
        self.restore(qd)
        return c

    def gravity(self, qd):
        """G(q) = b(q, 0) (nv,) (restores q̇)."""
        G = self.bias(np.zeros_like(qd))
        self.restore(qd)
        return G

    def terms(self, q, qd, v):
        """All the controller's terms at (q, q̇) for a velocity v, as a dict of numpy:
        p (3,), J (3, nv), M (nv, nv), c_qr (nv,) = C(q, q̇)v, G (nv,), jdot_v (3,)."""
        q, qd, v = (np.asarray(x, dtype=np.float64) for x in (q, qd, v))
        self.set_state(q, qd)
        p, J = self.site()
        M = self.mass()
        jd = self.jdot(v)
        c = self.coriolis(qd, v)
        G = self.gravity(qd)
        return dict(p=p, J=J, M=M, c_qr=c, G=G, jdot_v=jd)


def _external_force(t, p, P, surface=0.0):
    """Impact pulse + wall spring at time t [s] and site position p (3,) [m] → (3,) [N];
    ``surface`` [m] is how far the wall's surface has moved away along −normal."""
    imp, wall = P.impact, P.wall
    s = float(imp.steepness)
    mag = (
        0.5
        * float(imp.amplitude)
        * (math.tanh(s * (t - float(imp.t_on))) - math.tanh(s * (t - float(imp.t_off))))
    )
    F = mag * imp.direction
    if wall.t_on <= t < wall.t_off:
        depth = max(float(np.dot(wall.point - surface * wall.normal - p, wall.normal)), 0.0)
        F = F + wall.stiffness * depth * wall.normal
    return F


def _surface(state, F, t, t_contact, wall, h):
    """The body behind the wall over one physics step h [s] (semi-implicit Euler): it is
    pushed by the robot's force on it, m·s̈ = F·n (mass 0: fixed), and walks away at
    ``retreat_speed`` from ``retreat_delay`` after the first contact. state = (s, ṡ)."""
    s, sd = state
    mass = float(wall.mass)
    acc = float(np.dot(F, wall.normal)) / mass if mass > 0 else 0.0
    if t >= t_contact + float(wall.retreat_delay):
        sd = float(wall.retreat_speed)
    else:
        sd = sd + h * acc
    return s + h * sd, sd


def rollout(
    mj_model: mujoco.MjModel,
    params,
    n_steps: int,
    controller: str = "proposed",
    feedforward: str = "full",
    site: str = "ee",
    substeps: int = 1,
    dt: float | None = None,
    strategy: str = "none",
) -> dict[str, np.ndarray]:
    """Simulate the closed loop of ``engine.rollout`` with MuJoCo C and a numpy controller.

    Args:
      mj_model: MuJoCo C model (e.g. ``robots.get("arm3").load()``); not modified (copied when
        ``dt`` is given). The physics step is ``opt.timestep`` (or ``dt/substeps``).
      params: ``core.types.Params`` with unbatched leaves (JAX or numpy; read as float64).
      n_steps: number of control periods.
      controller: "proposed" (27)-(28), "impedance" (constant K_p = kp_high) or
        "switched" (kp_high → kp_low ``delay`` s after the first nonzero force); the
        impedance laws are those of ``engine.controllers``.
      feedforward: "full" (28) or "gravity" (u = −K_v s_q + g_scale·G).
      site: end-effector site name.
      substeps: physics steps per control period (control held; force re-evaluated).
      dt: control period [s]; default ``substeps·opt.timestep``.
      strategy: Remark 5's post-impact strategy, "none", "stop" or "retract" (with
        ``params.strategy``; ``core.strategy``), re-implemented here.
    Returns:
      dict of numpy arrays, leading axis n_steps, recorded at the start of each period:
      t (n,) [s]; p, pd, e, xi, rho, force (n, 3) [m, m, m, –, m, N]; u (n, nv) [N·m];
      q (n, nq) [rad]; qd (n, nv) [rad/s]; manip (n,) √det(JJᵀ); surface (n,) how far the
      wall's surface has moved away [m]; and ``diverged`` (bool
      scalar array: state went non-finite or |q̇| ≥ MAX_JOINT_SPEED, then frozen as the engine does).
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    if feedforward not in FEEDFORWARDS:
        raise ValueError(f"feedforward must be one of {FEEDFORWARDS}, got {feedforward!r}")
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
    if not (isinstance(n_steps, int) and n_steps > 0):
        raise ValueError(f"n_steps must be an int > 0, got n_steps = {n_steps}")
    if dt is not None:
        import copy

        mj_model = copy.copy(mj_model)
        mj_model.opt.timestep = float(dt) / int(substeps)
    P = _np_params(params)
    h = float(mj_model.opt.timestep)
    period = h * substeps
    perturbed = P.plant is not None
    if perturbed:
        # The controller reads its model at the measured state, the plant steps its own.
        sid = Oracle(mj_model, site).sid
        ctrl_model, plant_model = _plant.models(mj_model, P.plant, sid)
        ctrl, orc = Oracle(ctrl_model, site), Oracle(plant_model, site)
        seed = int(P.plant.seed)
        sensor = _plant.Sensor(P.plant, noise_table(seed, n_steps, mj_model.nv), period)
        actuator = _plant.Actuator(P.plant, period)
        friction = _plant.Friction(plant_model, P.plant)
        plant_log = {
            k: np.zeros(n_steps, bool) for k in ("saturated", "rate_limited", "over_speed")
        }
        plant_log["u_cmd"] = np.zeros((n_steps, mj_model.nv))
    else:
        orc = Oracle(mj_model, site)
        ctrl = orc
    m, d = orc.model, orc.data
    nv = m.nv
    if P.q0.shape != (m.nq,):
        raise ValueError(f"q0 must have shape ({m.nq},), got {P.q0.shape}")
    g = P.gains
    gains = (g.k, g.k_s, g.rho0, g.rho_inf, g.l)
    kv, g_scale, lam = P.kv, float(P.g_scale), float(P.damping)
    task = P.task
    p0, pf, T = task.p0, task.pf, float(task.duration)
    imp = P.impedance
    eye = np.eye(nv)
    path = None if strategy == "none" else _Strategy(strategy, P.strategy, p0, pf, T, period)

    out = {
        "t": np.zeros(n_steps),
        "p": np.zeros((n_steps, 3)),
        "pd": np.zeros((n_steps, 3)),
        "e": np.zeros((n_steps, 3)),
        "xi": np.zeros((n_steps, 3)),
        "rho": np.zeros((n_steps, 3)),
        "force": np.zeros((n_steps, 3)),
        "u": np.zeros((n_steps, nv)),
        "q": np.zeros((n_steps, m.nq)),
        "qd": np.zeros((n_steps, nv)),
        "manip": np.zeros(n_steps),
        "surface": np.zeros(n_steps),
    }
    mujoco.mj_resetData(m, d)
    d.qpos[:] = P.q0
    t_contact = np.inf
    diverged = False
    env = (0.0, 0.0)  # the wall's surface: (s [m], ṡ [m/s])

    for i in range(n_steps):
        t = i * period
        orc.stages()
        q, qd = d.qpos.copy(), d.qvel.copy()
        p, J = orc.site()
        p_true, J_true = p, J
        if perturbed:
            q_m, qd_m = sensor(i, q, qd)
            ctrl.set_state(q_m, qd_m)
            p, J = ctrl.site()
        else:
            qd_m = qd
        F = _external_force(t, p_true, P, env[0])
        if t_contact == np.inf and np.linalg.norm(F) > imp.contact_threshold:
            t_contact = t
        surface = env[0]
        env = _surface(env, F, t, t_contact, P.wall, h)
        if path is None:
            pd, pd_dot, pd_ddot = _quintic(t, p0, pf, T)
        else:
            pd, pd_dot, pd_ddot = path.desired(t)
        e = p - pd
        e_dot = J @ qd_m - pd_dot
        if controller == "proposed":
            vr, vr_dot, rho = _vr(t, e, e_dot, pd_dot, pd_ddot, gains)
            Jp = _pinv(J, lam)
            qr = Jp @ vr
            G = ctrl.gravity(qd_m)
            u = -kv * (qd_m - qr) + g_scale * G
            if feedforward == "full":
                qr_ddot = Jp @ (vr_dot - ctrl.jdot(qr))
                u = u + ctrl.mass() @ qr_ddot + ctrl.coriolis(qd_m, qr)
        else:
            if controller == "impedance" or t < t_contact + imp.delay:
                kp = float(imp.kp_high)
            else:
                kp = float(imp.kp_low)
            rho = _rho_terms(t, g.rho0, g.rho_inf, g.l)[0]
            bias = ctrl.data.qfrc_bias.copy()  # b(q, q̇) of the controller's model
            M = ctrl.mass()
            Minv_JT = np.linalg.solve(M, J.T)
            lam_inv = J @ Minv_JT
            w, V = np.linalg.eigh(0.5 * (lam_inv + lam_inv.T))
            Lam = (V / w) @ V.T
            Lam_half = (V / np.sqrt(w)) @ V.T
            Kd = 2.0 * imp.zeta * np.sqrt(kp) * Lam_half
            f = Lam @ (pd_ddot - ctrl.jdot(qd_m)) + Kd @ (-e_dot) + kp * (-e)
            G = ctrl.gravity(qd_m)
            u = J.T @ f + bias - (1.0 - g_scale) * G
            Jbar = Minv_JT @ Lam
            u = u - (eye - J.T @ Jbar.T) @ (kv * qd_m)
        rho = rho * np.ones(3)
        if path is not None:
            path.update(t, bool(np.max(np.abs(e / rho)) >= 1.0), e)
        out["t"][i] = t
        out["p"][i] = p
        out["pd"][i] = pd
        out["e"][i] = e
        out["xi"][i] = e / rho
        out["rho"][i] = rho
        out["force"][i] = F
        out["u"][i] = u
        out["q"][i] = q
        out["qd"][i] = qd
        out["manip"][i] = np.sqrt(max(np.linalg.det(J @ J.T), 0.0))
        out["surface"][i] = surface

        if perturbed:
            plant_log["u_cmd"][i] = u
            u = actuator(u)
            plant_log["saturated"][i] = actuator.saturated
            plant_log["rate_limited"][i] = actuator.rate_limited
            plant_log["over_speed"][i] = bool(np.any(np.abs(qd) > P.plant.speed_limit))
            out["u"][i] = u

        def tau_f(v):  # the friction's part of qfrc_applied (``_plant.Friction``)
            return friction(v) if perturbed else 0.0

        d.ctrl[:] = u
        d.qfrc_applied[:] = J_true.T @ F + tau_f(d.qvel)
        mujoco.mj_step(m, d)
        for j in range(1, substeps):
            tj = t + j * h
            orc.stages()
            pj, Jj = orc.site()
            Fj = _external_force(tj, pj, P, env[0])
            env = _surface(env, Fj, tj, t_contact, P.wall, h)
            d.qfrc_applied[:] = Jj.T @ Fj + tau_f(d.qvel)
            mujoco.mj_step(m, d)
        # (NaN compares False, so the max test also catches a non-finite q̇.)
        ok = not diverged and np.abs(d.qvel).max() < MAX_JOINT_SPEED and np.isfinite(d.qpos).all()
        if not ok:  # frozen at the last good state, like the engine
            diverged = True
            d.qpos[:] = q
            d.qvel[:] = qd
    out["diverged"] = np.asarray(diverged)
    if perturbed:
        out.update(plant_log)
    return out


def steps_per_second(
    mj_model: mujoco.MjModel, params, n_steps: int = 3000, repeats: int = 3, **kwargs
) -> float:
    """Best-of-``repeats`` control periods per second of ``rollout`` (wall clock)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        rollout(mj_model, params, n_steps, **kwargs)
        best = min(best, time.perf_counter() - t0)
    return n_steps / best
