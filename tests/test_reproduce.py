"""``ppcr reproduce --quick`` end to end, and its metrics checked against the paper's
claims (section 4.1, and 4.2 on the simulated LWR4+ with the gravity-only feed-forward).
One run shared by every test of the module."""

import contextlib
import io
import json
import math
import re

import pytest

from ppcr_jax import cli, robots

# "comparable" (Fig. 8: the proposed law vs the practical 0.2 s switch): within a factor
# of 1.5 either way — the paper shows the two curves at the same scale, not equal.
COMPARABLE_FACTOR = 1.5
# Fig. 6 is read off a plot ("approximately 12 N", ≈ 28,000 / ≈ 600 N/m): accept roughly
# -25% .. +30% around the paper's numbers (ours: 10.8 N, 28,700 and 654 N/m), which a
# wrong gain or a wrong stiffness definition (a factor of 2 or more) would leave.
FIG6_THRESHOLD_RANGE_N = (9.0, 13.0)
FIG6_K_NOMINAL_RANGE = (20_000.0, 35_000.0)
FIG6_K_REACTION_RANGE = (450.0, 800.0)
# The paper's numbers as it states them (Fig. 6, section 4.1; section 4.2 for the LWR4+:
# 10,073 N/m nominal, 204.37 N/m reaction). The report's "paper" column must show them.
PAPER_FIG6 = {
    "fig6.threshold_N": 12.0,
    "fig6.K_nominal_N_per_m": 28_000.0,
    "fig6.K_reaction_N_per_m": 600.0,
}
PAPER_LWR_K_NOMINAL = 10_073.0
PAPER_LWR_K_REACTION = 204.37
# Section 4.1's tracking claim: error < 1 mm "as prescribed" (the funnel's ρ∞), and the
# 660 N/m impedance "at least one order of magnitude" worse.
TRACKING_MAX_ERROR_M = 1e-3
TRACKING_IMPEDANCE_FACTOR = 10.0
# |ξ| < 1 is the funnel (nominal operation) by definition of the law (Fig. 7's claim).
FUNNEL_XI = 1.0
# The moving-contact rollout lasts 3 s (scenarios.moving_contact.HORIZON_S; p_d moves for
# the first 2 s): the arm must be in nominal mode again before its end.
LWR_MOVING_DURATION_S = 3.0
# A figure of the report (a 12-panel-or-less matplotlib PNG with axes, lines and labels)
# is well above 10 kB; an empty or failed savefig is a few kB at most.
MIN_FIGURE_BYTES = 10_000
# A number printed with d decimals (or d mantissa decimals in e-notation) is within half
# a unit of its last digit of the value it prints; the factor covers float64 round-off
# in the value's own computation (e.g. 100·(a − b)/b for the difference column).
PRINT_HALF_UNIT = 0.5 * (1 + 1e-9)
# Recorded ratios (the ρ∞ sweep's k·π²·dt/(4ρ∞), the tracking errors' quotient) against
# the same formula recomputed here in float64: only the operations' order may differ.
RATIO_RTOL = 1e-12
# A printed number: optional sign, digits with thousands commas, decimals, exponent.
NUMBER = re.compile(r"[-+]?\d[\d,]*(?:\.(\d+))?(?:e([-+]?\d+))?")
FIGURES = [
    "fig2_transform.png",
    "fig3_invariant_set.png",
    "fig4_errors.png",
    "fig5_efforts.png",
    "fig6_stiffness.png",
    "fig7_partial_gravity.png",
    "fig8_wall.png",
    "fig9_rho_inf.png",
    "lwr_fig10_push.png",
    "lwr_stiffness.png",
    "lwr_fig13_path.png",
    "lwr_fig14_force.png",
]
# LWR4+ (section 4.2). The paper: ≈ 10,073 N/m nominal, ≈ 204 N/m reaction. Ours at the IK
# configuration are 16,753 / 1,348 N/m (10 N / 40 N, 0.3 s pushes; the report explains
# the gap: configuration and push duration). Accept the paper's order of magnitude for the
# nominal figure and require reaction ≪ nominal (quasi-static ratio 66.8; a 0.3 s push
# gives ≈ 12, see tests/test_lwr4plus_scenarios.py).
LWR_K_NOMINAL_RANGE = (5e3, 4e4)
LWR_MIN_STIFFNESS_RATIO = 5.0
# The paper's stated q (holding FK(q)) with a 1 s push: the reaction stiffness is within
# 10% of its 204 N/m (203 N/m measured; quasi-static 202 N/m). 10%: the pulse's shape
# and the AUTh inertias may move it by a few percent, a wrong law or gain would not.
LWR_PAPERQ_REACTION_RTOL = 0.10


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["reproduce", "--quick", "--out", str(out), "--no-progress"])
    assert rc == 0
    return out, json.loads((out / "metrics.json").read_text()), buf.getvalue()


def test_outputs_exist(run):
    out, mt, stdout = run
    for f in FIGURES:
        assert (out / f).stat().st_size > MIN_FIGURE_BYTES, f
    report = (out / "report.md").read_text()
    assert "| quantity | paper | this run | difference |" in report
    # The CLI prints the report it wrote, then the run's wall time as metrics.json has it.
    assert report in stdout
    assert f"report.md) in {mt['seconds']:.0f} s" in stdout
    for key in (
        "fig6.threshold_N",
        "fig6.K_nominal_N_per_m",
        "fig6.K_reaction_N_per_m",
        "tracking.proposed_max_error_m",
        "tracking.impedance_660_max_error_m",
        "partial_gravity.max_abs_xi",
        "wall.peak_force_N",
        "rho_inf_sweep",
    ):
        assert key in mt, key
    assert set(mt["wall.peak_force_N"]) == {
        "proposed",
        "impedance_high",
        "switched_0.001",
        "switched_0.2",
    }
    assert mt["diverged"] and not any(mt["diverged"].values())
    for key in ("lwr.push", "lwr.curve", "lwr.moving", "lwr.quasi_static", "lwr.q_push_deg"):
        assert key in mt, key
    assert mt["lwr.feedforwards"] == ["gravity"] and mt["lwr.quick"] is True
    # The default engine ("auto") is the chain engine on both built-in arms, and says so.
    assert (mt["engine"], mt["lwr.engine"]) == ("chain", "chain")
    assert mt["lwr.diverged"] and not any(mt["lwr.diverged"].values())
    assert "## Section 4.2" in report
    for text in ("10,073", "204", "LWR4+ nominal stiffness", "peak contact force"):
        assert text in report, text
    assert "| moving contact: peak force, proposed (gravity ff) < impedance" in report


def test_lwr_push_stiffness(run):
    _, mt, _ = run
    P = mt["lwr.push"]
    small, large = P["gravity.push_10N"], P["gravity.push_40N"]
    assert small["mode"] == "nominal" and large["mode"] == "reaction"
    Kn, Kr = small["K_y_N_per_m"], large["K_y_N_per_m"]
    assert LWR_K_NOMINAL_RANGE[0] < Kn < LWR_K_NOMINAL_RANGE[1]
    assert Kn / Kr > LWR_MIN_STIFFNESS_RATIO
    Kr_paper_q = P["gravity.paperq_long_40N"]["K_y_N_per_m"]
    assert Kr_paper_q == pytest.approx(PAPER_LWR_K_REACTION, rel=LWR_PAPERQ_REACTION_RTOL)
    # The stiffness curve's plateaus bracket the two pushes' figures' order.
    c = mt["lwr.curve"]["gravity"]
    assert c["K_nominal_N_per_m"] > LWR_MIN_STIFFNESS_RATIO * c["K_reaction_N_per_m"]


def test_lwr_moving_contact(run):
    _, mt, _ = run
    mv = mt["lwr.moving"]
    g, imp = mv["gravity"], mv["impedance"]
    assert g["contact"] and imp["contact"]
    assert g["peak_force_N"] < imp["peak_force_N"]
    assert g["reaction_time_s"] > 0 and g["return_after_release_s"] > 0
    assert g["nominal_again_s"] < LWR_MOVING_DURATION_S  # nominal again before the end


def test_fig6_numbers(run):
    _, mt, _ = run
    assert FIG6_THRESHOLD_RANGE_N[0] <= mt["fig6.threshold_N"] <= FIG6_THRESHOLD_RANGE_N[1]
    assert FIG6_K_NOMINAL_RANGE[0] <= mt["fig6.K_nominal_N_per_m"] <= FIG6_K_NOMINAL_RANGE[1]
    assert FIG6_K_REACTION_RANGE[0] <= mt["fig6.K_reaction_N_per_m"] <= FIG6_K_REACTION_RANGE[1]


def test_tracking_claim(run):
    _, mt, _ = run
    err = mt["tracking.proposed_max_error_m"]
    assert err < TRACKING_MAX_ERROR_M
    assert mt["tracking.impedance_660_max_error_m"] >= TRACKING_IMPEDANCE_FACTOR * err


def test_partial_gravity_stays_in_funnel(run):
    _, mt, _ = run
    assert mt["partial_gravity.max_abs_xi"] < FUNNEL_XI


def test_wall_peaks(run):
    _, mt, _ = run
    pk = mt["wall.peak_force_N"]
    assert pk["proposed"] < pk["impedance_high"]
    ratio = pk["proposed"] / pk["switched_0.2"]
    assert 1 / COMPARABLE_FACTOR <= ratio <= COMPARABLE_FACTOR


def test_rho_inf_sweep_lower_and_earlier(run):
    _, mt, _ = run
    rows = sorted(mt["rho_inf_sweep"], key=lambda r: -r["rho_inf"])
    assert len(rows) >= 3
    for a, b in zip(rows, rows[1:], strict=False):
        assert b["first_peak_N"] < a["first_peak_N"]
        assert b["first_peak_time_s"] < a["first_peak_time_s"]
    # (ratio ≤ 1 itself is enforced by theorem1.check_discretisation before each rollout, so the
    # run's success implies it.) The recorded ratio is that of the row's own dt and ρ∞ with
    # the paper's k, and no row of the sweep diverged.
    k = float(robots.get("arm3").params().gains.k)
    for r in rows:
        assert not r["diverged"], r
        expected = k * math.pi**2 * r["dt_s"] / (4 * r["rho_inf"])
        assert r["ratio_k_pi2_dt_4rho"] == pytest.approx(expected, rel=RATIO_RTOL), r


# ----------------------------------------------------------------------------- report.md


def _table(report: str) -> dict[str, list[str]]:
    """The report's "| quantity | paper | this run | difference |" rows, by quantity."""
    rows = {}
    for line in report.splitlines():
        if not line.startswith("| ") or line.startswith(("| quantity |", "|---")):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        assert len(cells) == 4, line
        assert cells[0] not in rows, f"duplicate row {cells[0]!r}"
        rows[cells[0]] = cells[1:]
    return rows


def _row(table: dict[str, list[str]], label: str) -> list[str]:
    """The (paper, this run, difference) cells of the one row whose quantity has ``label``."""
    hits = [k for k in table if label in k]
    assert len(hits) == 1, (label, hits)
    return table[hits[0]]


def _assert_printed(cell: str, *values: float) -> None:
    """``cell``'s numbers, in order, are ``values`` as printed (to their last digit)."""
    found = list(NUMBER.finditer(cell))
    assert len(found) == len(values), (cell, values)
    for m, v in zip(found, values, strict=True):
        unit = 10.0 ** (int(m.group(2) or 0) - len(m.group(1) or ""))
        printed = float(m.group(0).replace(",", ""))
        assert abs(printed - v) <= PRINT_HALF_UNIT * unit, (cell, m.group(0), v)


def _assert_difference(cell: str, ours: float, paper: float) -> None:
    """The difference column: ``+N%`` = 100·(ours − paper)/paper, to the percent."""
    assert cell.endswith("%"), cell
    _assert_printed(cell, 100.0 * (ours - paper) / paper)


def test_report_matches_metrics(run):
    """Every number of report.md's tables that metrics.json holds is the one it holds."""
    out, mt, _ = run
    table = _table((out / "report.md").read_text())

    # Section 4.1, Fig. 6: paper, ours, difference.
    for key, label in (
        ("fig6.threshold_N", "nominal-mode threshold [N] (Fig. 6)"),
        ("fig6.K_nominal_N_per_m", "nominal stiffness [N/m] (Fig. 6)"),
        ("fig6.K_reaction_N_per_m", "reaction stiffness, F_E ≥ 30 N [N/m] (Fig. 6)"),
    ):
        paper, ours, diff = _row(table, label)
        _assert_printed(paper, PAPER_FIG6[key])
        _assert_printed(ours, mt[key])
        _assert_difference(diff, mt[key], PAPER_FIG6[key])

    _, ours, verdict = _row(table, "tracking error of the proposed law")
    _assert_printed(ours, mt["tracking.proposed_max_error_m"])
    assert verdict == (
        "holds" if mt["tracking.proposed_max_error_m"] < TRACKING_MAX_ERROR_M else "does not hold"
    )
    _, ours, _ = _row(table, "impedance (660 N/m) / proposed tracking error")
    _assert_printed(ours, mt["tracking.ratio"])
    assert mt["tracking.ratio"] == pytest.approx(
        mt["tracking.impedance_660_max_error_m"] / mt["tracking.proposed_max_error_m"],
        rel=RATIO_RTOL,
    )
    _, ours, _ = _row(table, "with 0.6·G (Fig. 7)")
    _assert_printed(ours, mt["partial_gravity.max_abs_xi"])

    wp = mt["wall.peak_force_N"]
    _, ours, _ = _row(table, "proposed < impedance 28,000 N/m (Fig. 8)")
    _assert_printed(ours, wp["proposed"], wp["impedance_high"])
    _, ours, diff = _row(table, "proposed ≈ switched 0.2 s (Fig. 8)")
    _assert_printed(ours, wp["proposed"], wp["switched_0.2"])
    _assert_difference(diff, wp["proposed"], wp["switched_0.2"])

    sw = mt["rho_inf_sweep"]
    _, ours, _ = _row(table, "lower, earlier first peak (Fig. 9)")
    first, last = sw[0], sw[-1]
    _assert_printed(
        ours,
        *(first["first_peak_N"], first["first_peak_time_s"], first["rho_inf"]),
        *(last["first_peak_N"], last["first_peak_time_s"], last["rho_inf"]),
    )

    # Section 4.2: the LWR4+ pushes (F/max|e_y|), quasi-static figures, moving contact.
    push = mt["lwr.push"]
    for run_key, label, paper_k in (
        ("push_10N", "LWR4+ nominal stiffness F/max\\|e_y\\|, 10 N", PAPER_LWR_K_NOMINAL),
        ("push_40N", "LWR4+ reaction stiffness, 40 N y-push (0.3 s)", PAPER_LWR_K_REACTION),
        ("long_40N", "LWR4+ reaction stiffness, 40 N y-push of 1 s", PAPER_LWR_K_REACTION),
        ("paperq_10N", "paper's stated q (holding FK(q)): nominal, 10 N", PAPER_LWR_K_NOMINAL),
        ("paperq_40N", "paper's stated q: reaction, 40 N (0.3 s)", PAPER_LWR_K_REACTION),
        ("paperq_long_40N", "paper's stated q: reaction, 40 N for 1 s", PAPER_LWR_K_REACTION),
    ):
        ours_k = push[f"gravity.{run_key}"]["K_y_N_per_m"]
        paper, ours, diff = _row(table, label)
        _assert_printed(paper, paper_k)
        _assert_printed(ours, ours_k)
        _assert_difference(diff, ours_k, paper_k)
    qs = mt["lwr.quasi_static"]
    for q_key, where in (("q_push", "at our IK q"), ("q_paper", "at the paper's q")):
        for k_key, label, paper_k in (
            ("K_nominal_N_per_m", "quasi-static nominal stiffness", PAPER_LWR_K_NOMINAL),
            ("K_reaction_N_per_m", "quasi-static reaction stiffness", PAPER_LWR_K_REACTION),
        ):
            paper, ours, diff = _quasi_row(table, label, where)
            _assert_printed(paper, paper_k)
            _assert_printed(ours, qs[q_key][k_key])
            _assert_difference(diff, qs[q_key][k_key], paper_k)
    curve = mt["lwr.curve"]["gravity"]
    _, ours, _ = _row(table, "LWR4+ stiffness-curve plateaus")
    _assert_printed(ours, curve["K_nominal_N_per_m"], curve["K_reaction_N_per_m"])

    mv = mt["lwr.moving"]
    _, ours, _ = _row(table, "moving contact: peak speed of p_d [m/s]")
    _assert_printed(ours, mt["lwr.moving.peak_speed_m_per_s"])
    _, ours, _ = _row(table, "moving contact, gravity ff: peak contact force [N]")
    _assert_printed(ours, mv["gravity"]["peak_force_N"], mv["gravity"]["t_peak_force_s"])
    _, ours, _ = _row(table, "moving contact, gravity ff: largest force ≥ 0.5 s")
    _assert_printed(ours, mv["gravity"]["late_peak_force_N"])
    _, ours, _ = _row(table, "moving contact, gravity ff: time in reaction mode [s]")
    _assert_printed(ours, mv["gravity"]["reaction_time_s"], mv["gravity"]["t_first_reaction_s"])
    _, ours, verdict = _row(table, "moving contact: peak force, proposed (gravity ff) < imp")
    _assert_printed(ours, mv["gravity"]["peak_force_N"], mv["impedance"]["peak_force_N"])
    peaks_ok = mv["gravity"]["peak_force_N"] < mv["impedance"]["peak_force_N"]
    assert verdict == ("holds" if peaks_ok else "does not hold")


def _quasi_row(table: dict[str, list[str]], label: str, where: str) -> list[str]:
    """The quasi-static row of ``label`` (nominal/reaction) at ``where`` (which q)."""
    hits = [k for k in table if k.startswith(label) and k.endswith(f"{where} [N/m]")]
    assert len(hits) == 1, (label, where, hits)
    return table[hits[0]]
