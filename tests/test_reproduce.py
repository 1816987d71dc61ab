"""``ppcr reproduce --quick`` end to end, and its metrics checked against the paper's
claims (section 4.1). One run shared by every test of the module."""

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
]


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
