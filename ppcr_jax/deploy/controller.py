"""The tuned controller outside JAX: law (27)-(28) and the impedance baselines at the control
rate, in numpy on MuJoCo C.

``Controller.step(t, q, dq) -> tau`` is what a 1 kHz loop next to the robot calls: the
paper's prescribed-performance law with the gains of a ``ppcr tune --save`` file (or any
``Params``), the same equations as ``engine.controllers`` (the JAX rollout is its test:
``tests/test_deploy.py``, ≤ 1e-9 m in closed loop with a MuJoCo C plant).

``law`` picks ``engine.controllers``' law: "proposed" (27)-(28), "impedance" (the force-free
impedance M_d = Λ(q), K_d = 2ζ√K_p Λ^½, K_p = kp_high, null-space damping K_v) or
"switched" (K_p → kp_low ``delay`` after the first contact; the detector reads the
``f_ext`` passed to ``step``: ‖f_ext‖ > contact_threshold, the ideal detector of the
simulator). Their gains are ``core.types.Impedance``'s fields; a gains file carries none,
so ``from_gains`` takes the robot's (``impedance_defaults``). Λ = (J M⁻¹ Jᵀ)⁻¹ from MuJoCo's
own LDLᵀ factor of M (``mj_factorM`` + ``mj_solveM`` on J's rows), the closed-form 3×3
inverse, and Λ^½ in closed form (``_sqrtm3``: the eigenvalues of the 3×3 by the
trigonometric cubic, then Cayley–Hamilton), so no LAPACK call and no per-step array.

Dynamics: MuJoCo C on the robot's own ``MjModel`` (``Robot.load()``: the model every
rollout of the simulator uses, URDF or MJCF, so no second model conversion can disagree).
Per step: ``mj_kinematics`` + ``mj_comPos`` + ``mj_crb`` (``mj_fwdPosition`` without
collision), p = site_xpos, J = ``mj_jacSite``, M = ``mj_fullM``, and the bias terms by
MuJoCo's RNE at three velocities — G = b(q, 0), C(q, q̇)q̇_r by polarisation
¼[b(q, q̇ + q̇_r) − b(q, q̇ − q̇_r)] (b(q, w) = C(q, w)w + G is quadratic in w with
symmetric Christoffel coefficients, so this is exact) — and J̇q̇_r by ``mj_jacDot`` at the
measured q̇. Every array is allocated once in ``__init__``; the 3×3 solve of the damped
pseudo-inverse J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ is a closed-form adjugate.

Output stage (``limits=True``, the default): the commanded torque is rate-limited to
τ_rate·dt per period and saturated at τ_max (the robot file's limits,
``robots.limits``), as the arm's firmware would; the flags of the last step are
``saturated`` / ``rate_limited``. A non-finite q or q̇ returns the hold command — the
gravity torque G at the last finite measurement, no motion asked — and sets ``fault``
(it never raises inside a real-time callback).

Remark 5's post-impact strategy (``strategy`` "stop" | "retract", the leaves of
``core.strategy``): the same timer (consecutive periods in reaction mode with a
non-receding ‖e‖) and the same closed-form time scaling τ(t), σ(t) and retraction, here
as scalars along the path's direction (the retraction runs along it too), for every law
(the engine's timer reads ξ = e/ρ of whichever law runs).

Units: s, m, rad, N·m. Shapes: nv joints, task space 3.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["IMPEDANCE_FIELDS", "LAWS", "Controller", "impedance_defaults"]

# The laws of ``engine.controllers.REGISTRY`` (``core.types.CONTROLLERS``).
LAWS = ("proposed", "impedance", "switched")
# ``core.types.Impedance``'s fields, in its order.
IMPEDANCE_FIELDS = ("kp_high", "kp_low", "delay", "zeta", "contact_threshold")


def impedance_defaults(robot) -> dict:
    """The impedance baselines' gains ``Robot.params()`` gives a robot, as plain floats
    (``Robot.impedance_defaults``, the one place they are set; tests/test_deploy.py checks
    them against ``Robot.params().impedance``)."""
    from .. import robots

    return robots.get(robot).impedance_defaults()


class Controller:
    """The proposed law (27)-(28), or an impedance baseline, of one robot with fixed gains.

    Args:
      robot: name or ``robots.Robot`` (its ``load()`` model is the controller's model).
      gains: {"k" [m/s], "ks" [1/s], "rho0" [m], "rho_inf" [m], "l" [1/s]}.
      kv: K_v's diagonal (nv,) [N·m·s/rad].
      task: (p0 (3,), pf (3,), duration [s]): the paper's quintic p_d(t); p0 = pf holds.
      dt: the control period [s] (the rate limit's period).
      feedforward: "full" (28) or "gravity" (u = −K_v s_q + g_scale·G).
      damping: λ of the damped pseudo-inverse [m]; g_scale: the gravity model's scale.
      limits: apply the robot file's torque and torque-rate limits (``robots.limits``;
        a limit the file does not know is not applied).
      strategy, leaves: Remark 5's post-impact strategy and its leaves (``core.strategy``).
      law: "proposed" | "impedance" | "switched" (``LAWS``).
      impedance: the baselines' {kp_high, kp_low [N/m], delay [s], zeta, contact_threshold
        [N]} (``IMPEDANCE_FIELDS``); missing ones are the robot's ``impedance_defaults``.
    """

    def __init__(
        self,
        robot,
        gains: dict,
        kv,
        task,
        dt: float,
        feedforward: str = "full",
        damping: float = 0.0,
        g_scale: float = 1.0,
        limits: bool = True,
        strategy: str = "none",
        leaves: dict | None = None,
        law: str = "proposed",
        impedance: dict | None = None,
    ):
        from .. import robots
        from ..core.strategy import DEFAULTS, STRATEGIES

        rb = robots.get(robot)
        if law not in LAWS:
            raise ValueError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
        if feedforward not in ("full", "gravity"):
            raise ValueError(f"feedforward must be full or gravity, got {feedforward!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a period > 0 s, got {dt}")
        self.robot, self.dt, self.full = rb, float(dt), feedforward == "full"
        self.law = law
        self.m = rb.load()
        self.d = mujoco.MjData(self.m)
        nv = self.nv = int(self.m.nv)
        self.sid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
        missing = [k for k in ("k", "ks", "rho0", "rho_inf", "l") if k not in gains]
        if missing:
            raise ValueError(f"gains: missing {', '.join(missing)}")
        self.k, self.ks = float(gains["k"]), float(gains["ks"])
        self.rho0, self.rho_inf, self.l = (
            float(gains["rho0"]),
            float(gains["rho_inf"]),
            float(gains["l"]),
        )
        self.kv = np.asarray(kv, dtype=float).reshape(-1)
        if self.kv.shape != (nv,):
            raise ValueError(f"kv must have {nv} values (one per joint), got {self.kv.size}")
        p0, pf, T = task
        self.p0, self.dp = np.asarray(p0, float), np.asarray(pf, float) - np.asarray(p0, float)
        self.T = max(float(T), 1e-12)
        self.lam2, self.g_scale = float(damping) ** 2, float(g_scale)
        lim = robots.limits(rb)
        # a limit the robot file does not know (None) is not applied (np.asarray(None)
        # would be NaN, and NaN bounds clip every torque to NaN)
        self.tau_max = _limit_array(lim.tau_max, nv) if limits else None
        self.tau_rate = _limit_array(lim.tau_rate, nv) if limits else None
        # preallocated work arrays
        self.J = np.zeros((3, nv))
        self.Jd = np.zeros((3, nv))
        self.M = np.zeros((nv, nv))
        self.Jp = np.zeros((nv, 3))
        self.A = np.zeros((3, 3))
        self.Ainv = np.zeros((3, 3))
        self.G = np.zeros(nv)
        self.zero, self.w = np.zeros(nv), np.zeros(nv)
        self.b1, self.b2 = np.zeros(nv), np.zeros(nv)
        self.edot, self.tmp3 = np.zeros(3), np.zeros(3)
        self.qr, self.qrdd, self.u = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        self.u_prev = None
        self.q_good = None
        self.e, self.xi, self.vr, self.vrd = (np.zeros(3) for _ in range(4))
        self.JMi = np.zeros((3, nv))
        self.JT = self.J.T  # a view of J's buffer (J is written in place)
        self.Lam, self.Lam_half = np.zeros((3, 3)), np.zeros((3, 3))
        self.A2, self.A3 = np.zeros((3, 3)), np.zeros((3, 3))
        self.f, self.tmp3b = np.zeros(3), np.zeros(3)
        self.fault = None
        self.saturated = self.rate_limited = False
        imp = impedance_defaults(rb) | {k: v for k, v in (impedance or {}).items() if v is not None}
        unknown = set(imp) - set(IMPEDANCE_FIELDS)
        if unknown:
            raise ValueError(f"impedance: unknown {', '.join(sorted(unknown))}")
        self.kp_high, self.kp_low, self.delay, self.zeta, self.contact_threshold = (
            float(imp[k]) for k in IMPEDANCE_FIELDS
        )
        if law != "proposed" and not (self.kp_high > 0 and self.kp_low > 0 and self.zeta >= 0):
            raise ValueError(f"impedance: kp_high, kp_low must be > 0 N/m and zeta >= 0, got {imp}")
        self.t_contact = math.inf
        if strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
        self.strategy = strategy
        lv = {**DEFAULTS, **{k: v for k, v in (leaves or {}).items() if v is not None}}
        self.t_p, self.t_s, self.d_r, self.t_r, self.t_n = (
            float(lv[k]) for k in ("t_p", "t_s", "d_r", "t_r", "t_n")
        )
        L = float(np.linalg.norm(self.dp))
        if strategy != "none" and L == 0.0:
            raise ValueError(f"strategy {strategy!r} needs a path to leave: the task holds a point")
        self.dr_over_L = self.d_r / L if (strategy == "retract" and L > 0) else 0.0
        self.n_react = self.n_nominal = 0
        self.e2_prev = math.inf
        self.t_stop = self.t_resume = math.inf

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_params(
        cls,
        robot,
        params,
        dt: float,
        feedforward: str = "full",
        limits=True,
        strategy="none",
        law="proposed",
    ):
        """From ``core.types.Params`` (unbatched; its gains, K_v, task, λ, g_scale,
        ``params.impedance`` and, with ``strategy``, ``params.strategy``'s leaves)."""
        g = params.gains
        gains = {
            "k": float(g.k),
            "ks": float(g.k_s),
            "rho0": float(g.rho0),
            "rho_inf": float(g.rho_inf),
            "l": float(g.l),
        }
        task = (np.asarray(params.task.p0), np.asarray(params.task.pf), float(params.task.duration))
        sp = params.strategy
        leaves = None if sp is None else {f: float(getattr(sp, f)) for f in sp._fields}
        return cls(
            robot,
            gains,
            np.asarray(params.kv, float),
            task,
            dt,
            feedforward,
            float(params.damping),
            float(params.g_scale),
            limits,
            strategy,
            leaves,
            law,
            {f: float(getattr(params.impedance, f)) for f in IMPEDANCE_FIELDS},
        )

    @classmethod
    def from_gains(
        cls,
        path,
        robot=None,
        task=None,
        feedforward=None,
        limits=True,
        law="proposed",
        impedance=None,
    ):
        """From a ``ppcr tune --save`` gains file: its robot (``robot`` must match it if
        given), dt, gains and K_v; ``task`` (p0, pf, T) defaults to holding the robot's
        p_e(q0); ``feedforward`` to the robot's stiffness-test variant. ``law`` "impedance"
        or "switched": a gains file carries no impedance gains, so they are the robot's
        defaults (``impedance_defaults``: what ``Robot.params()`` gives the JAX side),
        each replaced by ``impedance``'s entries."""
        from .. import robots
        from ..core import gainsfile

        d = gainsfile.load(path)
        if robot is not None and robots.get(robot).name != d["robot"]:
            raise ValueError(
                f"--gains: {path} holds gains of robot {d['robot']!r}, not "
                f"{robots.get(robot).name!r}"
            )
        st = d.get("strategy") or {"name": "none"}
        rb = robots.get(d["robot"])
        g = d["gains"]
        kv = d.get("kv_vector") or rb.kv_vector(float(g["kv"]))
        if task is None:
            p = rb.hold_point()
            task = (p, p, 1.0)
        return cls(
            rb,
            g,
            kv,
            task,
            float(d["dt"]),
            feedforward or rb.stiffness.feedforward,
            float(rb.damping),
            1.0,
            limits,
            st["name"],
            {k: v for k, v in st.items() if k != "name"},
            law,
            impedance,
        )

    # ------------------------------------------------------------------- the law
    def _quintic(self, t):
        """(s, ṡ, s̈) of the quintic 10s³ − 15s⁴ + 6s⁵ of t/T: p_d = p0 + (pf − p0)·s."""
        s = min(max(t / self.T, 0.0), 1.0)
        pos = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        if 0.0 <= t <= self.T:
            vel = 30.0 * s * s * (1.0 - s) * (1.0 - s) / self.T
            acc = 60.0 * s * (1.0 + s * (-3.0 + 2.0 * s)) / (self.T * self.T)
        else:
            vel = acc = 0.0
        return pos, vel, acc

    def _desired(self, t):
        """(s, ṡ, s̈) along p_f − p_0 at t: the quintic, or (after a stop) the time-scaled
        and retracted one."""
        if self.t_stop == math.inf:
            return self._quintic(t)
        Ts = self.t_s
        tau = t - _area(t, self.t_stop, Ts) + _area(t, self.t_resume, Ts)
        a1, a1d, _ = _ramp(t, self.t_stop, Ts)
        a2, a2d, _ = _ramp(t, self.t_resume, Ts)
        sig, sig_d = 1.0 - a1 + a2, a2d - a1d
        pos, vel, acc = self._quintic(tau)
        pos, vel, acc = pos, vel * sig, acc * sig * sig + vel * sig_d
        if self.dr_over_L:
            r1 = _ramp(t, self.t_stop + Ts, self.t_r)
            r2 = _ramp(t, self.t_resume, self.t_r)
            c = self.dr_over_L
            pos, vel, acc = (
                pos - c * (r1[0] - r2[0]),
                vel - c * (r1[1] - r2[1]),
                acc - c * (r1[2] - r2[2]),
            )
        return pos, vel, acc

    def _timer(self, t):
        """Remark 5's timer after the period at t (e, ξ of this period)."""
        e, dt = self.e, self.dt
        e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
        react = max(abs(self.xi[0]), abs(self.xi[1]), abs(self.xi[2])) >= 1.0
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

    def _rne(self, qvel, out):
        """b(q, qvel) = C(q, qvel)qvel + G(q) into ``out`` (kinematics already done)."""
        d = self.d
        d.qvel[:] = qvel
        mujoco.mj_comVel(self.m, d)
        mujoco.mj_rne(self.m, d, 0, out)

    def step(self, t: float, q, dq, f_ext=None) -> np.ndarray:
        """The torque command τ (nv,) [N·m] for the measured joint positions q (nv,) [rad]
        and velocities dq (nv,) [rad/s] at time t [s]. ``f_ext`` (3,) [N], optional: the
        external force on the end-effector (measured or estimated), read only by the
        switched impedance's contact detector (‖f_ext‖ > contact_threshold; a non-finite
        or absent one detects nothing). The returned array is reused by the next call
        (copy it to keep it)."""
        m, d = self.m, self.d
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and math.isfinite(t)):
            return self._hold("non-finite measurement")
        d.qpos[:] = q
        d.qvel[:] = dq
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_jacSite(m, d, self.J, None, self.sid)
        pos, vel, acc = self._desired(t)
        # ρ(t) = (ρ0 − ρ∞)e^{−lt} + ρ∞, α = −ρ̇/ρ
        a0 = (self.rho0 - self.rho_inf) * math.exp(-self.l * t)
        rho = a0 + self.rho_inf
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

    def _proposed(self, t, dq, pos, vel, acc, a0, rho):
        """Law (27)-(28) at the state set by ``step`` (kinematics, M's CRB, J done)."""
        m, d = self.m, self.d
        J, e, xi = self.J, self.e, self.xi
        # e = p − p_d, ė = J q̇ − ṗ_d
        np.matmul(J, dq, out=self.edot)  # J q̇
        alpha = self.l * a0 / rho
        alpha_dot = -(self.l * self.l * a0 * rho - (self.l * a0) ** 2) / (rho * rho)
        # per task axis, in scalars (3 axes: cheaper than ~30 tiny numpy calls):
        # e = p − p_d, ė = J q̇ − ṗ_d, ξ = e/ρ, h(ξ) (13), v_r (27) and v̇_r
        p, p0, dp, ed = d.site_xpos[self.sid], self.p0, self.dp, self.edot
        k, ksa = self.k, alpha + self.ks
        for i in range(3):
            ei = p[i] - (p0[i] + dp[i] * pos)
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
        # J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ with a closed-form 3×3 inverse
        A = self.A
        np.matmul(J, J.T, out=A)
        A[0, 0] += self.lam2
        A[1, 1] += self.lam2
        A[2, 2] += self.lam2
        _inv3(A, self.Ainv)
        np.matmul(J.T, self.Ainv, out=self.Jp)
        np.matmul(self.Jp, self.vr, out=self.qr)
        # G and the feed-forward terms
        self._rne(self.zero, self.G)
        u = self.u
        u[:] = -self.kv * (dq - self.qr) + self.g_scale * self.G
        if self.full:
            d.qvel[:] = dq
            mujoco.mj_comVel(m, d)
            mujoco.mj_jacDot(m, d, self.Jd, None, d.site_xpos[self.sid], m.site_bodyid[self.sid])
            np.matmul(self.Jd, self.qr, out=self.tmp3)
            np.subtract(self.vrd, self.tmp3, out=self.tmp3)
            np.matmul(self.Jp, self.tmp3, out=self.qrdd)
            mujoco.mj_fullM(m, d, self.M)
            np.add(dq, self.qr, out=self.w)
            self._rne(self.w, self.b1)
            np.subtract(dq, self.qr, out=self.w)
            self._rne(self.w, self.b2)
            u += self.M @ self.qrdd
            u += 0.25 * (self.b1 - self.b2)
        return u

    def _impedance(self, t, dq, pos, vel, acc, rho, f_ext):
        """The force-free impedance of ``engine.controllers._impedance_law`` at the state
        set by ``step``: x̃ = p_d − p, Λ = (J M⁻¹ Jᵀ)⁻¹, K_d = 2ζ√K_p Λ^½,
        f = Λ(p̈_d − J̇q̇) + K_d x̃̇ + K_p x̃, u = Jᵀf + b(q, q̇) − (1 − g_scale)G − N K_v q̇
        with the null-space projector N = I − Jᵀ(M⁻¹JᵀΛ)ᵀ; K_p = kp_high, or (switched)
        kp_low from ``delay`` after the first ‖f_ext‖ > contact_threshold."""
        m, d = self.m, self.d
        J, e, xi, ed = self.J, self.e, self.xi, self.edot
        if f_ext is not None and self.t_contact == math.inf:
            fx, fy, fz = float(f_ext[0]), float(f_ext[1]), float(f_ext[2])
            if math.sqrt(fx * fx + fy * fy + fz * fz) > self.contact_threshold:
                self.t_contact = t
        switched = self.law == "switched" and t >= self.t_contact + self.delay
        kp = self.kp_low if switched else self.kp_high
        # x̃ = p_d − p = −e and x̃̇ = ṗ_d − J q̇ (in ``edot``); x_dd = p̈_d − J̇ q̇
        np.matmul(J, dq, out=ed)
        d.qvel[:] = dq
        mujoco.mj_comVel(m, d)
        mujoco.mj_jacDot(m, d, self.Jd, None, d.site_xpos[self.sid], m.site_bodyid[self.sid])
        np.matmul(self.Jd, dq, out=self.tmp3)  # J̇ q̇
        p, p0, dp, x_dd = d.site_xpos[self.sid], self.p0, self.dp, self.tmp3
        for i in range(3):
            ei = p[i] - (p0[i] + dp[i] * pos)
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
        _inv3(A, self.Lam)
        _sqrtm3(self.Lam, self.Lam_half, self.A2, self.A3)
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

    def _limit(self, u):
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
        """The hold command: G at the last finite q (zero before any), flagged."""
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


def _limit_array(values, nv):
    """A per-joint limit (nv,) of the robot file, or None where it is unknown."""
    return None if values is None else np.broadcast_to(np.asarray(values, float), (nv,)).copy()


def _ramp(t, t0, T):
    """(S, Ṡ, S̈) of the smoothstep 10u³ − 15u⁴ + 6u⁵ of u = (t − t0)/T (0 before t0 and
    while t0 = ∞, 1 after t0 + T)."""
    if not t > t0:
        return 0.0, 0.0, 0.0
    u = (t - t0) / T
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    w = 1.0 - u
    return (
        u * u * u * (10.0 - 15.0 * u + 6.0 * u * u),
        30.0 * u * u * w * w / T,
        (60.0 * u * w * (1.0 - 2.0 * u) / (T * T)),
    )


def _area(t, t0, T):
    """∫ S dt from t0 to t [s]: T(5u⁴/2 − 3u⁵ + u⁶) on the ramp, T/2 + (t − t0 − T) after."""
    if not t > t0:
        return 0.0
    u = (t - t0) / T
    if u >= 1.0:
        return t - t0 - 0.5 * T
    return T * u**4 * (2.5 + u * (-3.0 + u))


def _inv3(A, out):
    """The inverse of the 3×3 matrix A into ``out`` (adjugate / determinant)."""
    a, b, c = A[0]
    d, e, f = A[1]
    g, h, i = A[2]
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    r = 1.0 / det
    out[0, 0], out[1, 0], out[2, 0] = co0 * r, co1 * r, co2 * r
    out[0, 1] = (c * h - b * i) * r
    out[1, 1] = (a * i - c * g) * r
    out[2, 1] = (b * g - a * h) * r
    out[0, 2] = (b * f - c * e) * r
    out[1, 2] = (c * d - a * f) * r
    out[2, 2] = (a * e - b * d) * r


def _sqrtm3(S, out, W, X):
    """The symmetric square root of the symmetric positive definite 3×3 S into ``out``
    (W, X: 3×3 work arrays), in closed form: S's eigenvalues μ by the trigonometric
    solution of its characteristic cubic, s = √μ, the invariants I1 = Σs, I2 = Σ sᵢsⱼ,
    I3 = Πs of B = √S, and Cayley–Hamilton: B³ − I1B² + I2B − I3I = 0 with B² = S gives
    B(S + I2I) = I1S + I3I, so B = (I1S + I3I)(S + I2I)⁻¹ (S + I2I is well conditioned:
    its eigenvalues are μ + I2 ≥ I2 > 0). The same matrix as ``(V √w) Vᵀ`` of ``eigh``
    (the JAX law's), to round-off."""
    a, b, c = S[0, 0], S[1, 1], S[2, 2]
    x, y, z = S[0, 1], S[0, 2], S[1, 2]
    q = (a + b + c) / 3.0
    p1 = x * x + y * y + z * z
    aq, bq, cq = a - q, b - q, c - q
    p2 = aq * aq + bq * bq + cq * cq + 2.0 * p1
    if p2 <= 1e-30 * q * q:  # S = qI (to round-off)
        mu0 = mu1 = mu2 = q
    else:
        pp = math.sqrt(p2 / 6.0)
        # det((S − qI)/pp) / 2, clipped to the acos domain
        det = aq * (bq * cq - z * z) - x * (x * cq - z * y) + y * (x * z - bq * y)
        r = min(max(det / (2.0 * pp * pp * pp), -1.0), 1.0)
        phi = math.acos(r) / 3.0
        mu0 = q + 2.0 * pp * math.cos(phi)
        mu2 = q + 2.0 * pp * math.cos(phi + 2.0 * math.pi / 3.0)
        mu1 = 3.0 * q - mu0 - mu2
    s0, s1, s2 = (math.sqrt(max(v, 0.0)) for v in (mu0, mu1, mu2))
    i1, i2, i3 = s0 + s1 + s2, s0 * s1 + s0 * s2 + s1 * s2, s0 * s1 * s2
    W[:] = S
    W[0, 0] += i2
    W[1, 1] += i2
    W[2, 2] += i2
    _inv3(W, X)
    np.multiply(S, i1, out=W)
    W[0, 0] += i3
    W[1, 1] += i3
    W[2, 2] += i3
    np.matmul(W, X, out=out)
