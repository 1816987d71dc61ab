"""``analysis.robustness`` over sampled plants, checked against what it claims to compute:

1. each plant's threshold and K(F_ref) re-simulated by the MuJoCo C oracle (no JAX in the
   loop): the threshold stays in the funnel, threshold + tol + a margin leaves it, and
   F_ref / max|e_x| of the oracle run is the reported K;
2. the empty spec is the ideal loop: the same threshold and K as ``stiffness_curve``;
3. ``Targets.meets`` at its boundaries, on hand-made arrays;
4. ``write_report``'s files, JSON stats and markdown;
5. ``ppcr robustness`` in a fresh interpreter: a good run and one-line errors for bad input.

All on arm3 (the 3-DOF arm compiles fastest), the pulse scenario, small batches: one
compiled perturbed program (shared through module fixtures), one nominal program for the
ideal curve, one CLI run that compiles; the bad-input runs fail before compiling anything.
"""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest
from ppcr_cli import run_main, run_ppcr

from ppcr_jax import analysis, robots
from ppcr_jax.analysis.robustness import Targets, robustness, robustness_many
from ppcr_jax.analysis.robustness_report import write_report
from ppcr_jax.analysis.stiffness import stiffness_curve
from ppcr_jax.core import plantspec, types
from ppcr_jax.oracle import mjc

ROBOT, SCENARIO = "arm3", "pulse"
FORCES = np.arange(5, 31, 2.0)  # [N]; arm3's thresholds on these plants are ~9-11 N
F_REF = 40.0  # [N], robustness's default, where K is read (a reaction force on arm3)
SPEC = "payload=0:0.3,payload_com=0.05,coulomb=0:0.1,q_counts=2**19"
N_PLANTS = 4
SEED = 0
# robustness's threshold resolution [N]: the reported threshold is the lower end of a
# bracket [lo, hi] with hi - lo <= BISECTION_TOL_N, hi a force that left the funnel.
BISECTION_TOL_N = 0.1
# The funnel's boundary |ξ| = 1 (the definition of the reaction mode, not a tolerance).
FUNNEL = 1.0
# The oracle's force above the threshold: threshold + tol >= hi up to round-off in the
# bracket arithmetic (~1e-14 N) and the oracle follows the JAX loop to round-off, so any
# margin > 0 works; 0.02 N is 5x below the bisection step and keeps the check tight (a
# threshold reported more than tol + 0.02 N below the true one fails it).
ORACLE_MARGIN_N = 0.02
# JAX (chain/MJX engine) and MuJoCo C follow the same perturbed loop to round-off: measured
# K agreement ~1e-15 relative at 40 N on arm3 (max|e_x| ~ 0.06 m after 3000 steps); 1e-9
# leaves room for accumulation and still fails on any modelling difference.
ORACLE_K_REL = 1e-9
# The perturbed program with the ideal plant and the nominal program are the same loop in
# different arithmetic order: measured agreement ~1e-15 relative; 1e-9 as above.
IDEAL_K_REL = 1e-9
# A plant spec's thresholds must spread by more than the resolution, or test 1 would not
# tell the plants apart (measured spread ~1.6 N on these 4 plants).
MIN_THRESHOLD_SPREAD_N = 5 * BISECTION_TOL_N
SUBPROCESS_TIMEOUT_S = 300  # one small CLI run on a loaded 2-core machine (~10 s alone)


def _row(tree, i):
    """Row i of every leaf of a batched pytree (one plant, unbatched leaves)."""
    return jax.tree_util.tree_map(lambda x: x[i], tree)


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def su():
    return analysis.setup(ROBOT, SCENARIO)


@pytest.fixture(scope="module")
def perturbed(su):
    spec = plantspec.parse(SPEC)
    plants = spec.sample(N_PLANTS, nv=int(su.m.nv), seed=SEED)
    res = robustness(
        su,
        su.params,
        plants,
        forces=FORCES,
        axis="x",
        f_ref=F_REF,
        tol=BISECTION_TOL_N,
        max_delay=spec.max_delay,
    )
    res.spec = spec.to_dict()
    res.spec_text = spec.describe()
    return res


def _oracle(su, plant, F):
    """The MuJoCo C loop on ``plant`` with an x-pulse of F [N]: (max|ξ_x|, max|e_x|) for
    t >= t_on (the scenario's mode reading on arm3), diverged."""
    p = types.replace(su.params, **{"impact.amplitude": F, "impact.direction": (1.0, 0.0, 0.0)})
    p = p._replace(plant=plant)
    out = mjc.rollout(
        su.robot.load(),
        p,
        int(round(su.duration / su.dt)),
        site=su.site,
        feedforward=su.feedforward,
    )
    after = out["t"] >= float(p.impact.t_on)
    xi = float(np.max(np.abs(out["xi"][after, 0])))
    e = float(np.max(np.abs(out["e"][after, 0])))
    return xi, e, bool(out["diverged"])


@pytest.fixture(scope="module")
def oracle_runs(su, perturbed):
    """Per plant: the oracle at F = threshold, at threshold + tol + margin, and at F_ref."""
    res = perturbed
    rows = []
    for i in range(res.n):
        plant = _row(res.plants, i)
        thr = float(res.threshold_N[i])
        above = thr + BISECTION_TOL_N + ORACLE_MARGIN_N
        rows.append(
            {
                "threshold": thr,
                "above": above,
                "at": _oracle(su, plant, thr),
                "over": _oracle(su, plant, above),
                "ref": _oracle(su, plant, F_REF),
            }
        )
    return rows


# ---------------------------------------------------------------------------- 1. oracle


def test_thresholds_are_where_the_oracle_leaves_the_funnel(perturbed, oracle_runs):
    res = perturbed
    # The premises of the check: every plant has a closed bracket inside the grid.
    assert not res.diverged.any() and not res.no_nominal_mode.any()
    assert not res.threshold_open.any(), res.threshold_N
    assert np.all(res.threshold_N > FORCES[0]), res.threshold_N
    spread = np.ptp(res.threshold_N)
    assert spread > MIN_THRESHOLD_SPREAD_N, f"the plants do not matter: {res.threshold_N}"
    for i, r in enumerate(oracle_runs):
        xi_at, _, dv_at = r["at"]
        xi_over, _, dv_over = r["over"]
        print(
            f"plant {i}: threshold {r['threshold']:.4f} N, oracle max|xi_x| {xi_at:.4f} "
            f"there, {xi_over:.4f} at {r['above']:.4f} N"
        )
        assert not dv_at and not dv_over
        assert xi_at < FUNNEL, f"plant {i} leaves the funnel at its threshold"
        assert xi_over >= FUNNEL, f"plant {i} still nominal {BISECTION_TOL_N} N above it"


def test_K_ref_matches_the_oracle(perturbed, oracle_runs):
    res = perturbed
    for i, r in enumerate(oracle_runs):
        _, e, dv = r["ref"]
        K = F_REF / e
        rel = abs(K / res.K_ref_N_per_m[i] - 1.0)
        print(
            f"plant {i}: K({F_REF:g} N) robustness {res.K_ref_N_per_m[i]:.6f}, oracle "
            f"{K:.6f} N/m (rel {rel:.1e})"
        )
        assert not dv
        assert rel <= ORACLE_K_REL


# ---------------------------------------------------------------------------- 2. ideal


# Gains × plants in one batch vs each gain set alone: the same rollouts in batches of a
# different size (XLA may vectorise them differently): round-off, ~1e-15 relative.
MANY_REL = 1e-9


def test_gains_times_plants_batch_equals_each_gain_set_alone(su, perturbed, monkeypatch):
    """``robustness_many`` (the tuners' batch of gains × plants) gives each gain set the
    thresholds and K(F_ref) that ``robustness`` gives it alone — also when its bisection
    rounds run only the open brackets (padded to a bucket size), as it does for a robust
    search's thousands of rows."""
    from ppcr_jax.analysis import robustness as rob_mod

    stiffer = su.params._replace(kv=su.params.kv * 1.5)
    kw = dict(forces=FORCES, axis="x", f_ref=F_REF, tol=BISECTION_TOL_N, max_delay=0)
    many = robustness_many(su, [su.params, stiffer], perturbed.plants, **kw)
    alone = robustness(su, stiffer, perturbed.plants, **kw)
    # Open brackets only: two more gain sets whose threshold lies above the grid (k and ρ∞
    # × 10, the same discretisation ratio: no bracket to bisect), so 8 of the 16 rows are
    # open — one bucket of 8 rows.
    monkeypatch.setattr(rob_mod, "BUCKET_MIN_ROWS", 1)
    monkeypatch.setattr(rob_mod, "BUCKET_HALVINGS", 1)
    g = su.params.gains
    high = types.replace(
        su.params,
        **{"gains.k": 10.0 * float(g.k), "gains.rho_inf": 10.0 * float(g.rho_inf),
           "gains.rho0": 10.0 * float(g.rho0)},
    )  # fmt: skip
    open_only = robustness_many(su, [su.params, stiffer, high, high], perturbed.plants, **kw)
    assert open_only[2].threshold_open.all() and open_only[3].threshold_open.all()
    n_f = many[0].forces.size
    per_row = (2 * many[0].n_rollouts - 2 * N_PLANTS * n_f) // (2 * N_PLANTS)  # bisection
    assert per_row > 0
    # rollouts per gain set: the grid on all 16 rows, the bisection on the 8 open ones only
    assert 4 * open_only[0].n_rollouts == 4 * N_PLANTS * n_f + 2 * N_PLANTS * per_row
    for got, ref in (
        (many[0], perturbed),
        (many[1], alone),
        *zip(open_only[:2], many, strict=True),
    ):
        assert got.n == ref.n == N_PLANTS
        np.testing.assert_allclose(got.threshold_N, ref.threshold_N, rtol=MANY_REL, atol=0)
        np.testing.assert_allclose(got.K_ref_N_per_m, ref.K_ref_N_per_m, rtol=MANY_REL)
        assert got.gains == ref.gains and got.kv == ref.kv
    # ... and the two gain sets differ, so the rows were not mixed up
    assert np.abs(many[1].K_ref_N_per_m / many[0].K_ref_N_per_m - 1).min() > 1e3 * MANY_REL


def test_empty_spec_is_the_ideal_loop(su):
    spec = plantspec.parse("")
    lim = robots.limits(su.robot)
    defaults = {"tau_max": lim.tau_max, "tau_rate": lim.tau_rate, "speed_limit": lim.speed_limit}
    plants = spec.sample(2, nv=int(su.m.nv), seed=SEED, defaults=defaults)
    assert np.all(np.isinf(plants.tau_max)), "arm3 has no torque limits (the premise)"
    res = robustness(
        su, su.params, plants, forces=FORCES, axis="x", f_ref=F_REF, tol=BISECTION_TOL_N
    )
    curve = stiffness_curve(
        su.m,
        su.params,
        res.forces,
        "x",
        duration=su.duration,
        site=su.site,
        feedforward=su.feedforward,
        mode_axes=su.mode_axes,
        tol=BISECTION_TOL_N,
    )
    K_ideal = float(curve.stiffness[res.forces == F_REF][0])
    print(
        f"ideal: stiffness_curve threshold {curve.threshold_N:.4f} N, K({F_REF:g}) "
        f"{K_ideal:.6f}; robustness {res.threshold_N}, {res.K_ref_N_per_m}"
    )
    assert np.isfinite(curve.threshold_N) and curve.threshold_N > FORCES[0]
    assert not res.diverged.any() and not res.no_nominal_mode.any()
    assert np.all(np.abs(res.threshold_N - curve.threshold_N) <= BISECTION_TOL_N)
    np.testing.assert_allclose(res.K_ref_N_per_m, K_ideal, rtol=IDEAL_K_REL)


# ---------------------------------------------------------------------------- 3. targets


def test_targets_threshold_boundary():
    t = Targets(threshold_N=20.0)  # default tolerance 1 N: pass at >= 19 N
    thr = np.array([19.0, np.nextafter(19.0, -np.inf), 18.9, 25.0, 0.0])
    K = np.full(thr.shape, 1e9)  # no stiffness target: K is ignored
    assert t.meets(thr, K).tolist() == [True, False, False, True, False]
    t2 = Targets(threshold_N=20.0, threshold_tol_N=0.0)
    assert t2.meets(np.array([20.0, 19.99]), np.ones(2)).tolist() == [True, False]
    assert Targets().meets(np.array([0.0, 5.0]), np.array([np.inf, 1.0])).all()


@pytest.mark.parametrize(
    "K, ok",
    [
        (650.0, True),
        (585.0, True),  # exactly -10 %
        (715.0, True),  # exactly +10 %
        (584.9, False),
        (715.1, False),
        (np.nan, False),
    ],
)
def test_targets_stiffness_boundary(K, ok):
    t = Targets(stiffness_N_per_m=650.0)  # default ±10 %
    assert t.meets(np.array([0.0]), np.array([K])).tolist() == [ok]


def test_targets_stiffness_boundary_exact_in_binary():
    # ±25 % of 800 N/m: 600 and 1000 N/m give |K/K_t - 1| = 0.25 exactly.
    t = Targets(stiffness_N_per_m=800.0, stiffness_tol=0.25)
    K = np.array([600.0, 1000.0, 599.0, 1001.0])
    assert t.meets(np.zeros(4), K).tolist() == [True, True, False, False]


def test_targets_need_both(perturbed):
    t = Targets(threshold_N=20.0, stiffness_N_per_m=650.0)
    thr = np.array([19.5, 19.5, 18.0, 18.0])
    K = np.array([650.0, 800.0, 650.0, 800.0])
    assert t.meets(thr, K).tolist() == [True, False, False, False]
    # A result's meets(): diverged plants never meet, whatever their numbers.
    dv = np.array([True] + [False] * (perturbed.n - 1))
    r = dataclasses.replace(perturbed, diverged=dv, targets=None)
    assert r.meets().tolist() == (~dv).tolist()


# ---------------------------------------------------------------------------- 4. report


def test_report_files_and_stats(perturbed, tmp_path):
    # A threshold target at the median plant: some plants meet it, some do not.
    med = float(np.median(perturbed.threshold_N))
    res = dataclasses.replace(perturbed, targets=Targets(threshold_N=med + 1.0))
    s = res.stats()
    assert 0.0 < s["fraction_meeting_targets"] < 1.0
    out = write_report(res, tmp_path / "rep")
    folder = tmp_path / "rep"
    assert (folder / "robustness.md").is_file() and (folder / "robustness.json").is_file()
    pngs = sorted(folder.glob("*.png"))
    assert len(pngs) == 2, pngs
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p
    assert sorted(out["files"]) == sorted(str(p) for p in folder.iterdir())
    data = json.loads((folder / "robustness.json").read_text())
    assert data["stats"] == s
    assert data["stats"]["n_plants"] == N_PLANTS
    assert data["per_plant"]["threshold_N"] == res.threshold_N.tolist()
    assert len(data["failing"]) == int((~res.meets()).sum())
    md = (folder / "robustness.md").read_text()
    assert f"{100 * s['fraction_meeting_targets']:.1f} %" in md
    assert res.spec_text in md


# ---------------------------------------------------------------------------- 5. CLI


def test_cli_json(user_env):
    out = run_ppcr(
        "robustness",
        "--robot",
        ROBOT,
        "--scenario",
        SCENARIO,
        "--forces",
        "5:21:5",
        "--plant",
        "payload=0:0.1,delay=0:2",
        "--samples",
        "2",
        "--json",
        env=user_env(),
        timeout=SUBPROCESS_TIMEOUT_S,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["stats"]["n_plants"] == 2
    assert data["forces_N"] == [5.0, 10.0, 15.0, 20.0, F_REF]
    assert data["plant_spec"] == {"payload": [0.0, 0.1], "delay": [0, 2]}
    assert len(data["per_plant"]["threshold_N"]) == 2
    # arm3's own K_v (inner ratio ~0.8) is beyond the 2-period limit 0.309: reported in
    # the JSON (the ratios themselves are checked in test_robust_tuning) and warned about.
    lim = data["loop_limits"]
    assert lim["max_delay"] == 2 and lim["within"] is False, lim
    assert lim["inner_loop_ratio"] > lim["inner_loop_limit"], lim
    assert "beyond a sampled-loop limit" in out.stderr and "delay of 2" in out.stderr


BAD_INPUT = {
    "unknown key": (["--plant", "pay=1"], ["--plant: pay:", "unknown"]),
    "negative mass": (["--plant", "payload=-1"], ["payload", ">= 0", "-1"]),
    "reversed range": (["--plant", "payload=3:0"], ["payload", "3:0", "reversed"]),
    "no samples": (["--plant", "payload=0:0.1", "--samples", "0"], ["--samples", "0"]),
    "missing file": (["--plant", "nosuch.json"], ["--plant", "nosuch.json"]),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_cli_bad_input_is_one_line(case, capsys, tmp_path):
    """Through ``cli.main`` in this process (each case fails before compiling; a fresh
    ``ppcr robustness`` process is run by test_cli_json and by test_plant_cli's shell case)."""
    base = ["robustness", "--robot", ROBOT, "--scenario", SCENARIO]
    out = run_main(*base, *BAD_INPUT[case][0], capsys=capsys, cwd=tmp_path)
    words = BAD_INPUT[case][1]
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("ppcr: error: "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert out.stdout == ""
