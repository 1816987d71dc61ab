"""Robust tuning (``tuning.robust``) on the paper's 3-DOF arm: the model-error bound against
MuJoCo C's own gravity of the perturbed plant, the delay-aware limits, and a small robust
tune whose gains meet the targets on fresh plants it never saw."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ppcr_jax import robots
from ppcr_jax.core import plant as plant_core
from ppcr_jax.core import plantspec, theorem1
from ppcr_jax.oracle import plant as oracle_plant
from ppcr_jax.tuning import make_problem, setup
from ppcr_jax.tuning.problem import delay_limits
from ppcr_jax.tuning.robust import model_error, tune_robust

# Gravity torques from two float64 implementations of the same rigid bodies: round-off.
GRAVITY_RTOL = 1e-9


@pytest.fixture(scope="module")
def problem():
    return make_problem(20.0, 650.0, tune="k,ks,rho_inf")


def test_payload_error_is_the_plants_own_gravity_difference(problem):
    """With a point payload at the site (radius 0), model_error's |τ_d| is max over the
    path of |G_plant(q) − G_model(q)|, G from MuJoCo C's RNE on the oracle's plant model
    (the payload merged into the site body by eigh + mj_setConst)."""
    mp = 0.4
    err = model_error(problem, {"payload": (0.0, mp)})
    rb = problem.robot
    mjm = rb.load()
    sid = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    P = jax.tree_util.tree_map(np.asarray, plant_core.ideal(3, jnp.float64, payload_mass=mp))
    _, plant_model = oracle_plant.models(mjm, P, sid)
    worst = np.zeros(3)
    for q in problem.path_q:
        G = []
        for mm in (mjm, plant_model):
            d = mujoco.MjData(mm)
            d.qpos[:] = q
            mujoco.mj_forward(mm, d)
            G.append(d.qfrc_bias.copy())  # at rest: the gravity torque
        worst = np.maximum(worst, np.abs(G[1] - G[0]))
    np.testing.assert_allclose(err["tau_d_max_Nm"], worst, rtol=GRAVITY_RTOL, atol=1e-12)
    assert err["threshold_share_N"] > 0


# The delayed loop's stability limit by bisection on ``numpy.roots`` (independent of the
# closed form 2 sin(π/(2(2d + 1))) the code uses): 60 halvings of [0, 2.5], the crossing a
# simple one, so the limit to ~1e-13.
ROOT_LIMIT_ABS = 1e-9


def _root_limit(delay: int) -> float:
    """The largest r with every root of z^{d+1} − z^d + r inside |z| < 1 (the torque
    ``delay`` periods late: s_{i+1} = s_i − r·s_{i−d}), by bisection on numpy.roots."""
    lo, hi = 0.0, 2.5
    for _ in range(60):
        r = 0.5 * (lo + hi)
        poly = [1.0, -1.0] + [0.0] * (delay - 1) + [r] if delay else [1.0, r - 1.0]
        lo, hi = (r, hi) if np.max(np.abs(np.roots(poly))) < 1.0 else (lo, r)
    return lo


def test_delay_limits_keep_the_factor_two_margin():
    """Each limit is half of the delayed loop's own stability limit, found from the roots
    (not from ``theorem1``'s formula); by hand: d = 0 → 2 (z = 1 − r), d = 1 → 1 (the
    roots' product r reaches 1)."""
    assert _root_limit(0) == pytest.approx(2.0, abs=ROOT_LIMIT_ABS)
    assert _root_limit(1) == pytest.approx(1.0, abs=ROOT_LIMIT_ABS)
    for d in range(4):
        disc, inner = delay_limits(d)
        half = _root_limit(d) / 2
        assert inner == pytest.approx(half, abs=ROOT_LIMIT_ABS), d
        assert disc == pytest.approx(half, abs=ROOT_LIMIT_ABS), d
    assert delay_limits(0) == (theorem1.DISCRETISATION_LIMIT, theorem1.INNER_LOOP_LIMIT)


# λ_max(M⁻¹K_v) by a general (non-symmetric) eigen-solver against the symmetric
# K^½M⁻¹K^½ form ``theorem1`` uses: equal to round-off on a 3 × 3 SPD problem.
EIG_REL = 1e-9


def test_loop_limits_for_a_delay_match_an_independent_eigenvalue():
    """``analysis.loop_limits`` on arm3's own gains (r ≈ 0.8: inside the delay-free limit 1,
    beyond the 2-period limit 0.309): ratios from M(q0) by MuJoCo C and numpy's general
    ``eigvals`` of M⁻¹K_v, limits from the delayed loop's roots (``numpy.roots``)."""
    from ppcr_jax import analysis

    rb = robots.get("arm3")
    su = analysis.setup(rb, "pulse", dt=1e-3)
    mjm = rb.load()
    d = mujoco.MjData(mjm)
    d.qpos[:] = np.asarray(su.params.q0)
    mujoco.mj_forward(mjm, d)
    M = np.zeros((mjm.nv, mjm.nv))
    mujoco.mj_fullM(mjm, d, M)
    kv = np.asarray(su.params.kv, float)
    r_inner = 1e-3 * float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(kv))).real))
    g = su.params.gains
    r_disc = float(g.k) * np.pi**2 * 1e-3 / (4.0 * float(g.rho_inf))

    def root_limit(delay):  # largest r with every root of z^{d+1} − z^d + r inside |z| < 1
        rs = np.linspace(1e-3, 2.5, 2500)
        ok = [np.max(np.abs(np.roots([1.0, -1.0] + [0.0] * (delay - 1) + [r]))) < 1 for r in rs]
        return float(rs[np.flatnonzero(ok)[-1]]) if delay else 2.0

    for delay, within in ((0, True), (2, False)):
        lim = analysis.loop_limits(rb, su.params, 1e-3, max_delay=delay)
        assert lim["max_delay"] == delay and lim["within"] is within, lim
        assert lim["inner_loop_ratio"] == pytest.approx(r_inner, rel=EIG_REL)
        assert lim["discretisation_ratio"] == pytest.approx(r_disc, rel=EIG_REL)
        # Half of the loop's stability limit (the factor-2 margin), to the root grid's step.
        assert lim["inner_loop_limit"] == pytest.approx(root_limit(delay) / 2, abs=1e-3)
        assert lim["discretisation_limit"] == lim["inner_loop_limit"]
    assert 0.309 < r_inner < 1.0, r_inner  # the case this test is about


def test_problem_for_a_delay_tightens_kv_box():
    p0 = make_problem(20.0, 650.0, tune="k,ks,rho_inf,kv")
    p2 = make_problem(20.0, 650.0, tune="k,ks,rho_inf,kv", max_delay=2)
    ratio = _root_limit(2) / _root_limit(0)  # from the roots, not theorem1's formula
    assert float(p2.spec.kv_hi) == pytest.approx(float(p0.spec.kv_hi) * ratio, rel=1e-9)
    assert p2.inner_loop_limit == pytest.approx(ratio * theorem1.INNER_LOOP_LIMIT, rel=1e-9)


def test_robust_tune_meets_targets_on_fresh_plants(problem):
    spec = plantspec.parse("payload=0:0.3,payload_com=0.05,coulomb=0:0.05,seed=5")
    res = tune_robust(setup(), problem, spec, quantile=0.9, samples=6, validate=6)
    val = res.validation
    print(res.rounds[-1], val.stats()["threshold_N"], val.stats()["K_ref_N_per_m"])
    assert res.feasible, res.binding_constraint
    # the validation plants are new draws (another seed), not the tuning ones
    assert not np.allclose(val.plants.payload_mass, res.tuning.plants.payload_mass)
    assert np.mean(val.meets()) >= 0.9
    assert np.quantile(val.threshold_N, 0.1) >= 20.0 - 1.0
    assert res.to_dict()["validation_plants"]["n_plants"] == 6


def test_bad_quantile_and_delay_are_refused(problem):
    spec = plantspec.parse("delay=0:1")
    with pytest.raises(ValueError, match=r"--quantile must be in \(0, 1\]"):
        tune_robust(None, problem, spec, quantile=0.0)
    with pytest.raises(ValueError, match=r"delay reaches 1 periods.*max_delay=1"):
        tune_robust(None, problem, spec)


def _candidate(thr, K, diverged=None):
    """The fields of a ``RobustnessResult`` that ``closest_feasible`` reads."""
    from types import SimpleNamespace

    thr, K = np.asarray(thr, float), np.asarray(K, float)
    dv = np.zeros(thr.shape, bool) if diverged is None else np.asarray(diverged)
    return SimpleNamespace(threshold_N=thr, K_ref_N_per_m=K, diverged=dv, n=thr.size)


def _met(c, F, K):
    """Fraction of ``c``'s plants meeting (F, K) with the search's tightened tolerances,
    written out from the definition."""
    from ppcr_jax.tuning import robust

    tF = 1.0 - robust.PAIR_MARGIN_THRESHOLD_N
    tK = 0.1 - robust.PAIR_MARGIN_STIFFNESS_REL
    ok = (c.threshold_N >= F - tF - 1e-9) & (np.abs(c.K_ref_N_per_m - K) <= tK * K * (1 + 1e-12))
    return float(np.mean(ok & ~c.diverged))


def test_closest_feasible_returns_the_request_when_it_is_met():
    from ppcr_jax.tuning.robust import closest_feasible

    c = _candidate(np.full(20, 30.0), np.full(20, 1000.0))
    got = closest_feasible([c], 14.0, 1000.0, 0.95)
    assert got["threshold_N"] == 14.0 and got["stiffness_N_per_m"] == pytest.approx(1000.0)
    assert got["distance_rel"] == pytest.approx(0.0, abs=1e-12)


def test_closest_feasible_is_met_and_nothing_nearer_is():
    """Random candidates: the pair returned is met by >= q of its candidate's plants, and a
    brute-force scan (every K of the grid, F on a 0.01 N grid, every candidate) finds
    no met pair nearer to the request."""
    from ppcr_jax.tuning import robust

    rng = np.random.default_rng(4)
    cands = []
    for _ in range(3):
        n = 32
        thr = np.where(rng.random(n) < 0.05, 0.0, rng.uniform(5, 30, n))
        K = 1200 * np.exp(rng.normal(0.05, 0.05, n))
        cands.append(_candidate(thr, K, rng.random(n) < 0.05))
    F_t, K_t, q = 20.0, 1200.0, 0.75
    got = robust.closest_feasible(cands, F_t, K_t, q)
    assert got is not None
    c = cands[got["round"]]
    assert _met(c, got["threshold_N"], got["stiffness_N_per_m"]) >= q - 1e-12
    best = np.inf
    for cc in cands:
        for Kc in K_t * robust.PAIR_K_GRID:
            for F in np.arange(robust.PAIR_MIN_THRESHOLD_N, F_t + 1e-9, 0.01):
                if _met(cc, F, Kc) >= q - 1e-12:
                    best = min(best, np.hypot((F_t - F) / F_t, (Kc - K_t) / K_t))
    assert got["distance_rel"] <= best + 1e-3  # the scan's F grid is 0.01 N = 5e-4 of F_t


def test_closest_feasible_none_when_no_band_holds_the_quantile():
    from ppcr_jax.tuning.robust import closest_feasible

    # K spread over a factor 8: no ±8 % band holds 95 % of the plants
    c = _candidate(np.full(40, 30.0), 1200 * np.exp2(np.linspace(-1.5, 1.5, 40)))
    assert closest_feasible([c], 14.0, 1200.0, 0.95) is None


# The search's test: a pair that the paper's gains (round 0 with zero tuner iterations)
# miss by far (K(40 N) ≈ 670 N/m on these plants) and two corners of the 2-level grid meet
# on all six plants (k_s = 54: measured K 2,329–2,668 N/m, thresholds ≥ 19.3 N).
SEARCH_PAIR = (20.0, 2550.0)
SEARCH_FORCES = np.arange(10.0, 61.0, 5.0)  # [N] a coarse grid: the search's batch stays small
# The chosen gains come back through the nominal record's θ (logit/log and back): round-off.
GAINS_RTOL = 1e-9


def test_search_finds_gains_the_rounds_missed():
    """``tune_robust(search=L)``: the gains × plants grid is evaluated when the rounds miss,
    its best candidate is taken, and an independent ``robustness`` call of those gains
    alone (not the batch) finds every plant meeting the pair."""
    from ppcr_jax import analysis
    from ppcr_jax.analysis.robustness import Targets, robustness
    from ppcr_jax.tuning.evaluate import gains_params

    F_t, K_t = SEARCH_PAIR
    problem = make_problem(F_t, K_t, tune="k,ks,rho_inf")
    spec = plantspec.parse("payload=0:0.3,payload_com=0.05,coulomb=0:0.05,seed=5")
    res = tune_robust(
        setup(), problem, spec, quantile=None, samples=6, validate=0, rounds=1,
        max_iter=0, search=2, forces=SEARCH_FORCES,
    )  # fmt: skip
    assert res.rounds[0]["fraction_meeting"] < 1.0  # the rounds missed ...
    assert res.search["candidates"] == 2**3
    assert res.source.startswith("search candidate")  # ... the search did not
    assert res.feasible and res.binding_constraint is None
    best = res.search["best_gains"]
    for name in ("k", "ks", "rho_inf"):
        assert res.gains[name] == pytest.approx(best[name], rel=GAINS_RTOL)
    su = analysis.setup(problem.robot, problem.scenario, problem.dt)
    params = gains_params(su.params, res.gains, np.asarray(problem.robot.kv_pattern, float))
    alone = robustness(
        su, params, res.tuning.plants, forces=SEARCH_FORCES, f_ref=problem.f_ref_N,
        axis=problem.axis, targets=Targets(F_t, K_t),
    )  # fmt: skip
    assert alone.meets().all(), alone.failing()


def test_search_levels_are_checked_before_any_rollout(problem):
    spec = plantspec.parse("payload=0:0.3")
    with pytest.raises(ValueError, match=r"--search must be an int >= 2"):
        tune_robust(None, problem, spec, search=1)
    with pytest.raises(ValueError, match=r"--search 7 over 3 tuned gains is 343 candidates"):
        tune_robust(None, problem, spec, search=7)


def test_narrowest_band_is_the_tightest_window_of_the_quantiles_plants():
    from types import SimpleNamespace

    from ppcr_jax.tuning.robust_search import narrowest_band

    K = np.array([1000.0, 1100.0, 1150.0, 1200.0, 2000.0, 900.0])
    react = np.array([True, True, True, True, True, False])  # the last: no reaction at F_ref
    thr = np.array([10.0, 10.0, 10.0, 10.0, 10.0, 10.0])
    c = SimpleNamespace(
        K_ref_N_per_m=K, threshold_N=thr, diverged=np.zeros(6, bool), reaction_at_ref=react, n=6
    )
    # 4 of 6 plants (q = 0.6 → ⌈3.6⌉ = 4): windows of 4 among 1000, 1100, 1150, 1200, 2000
    assert narrowest_band(c, 0.6) == pytest.approx(1200.0 / 1000.0)
    assert narrowest_band(c, 0.8) == pytest.approx(2000.0 / 1000.0)  # 5 of 6
    assert narrowest_band(c, None) == np.inf  # all 6: one never reacted
    # plants below a threshold floor do not count: without the 1000 N/m one, 4 of 6 span
    # 1100-2000
    c.threshold_N[0] = 1.0
    assert narrowest_band(c, 0.6, min_threshold=2.0) == pytest.approx(2000.0 / 1100.0)


def test_a_local_grid_is_centred_on_its_candidate(problem):
    """``candidates(center=g, step=h)``: 3 levels of 3 gains = 27 sets, the middle one g
    itself (to the θ round trip), every one inside the boxes (Theorem 1 and the limits)."""
    from ppcr_jax.tuning.robust_search import candidates, spacing

    glob = candidates(problem, 3)
    centre = glob[5]
    local = candidates(problem, 3, center=centre, step=0.5 * spacing(3))
    assert len(local) == 27
    for name in problem.tune:
        assert local[13][name] == pytest.approx(centre[name], rel=GAINS_RTOL)
    assert len({round(gl["k"], 12) for gl in local}) > 1  # the grid moves around it


def _spread_result(thr, K, targets):
    """A ``RobustnessResult`` with only what ``_spread_message`` reads filled in."""
    from ppcr_jax.analysis.robustness import RobustnessResult

    n = len(thr)
    no = np.zeros(n, bool)
    return RobustnessResult(
        robot="arm3", scenario="pulse", axis="x", f_ref=40.0, forces=np.array([5.0, 40.0]),
        gains={}, kv=[], plants=None, threshold_N=np.asarray(thr, float), threshold_open=no,
        K_ref_N_per_m=np.asarray(K, float), reaction_at_ref=~no, tracking_m=np.zeros(n),
        saturation_time_s=np.zeros(n), over_speed=no, diverged=no, no_nominal_mode=no,
        n_rollouts=0, targets=targets,
    )  # fmt: skip


def test_plant_spread_names_each_targets_misses_and_an_offset_band():
    """Two disjoint 5 % tails (a low threshold on plants 0-1, a K outside ±10 % on plants
    2-3 of 40) leave 90 % meeting both; the K range is narrow (±2 %) but centred 5 % high:
    the message says so, with the fractions counted here from the definition."""
    from ppcr_jax.analysis.robustness import Targets
    from ppcr_jax.tuning.robust import _spread_message

    targets = Targets(14.0, 1000.0)
    thr = np.full(40, 20.0)
    thr[:2] = 5.0  # below 14 − 1 N
    K = 1050.0 * (1 + 0.02 * np.linspace(-1, 1, 40))
    K[2:4] = 1200.0  # outside 1000 ± 10 %
    msg = _spread_message(_spread_result(thr, K, targets), targets, 0.95)
    assert msg.startswith("plant_spread: 90.0 % of the plants meet both targets")
    assert "(the quantile needs 95 %): 5.0 % miss the threshold, 5.0 % the stiffness band" in msg
    med = np.median(K)
    assert f"centred at {med:.0f} N/m, {100 * (med / 1000 - 1):+.1f} % off K_t = 1000 N/m" in msg
    # a K range wider than the band is named as such
    wide = 1000.0 * np.exp(np.linspace(-0.3, 0.3, 40))
    msg = _spread_message(_spread_result(np.full(40, 20.0), wide, targets), targets, None)
    assert "(the quantile needs 100 %)" in msg and "wider than the +-10 % band" in msg
