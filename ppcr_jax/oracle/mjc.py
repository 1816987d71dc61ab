"""The closed loop of ``engine.rollout`` in plain numpy + MuJoCo C (no MJX).

Two uses: the oracle that tests the MJX closed loop step by step, and the speed peer of
the benchmarks ("MuJoCo C stepping the same closed loop from a Python loop with a numpy
controller"). The controller is the project's one numpy controller,
``control.NumpyController`` (the deployed one: law (27)-(28) or the impedance baselines,
Remark 5's timer, everything from MuJoCo C's own functions at the measured state); this
module is the plant around it, its own:

* ``Oracle``: MuJoCo C quantities of one model at one state (p, J, M, C·v, G, J̇·v), for
  the tests of the engines' terms and the plant's site and Jacobian in the loop;
* the external force (the impact pulse and the wall's spring, the moving body behind the
  wall) and, with ``Params.plant``, the perturbed plant of ``oracle.plant`` (its models,
  sensor, actuator and friction);
* ``d.ctrl = u``, ``d.qfrc_applied = Jᵀ F_ext`` and ``mj_step`` (held for the period);
  with ``Impact.point``/``Impact.torque`` (a pulse off the hand's centre, a torque pulse)
  the whole wrench at the site: J_pᵀF + J_rᵀτ, τ = r × F_imp + profile·torque, r =
  R_e·point (the site frame's offset in the world).

The pose task (``task="pose"``, ``Params.rot``) and the posture term (``Params.posture``)
are the controller's (``control.pose``); the records e, ξ, ρ then have 6 entries.

Nothing is shared with ``core.law``/``engine`` but the ``Params`` container and the noise
draws. The timing is the engine's: the state at the start of period i has t = i·dt; what is
recorded is that state and the control computed from it.

Units: m, s, N, N·m, rad. Shapes: nq = nv = nu (hinge arms), task space 3 (6: "pose").
"""

from __future__ import annotations

import copy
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
from ..control import NumpyController, params_arguments  # noqa: E402
from ..control.path import quintic  # noqa: E402
from ..core.plant import noise_table  # noqa: E402
from ..core.strategy import STRATEGIES  # noqa: E402
from ..core.types import (  # noqa: E402
    CONTROLLERS,
    FEEDFORWARDS,
    MAX_JOINT_SPEED,
    TASKS,
    Config,
    validate_pose,
)
from . import plant as _plant  # noqa: E402


def _quintic(t, p0, pf, T):
    """p_d, ṗ_d, p̈_d [m, m/s, m/s²], each (3,): p0 + (pf − p0)(10s³ − 15s⁴ + 6s⁵), s = t/T,
    held at pf after T (and at p0 before 0) (``control.path.quintic``)."""
    s, sd, sdd = quintic(t, max(T, 1e-12))
    dp = pf - p0
    return p0 + dp * s, dp * sd, dp * sdd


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
        self._jacr = np.zeros((3, nv))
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

    def rotation(self):
        """(R_e (3, 3), J_r (3, nv)) of the site: ``site_xmat`` and ``mj_jacSite``'s jacr."""
        d = self.data
        mujoco.mj_jacSite(self.model, d, None, self._jacr, self.sid)
        return d.site_xmat[self.sid].reshape(3, 3).copy(), self._jacr.copy()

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


def _impact_torque(t, R, imp):
    """τ (3,) [N·m] of the impact about the site at t [s]: r × F_imp + profile·torque, with
    r = R_e·``imp.point`` (R = R_e (3, 3)) and F_imp the pulse alone (the wall acts at the
    site); ``Impact.point``/``torque`` None count as zero."""
    s = float(imp.steepness)
    profile = 0.5 * (math.tanh(s * (t - float(imp.t_on))) - math.tanh(s * (t - float(imp.t_off))))
    tau = np.zeros(3)
    if imp.point is not None:
        tau += np.cross(R @ imp.point, float(imp.amplitude) * profile * imp.direction)
    if imp.torque is not None:
        tau += profile * imp.torque
    return tau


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


class _Plant:
    """The oracle's plant for one rollout: the MuJoCo C model and data (an ``Oracle``), the
    wall's body and, with ``Params.plant``, ``oracle.plant``'s perturbed models, sensor,
    actuator and friction. ``ctrl_model`` is the model the controller reads; ``log`` the
    plant's records (empty without a plant)."""

    def __init__(self, mj_model, P, site, n_steps, substeps):
        self.P, self.substeps = P, int(substeps)
        self.h = float(mj_model.opt.timestep)
        self.period = self.h * substeps
        self.perturbed = P.plant is not None
        self.log = {}
        if self.perturbed:
            # The controller reads its model at the measured state, the plant steps its own.
            sid = Oracle(mj_model, site).sid
            self.ctrl_model, plant_model = _plant.models(mj_model, P.plant, sid)
            self.orc = Oracle(plant_model, site)
            noise = noise_table(int(P.plant.seed), n_steps, mj_model.nv)
            self.sensor = _plant.Sensor(P.plant, noise, self.period)
            self.actuator = _plant.Actuator(P.plant, self.period)
            self.friction = _plant.Friction(plant_model, P.plant)
            for k in ("saturated", "rate_limited", "over_speed"):
                self.log[k] = np.zeros(n_steps, bool)
            self.log["u_cmd"] = np.zeros((n_steps, mj_model.nv))
        else:
            self.ctrl_model, self.orc = mj_model, Oracle(mj_model, site)
        m, d = self.orc.model, self.orc.data
        if P.q0.shape != (m.nq,):
            raise ValueError(f"q0 must have shape ({m.nq},), got {P.q0.shape}")
        mujoco.mj_resetData(m, d)
        d.qpos[:] = P.q0
        self.t_contact, self.diverged = math.inf, False
        self.env = (0.0, 0.0)  # the wall's surface: (s [m], ṡ [m/s])
        # the impact's torque about the site (``Impact.point``/``torque``), at R_e and J_r
        self.wrench = P.impact.point is not None or P.impact.torque is not None

    def state(self):
        """(q (nq,), q̇ (nv,), p (3,), J (3, nv)) of the plant at the start of a period."""
        self.orc.stages()
        d = self.orc.data
        p, J = self.orc.site()
        if self.wrench:
            self.R, self.Jr = self.orc.rotation()
        return d.qpos.copy(), d.qvel.copy(), p, J

    def _applied(self, t, J, F):
        """J_pᵀF (+ J_rᵀτ of ``_impact_torque`` at the last read R_e, J_r) (nv,) [N·m]."""
        qfrc = J.T @ F
        if self.wrench:
            qfrc = qfrc + self.Jr.T @ _impact_torque(t, self.R, self.P.impact)
        return qfrc

    def measure(self, i, q, qd):
        """What the controller reads in period i: the sensor's (q, q̇), or the true state."""
        return self.sensor(i, q, qd) if self.perturbed else (q, qd)

    def force(self, t, p):
        """F_ext (3,) [N] at t [s] on the site at p, the first contact recorded and the
        wall's body moved one physics step; and the surface's offset before it [m]."""
        P = self.P
        F = _external_force(t, p, P, self.env[0])
        if self.t_contact == math.inf and np.linalg.norm(F) > P.impedance.contact_threshold:
            self.t_contact = t
        surface = self.env[0]
        self.env = _surface(self.env, F, t, self.t_contact, P.wall, self.h)
        return F, surface

    def actuate(self, i, u, qd):
        """The torque that reaches the joints (nv,) [N·m]: u, or (with a plant) the
        actuator's delayed, rate-limited and saturated u, logged."""
        if not self.perturbed:
            return u
        log, act = self.log, self.actuator
        log["u_cmd"][i] = u
        u = act(u)
        log["saturated"][i], log["rate_limited"][i] = act.saturated, act.rate_limited
        log["over_speed"][i] = bool(np.any(np.abs(qd) > self.P.plant.speed_limit))
        return u

    def _friction(self):
        """The friction's part of qfrc_applied at the current q̇ (``oracle.plant.Friction``)."""
        return self.friction(self.orc.data.qvel) if self.perturbed else 0.0

    def advance(self, t, u, J, F):
        """u held over the period from t: ``substeps`` mj_steps, Jᵀ F_ext (and J_rᵀτ)
        applied (the force re-evaluated at each later physics step)."""
        m, d = self.orc.model, self.orc.data
        d.ctrl[:] = u
        d.qfrc_applied[:] = self._applied(t, J, F) + self._friction()
        mujoco.mj_step(m, d)
        for j in range(1, self.substeps):
            tj = t + j * self.h
            self.orc.stages()
            pj, Jj = self.orc.site()
            if self.wrench:
                self.R, self.Jr = self.orc.rotation()
            Fj = _external_force(tj, pj, self.P, self.env[0])
            self.env = _surface(self.env, Fj, tj, self.t_contact, self.P.wall, self.h)
            d.qfrc_applied[:] = self._applied(tj, Jj, Fj) + self._friction()
            mujoco.mj_step(m, d)

    def check(self, q, qd):
        """Divergence (non-finite, or |q̇| ≥ MAX_JOINT_SPEED): frozen at the period's start
        (q, q̇) from then on, like the engine."""
        d = self.orc.data
        # (NaN compares False, so the max test also catches a non-finite q̇.)
        ok = np.abs(d.qvel).max() < MAX_JOINT_SPEED and np.isfinite(d.qpos).all()
        if self.diverged or not ok:
            self.diverged = True
            d.qpos[:] = q
            d.qvel[:] = qd


def _check_choices(controller, feedforward, strategy, n_steps, task):
    """The rollout's names and its number of periods, or a ValueError."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {controller!r}")
    if feedforward not in FEEDFORWARDS:
        raise ValueError(f"feedforward must be one of {FEEDFORWARDS}, got {feedforward!r}")
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
    if not (isinstance(n_steps, int) and n_steps > 0):
        raise ValueError(f"n_steps must be an int > 0, got n_steps = {n_steps}")


def _with_period(mj_model, dt, substeps):
    """The model, or (``dt`` [s] given) a copy whose physics step is dt/substeps."""
    if dt is None:
        return mj_model
    mj_model = copy.copy(mj_model)
    mj_model.opt.timestep = float(dt) / int(substeps)
    return mj_model


def _controller(plant, site, P, controller, feedforward, strategy):
    """The numpy controller on the controller's model with the Params' gains, no output
    limits (the plant's actuator has its own)."""
    return NumpyController(
        plant.ctrl_model,
        site,
        dt=plant.period,
        feedforward=feedforward,
        strategy=strategy,
        law=controller,
        **params_arguments(P),
    )


def _records(n, nq, nv, ne):
    """The rollout's records, zeros with leading axis n (e, ξ, ρ: ne task axes)."""
    out = {k: np.zeros((n, 3)) for k in ("p", "pd", "force")}
    out.update({k: np.zeros((n, ne)) for k in ("e", "xi", "rho")})
    out.update(t=np.zeros(n), u=np.zeros((n, nv)), q=np.zeros((n, nq)), qd=np.zeros((n, nv)))
    out.update(manip=np.zeros(n), surface=np.zeros(n))
    return out


def _record(out, i, t, ctrl, F, q, qd, surface):
    """Period i's row of every record but u: the state and what the controller read."""
    J = ctrl.J
    out["t"][i], out["force"][i], out["q"][i], out["qd"][i] = t, F, q, qd
    out["p"][i], out["pd"][i], out["e"][i] = ctrl.p, ctrl.pd, ctrl.e
    out["xi"][i], out["rho"][i] = ctrl.xi, ctrl.rho
    out["manip"][i] = np.sqrt(max(np.linalg.det(J @ J.T), 0.0))
    out["surface"][i] = surface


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
    task: str = "position",
) -> dict[str, np.ndarray]:
    """Simulate the closed loop of ``engine.rollout`` with MuJoCo C and the numpy controller.

    Args:
      mj_model: MuJoCo C model (e.g. ``robots.get("arm3").load()``); not modified (copied when
        ``dt`` is given). The physics step is ``opt.timestep`` (or ``dt/substeps``).
      params: ``core.types.Params`` with unbatched leaves (JAX or numpy; read as float64).
      n_steps: number of control periods.
      controller: "proposed" (27)-(28), "impedance" (constant K_p = kp_high) or
        "switched" (kp_high → kp_low ``impedance.delay`` s after the first contact,
        ‖F‖ > contact_threshold); the laws of ``engine.controllers``.
      feedforward: "full" (28) or "gravity" (u = −K_v s_q + g_scale·G).
      site: end-effector site name.
      substeps: physics steps per control period (control held; force re-evaluated).
      dt: control period [s]; default ``substeps·opt.timestep``.
      strategy: Remark 5's post-impact strategy, "none", "stop" or "retract" (with
        ``params.strategy``; ``core.strategy``).
      task: "position" (the paper's) or "pose" (with ``params.rot``; ``Config.task``);
        ``params.posture`` adds the posture term to either (``core.types.validate_pose``).
    Returns:
      dict of numpy arrays, leading axis n_steps, recorded at the start of each period:
      t (n,) [s]; p, pd, e, xi, rho, force (n, 3) [m, m, m, –, m, N] (e, xi, rho (n, 6)
      for "pose": [x, y, z, rx, ry, rz], m and rad); u (n, nv) [N·m];
      q (n, nq) [rad]; qd (n, nv) [rad/s]; manip (n,) √det(JJᵀ); surface (n,) how far the
      wall's surface has moved away [m]; and ``diverged`` (bool
      scalar array: state went non-finite or |q̇| ≥ MAX_JOINT_SPEED, then frozen as the engine
      does). With ``params.plant``: also u_cmd (n, nv) [N·m] (u is what reached the
      joints) and the flags saturated, rate_limited, over_speed (n,).
    """
    _check_choices(controller, feedforward, strategy, n_steps, task)
    mj_model = _with_period(mj_model, dt, substeps)
    P = _np_params(params)
    validate_pose(P, Config(n_steps=n_steps, task=task), int(mj_model.nv))
    plant = _Plant(mj_model, P, site, n_steps, substeps)
    ctrl = _controller(plant, site, P, controller, feedforward, strategy)
    out = _records(n_steps, plant.orc.model.nq, plant.orc.model.nv, ctrl.rows)
    for i in range(n_steps):
        t = i * plant.period
        q, qd, p_true, J_true = plant.state()
        q_m, qd_m = plant.measure(i, q, qd)
        F, surface = plant.force(t, p_true)
        u = ctrl.step(t, q_m, qd_m, F)
        _record(out, i, t, ctrl, F, q, qd, surface)
        out["u"][i] = u = plant.actuate(i, u, qd)
        plant.advance(t, u, J_true, F)
        plant.check(q, qd)
    out["diverged"] = np.asarray(plant.diverged)
    out.update(plant.log)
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
