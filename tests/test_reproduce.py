"""``ppcr reproduce --quick`` end to end, and its metrics checked against the paper's
claims (section 4.1, and 4.2 on the simulated LWR4+ with the gravity-only feed-forward).
One run shared by every test of the module."""

import contextlib
import io
import json

import pytest

from ppcr_jax import cli

# "comparable" (Fig. 8: the proposed law vs the practical 0.2 s switch): within a factor
# of 1.5 either way — the paper shows the two curves at the same scale, not equal.
COMPARABLE_FACTOR = 1.5
FIG6_THRESHOLD_RANGE_N = (9.0, 13.0)
FIG6_K_NOMINAL_RANGE = (20_000.0, 35_000.0)
FIG6_K_REACTION_RANGE = (450.0, 800.0)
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
        assert (out / f).stat().st_size > 10_000, f
    report = (out / "report.md").read_text()
    assert "| quantity | paper | this run | difference |" in report
    assert "report.md" in stdout or "Paper vs. this run" in stdout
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
    assert not any(mt["diverged"].values())
    for key in ("lwr.push", "lwr.curve", "lwr.moving", "lwr.quasi_static", "lwr.q_push_deg"):
        assert key in mt, key
    assert mt["lwr.feedforwards"] == ["gravity"] and mt["lwr.quick"] is True
    assert not any(mt["lwr.diverged"].values())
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
    assert Kr_paper_q == pytest.approx(204.37, rel=LWR_PAPERQ_REACTION_RTOL)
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
    assert g["nominal_again_s"] < 3.0  # back in nominal mode before the end of the run


def test_fig6_numbers(run):
    _, mt, _ = run
    assert FIG6_THRESHOLD_RANGE_N[0] <= mt["fig6.threshold_N"] <= FIG6_THRESHOLD_RANGE_N[1]
    assert FIG6_K_NOMINAL_RANGE[0] <= mt["fig6.K_nominal_N_per_m"] <= FIG6_K_NOMINAL_RANGE[1]
    assert FIG6_K_REACTION_RANGE[0] <= mt["fig6.K_reaction_N_per_m"] <= FIG6_K_REACTION_RANGE[1]


def test_tracking_claim(run):
    _, mt, _ = run
    assert mt["tracking.proposed_max_error_m"] < 1e-3
    assert mt["tracking.impedance_660_max_error_m"] >= 10 * mt["tracking.proposed_max_error_m"]


def test_partial_gravity_stays_in_funnel(run):
    _, mt, _ = run
    assert mt["partial_gravity.max_abs_xi"] < 1.0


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
        assert b["ratio_k_pi2_dt_4rho"] <= 1.0
