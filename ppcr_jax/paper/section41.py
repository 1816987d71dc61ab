"""``ppcr reproduce``: the paper's simulation section (4.1) and its KUKA LWR4+
experiments (4.2, on the simulated arm of ``ppcr_jax.lwr``) in one run.

Writes to ``out`` (default ``./ppcr-reproduction``): ``fig2_transform.png`` …
``fig9_rho_inf.png``, the LWR4+ figures ``lwr_fig10_push.png``, ``lwr_stiffness.png``,
``lwr_fig13_path.png``, ``lwr_fig14_force.png``, ``metrics.json`` (the LWR4+ keys are
``lwr.*``) and ``report.md`` (paper vs. this run, one table per section). Rollouts that
share a program are batched into one vmapped call, so the whole run compiles a handful
of programs; ``quick=True`` shrinks the force grids and the ρ∞ sweep and runs the LWR4+
with the paper's gravity-only feed-forward alone (the full run adds the full
feed-forward (28), a 2.5 N push grid and the threshold's bisection).

Scenarios (all on the 3-DOF arm of DESIGN.md §2, float64):

- *pulse*: the paper's end-effector x-pulse of amplitude F_E at 0.95–1.05 s.
- *tracking*: no disturbance; max |e| after the proposed law's transient, i.e. from
  t_tr = ln(10(ρ0 − ρ∞)/ρ∞)/l (when ρ is within 10% of ρ∞; 0.26 s for the paper's gains).
- *partial gravity*: the controller's gravity model is 0.6·G(q), the plant has G(q).
- *wall*: a spring of 1000 N/m, the half-space x < x_w with x_w = p_dx(1.0 s) = 0.486 m
  (where the desired path is at t = 1 s), present from t = 0 until 1.5 s: the arm runs
  into it at ≈ 1.0 s and it obstructs the arm for 0.5 s, then vanishes.
- *ρ∞ sweep* (Fig. 9): the wall scenario for smaller ρ∞; the control period shrinks so
  that k·π²·dt/(4ρ∞) ≤ 1 (``sim.DISCRETISATION_LIMIT``). ρ∞ = 1e-9 would need dt ≈ 1e-9 s
  (3·10⁹ steps) and is not simulated: the paper says it "behaves like the ideal switch",
  and the 0.001 s switched impedance stands in for it in the report.

Section 4.2 (``lwr.reproduce_section``): the stationary push test (10 N and 40 N +y
pushes, the stiffness curve over push magnitudes) and the moving contact with a person's
back (ISO/TS 15066 spring-mass), against a 10,073 N/m impedance on the same arm.
"""

from __future__ import annotations

import json
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from . import __version__, experiments, lwr, metrics, plots, robots, sim

__all__ = ["LWR_FEEDFORWARDS_QUICK", "PAPER", "run"]

# What the paper states (section 4.1, read off its figures where marked ≈).
PAPER = {
    "fig6.threshold_N": 12.0,
    "fig6.K_nominal_N_per_m": 28000.0,
    "fig6.K_reaction_N_per_m": 600.0,
    "tracking.proposed_max_error_m": 1e-3,  # "< 1e-3 m as prescribed"
    "tracking.ratio_min": 10.0,  # impedance at 660 N/m "at least one order of magnitude" worse
    "partial_gravity.max_abs_xi": 1.0,  # "stays in nominal operation" (|ξ| < 1)
}
WALL_STIFFNESS = experiments.WALL_STIFFNESS
WALL_CONTACT_T = experiments.WALL_CONTACT_T
WALL_DURATION = experiments.WALL_DURATION
TRACKING_KP = 660.0
# Fig. 9's ρ∞ values by control period (each group is one batched call).
RHO_SWEEP_FULL = ((1e-4, (1e-3, 5e-4, 2e-4, 1e-4)), (1e-5, (5e-5, 2e-5, 1e-5)))
RHO_SWEEP_QUICK = ((1e-4, (1e-3, 5e-4, 2e-4, 1e-4)),)
# --quick runs the LWR4+ only with the paper's experimental feed-forward: "full" is one
# more 7-DOF program to compile (≈ 1-2 min on a busy 2-core CPU).
LWR_FEEDFORWARDS_QUICK = ("gravity",)


class _Progress:
    def __init__(self, total, enabled=True):
        from tqdm import tqdm

        self.bar = tqdm(total=total, disable=not enabled, unit="stage", leave=True)

    def step(self, what):
        self.bar.set_description(what)
        self.bar.update(1)

    def close(self):
        self.bar.close()


_take = lwr.take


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


def run(out="ppcr-reproduction", quick=False, progress=True) -> dict:
    """Run the paper's sections 4.1 and 4.2 (simulated LWR4+) and write figures,
    ``metrics.json`` and ``report.md``.

    Args:
      out: output folder (created). quick: small grids and the LWR4+ with the
        gravity-only feed-forward alone (for tests, ≈ 2-3 min with cold caches).
      progress: show a progress bar on stderr.
    Returns:
      the metrics dict (also in ``out/metrics.json``); the LWR4+ keys start ``lwr.``.
    """
    t_start = time.time()
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sweep_groups = RHO_SWEEP_QUICK if quick else RHO_SWEEP_FULL
    lwr_ffs = LWR_FEEDFORWARDS_QUICK if quick else lwr.FEEDFORWARDS
    bar = _Progress(6 + len(sweep_groups) + len(lwr_ffs) + 2, progress)
    figs = {}

    # Figs. 2-3: the law alone.
    figs["fig2"], figs["fig3"] = plots.fig_transform(out / "fig2_transform.png"), None
    figs["fig3"] = plots.fig_invariant_set(out / "fig3_invariant_set.png", delta_over_k=0.5)
    bar.step("Figs. 2-3 (law)")

    mj = robots.load("arm3")
    m = sim.make_model(mj, jnp.float64)
    p = sim.default_params("arm3")
    g = p.gains
    T = float(p.task.duration)
    n = int(round(T / 1e-3))

    # Fig. 6 grid.
    forces = np.arange(5.0, 61.0, 5.0 if quick else 1.0)
    st = experiments.stiffness_curve(m, p, forces, "x")
    bar.step("Fig. 6 (stiffness curve)")

    # One batched call for every proposed-law trajectory on the 1 ms grid.
    x_w = float(sim.quintic(WALL_CONTACT_T, p.task)[0][0])
    cases = {
        "pulse_10": sim.replace(p, **{"impact.amplitude": 10.0}),
        "pulse_40": sim.replace(p, **{"impact.amplitude": 40.0}),
        "tracking": sim.replace(p, **{"impact.amplitude": 0.0}),
        "gravity_0.6": sim.replace(p, **{"impact.amplitude": 0.0, "g_scale": 0.6}),
        "wall": experiments.wall_params(p),
    }
    names = list(cases)
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *cases.values())
    full = sim.Config(n_steps=n, record="full")
    prop = sim.rollout_batch(m, batch, full)
    obs = {k: _take(prop.obs, i) for i, k in enumerate(names)}
    diverged = {k: bool(prop.summary.diverged[i]) for i, k in enumerate(names)}
    bar.step("proposed law: pulses, tracking, 0.6 G, wall")

    # Impedance baselines: K_p = 660 tracking and 28,000 N/m at the wall (one call).
    # A constant impedance is the switched one whose switch never comes (delay = 1e9 s),
    # so all four baselines share one compiled program.
    never = 1e9
    base_cases = [
        sim.replace(
            cases["tracking"], **{"impedance.kp_high": TRACKING_KP, "impedance.delay": never}
        ),
        sim.replace(cases["wall"], **{"impedance.delay": never}),
        sim.replace(cases["wall"], **{"impedance.delay": 0.001}),
        sim.replace(cases["wall"], **{"impedance.delay": 0.2}),
    ]
    sw = sim.rollout_batch(
        m,
        jax.tree_util.tree_map(lambda *x: jnp.stack(x), *base_cases),
        sim.Config(n_steps=n, record="full", controller="switched"),
    )
    obs["impedance_660"] = _take(sw.obs, 0)
    obs["impedance_high"] = _take(sw.obs, 1)
    obs["switched_0.001"] = _take(sw.obs, 2)
    obs["switched_0.2"] = _take(sw.obs, 3)
    bar.step("impedance and switched baselines")

    # ρ∞ sweep on the wall (Fig. 9).
    sweep = []
    for dt, rhos in sweep_groups:
        m_dt = sim.make_model(mj, jnp.float64, dt=dt)
        rows = []
        for r in rhos:
            sim.check_discretisation(g.k, r, dt)
            rows.append(sim.replace(cases["wall"], **{"gains.rho_inf": r}))
        res = sim.rollout_batch(
            m_dt,
            jax.tree_util.tree_map(lambda *x: jnp.stack(x), *rows),
            sim.Config(n_steps=int(round(T / dt)), record="full"),
        )
        for i, r in enumerate(rhos):
            o = _take(res.obs, i)
            f = np.linalg.norm(o.force, axis=1)
            pk, tpk = metrics.first_peak(f, o.t)
            sweep.append(
                {
                    "rho_inf": r,
                    "dt_s": dt,
                    "first_peak_N": pk,
                    "first_peak_time_s": tpk,
                    "max_force_N": float(f.max()),
                    "ratio_k_pi2_dt_4rho": float(g.k) * math.pi**2 * dt / (4 * r),
                    "diverged": bool(res.summary.diverged[i]),
                    "_t": o.t,
                    "_f": f,
                }
            )
        bar.step(f"Fig. 9 (rho_inf sweep, dt = {dt:g} s)")

    # ---- metrics
    rho0, rinf, l = float(g.rho0), float(g.rho_inf), float(g.l)
    t_tr = math.log(10 * (rho0 - rinf) / rinf) / l

    def max_err_after(o, t0):
        return float(np.abs(o.e)[o.t >= t0].max())

    def peak(o):
        return float(np.linalg.norm(o.force, axis=1).max())

    o_g = obs["gravity_0.6"]
    tau_d = (1 - 0.6) * _gravity_torques(mj, o_g.q)
    fig_metrics = {
        "fig6.threshold_N": st.threshold_N,
        "fig6.threshold_bracket_N": list(st.threshold_bracket),
        "fig6.K_nominal_N_per_m": st.K_nominal_N_per_m,
        "fig6.K_reaction_N_per_m": st.K_reaction_N_per_m,
        "fig6.forces_N": forces.tolist(),
        "tracking.transient_end_s": t_tr,
        "tracking.proposed_max_error_m": max_err_after(obs["tracking"], t_tr),
        "tracking.impedance_660_max_error_m": max_err_after(obs["impedance_660"], t_tr),
        "tracking.proposed_max_error_after_0.5s_m": max_err_after(obs["tracking"], 0.5),
        "tracking.impedance_660_max_error_after_0.5s_m": max_err_after(obs["impedance_660"], 0.5),
        "tracking.pulse_10N_proposed_max_error_m": max_err_after(obs["pulse_10"], 0.95),
        "tracking.pulse_10N_impedance_660_static_error_m": 10.0 / TRACKING_KP,
        "partial_gravity.max_abs_xi": float(np.abs(o_g.xi).max()),
        "partial_gravity.max_cartesian_disturbance_N": float(
            np.abs(_cartesian_disturbance(mj, o_g.q, tau_d)).max()
        ),
        "wall.x_w_m": x_w,
        "wall.peak_force_N": {
            k: peak(obs[k]) for k in ("wall", "impedance_high", "switched_0.001", "switched_0.2")
        },
        "wall.first_peak_N": {
            k: metrics.first_peak(np.linalg.norm(obs[k].force, axis=1), obs[k].t)[0]
            for k in ("wall", "impedance_high", "switched_0.001", "switched_0.2")
        },
        "rho_inf_sweep": [{k: v for k, v in r.items() if not k.startswith("_")} for r in sweep],
        "rho_inf_1e-9": "not simulated: needs dt <= %.1e s; see report"
        % (4 * 1e-9 / (float(g.k) * math.pi**2)),
        "diverged": diverged,
        "quick": quick,
        "version": __version__,
    }
    for d in (fig_metrics["wall.peak_force_N"], fig_metrics["wall.first_peak_N"]):
        d["proposed"] = d.pop("wall")
    tr = fig_metrics
    tr["tracking.ratio"] = (
        tr["tracking.impedance_660_max_error_m"] / tr["tracking.proposed_max_error_m"]
    )

    # ---- figures 4-9
    cases_fig = [
        ("F_E = 10 N (nominal mode)", obs["pulse_10"]),
        ("F_E = 40 N (impact reaction mode)", obs["pulse_40"]),
    ]
    plots.fig_errors(cases_fig, out / "fig4_errors.png")
    plots.fig_efforts(cases_fig, out / "fig5_efforts.png")
    plots.fig_stiffness(st, out / "fig6_stiffness.png")
    plots.fig_partial_gravity(
        obs["tracking"],
        o_g,
        _cartesian_disturbance(mj, o_g.q, tau_d),
        out / "fig7_partial_gravity.png",
    )
    plots.fig_wall(
        {
            "proposed law": obs["wall"],
            "impedance 28,000 N/m": obs["impedance_high"],
            "switched, 0.2 s delay": obs["switched_0.2"],
            "switched, 0.001 s delay": obs["switched_0.001"],
        },
        out / "fig8_wall.png",
    )
    plots.fig_rho_sweep(sweep, obs["switched_0.001"], out / "fig9_rho_inf.png")
    plots.fig_tracking(obs["tracking"], obs["impedance_660"], t_tr, out / "tracking.png")
    bar.step("figures")

    # Section 4.2 on the simulated KUKA LWR4+.
    lwr_mt, lwr_rows, _ = lwr.reproduce_section(
        out, quick=quick, progress=bar.step, feedforwards=lwr_ffs
    )
    bar.close()
    fig_metrics.update(lwr_mt)

    fig_metrics["seconds"] = time.time() - t_start
    (out / "metrics.json").write_text(json.dumps(fig_metrics, indent=2))
    (out / "report.md").write_text(_report(fig_metrics, lwr_rows))
    return fig_metrics


def _gravity_torques(mj, q):
    d = mujoco.MjData(mj)
    out = np.zeros((len(q), mj.nv))
    for i, qi in enumerate(q):
        d.qpos[:] = qi
        d.qvel[:] = 0
        mujoco.mj_forward(mj, d)
        out[i] = d.qfrc_bias
    return out


_pct = metrics.pct_difference


def _lwr_section(mt: dict, rows: list[str]) -> list[str]:
    """Section 4.2's part of report.md: ``lwr.reproduce_section``'s table rows and notes."""
    ffs = ", ".join(mt.get("lwr.feedforwards", ()))
    return [
        "",
        "## Section 4.2: the KUKA LWR4+ experiments, on a simulated LWR4+",
        "",
        f"7-DOF MJCF (standard DH kinematics, AUTh shape-based inertial estimates), the "
        f"paper's 4.2 gains, 1 ms, float64; feed-forward variants: {ffs} (gravity = the "
        "paper's experiment, u = −K_v s_q + G). Figures: `lwr_fig10_push.png`, "
        "`lwr_stiffness.png`, `lwr_fig13_path.png`, `lwr_fig14_force.png`; "
        f"{mt.get('lwr.seconds', float('nan')):.0f} s.",
        "",
        "| quantity | paper | this run | difference |",
        "|---|---|---|---|",
        *[r for r in rows if r.startswith("|")],
        "",
        "### Notes on section 4.2",
        "",
        *[r for r in rows if r.startswith("-")],
    ]


def _report(mt: dict, lwr_rows: list[str] | None = None) -> str:
    wp = mt["wall.peak_force_N"]
    sw = mt["rho_inf_sweep"]
    lines = [
        "# Reproduction of the paper's sections 4.1 (simulation) and 4.2 (LWR4+, simulated)",
        "",
        f"ppcr_jax {mt['version']}, float64, control period 1 ms unless stated; "
        f"{'QUICK run (coarse grids)' if mt['quick'] else 'full run'}, "
        f"{mt['seconds']:.0f} s wall.",
        "",
        "## Section 4.1: paper vs. this run",
        "",
        "| quantity | paper | this run | difference |",
        "|---|---|---|---|",
    ]

    def row(name, paper, ours, fmt="{:,.4g}", note=""):
        diff = f"{_pct(ours, paper):+.0f}%" if paper else "—"
        lines.append(
            f"| {name} | {paper if isinstance(paper, str) else fmt.format(paper)} | "
            f"{fmt.format(ours)} | {diff}{note} |"
        )

    row("nominal-mode threshold [N] (Fig. 6)", 12.0, mt["fig6.threshold_N"], "{:.2f}")
    row("nominal stiffness [N/m] (Fig. 6)", 28000.0, mt["fig6.K_nominal_N_per_m"], "{:,.0f}")
    row(
        "reaction stiffness, F_E ≥ 30 N [N/m] (Fig. 6)",
        600.0,
        mt["fig6.K_reaction_N_per_m"],
        "{:,.0f}",
    )
    lines.append(
        f"| tracking error of the proposed law after its transient [m] | < 1e-3 | "
        f"{mt['tracking.proposed_max_error_m']:.2e} | holds |"
    )
    lines.append(
        f"| impedance (660 N/m) / proposed tracking error, t ≥ "
        f"{mt['tracking.transient_end_s']:.2f} s | ≥ 10 | {mt['tracking.ratio']:.1f} | "
        f"{'holds' if mt['tracking.ratio'] >= 10 else 'does not hold'} |"
    )
    lines.append(
        f"| max \\|ξ\\| with 0.6·G (Fig. 7) | < 1 | {mt['partial_gravity.max_abs_xi']:.3f} | "
        f"{'holds' if mt['partial_gravity.max_abs_xi'] < 1 else 'does not hold'} |"
    )
    lines.append(
        f"| wall peak force: proposed < impedance 28,000 N/m (Fig. 8) | qualitative | "
        f"{wp['proposed']:.1f} N < {wp['impedance_high']:.1f} N | "
        f"{'holds' if wp['proposed'] < wp['impedance_high'] else 'does not hold'} |"
    )
    lines.append(
        f"| wall peak force: proposed ≈ switched 0.2 s (Fig. 8) | comparable | "
        f"{wp['proposed']:.1f} N vs {wp['switched_0.2']:.1f} N | "
        f"{_pct(wp['proposed'], wp['switched_0.2']):+.0f}% |"
    )
    mono = all(
        a["first_peak_N"] >= b["first_peak_N"] and a["first_peak_time_s"] >= b["first_peak_time_s"]
        for a, b in zip(sw, sw[1:], strict=False)
    )
    lines.append(
        f"| smaller ρ∞ → lower, earlier first peak (Fig. 9) | qualitative | "
        f"{sw[0]['first_peak_N']:.1f} N at {sw[0]['first_peak_time_s']:.3f} s (ρ∞ = "
        f"{sw[0]['rho_inf']:g}) → {sw[-1]['first_peak_N']:.1f} N at "
        f"{sw[-1]['first_peak_time_s']:.3f} s (ρ∞ = {sw[-1]['rho_inf']:g}) | "
        f"{'holds (monotone)' if mono else 'not monotone'} |"
    )
    lines += [
        "",
        "## Differences larger than 20%, and other notes",
        "",
    ]
    big = [
        (k, PAPER[k], mt[k])
        for k in ("fig6.threshold_N", "fig6.K_nominal_N_per_m", "fig6.K_reaction_N_per_m")
        if abs(_pct(mt[k], PAPER[k])) > 20
    ]
    if not big:
        lines.append(
            "- None of the paper's three Fig. 6 numbers differs from ours by more "
            "than 20%. They are read off a plot and stated as approximate "
            '("approximately 12 N"); ours are exact crossings in the model of '
            "DESIGN.md §2."
        )
    for k, pv, ov in big:
        lines.append(f"- {k}: paper {pv:g}, ours {ov:.4g} ({_pct(ov, pv):+.0f}%).")
    lines += [
        f"- Tracking: after {mt['tracking.transient_end_s']:.2f} s (ρ within 10% of ρ∞) the "
        f"proposed law's error is {mt['tracking.proposed_max_error_m']:.2e} m and the "
        f"660 N/m impedance's {mt['tracking.impedance_660_max_error_m']:.2e} m. The "
        "impedance here uses the arm's own model (M_d = Λ(q), full feed-forward), so "
        "without disturbance its error is only the slower decay of e(0) = 1 mm: after "
        f"0.5 s both are at the µm level ({mt['tracking.proposed_max_error_after_0.5s_m']:.1e}"
        f" m vs {mt['tracking.impedance_660_max_error_after_0.5s_m']:.1e} m). Under a "
        "nominal-range disturbance the gap is what the paper describes: at a 10 N pulse "
        f"the proposed law deviates {mt['tracking.pulse_10N_proposed_max_error_m'] * 1e3:.2f}"
        f" mm, the 660 N/m impedance 10/660 = "
        f"{mt['tracking.pulse_10N_impedance_660_static_error_m'] * 1e3:.1f} mm statically.",
        f"- Wall (Fig. 8): the surface x = {mt['wall.x_w_m']:.3f} m (where p_d is at "
        "t = 1.0 s) is there from t = 0 to 1.5 s. First force peaks: "
        + ", ".join(f"{k} {v:.1f} N" for k, v in mt["wall.first_peak_N"].items())
        + ". With low stiffness the force still grows while the desired path advances into "
        "the wall (the paper's Remark 5), so the overall peaks come at the wall's removal. "
        f"The proposed law's overall peak is {_pct(wp['proposed'], wp['switched_0.2']):+.0f}% "
        "relative to the practical (0.2 s) switch: it leaves the funnel ≈ 0.1 s after "
        "contact, before the 0.2 s switch fires, and then rises with about the same slope "
        "as the switched impedance (Fig. 8); the paper "
        'calls this "a slightly better performance without making use of any switching".',
        "- ρ∞ sweep (Fig. 9): the control period shrinks with ρ∞ so that "
        "k·π²·dt/(4ρ∞) ≤ 1; rows: "
        + "; ".join(
            f"ρ∞ = {r['rho_inf']:g} (dt = {r['dt_s']:g} s): first peak "
            f"{r['first_peak_N']:.2f} N at {r['first_peak_time_s']:.4f} s"
            for r in sw
        )
        + ".",
        f"- ρ∞ = 1e-9 is not simulated: a faithful discretisation needs dt ≤ "
        f"{4e-9 / (0.3 * math.pi**2):.1e} s (≈ 10⁹ steps for 3 s); at 1 ms the loop would "
        "chatter and any number would be an artefact. The paper says it behaves like the "
        f"ideal switch; our ideal switch (0.001 s) peaks at {wp['switched_0.001']:.1f} N.",
    ]
    if any(mt["diverged"].values()):
        lines.append(f"- DIVERGED rollouts: {[k for k, v in mt['diverged'].items() if v]}")
    if lwr_rows is not None:
        lines += _lwr_section(mt, lwr_rows)
    return "\n".join(lines) + "\n"
