"""The paper's KUKA LWR4+ experiments (section 4.2) in simulation, on ``robots/lwr4plus.xml``.

Two scenarios, both with the paper's gains ρ0 = 0.01 m, ρ∞ = 0.005 m, l = 20 1/s,
k_s = 3 1/s, k = 0.4 m/s, K_v = diag(25, 50, 25, 25, 2.5, 0.25, 0.025) N·m·s/rad, the
exact pseudo-inverse (λ = 0; J is well conditioned on both paths) and a 1 ms control
period (k·π²·dt/(4ρ∞) = 0.197, well inside ``sim.DISCRETISATION_LIMIT``):

*Stationary push test* (paper Fig. 10). The flange holds p_d = [−0.431, 0.6, 0.5] m from
rest, e(0) = 0 (so Remark 2's ρ0 ≥ |e(0)|/ζ2 holds for any ρ0 > 0). The paper's stated
configuration q = [−7.03, 44.45, 7.789, −113.26, −8.54, 21.27, −8.99] deg puts the
flange at ≈ [−0.431, 0.001, 0.160] m with the standard kinematics, not at p_d; we use
the configuration at p_d closest to it (``Q_PUSH``, from ``robots.ik.ik_position``,
q7 = −8.99 deg unchanged, q1 ≈ −47 deg: ‖q − q_paper‖ ≈ 74 deg). The paper pushed by
hand; we push with the smooth pulse of ``sim.Impact`` along +y: amplitude F_E, on at
t = 0.5 s, off at 0.8 s, steepness 30 1/s (10–90 % rise ≈ 73 ms, ≈ 0.3 s in all), one
push per rollout (the paper pushed twice in one run, 10 s apart). The small push
(10 N) stays in the funnel, the large one (40 N) leaves it. Apparent stiffness
K = F_E / max_{t ≥ t_on} |e_y| [N/m]. A 1 s push of 40 N (off at 1.5 s) shows how much
the reaction-mode figure depends on the push duration, and the same pushes at the paper's
stated q (holding FK(q) ≈ [−0.431, 0.001, 0.160] m) how much it depends on the
configuration; ``quasi_static_stiffness`` gives the slow-push limit K = c/(J K_v⁻¹ Jᵀ)_yy.

*Moving contact with a person's back* (paper Figs. 11–14). q(0) = [0, 30, 9, −60, −14,
22, −9] deg; the quintic straight line from p(0) = FK(q(0)) = [−0.65886, −0.05787,
0.63056] m (our FK; the paper's p(0) = [−0.668, −0.058, 0.626] m is 10.2 mm away, so we
start at our FK to have e(0) = 0) to p_f = [−0.431, 0.6, 0.5] m in 2 s; peak speed
1.875·‖p_f − p(0)‖/2 s = 0.664 m/s (the paper: 0.66 m/s). The back is a ``sim.Wall``
with ISO/TS 15066 Table A.3's back/shoulder body model, K = 35 N/mm and m_H = 40 kg:
a plane normal to the path, crossing it 45 % of the way along (the desired path gets
there at t = 0.95 s, at 0.66 m/s), present the whole run; 0.3 s after the first contact
("a few hundred milliseconds", the paper's "as soon as he realized the collision") the
person walks away along the path direction at 0.5 m/s. Compared with the same arm under
a constant impedance of K_p = 10,073 N/m (the paper's measured nominal stiffness of the
proposed law on the LWR4+; M_d = Λ(q), full model, ``sim`` controller "impedance"), and
with the ISO/TS 15066 back limits F_qs = 210 N, transient 2 × 210 = 420 N.

Both scenarios run under both feed-forward variants: ``"gravity"`` (the paper's
experiment, u = −K_v s_q + G: inertia and Coriolis terms left out) and ``"full"`` (28).

All rollouts of one feed-forward variant — the push-magnitude grid (the stiffness curve,
which contains the 10 N and 40 N pushes), the extra pushes and the moving contact — are
one vmapped call on one 3 s horizon, so ``reproduce_section`` compiles three programs
(proposed/gravity, proposed/full, impedance).

Units: m, s, N, N·m, rad (deg only where named ``*_DEG``). float64.
"""

from __future__ import annotations

import functools
import math
import pathlib
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import experiments, law, metrics, plots, robots, sim
from .cli import XLA_CPU_FLAG  # (cli imports no JAX)

__all__ = [
    "BACK_MASS_KG",
    "BACK_STIFFNESS_N_PER_M",
    "ISO_BACK_QUASI_STATIC_N",
    "ISO_BACK_TRANSIENT_N",
    "PAPER",
    "P_PUSH",
    "Q0_MOVING_DEG",
    "Q_PUSH",
    "Q_PUSH_PAPER_DEG",
    "FEEDFORWARDS",
    "SITE",
    "Scenarios",
    "config",
    "make_model",
    "moving_metrics",
    "moving_params",
    "moving_start",
    "peak_speed",
    "push_forces",
    "push_metrics",
    "push_params",
    "push_q0",
    "quasi_static_stiffness",
    "reproduce_section",
    "run_impedance",
    "run_scenarios",
    "take",
    "wall_geometry",
]

ROBOT = "lwr4plus"
SITE = "flange"
DT = 1e-3  # control period [s] (= the MJCF's physics step)
HORIZON_S = 3.0  # every rollout of a batch [s]

# --- stationary push test
P_PUSH = np.array([-0.431, 0.6, 0.5])  # p_d [m]
Q_PUSH_PAPER_DEG = np.array([-7.03, 44.45, 7.789, -113.26, -8.54, 21.27, -8.99])
# ik_position(model, "flange", P_PUSH, q_init=q_paper, q_rest=q_paper).q [rad], i.e.
# [-47.267, 45.287, -13.056, -55.449, -9.474, 9.504, -8.99] deg. Stored so that nothing
# re-solves it; tests/test_lwr4plus_scenarios.py checks it still puts the flange at P_PUSH
# to 1e-9 m and equals sim.default_params("lwr4plus").q0.
Q_PUSH = np.array(sim._LWR_Q_PUSH)  # one copy of the numbers, in sim.default_params
PUSH_T_ON = 0.5  # [s]: after ρ's transient (ρ − ρ∞ = 2e-7 m at 0.5 s)
PUSH_DURATION = 0.3  # t_off − t_on [s]
PUSH_LONG_DURATION = 1.0  # the sensitivity push [s]
PUSH_STEEPNESS = 30.0  # [1/s]
PUSH_SMALL_N = 10.0
PUSH_LARGE_N = 40.0
Y = np.array([0.0, 1.0, 0.0])
# Push-magnitude grids of the stiffness curve [N] (contain PUSH_SMALL_N and PUSH_LARGE_N).
FORCES_QUICK = np.arange(10.0, 60.1, 10.0)
FORCES_FULL = np.arange(2.5, 60.1, 2.5)

# --- moving contact
Q0_MOVING_DEG = np.array([0.0, 30.0, 9.0, -60.0, -14.0, 22.0, -9.0])
P0_MOVING_PAPER = np.array([-0.668, -0.058, 0.626])  # the paper's p(0) [m]
P_F_MOVING = np.array([-0.431, 0.6, 0.5])
MOVING_DURATION = 2.0  # [s]
# ISO/TS 15066 Table A.3 / A.2, back and shoulders (shared/data/iso_ts_15066.json).
BACK_STIFFNESS_N_PER_M = 35_000.0
BACK_MASS_KG = 40.0
ISO_BACK_QUASI_STATIC_N = 210.0
ISO_BACK_TRANSIENT_N = 420.0  # 2 × F_qs (footnote c)
WALL_FRACTION = 0.45  # where the back's plane crosses the straight path
RETREAT_DELAY_S = 0.3
RETREAT_SPEED = 0.5  # [m/s]
IMPEDANCE_KP = 10_073.0  # [N/m]
# ISO/TS 15066 treats a contact as transient for its first ~0.5 s; later force is compared
# with the quasi-static limit.
TRANSIENT_WINDOW_S = 0.5

FEEDFORWARDS = ("gravity", "full")
K_S = 3.0  # the paper's k_s [1/s] (for Remark 3 estimates)
# The LWR4+'s rated joint speeds (KUKA manual via CentroEPiaggio, shared/data/NOTES.md)
# [rad/s]; the simulated arm is not limited, this is only compared with.
QD_LIMIT = np.deg2rad([110.0, 110.0, 128.0, 128.0, 204.0, 184.0, 184.0])
TAU_LIMIT = np.array([176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0])  # [N·m], same source

# What the paper states (section 4.2).
PAPER = {
    "K_nominal_N_per_m": 10_073.0,
    "K_reaction_N_per_m": 204.37,
    "peak_speed_m_per_s": 0.66,
}


# ----------------------------------------------------------------------- configuration


@functools.lru_cache(maxsize=1)
def push_q0() -> np.ndarray:
    """Re-solve ``Q_PUSH``: IK at ``P_PUSH`` closest to the paper's q (MuJoCo C, ~20
    iterations, cached). Returns (7,) [rad]. Used by the tests; the scenarios use the
    stored ``Q_PUSH``."""
    from .robots.ik import ik_position

    q_paper = np.deg2rad(Q_PUSH_PAPER_DEG)
    res = ik_position(robots.load(ROBOT), SITE, P_PUSH, q_init=q_paper, q_rest=q_paper)
    if not res.converged:
        raise RuntimeError(f"IK at p_d did not converge: {res}")
    return res.q


@functools.lru_cache(maxsize=1)
def moving_start() -> np.ndarray:
    """p(0) = FK(q(0)) of the moving contact [m], (3,) (MuJoCo C kinematics)."""
    from .robots.ik import site_position

    return site_position(robots.load(ROBOT), SITE, np.deg2rad(Q0_MOVING_DEG))


def push_forces(quick: bool) -> np.ndarray:
    """The push-magnitude grid of the stiffness curve [N], (n,)."""
    return FORCES_QUICK if quick else FORCES_FULL


def push_params(amplitude: float, duration: float = PUSH_DURATION, dtype=jnp.float64, q0=None):
    """Stationary push test: ``sim.default_params("lwr4plus")`` with a +y push of
    ``amplitude`` [N] from ``PUSH_T_ON`` for ``duration`` [s]. ``q0`` (7,) [rad]: hold
    FK(q0) from q0 instead of P_PUSH from Q_PUSH (e.g. the paper's stated q).
    Returns ``sim.Params``."""
    p = sim.default_params(ROBOT, dtype)
    if q0 is None:
        q0, p_hold = Q_PUSH, P_PUSH
    else:
        from .robots.ik import site_position

        p_hold = site_position(robots.load(ROBOT), SITE, q0)
    return sim.replace(
        p,
        **{
            "q0": q0,
            "task.p0": p_hold,
            "task.pf": p_hold,
            "impact.amplitude": amplitude,
            "impact.direction": Y,
            "impact.t_on": PUSH_T_ON,
            "impact.t_off": PUSH_T_ON + duration,
            "impact.steepness": PUSH_STEEPNESS,
        },
    )


def wall_geometry() -> tuple[np.ndarray, np.ndarray, float]:
    """(point [m] (3,), unit normal (3,), time [s] at which p_d reaches the plane).

    The plane crosses the straight path p(0) → p_f at ``WALL_FRACTION`` of its length;
    its normal points back along the path (into free space, towards the arm)."""
    p0 = moving_start()
    d = P_F_MOVING - p0
    point = p0 + WALL_FRACTION * d
    normal = -d / np.linalg.norm(d)
    # Quintic fraction 10s³ − 15s⁴ + 6s⁵ = WALL_FRACTION, solved by bisection.
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if 10 * mid**3 - 15 * mid**4 + 6 * mid**5 < WALL_FRACTION:
            lo = mid
        else:
            hi = mid
    return point, normal, 0.5 * (lo + hi) * MOVING_DURATION


def moving_params(dtype=jnp.float64, with_person: bool = True):
    """Moving contact: q(0), the 2 s quintic from FK(q(0)) to p_f, the person's back
    (``with_person=False``: free motion). Impedance K_p = ``IMPEDANCE_KP``. No pulse."""
    point, normal, _ = wall_geometry()
    p = sim.default_params(ROBOT, dtype)
    return sim.replace(
        p,
        **{
            "q0": np.deg2rad(Q0_MOVING_DEG),
            "task.p0": moving_start(),
            "task.pf": P_F_MOVING,
            "task.duration": MOVING_DURATION,
            "impact.amplitude": 0.0,
            "wall.stiffness": BACK_STIFFNESS_N_PER_M if with_person else 0.0,
            "wall.point": point,
            "wall.normal": normal,
            "wall.t_on": 0.0,
            "wall.t_off": np.inf,
            "wall.mass": BACK_MASS_KG,
            "wall.retreat_delay": RETREAT_DELAY_S,
            "wall.retreat_speed": RETREAT_SPEED,
            "impedance.kp_high": IMPEDANCE_KP,
            "impedance.delay": 1e9,
        },
    )


def peak_speed() -> float:
    """max_t ‖ṗ_d(t)‖ of the moving contact's quintic [m/s] (= 1.875·L/T)."""
    return 1.875 * float(np.linalg.norm(P_F_MOVING - moving_start())) / MOVING_DURATION


def quasi_static_stiffness(q, gains=None, kv=None, axis: int = 1) -> dict:
    """The law's apparent stiffness along ``axis`` for a slow push, at configuration q.

    Quasi-statically (M q̈, C q̇ negligible, t ≫ 1/l so α ≈ 0) the inner loop gives
    q̇ = q̇_r + K_v⁻¹ Jᵀ F, hence ė = v_r + A F with the Cartesian mobility
    A = J K_v⁻¹ Jᵀ [m/(N·s)], and v_r = −c e with c = k_s + kπ²/(4ρ∞) in nominal mode
    (h linearised at ξ = 0) and c = k_s in reaction mode (h = 0). The steady error is
    e = A F / c, so K = c / A_ii. Does not depend on the feed-forward variant.

    Args: q (7,) [rad]; gains ``law.Gains`` and kv (7,) (default: the paper's).
    Returns: dict K_nominal_N_per_m, K_reaction_N_per_m, A (3×3 list), coupling A_xy/A_yy.
    """
    import mujoco

    p = sim.default_params(ROBOT, jnp.float64)
    g = gains or p.gains
    kv = np.asarray(p.kv if kv is None else kv, dtype=float)
    mj = robots.load(ROBOT)
    d = mujoco.MjData(mj)
    d.qpos[:] = np.asarray(q, dtype=float)
    mujoco.mj_kinematics(mj, d)
    mujoco.mj_comPos(mj, d)
    J = np.zeros((3, mj.nv))
    mujoco.mj_jacSite(mj, d, J, None, mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, SITE))
    A = J @ np.diag(1.0 / kv) @ J.T
    k, k_s, rho_inf = float(g.k), float(g.k_s), float(g.rho_inf)
    c_nom = k_s + k * law.h_max("sine") * math.pi / rho_inf  # = k_s + kπ²/(4ρ∞)
    return {
        "K_nominal_N_per_m": c_nom / A[axis, axis],
        "K_reaction_N_per_m": k_s / A[axis, axis],
        "A": A.tolist(),
        "coupling_xy": float(A[0, 1] / A[1, 1]),
    }


# ------------------------------------------------------------------------------ running


class Scenarios:
    """Names and ``sim.Params`` of one feed-forward variant's batch (host-side).

    Attributes: forces (n,) [N] (the curve, 0.3 s pushes); names list[str]: ``"push_<F>"``
    for each force, then (``extra``) ``"paperq_10"``, ``"paperq_40"`` (0.3 s pushes at
    the paper's stated q, holding FK(q)), ``"long_40"``, ``"paperq_long_40"`` (1 s
    pushes), and last ``"moving"``; params: stacked ``sim.Params`` (leading axis = names).
    """

    def __init__(self, forces, dtype=jnp.float64, extra: bool = True):
        self.forces = np.asarray(forces, dtype=float)
        cases = [push_params(f, dtype=dtype) for f in self.forces]
        self.names = [f"push_{f:g}" for f in self.forces]
        if extra:
            # The 1 s pushes, and the pushes at the paper's stated q (holding FK(q)).
            q_paper = np.deg2rad(Q_PUSH_PAPER_DEG)
            for f in (PUSH_SMALL_N, PUSH_LARGE_N):
                cases.append(push_params(f, dtype=dtype, q0=q_paper))
                self.names.append(f"paperq_{f:g}")
            # (Long pushes only for the large one: the nominal loop is quasi-static.)
            cases.append(push_params(PUSH_LARGE_N, PUSH_LONG_DURATION, dtype))
            self.names.append(f"long_{PUSH_LARGE_N:g}")
            cases.append(push_params(PUSH_LARGE_N, PUSH_LONG_DURATION, dtype, q0=q_paper))
            self.names.append(f"paperq_long_{PUSH_LARGE_N:g}")
        cases.append(moving_params(dtype))
        self.names.append("moving")
        self.params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *cases)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def with_forces(self, forces):
        """The same batch with the curve's amplitudes replaced (same shapes: no recompile)."""
        amp = np.asarray(self.params.impact.amplitude).copy()
        amp[: len(self.forces)] = forces
        return sim.replace(self.params, **{"impact.amplitude": amp})


def config(feedforward: str, controller: str = "proposed", record: str = "full") -> sim.Config:
    """The one ``sim.Config`` shape used here (3 s at 1 ms on the flange)."""
    return sim.Config(
        n_steps=int(round(HORIZON_S / DT)),
        controller=controller,
        feedforward=feedforward,
        record=record,
        site=SITE,
    )


FAST_XLA_FLAG = XLA_CPU_FLAG


def make_model(dtype=jnp.float64):
    """mjx model of the LWR4+ at the 1 ms control period.

    Warns once if JAX runs on CPU without ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false``:
    XLA's CPU fusion emitters turn MJX's kinematics of this 7-body chain into code that is
    ~100–1000× slower (≈ 15 closed-loop steps/s instead of ≈ 15k env-steps/s, measured).
    The flag must be set before JAX initialises its backend (the CLI and tests do it)."""
    import os
    import warnings

    if jax.default_backend() == "cpu" and FAST_XLA_FLAG not in os.environ.get("XLA_FLAGS", ""):
        warnings.warn(
            f"XLA_FLAGS lacks {FAST_XLA_FLAG}: the LWR4+ closed loop runs ~1000x slower on "
            "CPU without it (set it before JAX starts)",
            RuntimeWarning,
            stacklevel=2,
        )
    return sim.make_model(robots.load(ROBOT), dtype, dt=DT)


def run_scenarios(m, scen: Scenarios, feedforward: str):
    """One vmapped call: every rollout of ``scen`` under ``feedforward``. Returns
    ``sim.Rollout`` with numpy leaves (leading axis = ``scen.names``)."""
    r = sim.rollout_batch(m, scen.params, config(feedforward))
    return jax.tree_util.tree_map(np.asarray, r)


def run_impedance(m, dtype=jnp.float64):
    """The moving contact under the constant impedance K_p = ``IMPEDANCE_KP`` (numpy)."""
    r = sim.rollout(m, moving_params(dtype), config("full", controller="impedance"))
    return jax.tree_util.tree_map(np.asarray, r)


def take(obs, i):
    """Rollout ``i`` of a batched ``Obs`` (numpy)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[i], obs)


# ------------------------------------------------------------------------------ metrics


def push_metrics(o, amplitude: float, t_on: float, t_off: float) -> dict:
    """Metrics of one push rollout ``o`` (``sim.Obs``, numpy, time axis first).

    K_y = F_E/max|e_y| [N/m] over t ≥ t_on; max|ξ| per axis after onset; the mode
    (reaction if any |ξ_i| ≥ 1), the axis that left the funnel first, the return time
    after t_off (``metrics.return_time``) and the final error [m]."""
    after = o.t >= t_on
    e, xi = np.abs(o.e[after]), np.abs(o.xi[after])
    out_ax = np.flatnonzero((xi >= 1.0).any(axis=0))
    first = None
    if out_ax.size:
        first_idx = [int(np.argmax(xi[:, a] >= 1.0)) for a in range(3)]
        first = "xyz"[min(out_ax, key=lambda a: first_idx[a])]
    max_e = e.max(axis=0)
    return {
        "F_N": float(amplitude),
        "push_s": float(t_off - t_on),
        "max_abs_e_m": max_e.tolist(),
        "max_abs_xi": xi.max(axis=0).tolist(),
        "K_y_N_per_m": float(amplitude / max_e[1]),
        "mode": "reaction" if out_ax.size else "nominal",
        "first_axis_out": first,
        "t_max_e_y_s": float(o.t[after][int(np.argmax(e[:, 1]))]),
        "return_time_s": metrics.return_time(o.xi, o.t, t_off),
        "final_abs_e_m": float(np.abs(o.e[-1]).max()),
    }


def moving_metrics(o, dt: float = DT) -> dict:
    """Metrics of one moving-contact rollout ``o`` (``sim.Obs``, numpy).

    Contact: first/last instants with ‖F‖ > 0; peak ‖F‖ and when; the largest force more
    than ``TRANSIENT_WINDOW_S`` after the first contact (compared with F_qs); time with any
    |ξ_i| ≥ 1 (reaction time); the last reaction instant; return to nominal = the first
    instant after which |ξ| < 1 for good, minus the last contact instant (the person has
    moved away). Times [s], forces [N], errors [m]."""
    f = np.linalg.norm(o.force, axis=1)
    t = o.t
    touch = f > 0
    react = np.any(np.abs(o.xi) >= 1.0, axis=1)
    res = {
        "contact": bool(touch.any()),
        "peak_force_N": float(f.max()),
        "t_peak_force_s": float(t[int(np.argmax(f))]),
        "reaction_time_s": float(react.sum() * dt),
        "max_abs_e_m": float(np.abs(o.e).max()),
        "final_abs_e_m": float(np.abs(o.e[-1]).max()),
        "min_inv_cond": float(np.min(o.inv_cond)),
        "max_abs_u_Nm": float(np.abs(o.u).max()),
        "max_abs_qd_rad_s": float(np.abs(o.qd).max()),
        "max_abs_u_per_joint_Nm": np.abs(o.u).max(axis=0).tolist(),
        "max_abs_qd_per_joint_rad_s": np.abs(o.qd).max(axis=0).tolist(),
        "q_range_deg": [np.rad2deg(o.q.min(axis=0)).tolist(), np.rad2deg(o.q.max(axis=0)).tolist()],
    }
    if touch.any():
        i0, i1 = int(np.argmax(touch)), int(np.flatnonzero(touch)[-1])
        late = touch & (t >= t[i0] + TRANSIENT_WINDOW_S)
        res.update(
            t_contact_s=float(t[i0]),
            t_release_s=float(t[i1] + dt),
            contact_duration_s=float(t[i1] + dt - t[i0]),
            first_peak_N=metrics.first_peak(f, t)[0],
            late_peak_force_N=float(f[late].max()) if late.any() else 0.0,
        )
    if react.any():
        last = int(np.flatnonzero(react)[-1])
        res["t_first_reaction_s"] = float(t[int(np.argmax(react))])
        res["t_last_reaction_s"] = float(t[last])
        res["nominal_again_s"] = float(t[last] + dt) if last < len(t) - 1 else float("inf")
        if touch.any():
            res["return_after_release_s"] = res["nominal_again_s"] - res["t_release_s"]
            i1 = min(int(round(res["t_release_s"] / dt)), len(t) - 1)
            xi_rel = float(np.abs(o.xi[i1]).max())
            res["xi_at_release"] = xi_rel
            # Remark 3 with k_s = 3 1/s: ln|ξ(t_e)|/k_s once the disturbance is gone.
            res["remark3_return_s"] = float(np.log(max(xi_rel, 1.0)) / K_S)
    return res


def curve(forces, xi_all, xi_y, e_y) -> dict:
    """Stiffness curve of one variant: K = F/max|e_y| (n,), modes by any axis (|ξ_i| ≥ 1),
    the thresholds by any axis and by the y axis alone (``experiments.stiffness_curve``'s
    ``mode_axes="axis"``) as grid brackets, and the plateau medians: nominal over the forces with
    every |ξ_i| < 1, reaction over F ≥ 30 N with |ξ_y| ≥ 1 (forces where only x has left
    its funnel still see the nominal y stiffness and belong to neither plateau)."""
    forces = np.asarray(forces, dtype=float)
    K = forces / np.asarray(e_y)
    nom = np.asarray(xi_all) < 1.0
    y_out = np.asarray(xi_y) >= 1.0
    react = y_out & (forces >= experiments.REACTION_MIN_FORCE_N)
    if not react.any():
        react = y_out
    return {
        "forces_N": forces.tolist(),
        "K_N_per_m": K.tolist(),
        "max_abs_xi_all": np.asarray(xi_all).tolist(),
        "max_abs_xi_y": np.asarray(xi_y).tolist(),
        "threshold_bracket_N": list(metrics.threshold_from_grid(forces, xi_all)),
        "threshold_y_bracket_N": list(metrics.threshold_from_grid(forces, xi_y)),
        "K_nominal_N_per_m": float(np.median(K[nom])) if nom.any() else float("nan"),
        "K_reaction_N_per_m": float(np.median(K[react])) if react.any() else float("nan"),
    }


def _axis_max_after(obs, t_on, axis=None):
    """max over t ≥ t_on of |x| per rollout; x = ξ (all axes) or ξ/e on ``axis``."""
    after = obs.t >= t_on
    xi = np.abs(obs.xi)
    if axis is None:
        xi = xi.max(axis=-1)
    else:
        xi = xi[..., axis]
    return np.where(after, xi, 0.0).max(axis=1)


# ------------------------------------------------------------------------------ figures


def fig_push(obs: dict, path, small=PUSH_SMALL_N, large=PUSH_LARGE_N):
    """Paper Fig. 10: push force F_y [N] (top) and errors e_x, e_y, e_z [mm] with ±ρ
    (bottom), small push (left) and large push (right); solid: gravity-only feed-forward,
    dashed: full. ``obs[(ff, F)]`` is a ``sim.Obs`` of one rollout (numpy)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 6), sharex=True)
    cols = {"x": "tab:blue", "y": "tab:green", "z": "black"}
    for j, F in enumerate((small, large)):
        for ff, ls in (("gravity", "-"), ("full", "--")):
            if (ff, F) not in obs:
                continue
            o = obs[(ff, F)]
            keep = (o.t >= PUSH_T_ON - 0.2) & (o.t <= PUSH_T_ON + 1.7)
            t = o.t[keep]
            axes[0, j].plot(t, o.force[keep, 1], color="0.3", ls=ls, label=f"F_y ({ff})")
            for i, c in enumerate("xyz"):
                axes[1, j].plot(
                    t, 1e3 * o.e[keep, i], color=cols[c], ls=ls, label=f"$e_{c}$ ({ff})"
                )
        rho = 1e3 * obs[("gravity", F)].rho[keep, 0]
        axes[1, j].plot(t, rho, "r:", lw=1, label=r"$\pm\rho$")
        axes[1, j].plot(t, -rho, "r:", lw=1)
        axes[0, j].set_title(f"{F:g} N push along y ({PUSH_DURATION:g} s)")
        axes[0, j].set_ylabel("force [N]")
        axes[1, j].set_ylabel("error [mm]")
        axes[1, j].set_xlabel("t [s]")
        if F == large:
            axes[1, j].set_ylim(-1e3 * 0.12, 1e3 * 0.12)
        axes[1, j].legend(fontsize=7, ncol=2, loc="lower right")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("LWR4+ stationary push test (paper Fig. 10)")
    return plots.save(fig, path)


def fig_curve(curves: dict, path):
    """K = F/max|e_y| [N/m] (log) vs push magnitude, both variants, modes marked."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for ff, mk in (("gravity", "o"), ("full", "s")):
        if ff not in curves:
            continue
        c = curves[ff]
        f, K = np.asarray(c["forces_N"]), np.asarray(c["K_N_per_m"])
        nom = np.asarray(c["max_abs_xi_all"]) < 1
        y_out = np.asarray(c["max_abs_xi_y"]) >= 1
        mixed = ~nom & ~y_out
        ax.semilogy(f, K, "-", color="0.6", lw=0.8)
        ax.semilogy(f[nom], K[nom], mk, color="tab:blue", ms=4, label=f"nominal ({ff})")
        ax.semilogy(f[y_out], K[y_out], mk, color="tab:red", ms=4, label=f"reaction ({ff})")
        if mixed.any():
            ax.semilogy(
                f[mixed],
                K[mixed],
                mk,
                color="tab:orange",
                ms=4,
                label=f"x out of its funnel, y in ({ff})",
            )
    for val, lab in (
        (PAPER["K_nominal_N_per_m"], "paper nominal"),
        (PAPER["K_reaction_N_per_m"], "paper reaction"),
    ):
        ax.axhline(val, color="k", ls=":", lw=0.8)
        ax.text(f[0], val * 1.1, lab, fontsize=7)
    ax.set_xlabel("push magnitude F_E along y [N]")
    ax.set_ylabel("apparent stiffness F_E / max|e_y| [N/m]")
    ax.set_title(f"LWR4+ apparent stiffness ({PUSH_DURATION:g} s pushes)")
    ax.legend(fontsize=7)
    return plots.save(fig, path)


def fig_moving_path(o_prop, o_imp, path):
    """Paper Fig. 13: flange position p(t) and desired p_d(t) per axis [m]."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for i, c in enumerate("xyz"):
        axes[i].plot(o_prop.t, o_prop.pd[:, i], "k--", lw=1, label="$p_d$")
        axes[i].plot(o_prop.t, o_prop.p[:, i], color="tab:blue", label="proposed (gravity ff)")
        axes[i].plot(
            o_imp.t,
            o_imp.p[:, i],
            color="tab:red",
            lw=0.8,
            label=f"impedance {IMPEDANCE_KP:,.0f} N/m",
        )
        axes[i].set_ylabel(f"{c} [m]")
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("LWR4+ moving contact with a person's back: position (paper Fig. 13)")
    return plots.save(fig, path)


def fig_moving_force(runs: dict, path):
    """Paper Fig. 14: contact force components and ‖F‖ [N] (top, with the ISO/TS 15066
    back limits), errors e [mm] with ±ρ (middle), |ξ| max over axes (bottom)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    colors = {
        "proposed, gravity ff": "tab:blue",
        "proposed, full ff": "tab:green",
        "impedance": "tab:red",
    }
    for name, o in runs.items():
        c = colors.get(name, None)
        axes[0].plot(o.t, np.linalg.norm(o.force, axis=1), color=c, label=f"‖F‖ {name}")
        if name != "impedance":
            for i, ls in zip(range(3), ("-", "--", ":"), strict=True):
                axes[1].plot(
                    o.t, 1e3 * o.e[:, i], color=c, ls=ls, lw=0.9, label=f"$e_{'xyz'[i]}$ {name}"
                )
            axes[2].plot(o.t, np.abs(o.xi).max(axis=1), color=c, label=name)
    o = next(iter(runs.values()))
    axes[1].plot(o.t, 1e3 * o.rho[:, 0], "r:", lw=1)
    axes[1].plot(o.t, -1e3 * o.rho[:, 0], "r:", lw=1)
    axes[0].axhline(ISO_BACK_TRANSIENT_N, color="k", ls="--", lw=0.8)
    axes[0].axhline(ISO_BACK_QUASI_STATIC_N, color="k", ls=":", lw=0.8)
    axes[0].text(o.t[0], ISO_BACK_TRANSIENT_N * 1.02, "ISO/TS 15066 back, transient", fontsize=7)
    axes[0].text(o.t[0], ISO_BACK_QUASI_STATIC_N * 1.02, "quasi-static", fontsize=7)
    axes[2].axhline(1.0, color="k", ls=":", lw=0.8)
    axes[2].set_yscale("log")
    axes[0].set_ylabel("contact force [N]")
    axes[1].set_ylabel("error [mm]")
    axes[2].set_ylabel(r"max$_i$ |ξ_i|")
    axes[2].set_xlabel("t [s]")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=6, ncol=2)
    axes[2].legend(fontsize=7)
    fig.suptitle("LWR4+ moving contact: forces and errors (paper Figs. 13-14)")
    return plots.save(fig, path)


# ------------------------------------------------------------------------- reproduction


_pct = metrics.pct_difference


def reproduce_section(
    out_dir,
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
    feedforwards: tuple[str, ...] = FEEDFORWARDS,
) -> tuple[dict, list[str], list[pathlib.Path]]:
    """The paper's section 4.2 on the simulated LWR4+: figures, metrics, report rows.

    Args:
      out_dir: folder for the PNGs (created).
      quick: the 10 N push grid and no threshold refinement (the full run: 2.5 N grid and
        batched bisection of the any-axis threshold to 0.25 N, re-using the program).
      progress: optional callback, called with a short stage name after each stage
        (``len(feedforwards) + 2`` calls).
      feedforwards: the variants to run, a subset of ("gravity", "full") containing
        "gravity" (the paper's experiment). Each is one compiled program; "full" is the
        most expensive to compile (≈ 1–2 min on a busy 2-core CPU), so a caller short of
        time may pass ("gravity",).
    Returns:
      (metrics, rows, figures): ``metrics`` a JSON-able dict (keys ``lwr.*``); ``rows``
      markdown table rows "| quantity | paper | this run | difference |" followed by
      "- ..." note lines (explanations of the differences > 20 %); ``figures`` the PNGs.
    """
    t_start = time.time()
    ffs = tuple(feedforwards)
    if "gravity" not in ffs or not set(ffs) <= set(FEEDFORWARDS):
        raise ValueError(
            f"feedforwards must contain 'gravity' and be within {FEEDFORWARDS}, got {ffs}"
        )
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    step = progress or (lambda s: None)
    p_def = sim.default_params(ROBOT, jnp.float64)
    g = p_def.gains
    sim.check_discretisation(g.k, g.rho_inf, DT)
    ratio = float(g.k) * math.pi**2 * DT / (4 * float(g.rho_inf))
    m = make_model()
    scen = Scenarios(push_forces(quick))
    nF = len(scen.forces)
    res, curves = {}, {}
    for ff in ffs:
        r = run_scenarios(m, scen, ff)
        res[ff] = r
        xi_all = _axis_max_after(take(r.obs, slice(0, nF)), PUSH_T_ON)
        c = curve(
            scen.forces,
            xi_all,
            _axis_max_after(take(r.obs, slice(0, nF)), PUSH_T_ON, axis=1),
            np.where(r.obs.t[:nF] >= PUSH_T_ON, np.abs(r.obs.e[:nF, :, 1]), 0).max(axis=1),
        )
        lo, hi = c["threshold_bracket_N"]
        if not quick and np.isfinite(hi) and lo > 0:

            def evaluate(f, ff=ff):
                # The same compiled program (same shapes), new amplitudes.
                rr = sim.rollout_batch(m, scen.with_forces(f), config(ff))
                return _axis_max_after(take(rr.obs, slice(0, nF)), PUSH_T_ON)

            lo, hi, _ = metrics.bisect_threshold(evaluate, lo, hi, batch=nF, tol=0.25)
        c["threshold_N"] = lo
        c["threshold_refined_bracket_N"] = [lo, hi]
        curves[ff] = c
        step(f"LWR4+ proposed law, {ff} feed-forward")
    imp = run_impedance(m)
    step("LWR4+ impedance baseline")

    pushes, obs_push = {}, {}
    for ff in ffs:
        for F in (PUSH_SMALL_N, PUSH_LARGE_N):
            o = take(res[ff].obs, scen.index(f"push_{F:g}"))
            obs_push[(ff, F)] = o
            pushes[f"{ff}.push_{F:g}N"] = push_metrics(o, F, PUSH_T_ON, PUSH_T_ON + PUSH_DURATION)
            for tag, dur in (
                ("long", PUSH_LONG_DURATION),
                ("paperq", PUSH_DURATION),
                ("paperq_long", PUSH_LONG_DURATION),
            ):
                if f"{tag}_{F:g}" not in scen.names:
                    continue
                o = take(res[ff].obs, scen.index(f"{tag}_{F:g}"))
                pushes[f"{ff}.{tag}_{F:g}N"] = push_metrics(o, F, PUSH_T_ON, PUSH_T_ON + dur)
    moving = {}
    obs_moving = {}
    for ff in ffs:
        o = take(res[ff].obs, scen.index("moving"))
        obs_moving[f"proposed, {ff} ff"] = o
        moving[ff] = moving_metrics(o)
    obs_moving["impedance"] = imp.obs
    moving["impedance"] = moving_metrics(imp.obs)
    point, normal, t_wall = wall_geometry()
    diverged = {
        ff: [n for n, dv in zip(scen.names, res[ff].summary.diverged, strict=True) if dv]
        for ff in ffs
    }
    diverged["impedance"] = ["moving"] if bool(imp.summary.diverged) else []

    figures = [
        fig_push(obs_push, out / "lwr_fig10_push.png"),
        fig_curve(curves, out / "lwr_stiffness.png"),
        fig_moving_path(obs_moving["proposed, gravity ff"], imp.obs, out / "lwr_fig13_path.png"),
        fig_moving_force(obs_moving, out / "lwr_fig14_force.png"),
    ]
    step("LWR4+ figures")

    mt = {
        "lwr.q_push_deg": np.rad2deg(Q_PUSH).tolist(),
        "lwr.q_push_paper_deg": Q_PUSH_PAPER_DEG.tolist(),
        "lwr.q_push_distance_deg": float(np.linalg.norm(np.rad2deg(Q_PUSH) - Q_PUSH_PAPER_DEG)),
        "lwr.discretisation_ratio": ratio,
        "lwr.quasi_static": {
            "q_push": quasi_static_stiffness(Q_PUSH),
            "q_paper": quasi_static_stiffness(np.deg2rad(Q_PUSH_PAPER_DEG)),
        },
        "lwr.push": pushes,
        "lwr.curve": curves,
        "lwr.moving": moving,
        "lwr.moving.p0_m": moving_start().tolist(),
        "lwr.moving.p0_paper_m": P0_MOVING_PAPER.tolist(),
        "lwr.moving.p0_offset_m": float(np.linalg.norm(moving_start() - P0_MOVING_PAPER)),
        "lwr.moving.peak_speed_m_per_s": peak_speed(),
        "lwr.moving.wall_point_m": point.tolist(),
        "lwr.moving.wall_normal": normal.tolist(),
        "lwr.moving.t_pd_at_wall_s": t_wall,
        "lwr.diverged": diverged,
        "lwr.quick": quick,
        "lwr.feedforwards": list(ffs),
        "lwr.seconds": time.time() - t_start,
    }
    return mt, _rows(mt), figures


def _rows(mt: dict) -> list[str]:
    """Markdown rows "| quantity | paper | this run | difference |", then note lines."""
    P = mt["lwr.push"]
    mv = mt["lwr.moving"]
    cv = mt["lwr.curve"]
    qs = mt["lwr.quasi_static"]
    Kn, Kr = PAPER["K_nominal_N_per_m"], PAPER["K_reaction_N_per_m"]
    rows, big = [], []
    ffs = tuple(mt.get("lwr.feedforwards", FEEDFORWARDS))

    def row(name, paper, ours, fmt="{:,.0f}", diff=None, check=None):
        d = diff if diff is not None else f"{_pct(ours, paper):+.0f}%"
        ps = paper if isinstance(paper, str) else fmt.format(paper)
        os_ = ours if isinstance(ours, str) else fmt.format(ours)
        rows.append(f"| {name} | {ps} | {os_} | {d} |")
        if check is not None and abs(_pct(ours, paper)) > 20:
            big.append(check)

    S, L = PUSH_SMALL_N, PUSH_LARGE_N
    for ff in ffs:
        s, lg = P[f"{ff}.push_{S:g}N"], P[f"{ff}.push_{L:g}N"]
        row(
            f"LWR4+ nominal stiffness F/max\\|e_y\\|, {S:g} N y-push "
            f"({PUSH_DURATION:g} s), {ff} ff [N/m] ({s['mode']})",
            Kn,
            s["K_y_N_per_m"],
            check="nominal",
        )
        row(
            f"LWR4+ reaction stiffness, {L:g} N y-push ({PUSH_DURATION:g} s), {ff} ff [N/m] "
            f"({lg['mode']})",
            Kr,
            lg["K_y_N_per_m"],
            check="reaction",
        )
        ll = P[f"{ff}.long_{L:g}N"]
        row(
            f"LWR4+ reaction stiffness, {L:g} N y-push of {PUSH_LONG_DURATION:g} s, {ff} ff "
            f"[N/m] ({ll['mode']})",
            Kr,
            ll["K_y_N_per_m"],
            check="reaction",
        )
    for ff in ffs:
        ps, pl = P[f"{ff}.paperq_{S:g}N"], P[f"{ff}.paperq_long_{L:g}N"]
        row(
            f"same at the paper's stated q (holding FK(q)): nominal, {S:g} N, {ff} ff [N/m] "
            f"({ps['mode']})",
            Kn,
            ps["K_y_N_per_m"],
        )
        row(
            f"same at the paper's stated q: reaction, {L:g} N ({PUSH_DURATION:g} s), {ff} ff "
            f"[N/m] ({P[f'{ff}.paperq_{L:g}N']['mode']})",
            Kr,
            P[f"{ff}.paperq_{L:g}N"]["K_y_N_per_m"],
        )
        row(
            f"same at the paper's stated q: reaction, {L:g} N for {PUSH_LONG_DURATION:g} s, "
            f"{ff} ff [N/m] ({pl['mode']})",
            Kr,
            pl["K_y_N_per_m"],
        )
    for tag, label in (("q_push", "our IK q"), ("q_paper", "the paper's q")):
        row(
            f"quasi-static nominal stiffness (k_s + kπ²/4ρ∞)/(J K_v⁻¹ Jᵀ)_yy at {label} [N/m]",
            Kn,
            qs[tag]["K_nominal_N_per_m"],
        )
        row(
            f"quasi-static reaction stiffness k_s/(J K_v⁻¹ Jᵀ)_yy at {label} [N/m]",
            Kr,
            qs[tag]["K_reaction_N_per_m"],
        )
    for ff in ffs:
        c = cv[ff]
        lo, hi = c["threshold_N"], c["threshold_refined_bracket_N"][1]
        row(
            f"LWR4+ y-push nominal-mode threshold (any axis), {ff} ff [N]",
            "not stated",
            f"{lo:.2f} (bracket {lo:.2f}-{hi:.2f})",
            diff="—",
        )
        row(
            f"LWR4+ stiffness-curve plateaus (medians: nominal / reaction, F ≥ 30 N), {ff} ff "
            "[N/m]",
            f"{Kn:,.0f} / {Kr:,.0f}",
            f"{c['K_nominal_N_per_m']:,.0f} / {c['K_reaction_N_per_m']:,.0f}",
            diff=f"{_pct(c['K_nominal_N_per_m'], Kn):+.0f}% / "
            f"{_pct(c['K_reaction_N_per_m'], Kr):+.0f}%",
        )
    sp = mt["lwr.moving.peak_speed_m_per_s"]
    row(
        "moving contact: peak speed of p_d [m/s]",
        PAPER["peak_speed_m_per_s"],
        sp,
        fmt="{:.3f}",
        diff=f"{_pct(sp, PAPER['peak_speed_m_per_s']):+.1f}%",
    )
    rows.append(
        f"| moving contact: p(0) [m] | {P0_MOVING_PAPER.tolist()} | FK(q(0)) = "
        f"{np.round(mt['lwr.moving.p0_m'], 5).tolist()} | "
        f"{1e3 * mt['lwr.moving.p0_offset_m']:.1f} mm apart |"
    )
    g, im = mv["gravity"], mv["impedance"]
    for ff in ffs:
        d = mv[ff]
        late = d.get("late_peak_force_N", 0.0)
        back = d.get("return_after_release_s", float("nan"))
        rows += [
            f"| moving contact, {ff} ff: peak contact force [N] (ISO/TS 15066 back: "
            f'{ISO_BACK_TRANSIENT_N:g} N transient) | "relatively low" | '
            f"{d['peak_force_N']:.1f} at {d['t_peak_force_s']:.3f} s | "
            f"{'below' if d['peak_force_N'] < ISO_BACK_TRANSIENT_N else 'ABOVE'} the limit |",
            f"| moving contact, {ff} ff: largest force ≥ {TRANSIENT_WINDOW_S:g} s after first "
            f"contact [N] (ISO quasi-static {ISO_BACK_QUASI_STATIC_N:g} N) | — | {late:.1f} | "
            f"{'below' if late < ISO_BACK_QUASI_STATIC_N else 'ABOVE'} the limit |",
            f"| moving contact, {ff} ff: time in reaction mode [s] | not stated | "
            f"{d['reaction_time_s']:.3f} (from {d.get('t_first_reaction_s', float('nan')):.3f}"
            f" s) | — |",
            f"| moving contact, {ff} ff: back in nominal mode after the person has gone "
            f'| "errors returning within the high stiffness region" | '
            f"{back:.3f} s after the last contact ({d.get('t_release_s', float('nan')):.3f} → "
            f"{d.get('nominal_again_s', float('nan')):.3f} s; Remark 3: "
            f"{d.get('remark3_return_s', float('nan')):.3f} s) | "
            f"{'holds' if np.isfinite(back) else 'does not hold'} |",
        ]
    rows.append(
        f"| moving contact: peak force, proposed (gravity ff) < impedance "
        f"{IMPEDANCE_KP:,.0f} N/m | qualitative | {g['peak_force_N']:.1f} N < "
        f"{im['peak_force_N']:.1f} N | "
        f"{'holds' if g['peak_force_N'] < im['peak_force_N'] else 'does not hold'} |"
    )
    qsp, qsq = qs["q_push"], qs["q_paper"]
    notes = [
        "",
        "- LWR4+ push test: the paper's q does not reach its p_d with the standard "
        "kinematics (FK ≈ [−0.431, 0.001, 0.160] m); the default holds p_d at the IK "
        f"configuration closest to it, q = {np.round(mt['lwr.q_push_deg'], 2).tolist()} deg "
        f"({mt['lwr.q_push_distance_deg']:.0f} deg away), and the rows 'at the paper's "
        "stated q' hold FK(q) instead. Pushes: smooth +y pulses (steepness "
        f"{PUSH_STEEPNESS:g} 1/s) from t = {PUSH_T_ON:g} s, one per rollout; the paper's "
        "were by hand, profile and magnitude unknown.",
        f"- Discretisation: k·π²·dt/(4ρ∞) = {mt['lwr.discretisation_ratio']:.3f} at "
        "dt = 1 ms (limit 1).",
    ]
    if big:
        notes.append(
            "- Why the stiffnesses differ from the paper's by more than 20%: (i) for a slow "
            "push the law's stiffness is the quasi-static K = c/(J K_v⁻¹ Jᵀ)_yy (c = k_s + "
            "kπ²/(4ρ∞) = 200.4 1/s nominal, k_s = 3 1/s reaction), i.e. it is set by the "
            "configuration: at our IK q it is "
            f"{qsp['K_nominal_N_per_m']:,.0f} / {qsp['K_reaction_N_per_m']:,.0f} N/m, at the "
            f"paper's stated q {qsq['K_nominal_N_per_m']:,.0f} / "
            f"{qsq['K_reaction_N_per_m']:,.0f} N/m — the latter within "
            f"{abs(_pct(qsq['K_reaction_N_per_m'], Kr)):.0f}% of the paper's reaction figure "
            f"and {abs(_pct(qsq['K_nominal_N_per_m'], Kn)):.0f}% of its nominal one, which "
            "suggests the push was done at the stated q and the stated p_d is the moving "
            "test's target; (ii) in reaction mode the error builds up with time constant "
            "1/k_s = 0.33 s, so F/max|e| of a 0.3 s push is several times the quasi-static "
            "value and a 1 s push gets closer (the human push was presumably slow and long); "
            "(iii) the paper's force is KUKA's torque-based estimate and the real joints add "
            "friction and KUKA's own torque loops, ours is the exact applied force on a "
            "frictionless model; (iv) the AUTh inertias are shape-based estimates, which "
            "matter for the gravity-only variant (uncompensated inertial forces make its "
            "nominal stiffness ≈ 20% lower than with the full feed-forward)."
        )
    notes.append(
        "- LWR4+ y-pushes leave the funnel through the x axis first: J K_v⁻¹ Jᵀ is not "
        f"diagonal (A_xy/A_yy = {qsp['coupling_xy']:.2f} at our q, {qsq['coupling_xy']:.2f} "
        "at the paper's), so a y-force also moves the flange along x. The thresholds here "
        "count any axis (as `ppcr stiffness --robot lwr4plus` does); the y axis alone "
        '(`experiments.stiffness_curve(..., mode_axes="axis")`, the arm3 definition) '
        "would put them at the grid brackets "
        + ", ".join(f"{ff} {cv[ff]['threshold_y_bracket_N']}" for ff in ffs)
        + " N."
    )
    notes.append(
        f"- Moving contact: the back (35 N/mm, 40 kg; ISO/TS 15066 Table A.3) is a plane "
        f"normal to the path {100 * WALL_FRACTION:.0f}% of the way along (p_d reaches it at "
        f"{mt['lwr.moving.t_pd_at_wall_s']:.2f} s); the person walks away along the path at "
        f"{RETREAT_SPEED:g} m/s from {RETREAT_DELAY_S:g} s after the first contact. The "
        f"first peak ({g['first_peak_N']:.0f} N gravity ff"
        + (f", {mv['full']['first_peak_N']:.0f} N full ff" if "full" in mv else "")
        + ") is the passive impact of the arm's "
        "reflected mass on the 35 N/mm spring within ~10 ms, before any controller acts; "
        "then the law is in reaction mode, the arm bounces off and follows the retreating "
        "person with forces of tens of N, while the "
        f"{IMPEDANCE_KP:,.0f} N/m impedance (paper's nominal LWR stiffness; M_d = Λ(q), full "
        f"model) keeps pushing to {im['peak_force_N']:.0f} N and shoves the person away."
    )
    for ff in (*ffs, "impedance"):
        d = mv[ff]
        qd = np.asarray(d["max_abs_qd_per_joint_rad_s"])
        u = np.asarray(d["max_abs_u_per_joint_Nm"])
        over_qd = [f"q{j + 1} {qd[j]:.1f} rad/s" for j in np.flatnonzero(qd > QD_LIMIT)]
        over_u = [f"u{j + 1} {u[j]:.0f} N·m" for j in np.flatnonzero(u > TAU_LIMIT)]
        if over_qd or over_u:
            notes.append(
                f"- Moving contact, {ff}{'' if ff == 'impedance' else ' ff'}: stable (no "
                "divergence), but beyond the real LWR4+'s ratings (the model has no limits): "
                f"{', '.join(over_qd + over_u)}."
                + (
                    ""
                    if ff == "impedance"
                    else " The wrist gains K_v6 = 0.25, K_v7 = 0.025 N·m·s/rad leave the wrist "
                    "nearly undamped, so the impact whips joint 6 (it folds by up to "
                    f"{np.ptp(np.asarray(d['q_range_deg']), axis=0)[5]:.0f} deg)"
                )
                + (
                    "; with the full feed-forward, M q̈_r (q̈_r from v̇_r at the "
                    "impact: v̇_r contains (α + k_s + k h′(ξ)/ρ)·ė, up to 200 1/s × the jump in ė) "
                    "spikes the torque."
                    if ff == "full"
                    else ("" if ff == "impedance" else ".")
                )
            )
    dv = {k: v for k, v in mt["lwr.diverged"].items() if v}
    if dv:
        notes.append(f"- DIVERGED LWR4+ rollouts: {dv}")
    return rows + notes
