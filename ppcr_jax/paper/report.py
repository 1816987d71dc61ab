"""``report.md``: the paper's stated numbers (``paper.numbers``) against this run's metrics
(``section41``/``section42``), one table per section, and notes on the differences.

Every number in the prose is read from ``numbers``, the metrics, or the robots' and
scenarios' definitions; nothing is typed in.
"""

from __future__ import annotations

import math

import numpy as np

from .. import robots
from ..analysis import REACTION_MIN_FORCE_N
from ..analysis.metrics import pct_difference as _pct
from ..core import law, theorem1
from ..robots.lwr4plus import Q_PUSH_PAPER_DEG
from ..scenarios import moving_contact as mc
from ..scenarios import partial_gravity, wall
from . import numbers as N
from . import section41
from . import section42 as S42

__all__ = ["BIG_DIFFERENCE_PCT", "report"]

# Differences from the paper's numbers beyond this [%] are explained in the notes.
BIG_DIFFERENCE_PCT = 20.0
HEADER = ["| quantity | paper | this run | difference |", "|---|---|---|---|"]
FIG6 = {
    "fig6.threshold_N": N.FIG6_THRESHOLD_N,
    "fig6.K_nominal_N_per_m": N.FIG6_K_NOMINAL_N_PER_M,
    "fig6.K_reaction_N_per_m": N.FIG6_K_REACTION_N_PER_M,
}


def _holds(ok: bool, yes: str = "holds", no: str = "does not hold") -> str:
    return yes if ok else no


def _c_nominal(gains: dict) -> float:
    """c = k_s + kπ²/(4ρ∞) [1/s], the nominal-mode gain of v_r = −c e at ξ ≈ 0."""
    return gains["k_s"] + gains["k"] * law.h_max("sine") * math.pi / gains["rho_inf"]


def report(mt: dict) -> str:
    """report.md's text from ``paper.run``'s metrics ``mt`` (sections 4.1 and, when its
    ``lwr.*`` keys are present, 4.2)."""
    lines = [
        "# Reproduction of the paper's sections 4.1 (simulation) and 4.2 (LWR4+, simulated)",
        "",
        f"ppcr_jax {mt['version']}, float64, control period "
        f"{section41.DT * 1e3:g} ms unless stated; "
        f"{'QUICK run (coarse grids)' if mt['quick'] else 'full run'}, "
        f"{mt['seconds']:.0f} s wall.",
        *_section41(mt),
    ]
    if "lwr.push" in mt:
        lines += _section42(mt)
    return "\n".join(lines) + "\n"


def _section41(mt: dict) -> list[str]:
    wp = mt["wall.peak_force_N"]
    sw = mt["rho_inf_sweep"]
    lines = ["", "## Section 4.1: paper vs. this run", "", *HEADER]

    def row(name, paper, ours, fmt):
        lines.append(
            f"| {name} | {fmt.format(paper)} | {fmt.format(ours)} | {_pct(ours, paper):+.0f}% |"
        )

    row("nominal-mode threshold [N] (Fig. 6)", N.FIG6_THRESHOLD_N, mt["fig6.threshold_N"], "{:.2f}")
    row(
        "nominal stiffness [N/m] (Fig. 6)",
        N.FIG6_K_NOMINAL_N_PER_M,
        mt["fig6.K_nominal_N_per_m"],
        "{:,.0f}",
    )
    row(
        f"reaction stiffness, F_E ≥ {REACTION_MIN_FORCE_N:g} N [N/m] (Fig. 6)",
        N.FIG6_K_REACTION_N_PER_M,
        mt["fig6.K_reaction_N_per_m"],
        "{:,.0f}",
    )
    err, ratio, xi = (
        mt["tracking.proposed_max_error_m"],
        mt["tracking.ratio"],
        mt["partial_gravity.max_abs_xi"],
    )
    kp_tr, kp_w = N.TRACKING_IMPEDANCE_KP_N_PER_M, N.WALL_IMPEDANCE_KP_N_PER_M
    d_pr = N.SWITCH_DELAY_PRACTICAL_S
    lines += [
        f"| tracking error of the proposed law after its transient [m] | "
        f"< {N.TRACKING_MAX_ERROR_M:g} | {err:.2e} | {_holds(err < N.TRACKING_MAX_ERROR_M)} |",
        f"| impedance ({kp_tr:,.0f} N/m) / proposed tracking error, t ≥ "
        f"{mt['tracking.transient_end_s']:.2f} s | ≥ {N.TRACKING_RATIO_MIN:g} | {ratio:.1f} | "
        f"{_holds(ratio >= N.TRACKING_RATIO_MIN)} |",
        f"| max \\|ξ\\| with {partial_gravity.G_SCALE:g}·G (Fig. 7) | "
        f"< {N.FUNNEL_XI:g} | {xi:.3f} | {_holds(xi < N.FUNNEL_XI)} |",
        f"| wall peak force: proposed < impedance {kp_w:,.0f} N/m (Fig. 8) | qualitative | "
        f"{wp['proposed']:.1f} N < {wp['impedance_high']:.1f} N | "
        f"{_holds(wp['proposed'] < wp['impedance_high'])} |",
        f"| wall peak force: proposed ≈ switched {d_pr:g} s (Fig. 8) | comparable | "
        f"{wp['proposed']:.1f} N vs {wp['switched_0.2']:.1f} N | "
        f"{_pct(wp['proposed'], wp['switched_0.2']):+.0f}% |",
    ]
    mono = all(
        a["first_peak_N"] >= b["first_peak_N"] and a["first_peak_time_s"] >= b["first_peak_time_s"]
        for a, b in zip(sw, sw[1:], strict=False)
    )
    lines.append(
        f"| smaller ρ∞ → lower, earlier first peak (Fig. 9) | qualitative | "
        f"{sw[0]['first_peak_N']:.1f} N at {sw[0]['first_peak_time_s']:.3f} s (ρ∞ = "
        f"{sw[0]['rho_inf']:g}) → {sw[-1]['first_peak_N']:.1f} N at "
        f"{sw[-1]['first_peak_time_s']:.3f} s (ρ∞ = {sw[-1]['rho_inf']:g}) | "
        f"{_holds(mono, 'holds (monotone)', 'not monotone')} |"
    )
    lines += ["", f"## Differences larger than {BIG_DIFFERENCE_PCT:g}%, and other notes", ""]
    big = [(k, pv, mt[k]) for k, pv in FIG6.items() if abs(_pct(mt[k], pv)) > BIG_DIFFERENCE_PCT]
    if not big:
        lines.append(
            f"- None of the paper's three Fig. 6 numbers differs from ours by more than "
            f"{BIG_DIFFERENCE_PCT:g}%. They are read off a plot and stated as approximate "
            f'("approximately {N.FIG6_THRESHOLD_N:g} N"); ours are exact crossings in the '
            "model of `ppcr_jax/robots/arm3.py`."
        )
    for k, pv, ov in big:
        lines.append(f"- {k}: paper {pv:g}, ours {ov:.4g} ({_pct(ov, pv):+.0f}%).")
    arm = robots.get("arm3")
    k, rinf = arm.gains["k"], N.RHO_INF_IDEAL_M
    dt_ideal = theorem1.DISCRETISATION_LIMIT / theorem1.discretisation_ratio(k, rinf, 1.0)
    n_ideal = arm.task[2] / dt_ideal
    late = section41.LATE_S
    lines += [
        f"- Tracking: after {mt['tracking.transient_end_s']:.2f} s (ρ within 10% of ρ∞) the "
        f"proposed law's error is {err:.2e} m and the "
        f"{kp_tr:,.0f} N/m impedance's {mt['tracking.impedance_660_max_error_m']:.2e} m. The "
        "impedance here uses the arm's own model (M_d = Λ(q), full feed-forward), so "
        "without disturbance its error is only the slower decay of e(0): after "
        f"{late:g} s both are at the µm level "
        f"({mt['tracking.proposed_max_error_after_0.5s_m']:.1e} m vs "
        f"{mt['tracking.impedance_660_max_error_after_0.5s_m']:.1e} m). Under a "
        "nominal-range disturbance the gap is what the paper describes: at a 10 N pulse "
        f"the proposed law deviates {mt['tracking.pulse_10N_proposed_max_error_m'] * 1e3:.2f}"
        f" mm, the {kp_tr:,.0f} N/m impedance 10/{kp_tr:g} = "
        f"{mt['tracking.pulse_10N_impedance_660_static_error_m'] * 1e3:.1f} mm statically.",
        f"- Wall (Fig. 8): the surface x = {mt['wall.x_w_m']:.3f} m (where p_d is at "
        f"t = {wall.CONTACT_T:g} s) is there from t = 0 to "
        f"{wall.CONTACT_T + wall.DURATION:g} s. First force peaks: "
        + ", ".join(f"{k} {v:.1f} N" for k, v in mt["wall.first_peak_N"].items())
        + ". With low stiffness the force still grows while the desired path advances into "
        "the wall (the paper's Remark 5), so the overall peaks come at the wall's removal. "
        f"The proposed law's overall peak is {_pct(wp['proposed'], wp['switched_0.2']):+.0f}% "
        f"relative to the practical ({d_pr:g} s) switch: it leaves the funnel shortly after "
        f"contact, before the {d_pr:g} s switch fires, and then rises with about the same "
        "slope as the switched impedance (Fig. 8); the paper "
        'calls this "a slightly better performance without making use of any switching".'
        + (
            " Remark 5's post-impact strategy (`--strategy`, default leaves: stop once the "
            "contact has persisted 0.2 s, a 0.3 s ramp; retract 2 cm over 0.5 s) abandons "
            "the path: force at the wall's removal "
            + ", ".join(
                f"{k} {v['at_end_of_obstruction_N']:.1f} N" for k, v in mt["wall.strategy"].items()
            )
            + "; its maximum from 0.25 s after contact "
            + ", ".join(
                f"{k} {v['max_after_transient_N']:.1f} N" for k, v in mt["wall.strategy"].items()
            )
            + "."
            if "wall.strategy" in mt
            else ""
        ),
        "- ρ∞ sweep (Fig. 9): the control period shrinks with ρ∞ so that "
        f"k·π²·dt/(4ρ∞) ≤ {theorem1.DISCRETISATION_LIMIT:g}; rows: "
        + "; ".join(
            f"ρ∞ = {r['rho_inf']:g} (dt = {r['dt_s']:g} s): first peak "
            f"{r['first_peak_N']:.2f} N at {r['first_peak_time_s']:.4f} s"
            for r in sw
        )
        + ".",
        f"- ρ∞ = {rinf:g} is not simulated: a faithful discretisation needs dt ≤ "
        f"{dt_ideal:.1e} s (≈ {n_ideal:.0e} steps for {arm.task[2]:g} s); at "
        f"{section41.DT * 1e3:g} ms the loop would chatter and any number would be an "
        "artefact. The paper says it behaves like the ideal switch; our ideal switch "
        f"({N.SWITCH_DELAY_IDEAL_S:g} s) peaks at {wp['switched_0.001']:.1f} N.",
    ]
    if any(mt["diverged"].values()):
        lines.append(f"- DIVERGED rollouts: {[k for k, v in mt['diverged'].items() if v]}")
    return lines


def _section42(mt: dict) -> list[str]:
    """Section 4.2's table and notes (``section42.reproduce_section``'s metrics)."""
    P = mt["lwr.push"]
    mv = mt["lwr.moving"]
    cv = mt["lwr.curve"]
    qs = mt["lwr.quasi_static"]
    Kn, Kr = N.LWR_K_NOMINAL_N_PER_M, N.LWR_K_REACTION_N_PER_M
    lwr = robots.get("lwr4plus")
    c_nom, k_s = _c_nominal(lwr.gains), lwr.gains["k_s"]
    kv = lwr.kv_vector()
    rows, big = [], []
    ffs = tuple(mt.get("lwr.feedforwards", S42.FEEDFORWARDS))

    def row(name, paper, ours, fmt="{:,.0f}", diff=None, check=None):
        d = diff if diff is not None else f"{_pct(ours, paper):+.0f}%"
        ps = paper if isinstance(paper, str) else fmt.format(paper)
        os_ = ours if isinstance(ours, str) else fmt.format(ours)
        rows.append(f"| {name} | {ps} | {os_} | {d} |")
        if check is not None and abs(_pct(ours, paper)) > BIG_DIFFERENCE_PCT:
            big.append(check)

    S, L = S42.PUSH_SMALL_N, S42.PUSH_LARGE_N
    for ff in ffs:
        s, lg = P[f"{ff}.push_{S:g}N"], P[f"{ff}.push_{L:g}N"]
        row(
            f"LWR4+ nominal stiffness F/max\\|e_y\\|, {S:g} N y-push "
            f"({S42.PUSH_DURATION:g} s), {ff} ff [N/m] ({s['mode']})",
            Kn,
            s["K_y_N_per_m"],
            check="nominal",
        )
        row(
            f"LWR4+ reaction stiffness, {L:g} N y-push ({S42.PUSH_DURATION:g} s), {ff} ff [N/m] "
            f"({lg['mode']})",
            Kr,
            lg["K_y_N_per_m"],
            check="reaction",
        )
        ll = P[f"{ff}.long_{L:g}N"]
        row(
            f"LWR4+ reaction stiffness, {L:g} N y-push of {S42.PUSH_LONG_DURATION:g} s, {ff} ff "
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
            f"same at the paper's stated q: reaction, {L:g} N ({S42.PUSH_DURATION:g} s), {ff} ff "
            f"[N/m] ({P[f'{ff}.paperq_{L:g}N']['mode']})",
            Kr,
            P[f"{ff}.paperq_{L:g}N"]["K_y_N_per_m"],
        )
        row(
            f"same at the paper's stated q: reaction, {L:g} N for {S42.PUSH_LONG_DURATION:g} s, "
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
        N.LWR_PEAK_SPEED_M_PER_S,
        sp,
        fmt="{:.3f}",
        diff=f"{_pct(sp, N.LWR_PEAK_SPEED_M_PER_S):+.1f}%",
    )
    rows.append(
        f"| moving contact: p(0) [m] | {list(mc.P0_PAPER)} | FK(q(0)) = "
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
            f'{N.ISO_BACK_TRANSIENT_N:g} N transient) | "relatively low" | '
            f"{d['peak_force_N']:.1f} at {d['t_peak_force_s']:.3f} s | "
            f"{'below' if d['peak_force_N'] < N.ISO_BACK_TRANSIENT_N else 'ABOVE'} the limit |",
            f"| moving contact, {ff} ff: largest force ≥ {S42.TRANSIENT_WINDOW_S:g} s after first "
            f"contact [N] (ISO quasi-static {N.ISO_BACK_QUASI_STATIC_N:g} N) | — | {late:.1f} | "
            f"{'below' if late < N.ISO_BACK_QUASI_STATIC_N else 'ABOVE'} the limit |",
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
        f"{mc.IMPEDANCE_KP:,.0f} N/m | qualitative | {g['peak_force_N']:.1f} N < "
        f"{im['peak_force_N']:.1f} N | "
        f"{'holds' if g['peak_force_N'] < im['peak_force_N'] else 'does not hold'} |"
    )
    qsp, qsq = qs["q_push"], qs["q_paper"]
    gap = ""
    if "full" in ffs:
        kg = P[f"gravity.push_{S:g}N"]["K_y_N_per_m"]
        gap = f" ≈ {-_pct(kg, P[f'full.push_{S:g}N']['K_y_N_per_m']):.0f}%"
    notes = [
        "",
        "- LWR4+ push test: the paper's q does not reach its p_d with the standard "
        f"kinematics (FK ≈ {np.round(lwr.hold_point(np.deg2rad(Q_PUSH_PAPER_DEG)), 3).tolist()} "
        "m); the default holds p_d at the IK "
        f"configuration closest to it, q = {np.round(mt['lwr.q_push_deg'], 2).tolist()} deg "
        f"({mt['lwr.q_push_distance_deg']:.0f} deg away), and the rows 'at the paper's "
        "stated q' hold FK(q) instead. Pushes: smooth +y pulses (steepness "
        f"{lwr.stiffness.steepness:g} 1/s) from t = {S42.PUSH_T_ON:g} s, one per rollout; "
        "the paper's were by hand, profile and magnitude unknown.",
        f"- Discretisation: k·π²·dt/(4ρ∞) = {mt['lwr.discretisation_ratio']:.3f} at "
        f"dt = {S42.DT * 1e3:g} ms (limit {theorem1.DISCRETISATION_LIMIT:g}).",
    ]
    if big:
        notes.append(
            f"- Why the stiffnesses differ from the paper's by more than "
            f"{BIG_DIFFERENCE_PCT:g}%: (i) for a slow push the law's stiffness is the "
            "quasi-static K = c/(J K_v⁻¹ Jᵀ)_yy (c = k_s + "
            f"kπ²/(4ρ∞) = {c_nom:.1f} 1/s nominal, k_s = {k_s:g} 1/s reaction), i.e. it is "
            "set by the configuration: at our IK q it is "
            f"{qsp['K_nominal_N_per_m']:,.0f} / {qsp['K_reaction_N_per_m']:,.0f} N/m, at the "
            f"paper's stated q {qsq['K_nominal_N_per_m']:,.0f} / "
            f"{qsq['K_reaction_N_per_m']:,.0f} N/m — the latter within "
            f"{abs(_pct(qsq['K_reaction_N_per_m'], Kr)):.0f}% of the paper's reaction figure "
            f"and {abs(_pct(qsq['K_nominal_N_per_m'], Kn)):.0f}% of its nominal one, which "
            "suggests the push was done at the stated q and the stated p_d is the moving "
            "test's target; (ii) in reaction mode the error builds up with time constant "
            f"1/k_s = {1 / k_s:.2f} s, so F/max|e| of a {S42.PUSH_DURATION:g} s push is "
            f"several times the quasi-static value and a {S42.PUSH_LONG_DURATION:g} s push gets "
            "closer (the human push was presumably slow and long); "
            "(iii) the paper's force is KUKA's torque-based estimate and the real joints add "
            "friction and KUKA's own torque loops, ours is the exact applied force on a "
            "frictionless model; (iv) the AUTh inertias are shape-based estimates, which "
            "matter for the gravity-only variant (uncompensated inertial forces make its "
            f"nominal stiffness{gap} lower than with the full feed-forward)."
        )
    notes.append(
        "- LWR4+ y-pushes leave the funnel through the x axis first: J K_v⁻¹ Jᵀ is not "
        f"diagonal (A_xy/A_yy = {qsp['coupling_xy']:.2f} at our q, {qsq['coupling_xy']:.2f} "
        "at the paper's), so a y-force also moves the flange along x. The thresholds here "
        "count any axis (as `ppcr stiffness --robot lwr4plus` does); the y axis alone "
        '(`analysis.stiffness_curve(..., mode_axes="axis")`, the arm3 definition) '
        "would put them at the grid brackets "
        + ", ".join(f"{ff} {cv[ff]['threshold_y_bracket_N']}" for ff in ffs)
        + " N."
    )
    notes.append(
        f"- Moving contact: the back ({mc.BACK_STIFFNESS_N_PER_M / 1e3:g} N/mm, "
        f"{mc.BACK_MASS_KG:g} kg; ISO/TS 15066 Table A.3) is a plane "
        f"normal to the path {100 * mc.WALL_FRACTION:.0f}% of the way along (p_d reaches it at "
        f"{mt['lwr.moving.t_pd_at_wall_s']:.2f} s); the person walks away along the path at "
        f"{mc.RETREAT_SPEED:g} m/s from {mc.RETREAT_DELAY_S:g} s after the first contact. The "
        f"first peak ({g['first_peak_N']:.0f} N gravity ff"
        + (f", {mv['full']['first_peak_N']:.0f} N full ff" if "full" in mv else "")
        + ") is the passive impact of the arm's "
        f"reflected mass on the {mc.BACK_STIFFNESS_N_PER_M / 1e3:g} N/mm spring within ~10 ms, "
        "before any controller acts; "
        "then the law is in reaction mode, the arm bounces off and follows the retreating "
        "person with forces of tens of N, while the "
        f"{mc.IMPEDANCE_KP:,.0f} N/m impedance (paper's nominal LWR stiffness; M_d = Λ(q), full "
        f"model) keeps pushing to {im['peak_force_N']:.0f} N and shoves the person away."
    )
    for ff in (*ffs, "impedance"):
        d = mv[ff]
        qd = np.asarray(d["max_abs_qd_per_joint_rad_s"])
        u = np.asarray(d["max_abs_u_per_joint_Nm"])
        over_qd = [f"q{j + 1} {qd[j]:.1f} rad/s" for j in np.flatnonzero(qd > N.LWR_QD_LIMIT_RAD_S)]
        over_u = [f"u{j + 1} {u[j]:.0f} N·m" for j in np.flatnonzero(u > N.LWR_TAU_LIMIT_NM)]
        if over_qd or over_u:
            notes.append(
                f"- Moving contact, {ff}{'' if ff == 'impedance' else ' ff'}: stable (no "
                "divergence), but beyond the real LWR4+'s ratings (the model has no limits): "
                f"{', '.join(over_qd + over_u)}."
                + (
                    ""
                    if ff == "impedance"
                    else f" The wrist gains K_v6 = {kv[5]:g}, K_v7 = {kv[6]:g} N·m·s/rad "
                    "leave the wrist nearly undamped, so the impact whips joint 6 (it folds by "
                    "up to "
                    f"{np.ptp(np.asarray(d['q_range_deg']), axis=0)[5]:.0f} deg)"
                )
                + (
                    "; with the full feed-forward, M q̈_r (q̈_r from v̇_r at the "
                    f"impact: v̇_r contains (α + k_s + k h′(ξ)/ρ)·ė, up to {c_nom:.0f} 1/s × "
                    "the jump in ė) "
                    "spikes the torque."
                    if ff == "full"
                    else ("" if ff == "impedance" else ".")
                )
            )
    dv = {k: v for k, v in mt["lwr.diverged"].items() if v}
    if dv:
        notes.append(f"- DIVERGED LWR4+ rollouts: {dv}")
    ffs_s = ", ".join(mt.get("lwr.feedforwards", ()))
    return [
        "",
        "## Section 4.2: the KUKA LWR4+ experiments, on a simulated LWR4+",
        "",
        f"7-DOF MJCF (standard DH kinematics, AUTh shape-based inertial estimates), the "
        f"paper's 4.2 gains, {S42.DT * 1e3:g} ms, float64; feed-forward variants: {ffs_s} "
        "(gravity = the paper's experiment, u = −K_v s_q + G). Figures: "
        "`lwr_fig10_push.png`, `lwr_stiffness.png`, `lwr_fig13_path.png`, "
        f"`lwr_fig14_force.png`; {mt.get('lwr.seconds', float('nan')):.0f} s.",
        "",
        *HEADER,
        *rows,
        "",
        "### Notes on section 4.2",
        "",
        *[n for n in notes if n],
    ]
