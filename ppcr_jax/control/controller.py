"""The numpy controller on MuJoCo C: law (27)-(28) and the impedance baselines at the
control rate, for one ``MjModel`` and fixed gains.

``NumpyController.step(t, q, dq, f_ext) -> tau`` is the one numpy implementation of the
closed loop's controller: ``deploy.Controller`` (the robot file's model, limits and
defaults; what a 1 kHz loop next to the robot calls) is this class, and the MuJoCo C
oracle (``oracle.mjc.rollout``) drives it at each control period against its own plant.
The equations are ``engine.controllers``' (the JAX rollout is its test:
``tests/test_deploy.py`` ≤ 1e-9 m, ``tests/test_oracles*.py`` ≤ 1e-6 m).

``law`` picks ``engine.controllers``' law: "proposed" (27)-(28), "impedance" (the force-free
impedance M_d = Λ(q), K_d = 2ζ√K_p Λ^½, K_p = kp_high, null-space damping K_v) or
"switched" (K_p → kp_low ``switch_delay_s`` seconds after the first contact; the detector
reads the ``f_ext`` passed to ``step``: ‖f_ext‖ > contact_threshold, the ideal detector of
the simulator). Λ = (J M⁻¹ Jᵀ)⁻¹ from MuJoCo's own LDLᵀ factor of M (``mj_factorM`` +
``mj_solveM`` on J's rows), the closed-form 3×3 inverse, and Λ^½ in closed form
(``mat3.sqrtm3``), so no LAPACK call and no per-step array.

Dynamics, per step: ``mj_kinematics`` + ``mj_comPos`` + ``mj_crb`` (``mj_fwdPosition``
without collision), p = site_xpos, J = ``mj_jacSite``, M = ``mj_fullM``, and the bias terms
by MuJoCo's RNE at three velocities — G = b(q, 0), C(q, q̇)q̇_r by polarisation
¼[b(q, q̇ + q̇_r) − b(q, q̇ − q̇_r)] (b(q, w) = C(q, w)w + G is quadratic in w with
symmetric Christoffel coefficients, so this is exact) — and J̇q̇_r by ``mj_jacDot`` at the
measured q̇. Every array is allocated once in ``__init__``; the damped pseudo-inverse
J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ is a closed-form 3×3 Cholesky solve on J's rows (``mat3.cho_solve3``,
the engine's order of operations; backward stable near a singular pose).

Output stage: with ``tau_rate`` the command is rate-limited to τ_rate·dt per period, with
``tau_max`` saturated at ±τ_max; the flags of the last step are ``saturated`` /
``rate_limited``. A non-finite q or q̇ returns the hold command — g_scale·G at the last
finite measurement, no motion asked — and sets ``fault`` (it never raises inside a
real-time callback).

Remark 5's post-impact strategy (``strategy`` "stop" | "retract", the leaves of
``core.strategy``): the timer (consecutive periods in reaction mode with a non-receding
‖e‖) and the closed-form time scaling τ(t), σ(t) and retraction, as scalars along the
path's direction (the retraction runs along it too), for every law.

The pose task (``task_kind="pose"``: e = [p − p_d; log(R_e R_dᵀ)∨], one funnel per axis,
ω_r = J_l(φ)ν_r,o, the 6×n J = [J_p; J_r]) and the null-space posture term (``k_n``,
``q_n``; either task) run ``control.pose.Reference``: the same (27) per axis, q̇_r by
Cholesky solves with JJᵀ + λ²I and q̈_r its exact total derivative along (q̇, 1) (derived
there). Without them (``task_kind="position"``, no posture) the paper's path above runs,
its numbers unchanged.

After each ``step``: ``p`` (3,) the site position, ``pd`` (3,) p_d(t), ``e`` p − p_d
(3,; for "pose" (6,): [x, y, z, rx, ry, rz] [m, rad]), ``xi`` e/ρ (as ``e``), ``rho`` ρ(t)
[m] (a float; an array as ``e`` on the pose/posture path), ``J`` (3, nv) J_p and ``Jr``
(3, nv) J_r (pose) at the measured q; ``qr``, ``qrdd`` q̇_r, q̈_r (nv,) (q̈_r with the
full feed-forward).

Imports numpy, mujoco and math only (no JAX; ``lint-imports`` holds it).
Units: s, m, rad, N, N·m. Shapes: nv joints (hinges, nq = nv), task space 3 (6: "pose").
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from .. import names
from .mat3 import cho_solve3, inv3, sqrtm3
from .path import quintic, ramp, ramp_area
from .pose import Reference
from .pose import rot_gains as _rot_gains

__all__ = [
    "GAINS",
    "IMPEDANCE_FIELDS",
    "LAWS",
    "LEAVES",
    "NumpyController",
    "params_arguments",
]

# The laws of ``engine.controllers.REGISTRY`` (``core.types.CONTROLLERS``).
LAWS = names.CONTROLLERS
# The proposed law's gains, as a gains file names them.
GAINS = ("k", "ks", "rho0", "rho_inf", "l")
# ``core.types.Impedance``'s fields, in its order ("delay": the switch's delay [s]).
IMPEDANCE_FIELDS = ("kp_high", "kp_low", "delay", "zeta", "contact_threshold")
# ``core.strategy.Strategy``' leaves [s, s, m, s, s].
LEAVES = ("t_p", "t_s", "d_r", "t_r", "t_n")


def _gains_dict(g, cast) -> dict:
    """A ``law.Gains`` as {k, ks, rho0, rho_inf, l} (``GAINS``), each leaf cast."""
    values = (g.k, g.k_s, g.rho0, g.rho_inf, g.l)
    return {k: cast(v) for k, v in zip(GAINS, values, strict=True)}


def _pose_arguments(params) -> dict:
    """task_kind, rot_gains, rd, k_n and q_n of ``Params.rot`` / ``Params.posture``: task
    "pose" exactly when ``Params.rot`` is given (``core.types.validate_pose``'s rule)."""
    rot = getattr(params, "rot", None)
    posture = getattr(params, "posture", None)
    return dict(
        task_kind="position" if rot is None else "pose",
        rot_gains=None if rot is None else _gains_dict(rot.gains, lambda v: np.asarray(v, float)),
        rd=None if rot is None else np.asarray(rot.rd, float),
        k_n=None if posture is None else float(posture.k_n),
        q_n=None if posture is None else np.asarray(posture.q_n, float),
    )


def params_arguments(params) -> dict:
    """The constructor's gains, kv, task, damping, g_scale, leaves, impedance and the pose
    task's and posture's arguments (``task_kind``, ``rot_gains``, ``rd``, ``k_n``, ``q_n``:
    "pose" iff ``Params.rot`` is not None) of an unbatched ``core.types.Params`` (JAX or
    numpy leaves, read as floats)."""
    gains = _gains_dict(params.gains, float)
    tk = params.task
    sp = params.strategy
    return dict(
        gains=gains,
        kv=np.asarray(params.kv, float),
        task=(np.asarray(tk.p0, float), np.asarray(tk.pf, float), float(tk.duration)),
        damping=float(params.damping),
        g_scale=float(params.g_scale),
        leaves=None if sp is None else {f: float(getattr(sp, f)) for f in sp._fields},
        impedance={f: float(getattr(params.impedance, f)) for f in IMPEDANCE_FIELDS},
        **_pose_arguments(params),
    )


def _choice(what: str, value: str, allowed) -> str:
    """``value`` if it is one of ``allowed``, else a ValueError naming them."""
    if value not in allowed:
        raise ValueError(f"{what} must be one of {', '.join(allowed)}, got {value!r}")
    return value


def _limit_array(values, nv):
    """A per-joint limit (nv,) [N·m or N·m/s], or None where it is not applied."""
    return None if values is None else np.broadcast_to(np.asarray(values, float), (nv,)).copy()


class NumpyController:
    """The proposed law (27)-(28), or an impedance baseline, on one MuJoCo model.

    Args:
      model: the controller's ``MjModel`` (not modified; the controller owns an MjData).
      site: the end-effector site's name.
      gains: {"k" [m/s], "ks" [1/s], "rho0" [m], "rho_inf" [m], "l" [1/s]} (``GAINS``).
      kv: K_v's diagonal (nv,) [N·m·s/rad].
      task: (p0 (3,), pf (3,), duration [s]): the paper's quintic p_d(t); p0 = pf holds.
      dt: the control period [s] (the rate limit's and the strategy timer's period).
      feedforward: "full" (28) or "gravity" (u = −K_v s_q + g_scale·G).
      damping: λ of the damped pseudo-inverse [m]; g_scale: the gravity model's scale.
      tau_max, tau_rate: per-joint torque [N·m] and torque-rate [N·m/s] limits, scalar or
        (nv,); None applies none.
      strategy: Remark 5's "none" | "stop" | "retract"; leaves: its {t_p, t_s, d_r, t_r,
        t_n} (``LEAVES``), all needed unless "none".
      law: "proposed" | "impedance" | "switched" (``LAWS``).
      impedance: the baselines' {kp_high, kp_low [N/m], delay [s], zeta, contact_threshold
        [N]} (``IMPEDANCE_FIELDS``), all needed unless "proposed"; the switch's delay is
        the attribute ``switch_delay_s`` (seconds, where every other ``delay`` of the
        project counts control periods).
      task_kind: "position" (the paper's 3-D task) | "pose" (6-D: position and the
        rotation vector of R_e R_dᵀ; the proposed law, nv ≥ 6; ``control.pose``).
      rot_gains: the rotation axes' {"k" [rad/s], "ks" [1/s], "rho0" [rad], "rho_inf"
        [rad], "l" [1/s]}, each one value or three (per axis); rd: R_d (3, 3). Both needed
        for "pose", both None for "position" (``Params.rot``).
      k_n [1/s], q_n (nv,) [rad]: the posture term q̇_r += (I − J⁺J)k_n(q_n − q) (both or
        neither; None: no term, the paper's program; ``Params.posture``).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site: str,
        gains: dict,
        kv,
        task,
        dt: float,
        feedforward: str = "full",
        damping: float = 0.0,
        g_scale: float = 1.0,
        tau_max=None,
        tau_rate=None,
        strategy: str = "none",
        leaves: dict | None = None,
        law: str = "proposed",
        impedance: dict | None = None,
        task_kind: str = "position",
        rot_gains: dict | None = None,
        rd=None,
        k_n: float | None = None,
        q_n=None,
    ):
        self._set_choices(law, feedforward, strategy, dt)
        self._set_model(model, site)
        self._set_gains(gains, kv, damping, g_scale)
        self._set_task(task)
        self.tau_max = _limit_array(tau_max, self.nv)
        self.tau_rate = _limit_array(tau_rate, self.nv)
        rot = self._check_pose(task_kind, rot_gains, rd, k_n, q_n)
        self._allocate(self.nv)
        self._set_impedance(impedance)
        self._set_strategy(leaves)
        general = self.pose or k_n is not None
        self.ref = Reference(self, self.pose, rot, rd, k_n, q_n) if general else None

    # ----------------------------------------------------------------- construction
    def _set_choices(self, law, feedforward, strategy, dt):
        """Check and keep the law, feed-forward, strategy and period."""
        self.law = _choice("law", law, LAWS)
        self.full = _choice("feedforward", feedforward, names.FEEDFORWARDS) == "full"
        self.strategy = _choice("strategy", strategy, names.STRATEGIES)
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a period > 0 s, got {dt}")
        self.dt = float(dt)

    def _set_model(self, model, site):
        """The model, its own MjData, nv and the site's id."""
        self.m = model
        self.d = mujoco.MjData(model)
        self.nv = int(model.nv)
        self.sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        if self.sid < 0:
            raise ValueError(f"site {site!r} not found in the model")

    def _set_gains(self, gains, kv, damping, g_scale):
        """The law's gains, K_v (nv,), λ² and g_scale as floats."""
        missing = [k for k in GAINS if k not in gains]
        if missing:
            raise ValueError(f"gains: missing {', '.join(missing)}")
        self.k, self.ks, self.rho0, self.rho_inf, self.l = (float(gains[k]) for k in GAINS)
        self.kv = np.asarray(kv, dtype=float).reshape(-1)
        if self.kv.shape != (self.nv,):
            raise ValueError(f"kv must have {self.nv} values (one per joint), got {self.kv.size}")
        self.lam2, self.g_scale = float(damping) ** 2, float(g_scale)

    def _set_task(self, task):
        """The quintic's start p0 (3,), its displacement dp (3,) and duration T [s]."""
        p0, pf, T = task
        self.p0, self.dp = np.asarray(p0, float), np.asarray(pf, float) - np.asarray(p0, float)
        self.T = max(float(T), 1e-12)

    def _check_pose(self, task_kind, rot_gains, rd, k_n, q_n):
        """Check the task kind, the rotation gains, R_d and the posture term; keep ``pose``
        and ``rows`` (task rows: 6 or 3); return the rotation gains as
        ``pose.rot_gains`` gives them (None for "position")."""
        self.pose = _choice("task_kind", task_kind, names.TASKS) == "pose"
        self.rows = 6 if self.pose else 3
        if (k_n is None) != (q_n is None):
            raise ValueError("the posture term needs both k_n [1/s] and q_n (nv,) [rad]")
        if k_n is not None:
            kn, qn = float(k_n), np.asarray(q_n, float)
            if not (math.isfinite(kn) and kn >= 0):
                raise ValueError(f"k_n must be finite and >= 0 [1/s], got {k_n}")
            if qn.shape != (self.nv,) or not np.all(np.isfinite(qn)):
                raise ValueError(f"q_n must be {self.nv} finite joint angles [rad], got {qn}")
        if not self.pose:
            if rot_gains is not None or rd is not None:
                raise ValueError("rot_gains and rd (Params.rot) are read by task 'pose' only")
            return None
        if self.law != "proposed":
            raise ValueError(f"task 'pose' runs law 'proposed' only, got law {self.law!r}")
        if self.nv < 6:
            raise ValueError(
                f"task 'pose' needs an arm with at least 6 joints (a 6-D task), this model "
                f"has nv = {self.nv}: use task 'position'"
            )
        if rot_gains is None or rd is None:
            raise ValueError("task 'pose' needs rot_gains and rd (Params.rot)")
        R = np.asarray(rd, float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise ValueError(f"rd must be a finite (3, 3) rotation matrix, got shape {R.shape}")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) <= 0:
            raise ValueError("rd must be a rotation matrix (RᵀR = I, det R = +1)")
        return _rot_gains(rot_gains)

    def _allocate(self, nv):
        """Every work array of ``step``, once."""
        # [J_p; J_r] and their rates; J, Jd are J_p's and J̇_p's rows (views)
        self.J6, self.Jd6 = np.zeros((6, nv)), np.zeros((6, nv))
        self.J, self.Jd, self.JMi = self.J6[:3], self.Jd6[:3], np.zeros((3, nv))
        self.Jr = self.J6[3:]
        self.JT = self.J.T  # a view of J's buffer (J is written in place)
        self.M, self.JpT = np.zeros((nv, nv)), np.zeros((3, nv))
        self.Jp = self.JpT.T  # J⁺ (nv, 3), a view of the solve's (3, nv) output
        self.A = np.zeros((3, 3))
        self.Lam, self.Lam_half = np.zeros((3, 3)), np.zeros((3, 3))
        self.A2, self.A3 = np.zeros((3, 3)), np.zeros((3, 3))
        self.G, self.zero, self.w = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        self.b1, self.b2 = np.zeros(nv), np.zeros(nv)
        self.qr, self.qrdd, self.u = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        self.edot, self.tmp3, self.f, self.tmp3b = (np.zeros(3) for _ in range(4))
        self.vr, self.vrd, self.pd = (np.zeros(3) for _ in range(3))
        self.e6, self.xi6 = np.zeros(6), np.zeros(6)
        self.e, self.xi = self.e6[: self.rows], self.xi6[: self.rows]  # 6 for "pose"
        self.rho = math.nan
        self.u_prev = self.q_good = self.fault = None
        self.saturated = self.rate_limited = False

    def _set_impedance(self, impedance):
        """The baselines' gains (NaN when the proposed law runs without them)."""
        if impedance is None and self.law != "proposed":
            raise ValueError(f"law {self.law!r} needs the impedance gains")
        imp = impedance if impedance is not None else dict.fromkeys(IMPEDANCE_FIELDS, math.nan)
        missing = [k for k in IMPEDANCE_FIELDS if k not in imp]
        if missing:
            raise ValueError(f"impedance: missing {', '.join(missing)}")
        self.kp_high, self.kp_low, self.switch_delay_s, self.zeta, self.contact_threshold = (
            float(imp[k]) for k in IMPEDANCE_FIELDS
        )
        self.t_contact = math.inf

    def _set_strategy(self, leaves):
        """Remark 5's leaves and the timer's state (nothing to run for "none")."""
        if self.strategy != "none" and (leaves is None or set(LEAVES) - set(leaves)):
            raise ValueError(f"strategy {self.strategy!r} needs the leaves {', '.join(LEAVES)}")
        lv = leaves if self.strategy != "none" else dict.fromkeys(LEAVES, math.inf)
        self.t_p, self.t_s, self.d_r, self.t_r, self.t_n = (float(lv[k]) for k in LEAVES)
        L = float(np.linalg.norm(self.dp))
        self.dr_over_L = self.d_r / L if (self.strategy == "retract" and L > 0) else 0.0
        self.n_react = self.n_nominal = 0
        self.e2_prev = math.inf
        self.t_stop = self.t_resume = math.inf

    # ------------------------------------------------------------------- the path
    @property
    def p(self) -> np.ndarray:
        """The site position (3,) [m] at the last measured q (a view; copy to keep it)."""
        return self.d.site_xpos[self.sid]

    def _desired(self, t):
        """(s, ṡ, s̈) along p_f − p_0 at t: the quintic, or (after a stop) the time-scaled
        and retracted one."""
        if self.t_stop == math.inf:
            return quintic(t, self.T)
        Ts = self.t_s
        tau = t - ramp_area(t, self.t_stop, Ts) + ramp_area(t, self.t_resume, Ts)
        a1, a1d, _ = ramp(t, self.t_stop, Ts)
        a2, a2d, _ = ramp(t, self.t_resume, Ts)
        sig, sig_d = 1.0 - a1 + a2, a2d - a1d
        pos, vel, acc = quintic(tau, self.T)
        pos, vel, acc = pos, vel * sig, acc * sig * sig + vel * sig_d
        if self.dr_over_L:
            r1 = ramp(t, self.t_stop + Ts, self.t_r)
            r2 = ramp(t, self.t_resume, self.t_r)
            c = self.dr_over_L
            pos, vel, acc = (
                pos - c * (r1[0] - r2[0]),
                vel - c * (r1[1] - r2[1]),
                acc - c * (r1[2] - r2[2]),
            )
        return pos, vel, acc

    def _timer(self, t):
        """Remark 5's timer after the period at t (e, ξ of this period; for "pose" all six
        axes: reaction mode is any |ξ_i| ≥ 1, ‖e‖² sums m² and rad², as the engines')."""
        e, xi, dt = self.e, self.xi, self.dt
        e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        react = max(abs(xi[0]), abs(xi[1]), abs(xi[2])) >= 1.0
        if self.pose:
            e2 += e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
            react = react or max(abs(xi[3]), abs(xi[4]), abs(xi[5])) >= 1.0
        self.n_react = self.n_react + 1 if (react and e2 >= self.e2_prev) else 0
        self.e2_prev = e2
        if self.t_stop == math.inf and self.n_react * dt >= self.t_p - 0.5 * dt:
            self.t_stop = t + dt
        done = self.t_stop + self.t_s + (self.t_r if self.strategy == "retract" else 0.0)
        if t >= done and self.t_resume == math.inf:
            self.n_nominal = 0 if react else self.n_nominal + 1
            if self.n_nominal * dt >= self.t_n - 0.5 * dt:
                self.t_resume = t + dt
        else:
            self.n_nominal = 0

    # -------------------------------------------------------------------- the step
    def _rne(self, qvel, out):
        """b(q, qvel) = C(q, qvel)qvel + G(q) into ``out`` (kinematics already done)."""
        d = self.d
        d.qvel[:] = qvel
        mujoco.mj_comVel(self.m, d)
        mujoco.mj_rne(self.m, d, 0, out)

    def _measure(self, q, dq):
        """Kinematics, the composite inertias and J at the measured (q, q̇)."""
        m, d = self.m, self.d
        d.qpos[:] = q
        d.qvel[:] = dq
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_jacSite(m, d, self.J, self.Jr if self.pose else None, self.sid)

    def step(self, t: float, q, dq, f_ext=None) -> np.ndarray:
        """The torque command τ (nv,) [N·m] for the measured joint positions q (nv,) [rad]
        and velocities dq (nv,) [rad/s] at time t [s]. ``f_ext`` (3,) [N], optional: the
        external force on the end-effector (measured or estimated), read only by the
        switched impedance's contact detector (‖f_ext‖ > contact_threshold; a non-finite
        or absent one detects nothing). The returned array is reused by the next call
        (copy it to keep it)."""
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and math.isfinite(t)):
            return self._hold("non-finite measurement")
        self._measure(q, dq)
        pos, vel, acc = self._desired(t)
        # ρ(t) = (ρ0 − ρ∞)e^{−lt} + ρ∞, α = −ρ̇/ρ
        a0 = (self.rho0 - self.rho_inf) * math.exp(-self.l * t)
        rho = self.rho = a0 + self.rho_inf
        if self.law == "proposed":
            u = self._proposed(t, dq, pos, vel, acc, a0, rho)
        else:
            u = self._impedance(t, dq, pos, vel, acc, rho, f_ext)
        if self.q_good is None:
            self.q_good = np.zeros(self.nv)
        self.q_good[:] = q
        if self.strategy != "none":
            self._timer(t)
        self.fault = None
        return self._limit(u)

    def _general(self, t, dq, pos, vel, acc):
        """Law (27)-(28) with the pose task and/or the posture term: q̇_r and its exact
        q̈_r by ``control.pose.Reference``, then the same torque as ``_proposed``'s."""
        ref = self.ref
        ref.compute(self, t, dq, pos, vel, acc)
        self.rho = ref.rho
        return self._torque(dq)

    def _torque(self, dq):
        """(28) from q̇_r and q̈_r: u = −K_v s_q + g_scale·G, plus ("full") M q̈_r and
        C(q, q̇)q̇_r, the latter by RNE polarisation ¼(b(q̇ + q̇_r) − b(q̇ − q̇_r)) (each RNE
        call sets its own velocity, so the order of the calls changes no number)."""
        m, d = self.m, self.d
        self._rne(self.zero, self.G)
        u = self.u
        u[:] = -self.kv * (dq - self.qr) + self.g_scale * self.G
        if self.full:
            mujoco.mj_fullM(m, d, self.M)
            np.add(dq, self.qr, out=self.w)
            self._rne(self.w, self.b1)
            np.subtract(dq, self.qr, out=self.w)
            self._rne(self.w, self.b2)
            u += self.M @ self.qrdd
            u += 0.25 * (self.b1 - self.b2)
        return u

    def _proposed(self, t, dq, pos, vel, acc, a0, rho):
        """Law (27)-(28) at the state set by ``step`` (kinematics, M's CRB, J done); the
        pose task and the posture term by ``_general``."""
        if self.ref is not None:
            return self._general(t, dq, pos, vel, acc)
        m, d = self.m, self.d
        J, e, xi, pd = self.J, self.e, self.xi, self.pd
        np.matmul(J, dq, out=self.edot)  # J q̇
        alpha = self.l * a0 / rho
        alpha_dot = -(self.l * self.l * a0 * rho - (self.l * a0) ** 2) / (rho * rho)
        # per task axis, in scalars (3 axes: cheaper than ~30 tiny numpy calls):
        # e = p − p_d, ė = J q̇ − ṗ_d, ξ = e/ρ, h(ξ) (13), v_r (27) and v̇_r
        p, p0, dp, ed = d.site_xpos[self.sid], self.p0, self.dp, self.edot
        k, ksa = self.k, alpha + self.ks
        for i in range(3):
            pd[i] = p0[i] + dp[i] * pos
            ei = p[i] - pd[i]
            edi = ed[i] - dp[i] * vel
            xii = ei / rho
            if -1.0 < xii < 1.0:
                h = 0.25 * math.pi * math.sin(math.pi * xii)
                hp = 0.25 * math.pi * math.pi * math.cos(math.pi * xii)
            else:
                h = hp = 0.0
            e[i], ed[i], xi[i] = ei, edi, xii
            self.vr[i] = dp[i] * vel - ksa * ei - k * h
            self.vrd[i] = (
                dp[i] * acc - alpha_dot * ei - ksa * edi - k * hp * (edi + alpha * ei) / rho
            )
        # J⁺ = ((JJᵀ + λ²I)⁻¹J)ᵀ by a closed-form 3×3 Cholesky solve on J's rows
        A = self.A
        np.matmul(J, J.T, out=A)
        A[0, 0] += self.lam2
        A[1, 1] += self.lam2
        A[2, 2] += self.lam2
        cho_solve3(A, J, self.JpT, self.b1, self.b2)
        np.matmul(self.Jp, self.vr, out=self.qr)
        if self.full:  # q̈_r = J⁺(v̇_r − J̇q̇_r), J̇ at the measured q̇
            d.qvel[:] = dq
            mujoco.mj_comVel(m, d)
            mujoco.mj_jacDot(m, d, self.Jd, None, d.site_xpos[self.sid], m.site_bodyid[self.sid])
            np.matmul(self.Jd, self.qr, out=self.tmp3)
            np.subtract(self.vrd, self.tmp3, out=self.tmp3)
            np.matmul(self.Jp, self.tmp3, out=self.qrdd)
        return self._torque(dq)

    def _stiffness(self, t, f_ext):
        """K_p [N/m] at t: kp_high, or (switched) kp_low from ``switch_delay_s`` after the
        first ‖f_ext‖ > contact_threshold (which this call records)."""
        if f_ext is not None and self.t_contact == math.inf:
            fx, fy, fz = float(f_ext[0]), float(f_ext[1]), float(f_ext[2])
            if math.sqrt(fx * fx + fy * fy + fz * fz) > self.contact_threshold:
                self.t_contact = t
        switched = self.law == "switched" and t >= self.t_contact + self.switch_delay_s
        return self.kp_low if switched else self.kp_high

    def _impedance(self, t, dq, pos, vel, acc, rho, f_ext):
        """The force-free impedance of ``engine.controllers._impedance_law`` at the state
        set by ``step``: x̃ = p_d − p, Λ = (J M⁻¹ Jᵀ)⁻¹, K_d = 2ζ√K_p Λ^½,
        f = Λ(p̈_d − J̇q̇) + K_d x̃̇ + K_p x̃, u = Jᵀf + b(q, q̇) − (1 − g_scale)G − N K_v q̇
        with the null-space projector N = I − Jᵀ(M⁻¹JᵀΛ)ᵀ (K_p: ``_stiffness``)."""
        m, d = self.m, self.d
        J, e, xi, ed, pd = self.J, self.e, self.xi, self.edot, self.pd
        kp = self._stiffness(t, f_ext)
        # x̃ = p_d − p = −e and x̃̇ = ṗ_d − J q̇ (in ``edot``); x_dd = p̈_d − J̇ q̇
        np.matmul(J, dq, out=ed)
        d.qvel[:] = dq
        mujoco.mj_comVel(m, d)
        mujoco.mj_jacDot(m, d, self.Jd, None, d.site_xpos[self.sid], m.site_bodyid[self.sid])
        np.matmul(self.Jd, dq, out=self.tmp3)  # J̇ q̇
        p, p0, dp, x_dd = d.site_xpos[self.sid], self.p0, self.dp, self.tmp3
        for i in range(3):
            pd[i] = p0[i] + dp[i] * pos
            ei = p[i] - pd[i]
            e[i], xi[i] = ei, ei / rho
            ed[i] = dp[i] * vel - ed[i]
            x_dd[i] = dp[i] * acc - x_dd[i]
        # M⁻¹Jᵀ by MuJoCo's own LDLᵀ factor of M (rows of J M⁻¹), Λ⁻¹ = J M⁻¹ Jᵀ
        mujoco.mj_factorM(m, d)
        mujoco.mj_solveM(m, d, self.JMi, J)
        A = self.A
        np.matmul(self.JMi, self.JT, out=A)
        for i, j in ((0, 1), (0, 2), (1, 2)):
            A[i, j] = A[j, i] = 0.5 * (A[i, j] + A[j, i])
        inv3(A, self.Lam)
        sqrtm3(self.Lam, self.Lam_half, self.A2, self.A3)
        # f = Λ x_dd + K_d x̃̇ + K_p x̃ + Λ J M⁻¹ K_v q̇ (the null-space term's task part)
        f, w = self.f, self.w
        np.multiply(self.kv, dq, out=w)
        np.matmul(self.JMi, w, out=self.tmp3b)
        np.add(x_dd, self.tmp3b, out=x_dd)
        np.matmul(self.Lam, x_dd, out=f)
        np.matmul(self.Lam_half, ed, out=self.tmp3b)
        c = 2.0 * self.zeta * math.sqrt(kp)
        f[0] += c * self.tmp3b[0] - kp * e[0]
        f[1] += c * self.tmp3b[1] - kp * e[1]
        f[2] += c * self.tmp3b[2] - kp * e[2]
        # u = Jᵀ f + b(q, q̇) − (1 − g_scale) G − K_v q̇
        self._rne(dq, self.b1)
        self._rne(self.zero, self.G)
        u = self.u
        np.matmul(self.JT, f, out=u)
        u += self.b1
        u -= w
        if self.g_scale != 1.0:
            u -= (1.0 - self.g_scale) * self.G
        return u

    # --------------------------------------------------------------- output stage
    def _limit(self, u):
        """Rate-limit u about the last output, then saturate it (in place; sets the flags)."""
        self.saturated = self.rate_limited = False
        if self.tau_rate is not None and self.u_prev is not None:
            step = self.tau_rate * self.dt
            lo, hi = self.u_prev - step, self.u_prev + step
            self.rate_limited = bool(np.any((u < lo) | (u > hi)))
            np.clip(u, lo, hi, out=u)
        if self.tau_max is not None:
            self.saturated = bool(np.any(np.abs(u) > self.tau_max))
            np.clip(u, -self.tau_max, self.tau_max, out=u)
        if self.u_prev is None:
            self.u_prev = u.copy()
        else:
            self.u_prev[:] = u
        return u

    def _hold(self, why: str):
        """The hold command: g_scale·G at the last finite q (zero before any), flagged."""
        self.fault = why
        if self.q_good is None:
            self.u[:] = 0.0
            return self.u
        d = self.d
        d.qpos[:] = self.q_good
        mujoco.mj_kinematics(self.m, d)
        mujoco.mj_comPos(self.m, d)
        self._rne(self.zero, self.G)
        self.u[:] = self.g_scale * self.G
        return self.u
