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


class _Table:
    """The rows of a paper-vs-this-run table, and whether a row marked ``check`` differs
    from the paper by more than ``BIG_DIFFERENCE_PCT``."""

    def __init__(self):
        self.rows: list[str] = []
        self.big = False

    def add(self, name, paper, ours, fmt="{:,.0f}", diff=None, check=False) -> None:
        """A row: ``paper`` and ``ours`` (numbers through ``fmt``, or text), the difference
        ``diff`` (default: ours vs paper in %)."""
        d = diff if diff is not None else f"{_pct(ours, paper):+.0f}%"
        ps = paper if isinstance(paper, str) else fmt.format(paper)
        os_ = ours if isinstance(ours, str) else fmt.format(ours)
        self.rows.append(f"| {name} | {ps} | {os_} | {d} |")
        if check and abs(_pct(ours, paper)) > BIG_DIFFERENCE_PCT:
            self.big = True


def _section41(mt: dict) -> list[str]:
    """Section 4.1's table and notes (``section41.reproduce_section``'s metrics)."""
    return [
        "",
        "## Section 4.1: paper vs. this run",
        "",
        *HEADER,
        *_table41(mt),
        "",
        f"## Differences larger than {BIG_DIFFERENCE_PCT:g}%, and other notes",
        "",
        *_fig6_notes(mt),
        _tracking_note(mt),
        _wall_note(mt),
        *_sweep_notes(mt),
        *_diverged41(mt),
    ]


def _table41(mt: dict) -> list[str]:
    """Section 4.1's rows: Fig. 6's numbers, then the paper's claims."""
    wp = mt["wall.peak_force_N"]
    sw = mt["rho_inf_sweep"]
    t = _Table()
    t.add(
        "nominal-mode threshold [N] (Fig. 6)", N.FIG6_THRESHOLD_N, mt["fig6.threshold_N"], "{:.2f}"
    )
    t.add(
        "nominal stiffness [N/m] (Fig. 6)",
        N.FIG6_K_NOMINAL_N_PER_M,
        mt["fig6.K_nominal_N_per_m"],
        "{:,.0f}",
    )
    t.add(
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
    mono = all(
        a["first_peak_N"] >= b["first_peak_N"] and a["first_peak_time_s"] >= b["first_peak_time_s"]
        for a, b in zip(sw, sw[1:], strict=False)
    )
    return [
        *t.rows,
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
        f"| smaller ρ∞ → lower, earlier first peak (Fig. 9) | qualitative | "
        f"{sw[0]['first_peak_N']:.1f} N at {sw[0]['first_peak_time_s']:.3f} s (ρ∞ = "
        f"{sw[0]['rho_inf']:g}) → {sw[-1]['first_peak_N']:.1f} N at "
        f"{sw[-1]['first_peak_time_s']:.3f} s (ρ∞ = {sw[-1]['rho_inf']:g}) | "
        f"{_holds(mono, 'holds (monotone)', 'not monotone')} |",
    ]


def _fig6_notes(mt: dict) -> list[str]:
    """Fig. 6's numbers that differ from the paper's by more than ``BIG_DIFFERENCE_PCT``."""
    big = [(k, pv, mt[k]) for k, pv in FIG6.items() if abs(_pct(mt[k], pv)) > BIG_DIFFERENCE_PCT]
    if not big:
        return [
            f"- None of the paper's three Fig. 6 numbers differs from ours by more than "
            f"{BIG_DIFFERENCE_PCT:g}%. They are read off a plot and stated as approximate "
            f'("approximately {N.FIG6_THRESHOLD_N:g} N"); ours are exact crossings in the '
            "model of `ppcr_jax/robots/arm3.py`."
        ]
    return [f"- {k}: paper {pv:g}, ours {ov:.4g} ({_pct(ov, pv):+.0f}%)." for k, pv, ov in big]


def _tracking_note(mt: dict) -> str:
    """The tracking claim: both laws after the transient, and under a 10 N pulse."""
    kp_tr = N.TRACKING_IMPEDANCE_KP_N_PER_M
    return (
        f"- Tracking: after {mt['tracking.transient_end_s']:.2f} s (ρ within 10% of ρ∞) the "
        f"proposed law's error is {mt['tracking.proposed_max_error_m']:.2e} m and the "
        f"{kp_tr:,.0f} N/m impedance's {mt['tracking.impedance_660_max_error_m']:.2e} m. The "
        "impedance here uses the arm's own model (M_d = Λ(q), full feed-forward), so "
        "without disturbance its error is only the slower decay of e(0): after "
        f"{section41.LATE_S:g} s both are at the µm level "
        f"({mt['tracking.proposed_max_error_after_0.5s_m']:.1e} m vs "
        f"{mt['tracking.impedance_660_max_error_after_0.5s_m']:.1e} m). Under a "
        "nominal-range disturbance the gap is what the paper describes: at a 10 N pulse "
        f"the proposed law deviates {mt['tracking.pulse_10N_proposed_max_error_m'] * 1e3:.2f}"
        f" mm, the {kp_tr:,.0f} N/m impedance 10/{kp_tr:g} = "
        f"{mt['tracking.pulse_10N_impedance_660_static_error_m'] * 1e3:.1f} mm statically."
    )


def _wall_note(mt: dict) -> str:
    """Fig. 8: the first peaks, the overall peaks and Remark 5's strategies."""
    wp = mt["wall.peak_force_N"]
    d_pr = N.SWITCH_DELAY_PRACTICAL_S
    strategies = ""
    if "wall.strategy" in mt:
        ws = mt["wall.strategy"]
        strategies = (
            " Remark 5's post-impact strategy (`--strategy`, default leaves: stop once the "
            "contact has persisted 0.2 s, a 0.3 s ramp; retract 2 cm over 0.5 s) abandons "
            "the path: force at the wall's removal "
            + ", ".join(f"{k} {v['at_end_of_obstruction_N']:.1f} N" for k, v in ws.items())
            + "; its maximum from 0.25 s after contact "
            + ", ".join(f"{k} {v['max_after_transient_N']:.1f} N" for k, v in ws.items())
            + "."
        )
    return (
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
        + strategies
    )


def _sweep_notes(mt: dict) -> list[str]:
    """Fig. 9: the sweep's rows, and why ρ∞ = 1e-9 is not simulated."""
    arm = robots.get("arm3")
    k, rinf = arm.gains["k"], N.RHO_INF_IDEAL_M
    dt_ideal = theorem1.DISCRETISATION_LIMIT / theorem1.discretisation_ratio(k, rinf, 1.0)
    n_ideal = arm.task[2] / dt_ideal
    wp_ideal = mt["wall.peak_force_N"]["switched_0.001"]
    return [
        "- ρ∞ sweep (Fig. 9): the control period shrinks with ρ∞ so that "
        f"k·π²·dt/(4ρ∞) ≤ {theorem1.DISCRETISATION_LIMIT:g}; rows: "
        + "; ".join(
            f"ρ∞ = {r['rho_inf']:g} (dt = {r['dt_s']:g} s): first peak "
            f"{r['first_peak_N']:.2f} N at {r['first_peak_time_s']:.4f} s"
            for r in mt["rho_inf_sweep"]
        )
        + ".",
        f"- ρ∞ = {rinf:g} is not simulated: a faithful discretisation needs dt ≤ "
        f"{dt_ideal:.1e} s (≈ {n_ideal:.0e} steps for {arm.task[2]:g} s); at "
        f"{section41.DT * 1e3:g} ms the loop would chatter and any number would be an "
        "artefact. The paper says it behaves like the ideal switch; our ideal switch "
        f"({N.SWITCH_DELAY_IDEAL_S:g} s) peaks at {wp_ideal:.1f} N.",
    ]


def _diverged41(mt: dict) -> list[str]:
    """A note naming section 4.1's diverged rollouts, if any."""
    if any(mt["diverged"].values()):
        return [f"- DIVERGED rollouts: {[k for k, v in mt['diverged'].items() if v]}"]
    return []


def _section42(mt: dict) -> list[str]:
    """Section 4.2's table and notes (``section42.reproduce_section``'s metrics)."""
    ffs = tuple(mt.get("lwr.feedforwards", S42.FEEDFORWARDS))
    t = _Table()
    _push_rows(t, mt["lwr.push"], ffs)
    _quasi_static_rows(t, mt["lwr.quasi_static"])
    _curve_rows(t, mt["lwr.curve"], ffs)
    _moving_rows(t, mt, ffs)
    notes = [
        "",
        *_push_notes(mt, ffs, t.big),
        _moving_note(mt),
        *_ratings_notes(mt["lwr.moving"], ffs),
    ]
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
        *t.rows,
        "",
        "### Notes on section 4.2",
        "",
        *[n for n in notes if n],
    ]


def _push_rows(t: _Table, P: dict, ffs) -> None:
    """The push tests' stiffness rows: at our IK q (checked), then at the paper's q."""
    Kn, Kr = N.LWR_K_NOMINAL_N_PER_M, N.LWR_K_REACTION_N_PER_M
    S, L = S42.PUSH_SMALL_N, S42.PUSH_LARGE_N
    dur, long_ = S42.PUSH_DURATION, S42.PUSH_LONG_DURATION
    for ff in ffs:
        s, lg, ll = P[f"{ff}.push_{S:g}N"], P[f"{ff}.push_{L:g}N"], P[f"{ff}.long_{L:g}N"]
        t.add(
            f"LWR4+ nominal stiffness F/max\\|e_y\\|, {S:g} N y-push "
            f"({dur:g} s), {ff} ff [N/m] ({s['mode']})",
            Kn,
            s["K_y_N_per_m"],
            check=True,
        )
        t.add(
            f"LWR4+ reaction stiffness, {L:g} N y-push ({dur:g} s), {ff} ff [N/m] ({lg['mode']})",
            Kr,
            lg["K_y_N_per_m"],
            check=True,
        )
        t.add(
            f"LWR4+ reaction stiffness, {L:g} N y-push of {long_:g} s, {ff} ff "
            f"[N/m] ({ll['mode']})",
            Kr,
            ll["K_y_N_per_m"],
            check=True,
        )
    for ff in ffs:
        ps, pl = P[f"{ff}.paperq_{S:g}N"], P[f"{ff}.paperq_long_{L:g}N"]
        pL = P[f"{ff}.paperq_{L:g}N"]
        t.add(
            f"same at the paper's stated q (holding FK(q)): nominal, {S:g} N, {ff} ff [N/m] "
            f"({ps['mode']})",
            Kn,
            ps["K_y_N_per_m"],
        )
        t.add(
            f"same at the paper's stated q: reaction, {L:g} N ({dur:g} s), {ff} ff "
            f"[N/m] ({pL['mode']})",
            Kr,
            pL["K_y_N_per_m"],
        )
        t.add(
            f"same at the paper's stated q: reaction, {L:g} N for {long_:g} s, "
            f"{ff} ff [N/m] ({pl['mode']})",
            Kr,
            pl["K_y_N_per_m"],
        )


def _quasi_static_rows(t: _Table, qs: dict) -> None:
    """The quasi-static stiffness rows at our IK q and at the paper's q."""
    Kn, Kr = N.LWR_K_NOMINAL_N_PER_M, N.LWR_K_REACTION_N_PER_M
    for tag, label in (("q_push", "our IK q"), ("q_paper", "the paper's q")):
        t.add(
            f"quasi-static nominal stiffness (k_s + kπ²/4ρ∞)/(J K_v⁻¹ Jᵀ)_yy at {label} [N/m]",
            Kn,
            qs[tag]["K_nominal_N_per_m"],
        )
        t.add(
            f"quasi-static reaction stiffness k_s/(J K_v⁻¹ Jᵀ)_yy at {label} [N/m]",
            Kr,
            qs[tag]["K_reaction_N_per_m"],
        )


def _curve_rows(t: _Table, cv: dict, ffs) -> None:
    """The stiffness curve's threshold and plateaus per feed-forward variant."""
    Kn, Kr = N.LWR_K_NOMINAL_N_PER_M, N.LWR_K_REACTION_N_PER_M
    for ff in ffs:
        c = cv[ff]
        lo, hi = c["threshold_N"], c["threshold_refined_bracket_N"][1]
        t.add(
            f"LWR4+ y-push nominal-mode threshold (any axis), {ff} ff [N]",
            "not stated",
            f"{lo:.2f} (bracket {lo:.2f}-{hi:.2f})",
            diff="—",
        )
        t.add(
            f"LWR4+ stiffness-curve plateaus (medians: nominal / reaction, F ≥ 30 N), {ff} ff "
            "[N/m]",
            f"{Kn:,.0f} / {Kr:,.0f}",
            f"{c['K_nominal_N_per_m']:,.0f} / {c['K_reaction_N_per_m']:,.0f}",
            diff=f"{_pct(c['K_nominal_N_per_m'], Kn):+.0f}% / "
            f"{_pct(c['K_reaction_N_per_m'], Kr):+.0f}%",
        )


def _moving_rows(t: _Table, mt: dict, ffs) -> None:
    """The moving contact's rows: p_d's speed and start, then per variant the forces, the
    reaction time and the return to nominal mode, then proposed vs impedance."""
    mv = mt["lwr.moving"]
    sp = mt["lwr.moving.peak_speed_m_per_s"]
    t.add(
        "moving contact: peak speed of p_d [m/s]",
        N.LWR_PEAK_SPEED_M_PER_S,
        sp,
        fmt="{:.3f}",
        diff=f"{_pct(sp, N.LWR_PEAK_SPEED_M_PER_S):+.1f}%",
    )
    t.rows.append(
        f"| moving contact: p(0) [m] | {list(mc.P0_PAPER)} | FK(q(0)) = "
        f"{np.round(mt['lwr.moving.p0_m'], 5).tolist()} | "
        f"{1e3 * mt['lwr.moving.p0_offset_m']:.1f} mm apart |"
    )
    for ff in ffs:
        t.rows += _moving_variant_rows(ff, mv[ff])
    g, im = mv["gravity"], mv["impedance"]
    t.rows.append(
        f"| moving contact: peak force, proposed (gravity ff) < impedance "
        f"{mc.IMPEDANCE_KP:,.0f} N/m | qualitative | {g['peak_force_N']:.1f} N < "
        f"{im['peak_force_N']:.1f} N | "
        f"{'holds' if g['peak_force_N'] < im['peak_force_N'] else 'does not hold'} |"
    )


def _moving_variant_rows(ff: str, d: dict) -> list[str]:
    """One variant's moving-contact rows (``section42.moving_metrics`` ``d``)."""
    late = d.get("late_peak_force_N", 0.0)
    back = d.get("return_after_release_s", float("nan"))
    return [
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


def _push_notes(mt: dict, ffs, big: bool) -> list[str]:
    """The push test's notes: the configuration, the discretisation, why the stiffnesses
    differ from the paper's (when ``big``) and the x-y coupling."""
    P, cv, qs = mt["lwr.push"], mt["lwr.curve"], mt["lwr.quasi_static"]
    lwr = robots.get("lwr4plus")
    S = S42.PUSH_SMALL_N
    notes = [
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
        gap = ""
        if "full" in ffs:
            kg = P[f"gravity.push_{S:g}N"]["K_y_N_per_m"]
            gap = f" ≈ {-_pct(kg, P[f'full.push_{S:g}N']['K_y_N_per_m']):.0f}%"
        notes.append(_why_stiffness_note(qs, lwr.gains, gap))
    notes.append(
        "- LWR4+ y-pushes leave the funnel through the x axis first: J K_v⁻¹ Jᵀ is not "
        f"diagonal (A_xy/A_yy = {qs['q_push']['coupling_xy']:.2f} at our q, "
        f"{qs['q_paper']['coupling_xy']:.2f} "
        "at the paper's), so a y-force also moves the flange along x. The thresholds here "
        "count any axis (as `ppcr stiffness --robot lwr4plus` does); the y axis alone "
        '(`analysis.stiffness_curve(..., mode_axes="axis")`, the arm3 definition) '
        "would put them at the grid brackets "
        + ", ".join(f"{ff} {cv[ff]['threshold_y_bracket_N']}" for ff in ffs)
        + " N."
    )
    return notes


def _why_stiffness_note(qs: dict, gains: dict, gap: str) -> str:
    """Why the push stiffnesses differ from the paper's: configuration, push duration,
    force estimate, inertias (``gap``: the gravity-only variant's nominal deficit)."""
    Kn, Kr = N.LWR_K_NOMINAL_N_PER_M, N.LWR_K_REACTION_N_PER_M
    c_nom, k_s = _c_nominal(gains), gains["k_s"]
    qsp, qsq = qs["q_push"], qs["q_paper"]
    return (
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


def _moving_note(mt: dict) -> str:
    """The moving contact: the body model, the first peak, the law against the impedance."""
    mv = mt["lwr.moving"]
    g, im = mv["gravity"], mv["impedance"]
    return (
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


def _ratings_notes(mv: dict, ffs) -> list[str]:
    """Per variant and the impedance: joint speeds and torques beyond the LWR4+'s ratings."""
    lwr = robots.get("lwr4plus")
    kv, c_nom = lwr.kv_vector(), _c_nominal(lwr.gains)
    notes = []
    for ff in (*ffs, "impedance"):
        d = mv[ff]
        qd = np.asarray(d["max_abs_qd_per_joint_rad_s"])
        u = np.asarray(d["max_abs_u_per_joint_Nm"])
        over_qd = [f"q{j + 1} {qd[j]:.1f} rad/s" for j in np.flatnonzero(qd > N.LWR_QD_LIMIT_RAD_S)]
        over_u = [f"u{j + 1} {u[j]:.0f} N·m" for j in np.flatnonzero(u > N.LWR_TAU_LIMIT_NM)]
        if not (over_qd or over_u):
            continue
        why = ""
        if ff != "impedance":
            why = (
                f" The wrist gains K_v6 = {kv[5]:g}, K_v7 = {kv[6]:g} N·m·s/rad "
                "leave the wrist nearly undamped, so the impact whips joint 6 (it folds by "
                "up to "
                f"{np.ptp(np.asarray(d['q_range_deg']), axis=0)[5]:.0f} deg)"
            )
        if ff == "full":
            why += (
                "; with the full feed-forward, M q̈_r (q̈_r from v̇_r at the "
                f"impact: v̇_r contains (α + k_s + k h′(ξ)/ρ)·ė, up to {c_nom:.0f} 1/s × "
                "the jump in ė) "
                "spikes the torque."
            )
        elif ff != "impedance":
            why += "."
        notes.append(
            f"- Moving contact, {ff}{'' if ff == 'impedance' else ' ff'}: stable (no "
            "divergence), but beyond the real LWR4+'s ratings (the model has no limits): "
            f"{', '.join(over_qd + over_u)}." + why
        )
    return notes
