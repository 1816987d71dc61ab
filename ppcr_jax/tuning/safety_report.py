"""The safety report of ``tune_safe``: ``safety.md``, ``safety.json`` and
``safety_force.png`` (the speed table per body region, with the clamping's columns when a
post-impact strategy was tuned)."""

from __future__ import annotations

import math
import os

import numpy as np

from ..analysis import safety as asafety
from ..core import iso15066, jsonio
from ..scenarios import collision
from .problem import Problem
from .safety import REPORT_REGIONS, SafetyResult, _base, nominal_stiffness

__all__ = ["safety_report"]


def safety_report(folder, sres: SafetyResult, problem: Problem, m, regions=REPORT_REGIONS) -> dict:
    """Write ``safety.md``, ``safety.json`` and ``safety_force.png`` into ``folder``.

    The table has one row per region (``regions``, the tuned one first): Annex A's
    rigid-robot speed (m_R from Λ at the contact configuration, μ with the region's m_H),
    and the simulated limit speeds of the stiff impedance (K_p = the tuned gains' nominal
    stiffness, ``nominal_stiffness``) and of the tuned gains on the same collision
    scenario. The figure shows ‖F‖(t) at the tuned gains' limit speed for the tuned
    region, both controllers, with F_T and F_qs. Returns the JSON object."""
    from ..analysis import plotting

    os.makedirs(folder, exist_ok=True)
    res = sres.result
    base = _base(problem, res.gains)
    K_nom = nominal_stiffness(problem, res.gains, m)
    kw = dict(
        dt=problem.dt,
        feedforward=problem.cfg.feedforward,
        axis=problem.axis,
        engine=problem.cfg.engine,
    )
    order = [sres.region] + [r for r in regions if r != sres.region]
    table = asafety.speed_table(
        m,
        problem.robot,
        base,
        order,
        sres.contact,
        kp_nominal=K_nom,
        also=collision.CONTACTS,
        **kw,
    )
    if sres.strategy is not None:
        from .clamping import strategy_columns

        strategy_columns(m, problem, base, table, sres)
    reg = iso15066.region(sres.region)
    v_fig = table[0]["v_tuned_m_per_s"] or sres.speed or asafety.SPEED_MIN
    v_fig = max(v_fig, asafety.SPEED_MIN)
    _, t, f_tuned = asafety.collide(
        m, problem.robot, base, [v_fig], sres.region, sres.contact, traces=True, **kw
    )
    _, _, f_imp = asafety.collide(
        m,
        problem.robot,
        base,
        [v_fig],
        sres.region,
        sres.contact,
        controller="impedance",
        kp=K_nom,
        traces=True,
        **kw,
    )
    fig, ax = plotting.subplots(figsize=(7.5, 4.2))
    on = np.flatnonzero(np.maximum(f_tuned[0], f_imp[0]) > asafety.CONTACT_FORCE_N)
    t0 = t[on[0]] if on.size else 0.0
    win = (t >= t0 - 0.05) & (t <= t0 + collision.HOLD_S + 0.3)
    floor = 0.1  # [N]: the log axis starts here
    for f, color, label in (
        (f_imp[0], "tab:red", f"stiff impedance, K_p = {K_nom:,.0f} N/m"),
        (f_tuned[0], "tab:blue", "tuned PMPCR"),
    ):
        ax.plot(t[win] - t0, np.maximum(f[win], floor), color=color, label=label)
    if reg.F_T is not None:
        ax.axhline(reg.F_T, color="k", ls="--", lw=0.8, label=f"F_T = {reg.F_T:g} N")
    ax.axhline(reg.F_qs, color="k", ls=":", lw=0.8, label=f"F_qs = {reg.F_qs:g} N")
    ax.axvline(collision.TRANSIENT_S, color="0.5", lw=0.6)
    ax.set_yscale("log")
    ax.set_ylim(floor, 2.0 * max(float(np.max(f_imp)), float(np.max(f_tuned)), reg.F_qs))
    ax.set_xlabel("time since first contact [s] (grey: end of the transient phase)")
    ax.set_ylabel("contact force |F| [N]")
    ax.set_title(
        f"{problem.robot.name}: {sres.contact} {reg.name.lower()} at {v_fig:.3g} m/s "
        "(the tuned gains' limit speed)",
        fontsize=10,
    )
    ax.legend(loc="center right", fontsize=8)
    fig_path = plotting.save(fig, os.path.join(folder, "safety_force.png"))
    out = sres.to_dict()
    out["speed_table"] = table
    out["K_nominal_N_per_m"] = K_nom
    out["figure"] = str(fig_path)
    out["figure_speed_m_per_s"] = v_fig
    with open(os.path.join(folder, "safety.json"), "w") as f:
        f.write(jsonio.dumps(out, indent=1) + "\n")
    with open(os.path.join(folder, "safety.md"), "w") as f:
        f.write(_markdown(out, problem))
    return out


def _fmt(x, spec=".3g"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _markdown(out: dict, problem: Problem) -> str:
    """``safety.md`` from the report's JSON object ``out``: result, gains, the collision,
    the speed table per region, the clamping columns and the figure."""
    s = out["safety"]
    lines = [
        *_md_gains(out, problem),
        *_md_collision(s),
        *_md_speed_table(out),
        *(_md_strategy(s) if s["strategy"] else []),
        f"![force vs time]({os.path.basename(out['figure'])})",
        "",
        "The ISO/TS 15066 values were compiled from secondary sources (see the data file's "
        "SOURCES.md); verify them against the licensed standard before a safety case.",
        "",
    ]
    return "\n".join(lines)


def _md_gains(out: dict, problem: Problem) -> list:
    """The title, the verdict and the tuned gains with what they achieve."""
    s, g, a, t = out["safety"], out["gains"], out["achieved"], out["targets"]
    return [
        f"# Collision safety: {problem.robot.name}, {s['region_name'].lower()} ({s['contact']})",
        "",
        f"Result: **{'FEASIBLE' if out['feasible'] else 'INFEASIBLE'}**"
        + (f" (binding: {out['binding_constraint']})" if out["binding_constraint"] else ""),
        "",
        "## Gains",
        "",
        "| k [m/s] | k_s [1/s] | rho_inf [m] | rho_0 [m] | l [1/s] | kv (scale of K_v) |",
        "|---|---|---|---|---|---|",
        f"| {g['k']:.5g} | {g['ks']:.5g} | {g['rho_inf']:.5g} | {g['rho0']:.5g} | "
        f"{g['l']:.5g} | {g['kv']:.5g} |",
        "",
        f"Tuned on the `{problem.scenario}` scenario at dt = {problem.dt:g} s: threshold "
        f"{a['threshold_N']:.2f} N (target {t['threshold_N']:g}), reaction stiffness at "
        f"{t['f_ref_N']:g} N {a['K_reaction_N_per_m']:,.0f} N/m (target "
        f"{t['K_reaction_N_per_m']:,.0f}); nominal stiffness {out['K_nominal_N_per_m']:,.0f} N/m.",
        "",
    ]


def _md_collision(s: dict) -> list:
    """The body model, the arm's effective mass, the collision at the speed and the
    largest speed inside the limits (``s``: the report's ``safety`` object)."""
    lines = [
        "## The collision",
        "",
        f"Body model (ISO/TS 15066 Annex A, `ppcr_jax/data/iso_ts_15066.json`): K = "
        f"{s['K_N_per_m']:,.0f} N/m, m_H = {s['m_H_kg']:g} kg, F_T = {_fmt(s['F_T_N'], 'g')} N, "
        f"F_qs = {s['F_qs_N']:g} N. The path runs {s['depth_m']:g} m before the body's "
        f"surface and {s['depth_m']:g} m into it; {s['contact']} contact "
        + (
            "(the body cannot move: quasi-static contact; released 1 s after first contact)."
            if s["contact"] == "clamped"
            else "(the body's effective mass is pushed away: transient contact)."
        ),
        f"The arm's effective mass along the motion at the contact configuration: m_R = "
        f"1/(d^T J M^-1 J^T d) = {s['m_R_kg']:.4g} kg.",
        "",
    ]
    c = s["collision"]
    if c is not None:
        ret = (
            f"returns to nominal mode {c['return_time_s']:.3f} s after the contact ends"
            if c["returned"]
            else f"still in reaction mode {collision.AFTER_RELEASE_S:g} s after the release "
            "(small k_s: a slow return)"
        )
        lines += [
            f"At {c['speed']:.4g} m/s: peak transient force "
            f"{_fmt(c['peak_transient_N'], '.1f')} N, quasi-static "
            f"{_fmt(c['quasi_static_N'], '.1f')} N; {ret}.",
            "",
        ]
    if s["v_max_m_per_s"] is not None:
        lines += [
            f"Largest speed inside the limits with these gains: {s['v_max_m_per_s']:.3g} m/s.",
            "",
        ]
    return lines


def _md_speed_table(out: dict) -> list:
    """The speed limits per body region: Annex A's rigid formula next to the simulated
    limit speeds of the stiff impedance and the tuned gains, for both contacts."""
    s = out["safety"]
    other_c = next(c for c in collision.CONTACTS if c != s["contact"])
    lines = [
        "## Speed limits per body region",
        "",
        f"Speeds for {s['contact']} contact, and the same two for {other_c} contact in the "
        "last columns.",
        "",
        "Annex A's rigid-robot formula v = F_T/sqrt(mu K), mu = (1/m_H + 1/m_R)^-1 (and the "
        "same energy balance for a body that cannot move, mu = m_R: no speed above it can "
        "stay inside a clamped contact), next to "
        "the simulated limit speeds (peak transient <= F_T in the first 0.5 s of contact and "
        f"quasi-static <= F_qs after it, {s['contact']} contact) of the stiff impedance at "
        f"the same nominal stiffness (K_p = {out['K_nominal_N_per_m']:,.0f} N/m) and of the "
        "tuned gains.",
        "",
        "| region | F_T [N] | F_qs [N] | K [N/m] | m_H [kg] | m_R [kg] | mu [kg] | Annex A "
        "rigid formula [m/s] | rigid, clamped (mu = m_R) [m/s] | stiff impedance [m/s] | "
        f"tuned [m/s] | {other_c}: stiff impedance [m/s] | {other_c}: tuned [m/s] |"
        + (" clamping: tuned [m/s] | clamping: tuned + strategy [m/s] |" if s["strategy"] else ""),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        + ("---|---|" if s["strategy"] else ""),
    ]
    lines += [_md_speed_row(r, bool(s["strategy"])) for r in out["speed_table"]]
    return [
        *lines,
        "",
        f"0 means no speed >= {asafety.SPEED_MIN:g} m/s stays inside; "
        f"{asafety.SPEED_MAX:g} means every searched speed does. The rigid formula ignores "
        "the controller (energy only) and uses the free body's mu; the simulated speeds "
        "include what the controller pushes during and after the contact. Clamped, the "
        "stiff impedance presses K_p K/(K_p + K) times the commanded depth into the body "
        "at any speed, so no speed keeps it inside F_qs.",
        "",
    ]


def _md_speed_row(r: dict, strategy: bool) -> str:
    """One region's row of the speed table (``r``: a ``speed_table`` row)."""
    other = next((r[c] for c in collision.CONTACTS if c in r), {})
    return (
        f"| {r['region']} | {_fmt(r['F_T_N'], 'g')} | {r['F_qs_N']:g} | {r['K_N_per_m']:,.0f} "
        f"| {r['m_H_kg']:g} | {r['m_R_kg']:.4g} | {r['mu_kg']:.3g} | "
        f"{_fmt(r['v_rigid_m_per_s'])} | {_fmt(r['v_rigid_clamped_m_per_s'])} | "
        f"{_fmt(r['v_impedance_m_per_s'])} | "
        f"{_fmt(r['v_tuned_m_per_s'])} | {_fmt(other.get('v_impedance_m_per_s'))} | "
        f"{_fmt(other.get('v_tuned_m_per_s'))} |"
        + (
            f" {_fmt(r.get('v_clamping_tuned_m_per_s'))} | "
            f"{_fmt(r.get('v_clamping_strategy_m_per_s'))} |"
            if strategy
            else ""
        )
    )


def _md_strategy(s: dict) -> list:
    """What the clamping columns are: the path through the body and the strategy."""
    st = s["strategy"]
    leaves = ", ".join(f"{k} = {_fmt(st.get(k), 'g')}" for k in ("t_p", "t_s", "d_r", "t_r"))
    return [
        f"The clamping columns: the {s['contact']} body on a path that goes on "
        f"{_fmt(s.get('through_m') or 0.2, 'g')} m past first contact (scenario "
        "`clamping`, released 1 s after the path's end), with the paper's law and with "
        f"Remark 5's post-impact strategy `{st['name']}` ({leaves} [s, m]; t_n = "
        f"{_fmt(st.get('t_n'), 'g')}); 0 means no speed >= 0.05 m/s stays inside.",
        "",
    ]
