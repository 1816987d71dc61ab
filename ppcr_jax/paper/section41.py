"""The paper's simulation section (4.1) on the 3-DOF arm (``robots.get("arm3")``, float64).

Scenarios (1 ms control period unless stated):

- *pulse* (Figs. 4-6): the arm3 stiffness-test end-effector x-pulse of amplitude F_E at
  0.95-1.05 s; Fig. 6 is ``analysis.stiffness_curve`` over a force grid.
- *tracking*: no disturbance; max |e| after the proposed law's transient, i.e. from
  t_tr = ln(10(ρ0 − ρ∞)/ρ∞)/l (when ρ is within 10% of ρ∞; 0.26 s for the paper's gains),
  against the paper's 660 N/m impedance.
- *partial gravity* (Fig. 7, ``scenarios.partial_gravity``): the controller's gravity model
  is 0.6·G(q), the plant has G(q).
- *wall* (Fig. 8, ``scenarios.wall``): a spring of 1000 N/m on x < x_w with
  x_w = p_dx(1.0 s) = 0.486 m, present from t = 0 until 1.5 s; against a constant
  28,000 N/m impedance and the switched impedance with 0.2 s and 0.001 s delays.
- *ρ∞ sweep* (Fig. 9): the wall scenario for smaller ρ∞; the control period shrinks so
  that k·π²·dt/(4ρ∞) ≤ 1 (``theorem1.DISCRETISATION_LIMIT``). ρ∞ = 1e-9 would need
  dt ≈ 1e-9 s (3·10⁹ steps) and is not simulated: the paper says it "behaves like the
  ideal switch", and the 0.001 s switched impedance stands in for it in the report.

Rollouts that share a program are batched into one vmapped call.
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from .. import __version__, robots, scenarios
from ..analysis import metrics, stiffness_curve
from ..core import strategy, theorem1
from ..core.signals import quintic
from ..core.types import Config, replace
from ..engine import make_model, rollout_batch
from ..engine.loop import engine_ran
from ..scenarios import partial_gravity, wall
from . import figures, numbers
from .section42 import take

__all__ = ["RHO_SWEEP_FULL", "RHO_SWEEP_QUICK", "n_stages", "reproduce_section"]

ROBOT = robots.get("arm3")
DT = 1e-3  # control period [s]
# Fig. 6's force grids [N] (quick: 5 N steps; full: 1 N, then bisection to 0.1 N).
FORCES_QUICK = np.arange(5.0, 61.0, 5.0)
FORCES_FULL = np.arange(5.0, 61.0, 1.0)
# Fig. 9's ρ∞ values [m] by control period [s] (each group is one batched call).
RHO_SWEEP_FULL = ((1e-4, (1e-3, 5e-4, 2e-4, 1e-4)), (1e-5, (5e-5, 2e-5, 1e-5)))
RHO_SWEEP_QUICK = ((1e-4, (1e-3, 5e-4, 2e-4, 1e-4)),)
# A constant impedance is the switched one whose switch never comes (delay [s]), so all
# four baselines share one compiled program.
NEVER_S = 1e9
# The tracking error is read from when ρ − ρ∞ is within ρ∞/TRANSIENT_FACTOR (the end of
# the funnel's transient: ρ within 10% of ρ∞).
TRANSIENT_FACTOR = 10.0
# The wall's force "after the transient": from this long after first contact to the wall's
# removal (arm3's first force peak comes within 0.05 s of contact).
WALL_TRANSIENT_S = 0.25
# Tracking under a nominal-range pulse: the deviation is read from this instant [s] (the
# 10 N pulse's onset, ``robots.arm3``'s stiffness test).
PULSE_ONSET_S = ROBOT.stiffness.t_on
# Tracking errors are also compared from this instant [s], when both decays are done.
LATE_S = 0.5


def n_stages(quick: bool) -> int:
    """How many times ``reproduce_section`` calls ``progress``."""
    return 5 + len(RHO_SWEEP_QUICK if quick else RHO_SWEEP_FULL)


def _stack(cases):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *cases)


def _cartesian_disturbance(mj, q, tau):
    """F = J⁺ᵀ τ: a joint torque disturbance seen at the end-effector [N], (n, 3)."""
    d = mujoco.MjData(mj)
    jac = np.zeros((3, mj.nv))
    out = np.zeros((len(q), 3))
    for i, (qi, ti) in enumerate(zip(q, tau, strict=True)):
        d.qpos[:] = qi
        mujoco.mj_kinematics(mj, d)
        mujoco.mj_comPos(mj, d)
        mujoco.mj_jacSite(mj, d, jac, None, 0)
        out[i] = np.linalg.lstsq(jac.T, ti, rcond=None)[0]
    return out


def _gravity_torques(mj, q):
    """G(q) at rest [N·m], (n, nv), by MuJoCo C."""
    d = mujoco.MjData(mj)
    out = np.zeros((len(q), mj.nv))
    for i, qi in enumerate(q):
        d.qpos[:] = qi
        d.qvel[:] = 0
        mujoco.mj_forward(mj, d)
        out[i] = d.qfrc_bias
    return out


def _max_err_after(o, t0):
    """max_{t ≥ t0} ‖e‖∞ [m]."""
    return float(np.abs(o.e)[o.t >= t0].max())


def _peak(o):
    """max_t ‖F‖ [N]."""
    return float(np.linalg.norm(o.force, axis=1).max())


class _Arm(NamedTuple):
    """The 3-DOF arm at the 1 ms control period."""

    mj: mujoco.MjModel  # MuJoCo C model
    m: object  # the engine's model (``make_model``, float64, dt = DT)
    p: object  # ``Params`` (the paper's, float64)
    n: int  # control periods of the task


class _Runs(NamedTuple):
    """The 1 ms rollouts by name (``Obs``, numpy) and which of them diverged."""

    cases: dict  # name -> ``Params`` of the proposed law's runs
    obs: dict  # name -> ``Obs``
    diverged: dict  # name -> bool


def _arm() -> _Arm:
    """The arm's models and parameters."""
    mj = ROBOT.load()
    p = ROBOT.params(jnp.float64)
    return _Arm(mj, make_model(mj, jnp.float64, dt=DT), p, int(round(float(p.task.duration) / DT)))


def _proposed(arm: _Arm, engine: str) -> _Runs:
    """One batched call for every proposed-law trajectory on the 1 ms grid."""
    p = arm.p
    cases = {
        "pulse_10": replace(p, **{"impact.amplitude": 10.0}),
        "pulse_40": replace(p, **{"impact.amplitude": 40.0}),
        "tracking": replace(p, **{"impact.amplitude": 0.0}),
        "gravity_0.6": scenarios.params("partial_gravity", ROBOT, jnp.float64),
        "wall": scenarios.params("wall", ROBOT, jnp.float64),
    }
    cfg = Config(n_steps=arm.n, record="full", engine=engine)
    prop = rollout_batch(arm.m, _stack(cases.values()), cfg)
    obs = {k: take(prop.obs, i) for i, k in enumerate(cases)}
    diverged = {k: bool(prop.summary.diverged[i]) for i, k in enumerate(cases)}
    return _Runs(cases, obs, diverged)


def _baselines(arm: _Arm, runs: _Runs, engine: str) -> None:
    """Impedance baselines into ``runs.obs``: 660 N/m tracking, 28,000 N/m and the
    switched ones at the wall (one batched call)."""
    kp_wall = numbers.WALL_IMPEDANCE_KP_N_PER_M
    tr_kp = numbers.TRACKING_IMPEDANCE_KP_N_PER_M
    cases = runs.cases
    base = {
        "impedance_660": (cases["tracking"], tr_kp, NEVER_S),
        "impedance_high": (cases["wall"], kp_wall, NEVER_S),
        "switched_0.001": (cases["wall"], kp_wall, numbers.SWITCH_DELAY_IDEAL_S),
        "switched_0.2": (cases["wall"], kp_wall, numbers.SWITCH_DELAY_PRACTICAL_S),
    }
    rows = [
        replace(c, **{"impedance.kp_high": kp, "impedance.delay": dl})
        for c, kp, dl in base.values()
    ]
    cfg = Config(n_steps=arm.n, record="full", controller="switched", engine=engine)
    sw = rollout_batch(arm.m, _stack(rows), cfg)
    for i, k in enumerate(base):
        runs.obs[k] = take(sw.obs, i)


def _strategies(arm: _Arm, runs: _Runs, engine: str) -> None:
    """Remark 5 into ``runs``: the wall with each post-impact strategy (its default leaves)."""
    wall_st = runs.cases["wall"]._replace(strategy=strategy.default(jnp.float64))
    for name in ("stop", "retract"):
        cfg = Config(n_steps=arm.n, record="full", strategy=name, engine=engine)
        r = rollout_batch(arm.m, _stack([wall_st]), cfg)
        runs.obs[f"wall_{name}"] = take(r.obs, 0)
        runs.diverged[f"wall_{name}"] = bool(r.summary.diverged[0])


def _rho_group(arm: _Arm, wall_case, dt: float, rhos, engine: str) -> list[dict]:
    """Fig. 9: the wall at control period ``dt`` [s] for each ρ∞ of ``rhos`` (one call)."""
    g = arm.p.gains
    m_dt = make_model(arm.mj, jnp.float64, dt=dt)
    for r in rhos:
        theorem1.check_discretisation(g.k, r, dt)
    batch = _stack([replace(wall_case, **{"gains.rho_inf": r}) for r in rhos])
    cfg = Config(n_steps=int(round(float(arm.p.task.duration) / dt)), record="full", engine=engine)
    res = rollout_batch(m_dt, batch, cfg)
    rows = []
    for i, r in enumerate(rhos):
        o = take(res.obs, i)
        f = np.linalg.norm(o.force, axis=1)
        pk, tpk = metrics.first_peak(f, o.t)
        rows.append(
            {
                "rho_inf": r,
                "dt_s": dt,
                "first_peak_N": pk,
                "first_peak_time_s": tpk,
                "max_force_N": float(f.max()),
                "ratio_k_pi2_dt_4rho": float(theorem1.discretisation_ratio(float(g.k), r, dt)),
                "diverged": bool(res.summary.diverged[i]),
                "_t": o.t,
                "_f": f,
            }
        )
    return rows


def _transient_end(gains) -> float:
    """t_tr = ln(10(ρ0 − ρ∞)/ρ∞)/l [s]: when ρ is within 10% of ρ∞."""
    rho0, rinf, l = float(gains.rho0), float(gains.rho_inf), float(gains.l)
    return math.log(TRANSIENT_FACTOR * (rho0 - rinf) / rinf) / l


def _gravity_disturbance(mj, o_g) -> np.ndarray:
    """The 0.6·G run's missing gravity (1 − G_SCALE)·G(q) seen at the end-effector [N], (n, 3)."""
    return _cartesian_disturbance(
        mj, o_g.q, (1 - partial_gravity.G_SCALE) * _gravity_torques(mj, o_g.q)
    )


def _metrics(arm: _Arm, st, forces, runs: _Runs, sweep, f_dist, quick: bool, engine: str) -> dict:
    """The section's JSON-able metrics from the runs."""
    g, obs = arm.p.gains, runs.obs
    t_tr = _transient_end(g)
    tr_kp = numbers.TRACKING_IMPEDANCE_KP_N_PER_M
    o_g = obs["gravity_0.6"]
    # metrics key → rollout name of the wall runs
    walls = {k: k for k in ("impedance_high", "switched_0.001", "switched_0.2")}
    walls["proposed"] = "wall"
    dt_ideal = theorem1.DISCRETISATION_LIMIT / theorem1.discretisation_ratio(
        float(g.k), numbers.RHO_INF_IDEAL_M, 1.0
    )
    mt = {
        "fig6.threshold_N": st.threshold_N,
        "fig6.threshold_bracket_N": list(st.threshold_bracket),
        "fig6.K_nominal_N_per_m": st.K_nominal_N_per_m,
        "fig6.K_reaction_N_per_m": st.K_reaction_N_per_m,
        "fig6.forces_N": forces.tolist(),
        "tracking.transient_end_s": t_tr,
        "tracking.proposed_max_error_m": _max_err_after(obs["tracking"], t_tr),
        "tracking.impedance_660_max_error_m": _max_err_after(obs["impedance_660"], t_tr),
        "tracking.proposed_max_error_after_0.5s_m": _max_err_after(obs["tracking"], LATE_S),
        "tracking.impedance_660_max_error_after_0.5s_m": _max_err_after(
            obs["impedance_660"], LATE_S
        ),
        "tracking.pulse_10N_proposed_max_error_m": _max_err_after(obs["pulse_10"], PULSE_ONSET_S),
        "tracking.pulse_10N_impedance_660_static_error_m": 10.0 / tr_kp,
        "partial_gravity.max_abs_xi": float(np.abs(o_g.xi).max()),
        "partial_gravity.max_cartesian_disturbance_N": float(np.abs(f_dist).max()),
        "wall.x_w_m": float(quintic(wall.CONTACT_T, arm.p.task)[0][0]),
        "wall.peak_force_N": {k: _peak(obs[v]) for k, v in walls.items()},
        "wall.first_peak_N": {
            k: metrics.first_peak(np.linalg.norm(obs[v].force, axis=1), obs[v].t)[0]
            for k, v in walls.items()
        },
        "wall.strategy": {
            name: _wall_forces(obs[run])
            for name, run in (("none", "wall"), ("stop", "wall_stop"), ("retract", "wall_retract"))
        },
        "rho_inf_sweep": [{k: v for k, v in r.items() if not k.startswith("_")} for r in sweep],
        "rho_inf_1e-9": f"not simulated: needs dt <= {dt_ideal:.1e} s; see report",
        "diverged": runs.diverged,
        "quick": quick,
        "version": __version__,
        "engine": engine_ran(arm.m, engine),
    }
    mt["tracking.ratio"] = (
        mt["tracking.impedance_660_max_error_m"] / mt["tracking.proposed_max_error_m"]
    )
    return mt


def _figures(out: pathlib.Path, st, obs: dict, sweep, f_dist, t_tr: float) -> None:
    """Figs. 4-9 and the tracking plot into ``out``."""
    kp_wall = numbers.WALL_IMPEDANCE_KP_N_PER_M
    pulses = [
        ("F_E = 10 N (nominal mode)", obs["pulse_10"]),
        ("F_E = 40 N (impact reaction mode)", obs["pulse_40"]),
    ]
    figures.fig_errors(pulses, out / "fig4_errors.png")
    figures.fig_efforts(pulses, out / "fig5_efforts.png")
    figures.fig_stiffness(st, out / "fig6_stiffness.png")
    figures.fig_partial_gravity(
        obs["tracking"], obs["gravity_0.6"], f_dist, out / "fig7_partial_gravity.png"
    )
    figures.fig_wall(
        {
            "proposed law": obs["wall"],
            f"impedance {kp_wall:,.0f} N/m": obs["impedance_high"],
            f"switched, {numbers.SWITCH_DELAY_PRACTICAL_S:g} s delay": obs["switched_0.2"],
            f"switched, {numbers.SWITCH_DELAY_IDEAL_S:g} s delay": obs["switched_0.001"],
            "proposed + stop (Remark 5)": obs["wall_stop"],
            "proposed + retract (Remark 5)": obs["wall_retract"],
        },
        out / "fig8_wall.png",
    )
    figures.fig_rho_sweep(sweep, obs["switched_0.001"], out / "fig9_rho_inf.png")
    figures.fig_tracking(obs["tracking"], obs["impedance_660"], t_tr, out / "tracking.png")


def reproduce_section(
    out,
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
    engine: str = "auto",
) -> dict:
    """Section 4.1: write Figs. 2-9 and the tracking plot to ``out``, return the metrics.

    Args:
      out: output folder (created). quick: the 5 N force grid, no threshold bisection and
        one ρ∞ group. progress: optional callback with a stage name (``n_stages`` calls).
        engine: ``Config.engine`` of every rollout ("auto", "chain", "mjx").
    Returns:
      a JSON-able metrics dict (keys ``fig6.*``, ``tracking.*``, ``partial_gravity.*``,
      ``wall.*``, ``rho_inf_sweep``, ``rho_inf_1e-9``, ``diverged``, ``quick``, ``version``).
    """
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    step = progress or (lambda s: None)

    figures.fig_transform(out / "fig2_transform.png")
    figures.fig_invariant_set(out / "fig3_invariant_set.png", delta_over_k=0.5)
    step("Figs. 2-3 (law)")

    arm = _arm()
    forces = FORCES_QUICK if quick else FORCES_FULL
    st = stiffness_curve(arm.m, arm.p, forces, "x", engine=engine)
    step("Fig. 6 (stiffness curve)")

    runs = _proposed(arm, engine)
    step("proposed law: pulses, tracking, 0.6 G, wall")
    _baselines(arm, runs, engine)
    step("impedance and switched baselines")
    _strategies(arm, runs, engine)
    step("wall with the post-impact strategies")

    sweep = []
    for dt, rhos in RHO_SWEEP_QUICK if quick else RHO_SWEEP_FULL:
        sweep += _rho_group(arm, runs.cases["wall"], dt, rhos, engine)
        step(f"Fig. 9 (rho_inf sweep, dt = {dt:g} s)")

    f_dist = _gravity_disturbance(arm.mj, runs.obs["gravity_0.6"])
    mt = _metrics(arm, st, forces, runs, sweep, f_dist, quick, engine)
    _figures(out, st, runs.obs, sweep, f_dist, mt["tracking.transient_end_s"])
    step("figures")
    return mt


def _wall_forces(o) -> dict:
    """The wall run's force [N]: its peak, its maximum from ``WALL_TRANSIENT_S`` after
    first contact to the wall's removal, and its value at the last period before it."""
    f = np.linalg.norm(np.asarray(o.force), axis=1)
    t = np.asarray(o.t)
    on = np.flatnonzero(f > 0)
    t_c = float(t[on[0]]) if on.size else math.nan
    t_end = wall.CONTACT_T + wall.DURATION
    late = (t >= t_c + WALL_TRANSIENT_S) & (t < t_end)
    last = np.flatnonzero(t < t_end)[-1]
    return {
        "peak_N": float(f.max()),
        "max_after_transient_N": float(f[late].max()) if late.any() else 0.0,
        "at_end_of_obstruction_N": float(f[last]),
    }
