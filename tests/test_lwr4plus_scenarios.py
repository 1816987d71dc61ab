"""The paper's section 4.2 scenarios on the simulated KUKA LWR4+ (``ppcr_jax.paper.section42``).

* the stationary push test's configuration, defaults, Remark 2 and the discretisation;
* the moving contact's start, speed and the person's back;
* closed loop (gravity-only feed-forward, the paper's experimental variant): the small
  push stays nominal, the large one leaves the funnel, nominal stiffness ≫ reaction
  stiffness; the moving contact does not diverge, stays below the impedance's force and
  returns to nominal after the person has gone.

* ``ppcr stiffness --robot lwr4plus`` (through ``cli.main``): its JSON against the
  direct push rollouts above and the paper's mode classification, its threshold against
  fresh rollouts just below and above it, and its refusal of bad input.

One module-scoped fixture runs all closed-loop cases: the two 0.3 s pushes and the moving
contact in one vmapped call (3 rollouts × 3 s), plus the impedance baseline (1 rollout).
The CLI adds one program (summary record, 2 pushes × 1.5 s); the threshold check re-uses
the fixture's program (same model, shapes and config). The full feed-forward variant is
exercised by ``paper.section42.reproduce_section`` (``ppcr reproduce``), not here.
"""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest
from lwr4plus_dh import dh_fk

from ppcr_jax import cli, robots
from ppcr_jax.core import theorem1
from ppcr_jax.core.signals import quintic
from ppcr_jax.paper import numbers
from ppcr_jax.paper import section42 as s42
from ppcr_jax.robots.ik import ik_position, site_position
from ppcr_jax.robots.lwr4plus import P_PUSH, Q_PUSH, Q_PUSH_PAPER_DEG
from ppcr_jax.scenarios import moving_contact as mc

# Q_PUSH must put the flange on p_d (the brief's tolerance) [m].
IK_POS_TOL_M = 1e-9
# Re-solving the IK from the paper's q reproduces the stored constant (Gauss-Newton to
# machine precision, null-space residual < 1e-9 rad) [rad].
IK_REPRO_TOL_RAD = 1e-7
# The paper states 0.66 m/s (two digits): ours must round to it (1%) [–].
PEAK_SPEED_RTOL = 0.01
# The quasi-static reaction stiffness at the paper's stated q vs its 204.37 N/m (202 N/m
# computed; 5% leaves room for the AUTh inertia estimates, not for a wrong gain) [–].
PAPERQ_QS_REACTION_RTOL = 0.05
# The moving contact's p(0) (MuJoCo C kinematics) vs the standard DH chain at its q(0):
# 7 products of exact rotations/translations in float64 (measured 7e-18 m) [m].
P0_TOL_M = 1e-12
# Nominal/reaction apparent stiffness of the 10 N / 40 N, 0.3 s y-pushes. Quasi-statically
# the ratio is c_nom/c_react = (k_s + kπ²/(4ρ∞))/k_s = 66.8 (section42.quasi_static_stiffness);
# a 0.3 s push builds up at most 1 − exp(−k_s·0.3 s) ≈ 59% of the reaction-mode static
# error, and less because e_y stays inside its funnel for the first part of the push, so
# the measured ratio is ≈ 12. Require 5: a loop whose reaction mode were not much softer
# than its nominal mode fails, model or pulse tweaks of tens of percent do not.
MIN_STIFFNESS_RATIO = 5.0
# The nominal stiffness is of the order of the paper's 10,073 N/m (quasi-static 20,117 N/m
# at Q_PUSH; 16,753 N/m measured with the gravity-only feed-forward).
K_NOMINAL_RANGE = (5e3, 4e4)
# ``ppcr stiffness --robot lwr4plus`` vs the fixture's rollouts of the same pushes: same
# params (the robot's default stiffness-test timing), feed-forward and
# step, but a "summary" program over 1.5 s vs a "full" one over 3 s; max|e_y| is reached
# during the push (t < 1 s), so the two differ only by the rounding of differently fused
# XLA programs.
CLI_VS_ROLLOUT_RTOL = 1e-9
# The CLI's threshold bisection stops at 0.1 N (analysis.stiffness_curve's tol); pushes
# this far outside its bracket must be nominal below and reaction above [N].
THRESHOLD_MARGIN_N = 0.25
# arm3's ``ppcr stiffness --json`` keys (tests/test_sim.py), which the LWR4+ must also have.
STIFFNESS_JSON_KEYS = {
    "threshold_N",
    "threshold_bracket_N",
    "K_nominal_N_per_m",
    "K_reaction_N_per_m",
    "rollouts",
    "rows",
}


@pytest.fixture(scope="module")
def model():
    return s42.make_model()


@pytest.fixture(scope="module")
def runs(model):
    """(Scenarios, proposed-law Rollout [gravity ff], impedance Rollout), numpy leaves."""
    m = model
    scen = s42.Scenarios((s42.PUSH_SMALL_N, s42.PUSH_LARGE_N), extra=False)
    assert scen.names == [f"push_{s42.PUSH_SMALL_N:g}", f"push_{s42.PUSH_LARGE_N:g}", "moving"]
    return scen, s42.run_scenarios(m, scen, "gravity"), s42.run_impedance(m)


def _push(runs, F):
    scen, r, _ = runs
    i = scen.index(f"push_{F:g}")
    o = s42.take(r.obs, i)
    return s42.push_metrics(o, F, s42.PUSH_T_ON, s42.PUSH_T_ON + s42.PUSH_DURATION), r, i


# ---------------------------------------------------------------------- set-up (no JAX)


def test_q_push_is_an_ik_solution_at_p_d():
    rb = robots.get("lwr4plus")
    mj = rb.load()
    assert np.linalg.norm(site_position(mj, rb.site, Q_PUSH) - P_PUSH) <= IK_POS_TOL_M
    q_paper = np.deg2rad(Q_PUSH_PAPER_DEG)
    res = ik_position(mj, rb.site, np.asarray(P_PUSH), q_init=q_paper, q_rest=q_paper)
    assert res.converged
    np.testing.assert_allclose(res.q, Q_PUSH, rtol=0, atol=IK_REPRO_TOL_RAD)
    # The stored configuration is the robot's default (one source of truth).
    np.testing.assert_array_equal(np.asarray(rb.params().q0), Q_PUSH)
    # q7 is the paper's; the configuration is far from the paper's stated one (74 deg).
    q_deg = np.rad2deg(Q_PUSH)
    assert abs(q_deg[6] - np.asarray(Q_PUSH_PAPER_DEG)[6]) < 1e-6
    assert 70 < np.linalg.norm(q_deg - np.asarray(Q_PUSH_PAPER_DEG)) < 80


def test_defaults_are_the_paper_push_test():
    p = robots.get("lwr4plus").params()
    g = p.gains
    assert [float(x) for x in (g.rho0, g.rho_inf, g.l, g.k_s, g.k)] == [0.01, 0.005, 20, 3, 0.4]
    np.testing.assert_array_equal(np.asarray(p.kv), [25, 50, 25, 25, 2.5, 0.25, 0.025])
    np.testing.assert_array_equal(np.asarray(p.task.p0), P_PUSH)
    np.testing.assert_array_equal(np.asarray(p.task.pf), P_PUSH)
    np.testing.assert_array_equal(np.asarray(p.impact.direction), [0.0, 1.0, 0.0])
    assert float(p.wall.stiffness) == 0.0 and float(p.damping) == 0.0
    # Remark 2 with e(0) = 0: any ρ0 > 0 is admissible, for any Δ < πk/4.
    rb = robots.get("lwr4plus")
    e0 = site_position(rb.load(), rb.site, np.asarray(p.q0)) - np.asarray(P_PUSH)
    assert np.max(np.abs(e0)) < IK_POS_TOL_M
    delta = 0.9 * float(theorem1.bound(g.k))
    assert np.all(theorem1.remark2_rho0_min(e0, delta, float(g.k)) <= float(g.rho0))
    # Discretisation at 1 ms: k π² dt / (4 ρ∞) = 0.197 < 1.
    theorem1.check_discretisation(g.k, g.rho_inf, s42.DT)
    r = float(g.k) * np.pi**2 * s42.DT / (4 * float(g.rho_inf))
    assert abs(r - 0.197) < 1e-3


def test_moving_contact_set_up():
    p0 = mc.start()
    np.testing.assert_allclose(p0, dh_fk(np.deg2rad(mc.Q0_DEG))[:3, 3], rtol=0, atol=P0_TOL_M)
    assert 9e-3 < np.linalg.norm(p0 - np.asarray(mc.P0_PAPER)) < 11e-3  # 10.2 mm
    p = mc.build(robots.get("lwr4plus"), None)
    t = np.linspace(0.0, mc.DURATION, 4001)
    _, v, _ = jax.vmap(lambda s: quintic(s, p.task))(t)
    speed = np.linalg.norm(np.asarray(v), axis=1).max()
    assert abs(speed - mc.peak_speed()) < 1e-6
    v_paper = numbers.LWR_PEAK_SPEED_M_PER_S
    assert abs(speed - v_paper) / v_paper < PEAK_SPEED_RTOL
    # The back's plane is normal to the path, 45% along it, facing the arm, and p_d
    # reaches it at the computed time.
    point, normal, t_wall = mc.wall_geometry()
    d = np.asarray(mc.P_F) - p0
    np.testing.assert_allclose(normal, -d / np.linalg.norm(d), atol=1e-15)
    np.testing.assert_allclose(point, p0 + mc.WALL_FRACTION * d, atol=1e-15)
    pd_wall = np.asarray(quintic(t_wall, p.task)[0])
    assert abs(np.dot(pd_wall - point, normal)) < 1e-9
    assert float(p.wall.stiffness) == 35_000.0 and float(p.wall.mass) == 40.0
    assert float(p.impedance.kp_high) == mc.IMPEDANCE_KP


def test_quasi_static_stiffness():
    """K = c/(J K_v⁻¹ Jᵀ)_yy: the nominal/reaction ratio is the gains' (k_s + kπ²/4ρ∞)/k_s,
    and at the paper's stated q the reaction figure is close to the paper's 204 N/m."""
    a = s42.quasi_static_stiffness(Q_PUSH)
    ratio = (3.0 + 0.4 * np.pi**2 / (4 * 0.005)) / 3.0
    assert abs(a["K_nominal_N_per_m"] / a["K_reaction_N_per_m"] - ratio) < 1e-9
    b = s42.quasi_static_stiffness(np.deg2rad(np.asarray(Q_PUSH_PAPER_DEG)))
    Kr = numbers.LWR_K_REACTION_N_PER_M
    assert abs(b["K_reaction_N_per_m"] - Kr) / Kr < PAPERQ_QS_REACTION_RTOL


# ----------------------------------------------------------------------- closed loop


def test_everything_finite(runs):
    _, r, imp = runs
    for name, roll in (("proposed", r), ("impedance", imp)):
        for leaf in jax.tree_util.tree_leaves(roll):
            a = np.asarray(leaf)
            if np.issubdtype(a.dtype, np.floating):
                assert np.all(np.isfinite(a)), name
        assert not np.any(np.asarray(roll.summary.diverged)), name


def test_small_push_stays_nominal_large_push_leaves_the_funnel(runs):
    small, _, _ = _push(runs, s42.PUSH_SMALL_N)
    large, _, _ = _push(runs, s42.PUSH_LARGE_N)
    assert small["mode"] == "nominal" and max(small["max_abs_xi"]) < 0.5
    assert large["mode"] == "reaction" and max(large["max_abs_xi"]) > 2.0
    # The large push leaves through x (J K_v⁻¹ Jᵀ couples y-forces into x) and along y.
    assert large["first_axis_out"] == "x" and large["max_abs_xi"][1] > 1.0
    # Both come back: nominal push at once, the large one within ~Remark 3's time.
    assert small["return_time_s"] == 0.0
    assert 0.0 < large["return_time_s"] < 1.5
    assert small["final_abs_e_m"] < 1e-6 and large["final_abs_e_m"] < 1e-5


def test_nominal_stiffness_much_larger_than_reaction(runs):
    small, _, _ = _push(runs, s42.PUSH_SMALL_N)
    large, _, _ = _push(runs, s42.PUSH_LARGE_N)
    Kn, Kr = small["K_y_N_per_m"], large["K_y_N_per_m"]
    print(f"LWR4+ gravity ff: K nominal {Kn:,.0f} N/m, K reaction {Kr:,.0f} N/m")
    assert K_NOMINAL_RANGE[0] < Kn < K_NOMINAL_RANGE[1]
    assert Kn / Kr > MIN_STIFFNESS_RATIO


def test_moving_contact(runs):
    scen, r, imp = runs
    o = s42.take(r.obs, scen.index("moving"))
    mv = s42.moving_metrics(o)
    mi = s42.moving_metrics(imp.obs)
    print(
        f"LWR4+ moving contact (gravity ff): peak {mv['peak_force_N']:.1f} N, reaction "
        f"{mv['reaction_time_s']:.3f} s, nominal again {mv['return_after_release_s']:.3f} s "
        f"after the last contact; impedance peak {mi['peak_force_N']:.1f} N"
    )
    assert not bool(r.summary.diverged[scen.index("moving")])
    assert mv["contact"] and mi["contact"]
    # The arm starts on its path (e(0) = 0) and tracks it until the contact.
    before = o.t < mv["t_contact_s"]
    assert np.abs(o.xi[before]).max() < 1.0
    # Proposed law: lower peak than the stiff impedance, and below ISO's transient limit.
    assert mv["peak_force_N"] < mi["peak_force_N"]
    assert mv["peak_force_N"] < numbers.ISO_BACK_TRANSIENT_N
    # It goes into reaction mode on contact and comes back after the person has gone.
    assert mv["reaction_time_s"] > 0.1
    assert mv["t_first_reaction_s"] >= mv["t_contact_s"]
    assert np.isfinite(mv["nominal_again_s"]) and mv["nominal_again_s"] < s42.HORIZON_S
    assert mv["return_after_release_s"] > 0.0
    after = o.t >= mv["nominal_again_s"]
    assert np.abs(o.xi[after]).max() < 1.0
    assert mv["final_abs_e_m"] < float(np.asarray(o.rho)[-1, 0])


# ------------------------------------------------------------- ppcr stiffness --robot


@pytest.fixture(scope="module")
def stiffness_json():
    """``ppcr stiffness --robot lwr4plus --forces 10,40 --json``, in-process, once."""
    import contextlib
    import io

    buf = io.StringIO()
    argv = ["stiffness", "--robot", "lwr4plus", "--forces", "10,40", "--json"]
    with contextlib.redirect_stdout(buf):
        rc = cli.main(argv)
    assert rc == 0
    return json.loads(buf.getvalue())


def test_cli_stiffness_defaults_are_the_paper_push_test(stiffness_json):
    out = stiffness_json
    assert STIFFNESS_JSON_KEYS <= set(out)
    assert out["robot"] == "lwr4plus" and out["axis"] == "y"
    assert out["feedforward"] == "gravity" and out["mode_axes"] == "any"
    assert out["duration_s"] == 1.5
    assert out["kv"] == [25.0, 50.0, 25.0, 25.0, 2.5, 0.25, 0.025]
    assert [r["F_N"] for r in out["rows"]] == [s42.PUSH_SMALL_N, s42.PUSH_LARGE_N]
    assert not any(r["diverged"] for r in out["rows"])


def test_cli_stiffness_matches_direct_push_rollouts(stiffness_json, runs):
    """Each row's K = F/max|e_y| and mode equal those of the independent full-record push
    rollout at the same force; the modes are the paper's (10 N nominal, 40 N reaction)."""
    rows = {r["F_N"]: r for r in stiffness_json["rows"]}
    for F, paper_mode in ((s42.PUSH_SMALL_N, "nominal"), (s42.PUSH_LARGE_N, "reaction")):
        direct, _, _ = _push(runs, F)
        r = rows[F]
        assert r["K_N_per_m"] == pytest.approx(direct["K_y_N_per_m"], rel=CLI_VS_ROLLOUT_RTOL)
        assert r["max_abs_e_m"] == pytest.approx(direct["max_abs_e_m"][1], rel=CLI_VS_ROLLOUT_RTOL)
        assert r["max_abs_xi"] == pytest.approx(direct["max_abs_xi"][1], rel=CLI_VS_ROLLOUT_RTOL)
        assert r["max_abs_xi_all"] == pytest.approx(
            max(direct["max_abs_xi"]), rel=CLI_VS_ROLLOUT_RTOL
        )
        assert r["mode"] == direct["mode"] == paper_mode
    # One force per plateau: the medians are those rows.
    assert stiffness_json["K_nominal_N_per_m"] == rows[s42.PUSH_SMALL_N]["K_N_per_m"]
    assert stiffness_json["K_reaction_N_per_m"] == rows[s42.PUSH_LARGE_N]["K_N_per_m"]


def test_cli_stiffness_threshold_separates_fresh_rollouts(stiffness_json, model):
    """Pushes just below / above the CLI's threshold bracket, simulated afresh (full
    record, any-axis mode of ``s42.push_metrics``), are nominal / reaction."""
    lo, hi = stiffness_json["threshold_bracket_N"]
    assert s42.PUSH_SMALL_N < lo < hi < s42.PUSH_LARGE_N
    assert hi - lo <= 0.1 + 1e-12
    below, above = lo - THRESHOLD_MARGIN_N, hi + THRESHOLD_MARGIN_N
    scen = s42.Scenarios((below, above), extra=False)  # the fixture's shapes: no compile
    r = s42.run_scenarios(model, scen, "gravity")
    for F, mode in ((below, "nominal"), (above, "reaction")):
        o = s42.take(r.obs, scen.index(f"push_{F:g}"))
        m = s42.push_metrics(o, F, s42.PUSH_T_ON, s42.PUSH_T_ON + s42.PUSH_DURATION)
        assert m["mode"] == mode, (F, m["max_abs_xi"])


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--robot", "kr210"], ["robot must be one of", "'kr210'"]),  # not registered
        (["--robot", "lwr4plus", "--axis", "w"], ["--axis must be one of", "'w'"]),
        (["--robot", "lwr4plus", "--kv", "1,2"], ["--kv needs 1 value", "or 7", "'1,2'"]),
        (["--robot", "lwr4plus", "--kv", "a"], ["--kv must be a number", "'a'"]),
        (["--robot", "lwr4plus", "--duration", "0.7"], ["--duration must be longer", "0.7"]),
        (["--robot", "lwr4plus", "--feedforward", "none"], ["--feedforward", "'none'"]),
        (["--robot", "lwr4plus", "--dt", "0.01"], ["dt = 0.01 s is too coarse", "use dt <="]),
    ],
)
def test_cli_stiffness_lwr4plus_bad_input_exits_2_with_one_line(capsys, argv, words):
    try:
        rc = cli.main(["stiffness", *argv])
    except SystemExit as exc:  # argparse's own checks (choices) exit from parse_args
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, argv
    assert err.startswith("ppcr: error:") and err.count("\n") == 1, err
    for w in words:  # the line names the parameter and the value it refused
        assert w in err, (w, err)


# ------------------------------------------------------------------- sweeps on the LWR4+

# The sweep's summary program and the fixture's full-record program are different XLA
# programs (and batch sizes): they agree to float64 round-off, not bit for bit.
SWEEP_VS_ROLLOUT_RTOL = 1e-9


def test_sweep_push_and_moving_contact_equal_the_scenario_rollouts(runs, tmp_path):
    """`ppcr_jax.sweep` on scenarios "push" and "moving_contact" (gravity feed-forward)
    gives the values that the direct rollouts of ``s42.push_params``/``s42.moving_params``
    (the ``runs`` fixture, full records, metrics from the trajectories) give."""
    from ppcr_jax import sweep

    scen, r, _ = runs
    common = dict(robot="lwr4plus", duration=s42.HORIZON_S, feedforward="gravity")
    push = sweep.SweepSpec(
        scenario="push",
        pulse_t_on=s42.PUSH_T_ON,
        pulse_t_off=s42.PUSH_T_ON + s42.PUSH_DURATION,
        axes={"force": [s42.PUSH_SMALL_N, s42.PUSH_LARGE_N]},
        **common,
    )
    moving = sweep.SweepSpec(scenario="moving_contact", axes={"k": [0.4]}, **common)
    ds_push = sweep.open(sweep.run(push, tmp_path / "push.zarr", progress=False)["out"])
    ds_mov = sweep.open(sweep.run(moving, tmp_path / "mov.zarr", progress=False)["out"])
    for F in (s42.PUSH_SMALL_N, s42.PUSH_LARGE_N):
        o = s42.take(r.obs, scen.index(f"push_{F:g}"))
        after = o.t >= s42.PUSH_T_ON
        e_y = np.max(np.abs(o.e[after, 1]))
        pt = ds_push.sel(force=F)
        np.testing.assert_allclose(float(pt.max_abs_e), e_y, rtol=SWEEP_VS_ROLLOUT_RTOL)
        np.testing.assert_allclose(float(pt.stiffness), F / e_y, rtol=SWEEP_VS_ROLLOUT_RTOL)
        assert int(pt.mode) == int(np.max(np.abs(o.xi[after, 1])) >= 1.0)
    o = s42.take(r.obs, scen.index("moving"))
    peak = np.max(np.linalg.norm(o.force, axis=1))
    np.testing.assert_allclose(
        float(ds_mov.peak_force.sel(k=0.4)), peak, rtol=SWEEP_VS_ROLLOUT_RTOL
    )
    assert not bool(ds_mov.diverged.any()) and not bool(ds_push.diverged.any())


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(robot="arm3", scenario="moving_contact"), "defined for 'lwr4plus' only"),
        (dict(robot="lwr4plus", scenario="wall"), "does not support robot 'lwr4plus'"),
        (dict(robot="lwr4plus", scenario="moving_contact", axes={"force": [10.0]}), "force"),
        (dict(robot="lwr4plus", scenario="push", feedforward="none"), "feedforward"),
    ],
)
def test_sweep_scenario_robot_mismatch_is_refused(kw, words):
    from ppcr_jax import sweep

    with pytest.raises(ValueError, match=words):
        sweep.SweepSpec(**kw)
