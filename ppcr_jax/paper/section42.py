"""The paper's section 4.2 (KUKA LWR4+) on the simulated arm (``robots.get("lwr4plus")``).

Two scenarios, both with the paper's gains ρ0 = 0.01 m, ρ∞ = 0.005 m, l = 20 1/s,
k_s = 3 1/s, k = 0.4 m/s, K_v = diag(25, 50, 25, 25, 2.5, 0.25, 0.025) N·m·s/rad, the exact
pseudo-inverse (λ = 0; J is well conditioned on both paths) and a 1 ms control period
(k·π²·dt/(4ρ∞) = 0.197, well inside ``theorem1.DISCRETISATION_LIMIT``):

*Stationary push test* (paper Fig. 10; scenario ``push``). The flange holds
p_d = ``robots.lwr4plus.P_PUSH`` from rest at ``Q_PUSH`` (e(0) = 0): the IK configuration
at p_d closest to the paper's stated q, which puts the flange elsewhere with the standard
kinematics (‖q − q_paper‖ ≈ 74 deg). The paper pushed by hand; we push with the robot's
stiffness-test pulse along +y (on at 0.5 s, off at 0.8 s, steepness 30 1/s), one push per
rollout. Apparent stiffness K = F_E / max_{t ≥ t_on} |e_y| [N/m]. A 1 s push of 40 N shows
how much the reaction figure depends on the push duration, and the same pushes at the
paper's stated q (holding FK(q)) how much it depends on the configuration;
``quasi_static_stiffness`` gives the slow-push limit K = c/(J K_v⁻¹ Jᵀ)_yy.

*Moving contact with a person's back* (paper Figs. 11-14; ``scenarios.moving_contact``):
the 2 s quintic from FK(q(0)) into ISO/TS 15066's back/shoulder body model, which walks
away 0.3 s after the first contact; compared with a constant impedance of K_p = 10,073 N/m
(``moving_contact.IMPEDANCE_KP``; M_d = Λ(q), full model, controller "impedance").

Both scenarios run under both feed-forward variants: ``"gravity"`` (the paper's experiment,
u = −K_v s_q + G) and ``"full"`` (28). All rollouts of one variant (the push grid of the
stiffness curve, which contains the 10 N and 40 N pushes, the extra pushes and the moving
contact) are one vmapped call on one 3 s horizon, so ``reproduce_section`` compiles three
programs (proposed/gravity, proposed/full, impedance). The stiffness curve is
``analysis.curve_from_summary`` of that batch's summaries.

Units: m, s, N, N·m, rad (deg only where named ``*_DEG``). float64.
"""

from __future__ import annotations

import math
import pathlib
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from .. import robots, scenarios
from ..analysis import curve_from_summary, metrics, refine_threshold
from ..core import law, theorem1
from ..core.types import Config, replace
from ..engine import make_model as _make_model
from ..engine import rollout, rollout_batch
from ..engine.loop import engine_ran
from ..robots.lwr4plus import Q_PUSH, Q_PUSH_PAPER_DEG
from ..scenarios import moving_contact
from . import figures

__all__ = [
    "DT",
    "FEEDFORWARDS",
    "PUSH_LARGE_N",
    "PUSH_SMALL_N",
    "Scenarios",
    "config",
    "make_model",
    "moving_metrics",
    "push_forces",
    "push_metrics",
    "quasi_static_stiffness",
    "reproduce_section",
    "run_impedance",
    "run_scenarios",
    "take",
]

ROBOT = robots.get("lwr4plus")
DT = 1e-3  # control period [s] (= the MJCF's physics step)
HORIZON_S = moving_contact.HORIZON_S  # every rollout of a batch [s]
FEEDFORWARDS = ("gravity", "full")

# --- stationary push test (timing: the robot's stiffness test)
PUSH_T_ON = ROBOT.stiffness.t_on  # [s], after ρ's transient (ρ − ρ∞ = 2e-7 m at 0.5 s)
PUSH_DURATION = ROBOT.stiffness.t_off - ROBOT.stiffness.t_on  # [s]
PUSH_LONG_DURATION = 1.0  # the sensitivity push [s]
PUSH_SMALL_N = 10.0  # stays in the funnel
PUSH_LARGE_N = 40.0  # leaves it
# Push-magnitude grids of the stiffness curve [N] (contain PUSH_SMALL_N and PUSH_LARGE_N).
FORCES_QUICK = np.arange(10.0, 60.1, 10.0)
FORCES_FULL = np.arange(2.5, 60.1, 2.5)
# The full run bisects the any-axis threshold to this bracket width [N] (a tenth of the
# grid step; finer adds compiled-batch calls for no visible change in the report).
THRESHOLD_TOL_N = 0.25

# --- moving contact. ISO/TS 15066 treats a contact as transient for its first ~0.5 s;
# later force is compared with the quasi-static limit.
TRANSIENT_WINDOW_S = 0.5


def push_forces(quick: bool) -> np.ndarray:
    """The push-magnitude grid of the stiffness curve [N], (n,)."""
    return FORCES_QUICK if quick else FORCES_FULL


def _push(amplitude: float, duration: float = PUSH_DURATION, dtype=jnp.float64, q0=None):
    """Scenario ``push`` with a +y push of ``amplitude`` [N] from ``PUSH_T_ON`` for
    ``duration`` [s]; ``q0`` (7,) [rad]: hold FK(q0) from q0 (e.g. the paper's stated q)
    instead of P_PUSH from Q_PUSH. Returns ``Params``."""
    p = scenarios.params("push", ROBOT, dtype)
    upd = {"impact.amplitude": amplitude, "impact.t_off": PUSH_T_ON + duration}
    if q0 is not None:
        hold = ROBOT.hold_point(q0)
        upd.update({"q0": q0, "task.p0": hold, "task.pf": hold})
    return replace(p, **upd)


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
    p = ROBOT.params(jnp.float64)
    g = gains or p.gains
    kv = np.asarray(p.kv if kv is None else kv, dtype=float)
    mj = ROBOT.load()
    d = mujoco.MjData(mj)
    d.qpos[:] = np.asarray(q, dtype=float)
    mujoco.mj_kinematics(mj, d)
    mujoco.mj_comPos(mj, d)
    J = np.zeros((3, mj.nv))
    sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, ROBOT.site)
    mujoco.mj_jacSite(mj, d, J, None, sid)
    A = J @ np.diag(1.0 / kv) @ J.T
    k, k_s, rho_inf = float(g.k), float(g.k_s), float(g.rho_inf)
    c_nom = k_s + k * law.h_max("sine") * math.pi / rho_inf  # = k_s + kπ²/(4ρ∞)
    return {
        "K_nominal_N_per_m": c_nom / A[axis, axis],
        "K_reaction_N_per_m": k_s / A[axis, axis],
        "A": A.tolist(),
        "coupling_xy": float(A[0, 1] / A[1, 1]),
    }


class Scenarios:
    """Names and ``Params`` of one feed-forward variant's batch (host-side).

    Attributes: forces (n,) [N] (the curve, 0.3 s pushes); names list[str]: ``"push_<F>"``
    for each force, then (``extra``) ``"paperq_10"``, ``"paperq_40"`` (0.3 s pushes at
    the paper's stated q, holding FK(q)), ``"long_40"``, ``"paperq_long_40"`` (1 s
    pushes), and last ``"moving"``; params: stacked ``Params`` (leading axis = names).
    """

    def __init__(self, forces, dtype=jnp.float64, extra: bool = True):
        self.forces = np.asarray(forces, dtype=float)
        cases = [_push(f, dtype=dtype) for f in self.forces]
        self.names = [f"push_{f:g}" for f in self.forces]
        if extra:
            q_paper = np.deg2rad(Q_PUSH_PAPER_DEG)
            for f in (PUSH_SMALL_N, PUSH_LARGE_N):
                cases.append(_push(f, dtype=dtype, q0=q_paper))
                self.names.append(f"paperq_{f:g}")
            # (Long pushes only for the large one: the nominal loop is quasi-static.)
            cases.append(_push(PUSH_LARGE_N, PUSH_LONG_DURATION, dtype))
            self.names.append(f"long_{PUSH_LARGE_N:g}")
            cases.append(_push(PUSH_LARGE_N, PUSH_LONG_DURATION, dtype, q0=q_paper))
            self.names.append(f"paperq_long_{PUSH_LARGE_N:g}")
        cases.append(moving_contact.build(ROBOT, dtype))
        self.names.append("moving")
        self.params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *cases)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def with_forces(self, forces):
        """The same batch with the curve's amplitudes replaced (same shapes: no recompile)."""
        amp = np.asarray(self.params.impact.amplitude).copy()
        amp[: len(self.forces)] = forces
        return replace(self.params, **{"impact.amplitude": amp})


def config(
    feedforward: str, controller: str = "proposed", record: str = "full", engine: str = "auto"
) -> Config:
    """The one ``Config`` shape used here (3 s at 1 ms on the flange)."""
    return Config(
        n_steps=int(round(HORIZON_S / DT)),
        controller=controller,
        feedforward=feedforward,
        record=record,
        site=ROBOT.site,
        engine=engine,
    )


def make_model(dtype=jnp.float64):
    """mjx model of the LWR4+ at the 1 ms control period."""
    return _make_model(ROBOT.load(), dtype, dt=DT)


def run_scenarios(m, scen: Scenarios, feedforward: str, engine: str = "auto"):
    """One vmapped call: every rollout of ``scen`` under ``feedforward``. Returns
    ``Rollout`` with numpy leaves (leading axis = ``scen.names``)."""
    r = rollout_batch(m, scen.params, config(feedforward, engine=engine))
    return jax.tree_util.tree_map(np.asarray, r)


def run_impedance(m, dtype=jnp.float64, engine: str = "auto"):
    """The moving contact under the constant impedance K_p = ``moving_contact.IMPEDANCE_KP``
    (numpy leaves)."""
    p = moving_contact.build(ROBOT, dtype)
    r = rollout(m, p, config("full", controller="impedance", engine=engine))
    return jax.tree_util.tree_map(np.asarray, r)


def take(obs, i):
    """Rollout ``i`` (an index or a slice) of a batched ``Obs`` (numpy)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[i], obs)


def push_metrics(o, amplitude: float, t_on: float, t_off: float) -> dict:
    """Metrics of one push rollout ``o`` (``Obs``, numpy, time axis first).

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
    """Metrics of one moving-contact rollout ``o`` (``Obs``, numpy).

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
            # Remark 3: ln|ξ(t_e)|/k_s once the disturbance is gone.
            res["remark3_return_s"] = float(np.log(max(xi_rel, 1.0)) / ROBOT.gains["k_s"])
    return res


def _curve(scen: Scenarios, r) -> tuple[dict, object]:
    """The stiffness curve of the batch's push grid (``analysis.curve_from_summary``, modes
    from any axis) as a JSON-able dict, and the ``StiffnessResult``. ``r``: the batch's
    ``Rollout`` (numpy). K = F/max|e_y|; nominal plateau: every |ξ_i| < 1; reaction
    plateau: F ≥ 30 N with |ξ_y| ≥ 1 (forces where only x has left its funnel still see
    the nominal y stiffness and belong to neither)."""
    n = len(scen.forces)
    s = take(r.summary, slice(0, n))
    res = curve_from_summary(
        scen.forces, s.max_abs_xi, s.max_abs_xi_all, s.max_abs_e, s.diverged, "any"
    )
    return {
        "forces_N": res.forces.tolist(),
        "K_N_per_m": res.stiffness.tolist(),
        "max_abs_xi_all": res.max_abs_xi_all.tolist(),
        "max_abs_xi_y": res.max_abs_xi.tolist(),
        "threshold_bracket_N": list(res.threshold_bracket),
        "threshold_y_bracket_N": list(metrics.threshold_from_grid(res.forces, res.max_abs_xi)),
        "K_nominal_N_per_m": res.K_nominal_N_per_m,
        "K_reaction_N_per_m": res.K_reaction_N_per_m,
    }, res


def _check_feedforwards(feedforwards) -> tuple[str, ...]:
    """``feedforwards`` as a tuple; ``ValueError`` unless "gravity" ∈ it ⊆ ``FEEDFORWARDS``."""
    ffs = tuple(feedforwards)
    if "gravity" not in ffs or not set(ffs) <= set(FEEDFORWARDS):
        raise ValueError(
            f"feedforwards must contain 'gravity' and be within {FEEDFORWARDS}, got {ffs}"
        )
    return ffs


def _run_variant(m, scen: Scenarios, ff: str, quick: bool, engine: str) -> tuple[object, dict]:
    """One feed-forward variant's batch and its stiffness curve (the full run bisects the
    threshold with the same compiled program). Returns (``Rollout`` (numpy), curve dict)."""
    nF = len(scen.forces)
    r = run_scenarios(m, scen, ff, engine)
    c, st = _curve(scen, r)
    if not quick:

        def evaluate(f):
            # The same compiled program (same shapes), new amplitudes.
            rr = rollout_batch(m, scen.with_forces(f), config(ff, engine=engine))
            s = take(rr.summary, slice(0, nF))
            return np.asarray(s.max_abs_xi_all), np.asarray(s.diverged)

        st = refine_threshold(st, evaluate, batch=nF, tol=THRESHOLD_TOL_N)
    c["threshold_N"] = st.threshold_N
    c["threshold_refined_bracket_N"] = list(st.threshold_bracket)
    return r, c


def _pushes(res: dict, scen: Scenarios, ffs) -> tuple[dict, dict]:
    """The push tests' metrics (``"<ff>.<tag>_<F>N"`` -> ``push_metrics``) and the
    ``Obs`` of the 10 N and 40 N pushes by (ff, F) for Fig. 10."""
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
    return pushes, obs_push


def _moving(res: dict, imp, scen: Scenarios, ffs) -> tuple[dict, dict]:
    """The moving contact's metrics (ff or "impedance" -> ``moving_metrics``) and its
    ``Obs`` by figure label."""
    moving, obs_moving = {}, {}
    for ff in ffs:
        o = take(res[ff].obs, scen.index("moving"))
        obs_moving[f"proposed, {ff} ff"] = o
        moving[ff] = moving_metrics(o)
    obs_moving["impedance"] = imp.obs
    moving["impedance"] = moving_metrics(imp.obs)
    return moving, obs_moving


def _diverged(res: dict, imp, scen: Scenarios, ffs) -> dict:
    """The names of the rollouts that diverged, per variant and for the impedance."""
    diverged = {
        ff: [n for n, dv in zip(scen.names, res[ff].summary.diverged, strict=True) if dv]
        for ff in ffs
    }
    diverged["impedance"] = ["moving"] if bool(imp.summary.diverged) else []
    return diverged


def _figures(out: pathlib.Path, obs_push: dict, curves: dict, obs_moving: dict) -> None:
    """Figs. 10, 13, 14 and the stiffness curve into ``out``."""
    figures.fig_push(
        obs_push, out / "lwr_fig10_push.png", PUSH_SMALL_N, PUSH_LARGE_N, PUSH_T_ON, PUSH_DURATION
    )
    figures.fig_curve(curves, out / "lwr_stiffness.png", PUSH_DURATION)
    figures.fig_moving_path(
        obs_moving["proposed, gravity ff"],
        obs_moving["impedance"],
        out / "lwr_fig13_path.png",
        moving_contact.IMPEDANCE_KP,
    )
    figures.fig_moving_force(obs_moving, out / "lwr_fig14_force.png")


def _configurations() -> dict:
    """The push configuration against the paper's stated q (``lwr.q_push*`` keys) [deg]."""
    q_push, q_paper_deg = np.asarray(Q_PUSH), np.asarray(Q_PUSH_PAPER_DEG)
    return {
        "lwr.q_push_deg": np.rad2deg(q_push).tolist(),
        "lwr.q_push_paper_deg": q_paper_deg.tolist(),
        "lwr.q_push_distance_deg": float(np.linalg.norm(np.rad2deg(q_push) - q_paper_deg)),
    }


def _quasi_static() -> dict:
    """``quasi_static_stiffness`` at our IK q and at the paper's stated q."""
    return {
        "q_push": quasi_static_stiffness(np.asarray(Q_PUSH)),
        "q_paper": quasi_static_stiffness(np.deg2rad(np.asarray(Q_PUSH_PAPER_DEG))),
    }


def _moving_geometry() -> dict:
    """The moving contact's start, speed and wall (``lwr.moving.*`` keys) [m, m/s, s]."""
    p0, p0_paper = moving_contact.start(), np.asarray(moving_contact.P0_PAPER)
    point, normal, t_wall = moving_contact.wall_geometry()
    return {
        "lwr.moving.p0_m": p0.tolist(),
        "lwr.moving.p0_paper_m": p0_paper.tolist(),
        "lwr.moving.p0_offset_m": float(np.linalg.norm(p0 - p0_paper)),
        "lwr.moving.peak_speed_m_per_s": moving_contact.peak_speed(),
        "lwr.moving.wall_point_m": point.tolist(),
        "lwr.moving.wall_normal": normal.tolist(),
        "lwr.moving.t_pd_at_wall_s": t_wall,
    }


def reproduce_section(
    out_dir,
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
    feedforwards: tuple[str, ...] = FEEDFORWARDS,
    engine: str = "auto",
) -> dict:
    """The paper's section 4.2 on the simulated LWR4+: figures and metrics.

    Args:
      out_dir: folder for the PNGs (created).
      quick: the 10 N push grid and no threshold refinement (the full run: 2.5 N grid and
        batched bisection of the any-axis threshold to ``THRESHOLD_TOL_N``, re-using the
        program).
      progress: optional callback, called with a short stage name after each stage
        (``len(feedforwards) + 2`` calls).
      feedforwards: the variants to run, a subset of ("gravity", "full") containing
        "gravity" (the paper's experiment). Each is one compiled program; "full" is the
        most expensive to compile (≈ 1-2 min on a busy 2-core CPU).
      engine: ``Config.engine`` of every rollout ("auto", "chain", "mjx").
    Returns:
      a JSON-able metrics dict (keys ``lwr.*``); ``paper.report`` turns it into report rows.
    """
    t_start = time.time()
    ffs = _check_feedforwards(feedforwards)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    step = progress or (lambda s: None)
    g = ROBOT.params(jnp.float64).gains
    theorem1.check_discretisation(g.k, g.rho_inf, DT)
    ratio = float(theorem1.discretisation_ratio(float(g.k), float(g.rho_inf), DT))
    m = make_model()
    scen = Scenarios(push_forces(quick))
    res, curves = {}, {}
    for ff in ffs:
        res[ff], curves[ff] = _run_variant(m, scen, ff, quick, engine)
        step(f"LWR4+ proposed law, {ff} feed-forward")
    imp = run_impedance(m, engine=engine)
    step("LWR4+ impedance baseline")

    pushes, obs_push = _pushes(res, scen, ffs)
    moving, obs_moving = _moving(res, imp, scen, ffs)
    diverged = _diverged(res, imp, scen, ffs)
    _figures(out, obs_push, curves, obs_moving)
    step("LWR4+ figures")

    return {
        **_configurations(),
        "lwr.discretisation_ratio": ratio,
        "lwr.quasi_static": _quasi_static(),
        "lwr.push": pushes,
        "lwr.curve": curves,
        "lwr.moving": moving,
        **_moving_geometry(),
        "lwr.diverged": diverged,
        "lwr.quick": quick,
        "lwr.feedforwards": list(ffs),
        "lwr.engine": engine_ran(m, engine),
        "lwr.seconds": time.time() - t_start,
    }
