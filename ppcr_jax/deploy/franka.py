"""A Franka arm (the Panda) through pylibfranka: the deployed ``Controller`` as its torque
callback, and the same callback against a MuJoCo C plant (``SimFrankaRobot``).

pylibfranka (the Python binding in libfranka's repository, ``pip install pylibfranka``,
0.21) has one torque interface, libfranka's *active control*:
``Robot(ip).start_torque_control()`` returns an ``ActiveControlBase`` whose ``readOnce()``
blocks until the next 1 kHz state and returns ``(RobotState, Duration)`` (the time since
the last read; 0 at the first), and whose ``writeOnce(Torques(tau_J))`` sends a command;
``Torques.motion_finished = True`` ends the motion. ``RobotState`` carries q, dq, tau_J
(the measured link-side torques), tau_J_d (the last desired torque *without gravity*),
O_F_ext_hat_K (the estimated external wrench, positive when the robot pushes) and time.

What the arm does with a command: it adds its own gravity compensation (libfranka's model
G_franka(q)), so the torque to send is τ − G. ``FrankaAdapter.callback(state, period)``
computes the deployed law's τ (which holds OUR model's G(q) — the robot file's MuJoCo
model, the one every rollout used) and sends τ − G_ours(q); on the real arm the joints
then get τ − G_ours + G_franka: the law's torque exactly where the two gravity models
agree, and their difference (payload, model error) as an unmodelled disturbance where they
do not. In ``SimFrankaRobot`` the plant adds its own G (the same model's), so the
subtraction and re-addition cancel to round-off and the loop is the plain ``Controller``'s.

Output stage (the adapter's; its ``Controller`` is built with ``limits=False``, so nothing
is limited twice): τ is saturated at the robot file's τ_max (the Panda's 87/12 N·m), G is
subtracted, and the result is rate-limited as ``franka::limitRate(kMaxTorqueRate,
tau_J, tau_J_d)`` does in libfranka's ``Robot::control(..., limit_rate=true)``:
τ_sent = τ_last + clamp((τ_cmd − τ_last)/kDeltaT, ±kMaxTorqueRate)·kDeltaT with
kDeltaT = 1 ms and kMaxTorqueRate = 1000 − 1e-3 N·m/s per joint (``rate_limiting.h``),
τ_last = the state's tau_J_d (what the robot received last), i.e. at most ≈ 1 N·m per
joint and period. The limit is on the sent, gravity-free signal because that is the one
the arm checks (``controller_torque_discontinuity``); pylibfranka's active control itself
applies neither this limiter nor libfranka's optional low-pass (``cutoff_frequency``:
offered here too, off by default, ``franka::lowpassFilter``).

The limit binds in reaction mode: where ξ crosses ±1, h'(ξ) jumps and so does M q̈_r.
Measured on ``SimFrankaRobot`` with the Panda's default gains and a 40 N stiffness-test
pulse: the unlimited law asks for steps of up to 87 N·m in one period (37 N·m where ξ
re-enters the funnel at ≈ 2 s, after which it holds again); with the limiter the loop
does not re-enter but settles into a limit cycle (|ξ| up to 4.6, 2.8 mm peak to peak in
x, 15-20 % of the periods limited, still at 6 s). At 20 N (inside the funnel) it never
binds. Gains for a Franka arm should be checked against this on ``--sim --franka``.

Faults: a non-finite q or dq (or period) gives the controller's hold command — G at the
last finite q, no motion asked — whose gravity-free part is zero: the adapter ramps the
sent torque to 0 (the arm holds itself against gravity) at the rate limit, sets ``fault``
and counts it; an exception inside the callback does the same. The callback never raises.

Without pylibfranka the package works as before; asking for a real arm (``run_real``,
``ppcr deploy --robot-ip``) is one line: ``MISSING``.

Units: s, m, rad, N·m.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np

from .controller import Controller

__all__ = [
    "K_DELTA_T",
    "MAX_TORQUE_RATE",
    "MISSING",
    "FrankaAdapter",
    "SimFrankaRobot",
    "SimTorques",
    "control_loop",
    "limit_rate",
    "lowpass",
    "run_real",
]

MISSING = "pylibfranka is not installed: pip install ppcr_jax[franka]"
# franka::kDeltaT [s] and franka::kMaxTorqueRate [N·m/s] (libfranka rate_limiting.h:
# 1000 − kLimitEps, kLimitEps = 1e-3, per joint).
K_DELTA_T = 1e-3
MAX_TORQUE_RATE = 1000.0 - 1e-3


def limit_rate(commanded, last, out, max_rate=MAX_TORQUE_RATE, delta_t=K_DELTA_T):
    """``franka::limitRate`` for torques into ``out`` (7,): last + clamp((commanded −
    last)/kDeltaT, ±max_rate)·kDeltaT, per joint (libfranka rate_limiting.cpp). Returns
    whether it changed a joint's command."""
    np.subtract(commanded, last, out=out)
    out /= delta_t
    changed = bool(np.any(np.abs(out) > max_rate))
    np.clip(out, -max_rate, max_rate, out=out)
    out *= delta_t
    out += last
    return changed


def lowpass(commanded, last, out, cutoff_frequency, sample_time=K_DELTA_T):
    """``franka::lowpassFilter`` into ``out``: g·commanded + (1 − g)·last with
    g = T/(T + 1/(2π f_c)) (libfranka lowpass_filter.cpp)."""
    g = sample_time / (sample_time + 1.0 / (2.0 * math.pi * cutoff_frequency))
    np.multiply(commanded, g, out=out)
    out += (1.0 - g) * last
    return out


def _seconds(period) -> float:
    """A pylibfranka ``Duration`` (``to_sec()``) or a number of seconds."""
    to_sec = getattr(period, "to_sec", None)
    return float(to_sec() if to_sec is not None else period)


class FrankaAdapter:
    """The deployed ``Controller`` of the Panda as libfranka's torque callback.

    Args:
      controller: a ``Controller`` of a 7-joint arm built with ``limits=False`` (the
        adapter's output stage applies the limits; see the module docstring).
      limit_rate: apply ``franka::limitRate`` (kMaxTorqueRate per joint) to the sent torque.
      saturate: saturate τ at the robot file's τ_max before G is subtracted.
      cutoff_frequency: libfranka's first-order low-pass on the sent torque [Hz] (None: off,
        as pylibfranka's active control).
    Attributes (of the last call): ``t`` [s] (the sum of the periods), ``fault`` (None or
    why), ``rate_limited``, ``saturated``; counts ``faults``, ``rate_limited_periods``,
    ``saturated_periods``, ``calls``; ``max_abs_e`` [m] the largest |e_i| so far; ``sent``
    (7,) the last torque sent [N·m].
    """

    def __init__(
        self, controller: Controller, limit_rate=True, saturate=True, cutoff_frequency=None
    ):
        from .. import robots

        if controller.nv != 7:
            raise ValueError(f"a Franka arm has 7 joints, the controller's robot {controller.nv}")
        if controller.tau_max is not None or controller.tau_rate is not None:
            raise ValueError(
                "FrankaAdapter applies libfranka's limits itself: build the Controller with "
                "limits=False (or use FrankaAdapter.from_gains)"
            )
        if cutoff_frequency is not None and not (0 < cutoff_frequency < 1000.0):
            raise ValueError(f"cutoff_frequency must be in (0, 1000) Hz, got {cutoff_frequency}")
        self.ctrl = controller
        self.limit = bool(limit_rate)
        self.cutoff = cutoff_frequency
        lim = robots.limits(controller.robot)
        self.tau_max = None if (not saturate or lim.tau_max is None) else np.asarray(lim.tau_max)
        self._tau_max = None if self.tau_max is None else self.tau_max.tolist()
        self.t = 0.0
        self.sent = np.zeros(7)
        self._out = np.zeros(7)
        self._fext = np.zeros(3)
        self.fault = None
        self.rate_limited = self.saturated = False
        self.faults = self.rate_limited_periods = self.saturated_periods = self.calls = 0
        self.max_abs_e = 0.0

    @classmethod
    def from_gains(cls, path, law="proposed", task=None, **kwargs):
        """From a ``ppcr tune --save`` file of the Panda (``Controller.from_gains`` with
        ``limits=False``); ``kwargs`` go to the adapter."""
        ctrl = Controller.from_gains(path, robot="panda", task=task, limits=False, law=law)
        return cls(ctrl, **kwargs)

    def hold_at(self, q) -> np.ndarray:
        """Make the task holding p_e(q) (the arm's own start, before the loop starts: a real
        arm never starts exactly at the robot file's q0). Returns that point (3,) [m]."""
        c = self.ctrl
        if c.strategy != "none":
            raise ValueError("hold_at: a strategy needs a path, not a held point")
        c.d.qpos[:] = np.asarray(q, float)
        mujoco.mj_kinematics(c.m, c.d)
        c.p0 = c.d.site_xpos[c.sid].copy()  # new arrays: the task's may be the caller's
        c.dp = np.zeros(3)
        return c.p0.copy()

    def callback(self, state, period) -> np.ndarray:
        """The torque to send (7,) [N·m] for a pylibfranka ``RobotState`` (or anything with
        its fields q, dq, tau_J_d and O_F_ext_hat_K) after ``period`` (a ``Duration`` or
        seconds; 0 at the first call). τ − G_ours(q), saturated and rate-limited; the
        returned array is reused by the next call. Never raises.

        The output stage runs on the 7 joints as Python floats (a dozen tiny numpy calls
        cost ~30 µs; the loop ~5 µs), with ``limit_rate``'s and ``lowpass``'s arithmetic
        operation for operation (tests/test_deploy_franka.py compares them)."""
        self.calls += 1
        self.fault = None
        self.saturated = False
        last = self.sent.tolist()
        target = [0.0] * 7
        try:
            tjd = getattr(state, "tau_J_d", None)  # what the robot received last
            if tjd is not None:
                v = [float(x) for x in tjd]
                if len(v) == 7 and all(map(math.isfinite, v)):
                    last = v
            dt = _seconds(period)
            if not (math.isfinite(dt) and dt >= 0.0):
                raise ValueError(f"non-finite or negative period {dt}")
            self.t += dt
            c = self.ctrl
            fext = None
            if c.law == "switched":
                w = getattr(state, "O_F_ext_hat_K", None)
                if w is not None:  # the robot's push on the world is positive: F = −w
                    self._fext[0], self._fext[1], self._fext[2] = -w[0], -w[1], -w[2]
                    fext = self._fext
            tau = c.step(self.t, state.q, state.dq, fext)
            self.fault = c.fault
            if self.fault is None:
                e = c.e
                self.max_abs_e = max(self.max_abs_e, abs(e[0]), abs(e[1]), abs(e[2]))
                # saturate τ, then send τ − G: libfranka adds the arm's gravity (G: the
                # g_scale·G the law's τ holds)
                tm, gs, G, tl = self._tau_max, c.g_scale, c.G.tolist(), tau.tolist()
                for j in range(7):
                    x = tl[j]
                    if tm is not None:
                        if x > tm[j]:
                            x, self.saturated = tm[j], True
                        elif x < -tm[j]:
                            x, self.saturated = -tm[j], True
                    target[j] = x - gs * G[j]
                if not all(map(math.isfinite, target)):
                    self.fault = "non-finite command"
                    target = [0.0] * 7
            # else: the hold command G(q_good) less the same G: ask for no torque (0)
        except Exception as exc:  # never raise inside the 1 kHz loop
            self.fault = f"{type(exc).__name__}: {exc}"
            target = [0.0] * 7
        if not all(map(math.isfinite, last)):
            last = [0.0] * 7
        if self.cutoff is not None:  # franka::lowpassFilter about the last command
            g = K_DELTA_T / (K_DELTA_T + 1.0 / (2.0 * math.pi * self.cutoff))
            target = [g * x + (1.0 - g) * y for x, y in zip(target, last, strict=True)]
        self.rate_limited = False
        if self.limit:  # franka::limitRate(kMaxTorqueRate, target, last)
            r = MAX_TORQUE_RATE
            for j in range(7):
                dx = (target[j] - last[j]) / K_DELTA_T
                if dx > r:
                    dx, self.rate_limited = r, True
                elif dx < -r:
                    dx, self.rate_limited = -r, True
                target[j] = dx * K_DELTA_T + last[j]
        out = self._out
        out[:] = target
        self.sent[:] = out
        self.faults += self.fault is not None
        self.rate_limited_periods += self.rate_limited
        self.saturated_periods += self.saturated
        return out


# ------------------------------------------------------------------ the loop itself


def control_loop(adapter: FrankaAdapter, robot, torques, duration: float, latency=None):
    """pylibfranka's read-once / write-once torque loop, for a real ``pylibfranka.Robot``
    (``torques`` = ``pylibfranka.Torques``) or a ``SimFrankaRobot`` (``SimTorques``): the
    task is the hold of the arm's measured start (``FrankaAdapter.hold_at``), then each
    period reads the state, calls ``adapter.callback`` and writes its torque; the last
    command (adapter.t ≥ duration) has ``motion_finished``. ``latency``: an array that
    gets each callback's duration [µs] (as many as fit). Returns the number of periods."""
    adapter.hold_at(np.asarray(robot.read_once().q, float))
    active = robot.start_torque_control()
    half = 0.5 * adapter.ctrl.dt
    n = 0
    while True:
        state, period = active.readOnce()
        t0 = time.perf_counter_ns()
        tau = adapter.callback(state, period)
        if latency is not None and n < len(latency):
            latency[n] = (time.perf_counter_ns() - t0) / 1e3
        cmd = torques(tau.tolist())
        done = adapter.t >= duration - adapter.ctrl.dt - half  # the last of round(duration/dt)
        cmd.motion_finished = done
        active.writeOnce(cmd)
        n += 1
        if done:
            return n


def _pylibfranka():
    try:
        import pylibfranka
    except ImportError:  # a missing wheel or a libfranka it cannot load
        raise ValueError(MISSING) from None
    return pylibfranka


def run_real(adapter: FrankaAdapter, hostname: str, duration: float, latency=None, realtime=True):
    """The adapter on a real arm at ``hostname`` through pylibfranka (``ValueError``
    ``MISSING`` when it is not importable), for ``duration`` s holding the arm's start.
    ``realtime``: pylibfranka's ``RealtimeConfig.kEnforce`` (else ``kIgnore``). The robot
    is stopped if the loop ends early (a libfranka exception propagates)."""
    plf = _pylibfranka()
    cfg = plf.RealtimeConfig.kEnforce if realtime else plf.RealtimeConfig.kIgnore
    robot = plf.Robot(hostname, cfg)
    finished = False
    try:
        n = control_loop(adapter, robot, plf.Torques, duration, latency)
        finished = True
        return n
    finally:
        if not finished:
            robot.stop()


# ------------------------------------------------------------- libfranka in simulation


class SimDuration:
    """``pylibfranka.Duration``'s interface: ``to_sec()``."""

    __slots__ = ("s",)

    def __init__(self, s: float):
        self.s = s

    def to_sec(self) -> float:
        return self.s


class SimTorques:
    """``pylibfranka.Torques``' interface: ``tau_J`` (7,) and ``motion_finished``."""

    __slots__ = ("motion_finished", "tau_J")

    def __init__(self, tau_J):
        self.tau_J = tau_J
        self.motion_finished = False


class SimRobotState:
    """The fields of ``pylibfranka.RobotState`` the simulation fills: q, dq [rad, rad/s];
    tau_J (the applied link-side torques, gravity included), tau_J_d (the last command,
    without gravity) [N·m]; O_F_ext_hat_K (6,) the external wrench with libfranka's sign
    (the robot's push on the world positive: −F on the hand, torques 0); time
    (``SimDuration`` since the start)."""

    def __init__(self, nv=7):
        self.q, self.dq = np.zeros(nv), np.zeros(nv)
        self.tau_J, self.tau_J_d = np.zeros(nv), np.zeros(nv)
        self.O_F_ext_hat_K = np.zeros(6)
        self.time = SimDuration(0.0)


class SimFrankaRobot:
    """libfranka and the arm in simulation: a MuJoCo C plant of the Panda (the robot file's
    model, at rest at q0) behind pylibfranka's interface — ``read_once()``,
    ``start_torque_control()`` → ``readOnce()`` / ``writeOnce(torques)``. ``writeOnce``
    adds the plant's gravity G_plant(q) to the command (as libfranka and the arm do) and
    steps the plant one period with the external force ``force(t, p) -> F`` (3,) [N] on
    the hand (Jᵀ F, evaluated at the period's start); ``readOnce`` paces the loop at the
    control period (``pace``: busy-waiting to the next period's start, as the arm's 1 kHz
    packets would; ``overruns`` counts periods that started late).

    Attributes: ``p`` (n, 3) the hand at each period's start (``log=True``), ``t``.
    """

    def __init__(self, robot="panda", q0=None, dt=1e-3, force=None, pace=True, log=False):
        from .. import robots

        rb = robots.get(robot)
        self.m = rb.load()
        self.m.opt.timestep = float(dt)
        self.d = mujoco.MjData(self.m)
        self.dg = mujoco.MjData(self.m)  # G_plant(q) without touching the plant's state
        nv = self.nv = int(self.m.nv)
        self.d.qpos[:] = np.asarray(rb.q0 if q0 is None else q0, float)
        self.sid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
        self.dt, self.force, self.pace = float(dt), force, bool(pace)
        self.J = np.zeros((3, nv))
        self.F = np.zeros(3)
        self.G, self.zero = np.zeros(nv), np.zeros(nv)
        self.state = SimRobotState(nv)
        self.i = 0
        self.t = 0.0
        self.overruns = 0
        self.log = [] if log else None
        self._active = False
        self._finished = False
        self._t_next = None
        self._last_read = None

    @property
    def p(self):
        return np.asarray(self.log)

    # -- pylibfranka.Robot
    def read_once(self):
        self._measure()
        return self.state

    def start_torque_control(self):
        if self._active:
            raise RuntimeError("a torque control is already running")
        self._active, self._finished = True, False
        return self

    def stop(self):
        self._active = False

    # -- pylibfranka.ActiveControlBase
    def readOnce(self):
        if self.pace:
            now = time.perf_counter()
            if self._t_next is None:  # the first period starts now
                self._t_next = now
            elif now > self._t_next:  # this period started late
                self.overruns += 1
                self._t_next = now
            else:
                while time.perf_counter() < self._t_next:
                    pass
            self._t_next += self.dt
        self._measure()
        t = self.t
        period = 0.0 if self._last_read is None else t - self._last_read
        self._last_read = t
        if self.log is not None:
            self.log.append(self.d.site_xpos[self.sid].copy())
        return self.state, SimDuration(period)

    def writeOnce(self, cmd):
        if self._finished or not self._active:
            raise RuntimeError("writeOnce must not be called after the motion has finished.")
        m, d, s = self.m, self.d, self.state
        tau = np.asarray(cmd.tau_J, float)
        if not np.all(np.isfinite(tau)):  # libfranka's checkFinite
            raise ValueError("Commanding value is infinite or NaN.")
        self._gravity(d.qpos)
        s.tau_J_d[:] = tau
        np.add(tau, self.G, out=d.ctrl)  # libfranka + the arm add gravity
        s.tau_J[:] = d.ctrl
        np.matmul(self.J.T, self.F, out=d.qfrc_applied)
        mujoco.mj_step(m, d)
        self.i += 1
        self.t = self.i * self.dt
        if cmd.motion_finished:
            self._finished, self._active = True, False

    # -- the plant
    def _measure(self):
        """Kinematics at the period's start, the external force there, the state."""
        m, d, s = self.m, self.d, self.state
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self.J, None, self.sid)
        if self.force is not None:
            self.F[:] = self.force(self.t, d.site_xpos[self.sid])
        s.q[:] = d.qpos
        s.dq[:] = d.qvel
        s.O_F_ext_hat_K[:3] = -self.F
        s.time.s = self.t

    def _gravity(self, q):
        dg = self.dg
        dg.qpos[:] = q
        dg.qvel[:] = 0.0
        mujoco.mj_kinematics(self.m, dg)
        mujoco.mj_comPos(self.m, dg)
        mujoco.mj_comVel(self.m, dg)
        mujoco.mj_rne(self.m, dg, 0, self.G)
