"""The perturbed plant (``core.plant``, ``Params.plant``) on both JAX engines against the
MuJoCo C oracle, and the transformations it promises.

Oracle: the oracle builds its plant independently (``oracle.plant``: the payload merged
into the site body's inertial by ``numpy.linalg.eigh`` + ``mj_setConst``, link scales on
``body_mass``/``body_inertia``, armature on ``dof_armature``, friction, delay FIFO, rate
limit and saturation in numpy); the engines use traced link inertias (chain) and patched
``cinert`` rows (MJX). Only the noise draws are shared (``core.plant.noise_table``), so
that both sides see the same random numbers. Each perturbation kind alone and all of them
together run as one batch per engine (one compiled program each).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ppcr_jax import engine, robots, scenarios
from ppcr_jax.core import plant as plant_core
from ppcr_jax.core import theorem1, types
from ppcr_jax.oracle import mjc

# Both sides integrate the same semi-implicit Euler with the same torques; round-off is
# ~1e-15 per step. 1e-6 m (1/1000 of arm3's ρ∞) flags any difference of model or timing
# (one period of delay too many moves the tip by ~1e-4 m in these runs).
TOL_M = 1e-6
# The applied torque, relative to its largest value over the run: a wrong friction or
# saturation changes it by >> 1e-4.
TOL_U_REL = 1e-6
# Rotation of the encoder: 2^19 counts per turn (the figure for the Panda).
Q_STEP = 2.0 * np.pi / 2**19
N_STEPS = 1500  # 1.5 s at dt = 1 ms: arm3's pulse at 0.95–1.05 s and 0.45 s after it
MAX_DELAY = 2
# arm3's K_v (15) has an inner-loop ratio r = 0.83 at q0; a sampled loop delayed by d
# periods is stable only for r < 2 sin(π/(2(2d + 1))) = 0.618 at d = 2, so the oracle runs
# use half of it (r ≈ 0.42): a delayed loop that diverges would amplify round-off into
# chaos and compare nothing.
KV_SCALE = 0.5

CASES = {
    "payload": dict(
        payload_mass=0.5, payload_com=[0.02, 0.01, 0.03], payload_inertia=[1e-3, 2e-3, 2.5e-3]
    ),
    "payload_known": dict(payload_mass=0.5, payload_com=[0.02, 0.01, 0.03], payload_known=1.0),
    "links": dict(link_scale=[1.1, 0.9, 1.05], armature=[0.01, 0.02, 0.005]),
    "friction": dict(viscous=[0.05, 0.05, 0.02], coulomb=[0.1, 0.2, 0.1]),
    # arm3 at half K_v peaks at |u| = (24.6, 63.9, 3.0) N·m around the pulse, and changes
    # u by up to 7e4 N·m/s in its first periods: both limits bind.
    "saturation": dict(tau_max=[20.0, 40.0, 2.5]),
    "rate_limit": dict(tau_rate=[1000.0, 1000.0, 1000.0]),
    "delay": dict(delay=2.0),
    "noise": dict(q_step=Q_STEP, q_noise=1e-5, qd_noise=1e-3, seed=3.0),
    "filtered_qd": dict(q_step=Q_STEP, q_noise=1e-5, qd_filter_hz=100.0, seed=4.0),
}
CASES["all"] = {k: v for case in CASES.values() for k, v in case.items()}
# A Coulomb torque whose slope c/w is stiff against arm3's wrist (M33 = 0.066 kg·m² at
# q0): h·c/(w·M33) = 3.8 > 2, where an explicit friction step oscillates around q̇ = 0
# (measured on the oracle with the friction explicit: q̇3 changed sign 215 times in
# 1.5 s; with its slope implicit, 3). Kept out of "all", which is the nominal widths.
STICKY = dict(coulomb=[0.0, 0.0, 5.0], friction_width=0.02)
CASES["sticky_friction"] = STICKY
# Sign changes of the sticky joint's q̇ that a joint which sticks can show: it stops and
# restarts a few times with the motion (3 measured), against hundreds when it chatters.
MAX_STICKY_SIGN_CHANGES = 10


def _stack(trees):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *trees)


@pytest.fixture(scope="module")
def arm3_case():
    rb = robots.get("arm3")
    mjm = rb.load()
    m = engine.make_model(mjm, jnp.float64)
    base = scenarios.get("pulse").build(rb, jnp.float64)
    base = base._replace(kv=base.kv * KV_SCALE)
    plants = [plant_core.ideal(3, jnp.float64, **kw) for kw in CASES.values()]
    singles = [base._replace(plant=p) for p in plants]
    batch = types.broadcast(base, len(plants))._replace(plant=_stack(plants))
    return rb, mjm, m, singles, batch


@pytest.fixture(scope="module")
def arm3_runs(arm3_case):
    rb, mjm, m, singles, batch = arm3_case
    out = {}
    for eng in ("chain", "mjx"):
        cfg = types.Config(n_steps=N_STEPS, engine=eng, max_delay=MAX_DELAY, site=rb.site)
        out[eng] = engine.rollout_batch(m, batch, cfg)
    out["mjc"] = [mjc.rollout(mjm, p, N_STEPS, site=rb.site) for p in singles]
    return out


@pytest.mark.parametrize("eng", ["chain", "mjx"])
@pytest.mark.parametrize("case", list(CASES))
def test_perturbed_plant_equals_mujoco_c(arm3_runs, eng, case):
    i = list(CASES).index(case)
    got = jax.tree_util.tree_map(lambda x: np.asarray(x[i]), arm3_runs[eng])
    ref = arm3_runs["mjc"][i]
    dp = np.abs(got.obs.p - ref["p"]).max()
    du = np.abs(got.obs.u - ref["u"]).max() / np.abs(ref["u"]).max()
    print(f"{eng} {case}: |dp| {dp:.2e} m, |du|/max|u| {du:.2e}")
    assert not ref["diverged"] and not got.summary.diverged
    assert dp <= TOL_M
    assert du <= TOL_U_REL
    dt = 1e-3
    assert got.plant.saturation_time == pytest.approx(ref["saturated"].sum() * dt, abs=dt / 2)
    assert got.plant.rate_limited_time == pytest.approx(ref["rate_limited"].sum() * dt, abs=dt / 2)


def test_each_perturbation_changes_the_rollout(arm3_case, arm3_runs):
    """Each case must move the loop well beyond the oracle tolerance, or the oracle test
    above would pass for a perturbation that is silently ignored."""
    rb, mjm, _, singles, _ = arm3_case
    ideal = mjc.rollout(mjm, singles[0]._replace(plant=None), N_STEPS, site=rb.site)
    for i, case in enumerate(CASES):
        ref = arm3_runs["mjc"][i]
        du = np.abs(ref["u"] - ideal["u"]).max() / np.abs(ideal["u"]).max()
        print(f"{case}: |u − u_ideal|/max|u| = {du:.2e}")
        assert du > 1e3 * TOL_U_REL, case


@pytest.mark.parametrize("side", ["mjc", "chain", "mjx"])
def test_a_stiff_coulomb_slope_sticks_instead_of_chattering(arm3_runs, side):
    """The friction's slope is integrated implicitly (``core.plant`` step 4) on every
    side: the joint sticks rather than oscillating from step to step."""
    i = list(CASES).index("sticky_friction")
    run = arm3_runs[side]
    qd = run[i]["qd"][:, 2] if side == "mjc" else np.asarray(run.obs.qd[i, :, 2])
    flips = int(np.sum(np.sign(qd[1:]) != np.sign(qd[:-1])))
    print(f"{side}: q̇3 changed sign {flips} times")
    assert flips <= MAX_STICKY_SIGN_CHANGES


def test_limit_cases_bind(arm3_runs):
    i, j = list(CASES).index("saturation"), list(CASES).index("rate_limit")
    assert arm3_runs["mjc"][i]["saturated"].any()
    assert arm3_runs["mjc"][j]["rate_limited"].any()
    assert float(arm3_runs["chain"].plant.saturation_time[i]) > 0
    assert float(arm3_runs["chain"].plant.rate_limited_time[j]) > 0


def test_ideal_plant_equals_the_ideal_loop(arm3_case):
    """An ideal ``Plant`` (the perturbed program) gives the ideal loop's rollout."""
    rb, _, m, singles, _ = arm3_case
    nominal = singles[0]._replace(plant=None)
    cfg = types.Config(n_steps=N_STEPS, engine="chain", site=rb.site, record="summary")
    a = engine.rollout(m, nominal, cfg)
    b = engine.rollout(m, nominal._replace(plant=plant_core.ideal(3, jnp.float64)), cfg)
    assert b.plant is not None and a.plant is None
    for f in ("max_abs_xi", "max_abs_e", "max_abs_u"):
        assert float(getattr(b.summary, f)) == pytest.approx(
            float(getattr(a.summary, f)), rel=1e-12
        )


def test_inner_loop_delay_limit_matches_characteristic_roots():
    """r < 2 sin(π/(2(2d+1))) for s_{i+1} = s_i − r s_{i−d}: checked against the roots of
    z^{d+1} − z^d + r (numpy.roots), just inside and just outside the limit."""
    for d in range(0, 5):
        lim = theorem1.inner_loop_limit_delayed(d)
        for r, stable in ((lim * (1 - 1e-6), True), (lim * (1 + 1e-6), False)):
            coeffs = np.zeros(d + 2)
            coeffs[0], coeffs[1], coeffs[-1] = 1.0, -1.0, r
            if d == 0:
                coeffs = np.array([1.0, r - 1.0])
            rho = np.abs(np.roots(coeffs)).max()
            assert (rho < 1.0) == stable, (d, r, rho)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("payload_mass", -1.0, r"plant\.payload_mass must be >= 0"),
        ("delay", 3.0, r"plant\.delay must be in 0\.\.2"),
        ("delay", 0.5, r"plant\.delay must be a whole number"),
        ("link_scale", [1.0, 0.0, 1.0], r"plant\.link_scale must be > 0"),
        ("friction_width", 0.0, r"plant\.friction_width must be > 0"),
        ("payload_known", 2.0, r"plant\.payload_known must be in \[0, 1\]"),
        ("tau_max", [1.0, -1.0, 1.0], r"plant\.tau_max must be > 0"),
    ],
)
def test_bad_plant_is_refused(arm3_case, field, value, match):
    rb, _, m, singles, _ = arm3_case
    bad = singles[0]._replace(plant=plant_core.ideal(3, jnp.float64, **{field: value}))
    cfg = types.Config(n_steps=10, engine="chain", max_delay=MAX_DELAY, site=rb.site)
    with pytest.raises(ValueError, match=match):
        engine.rollout(m, bad, cfg)


def test_unknown_plant_field_is_named():
    with pytest.raises(ValueError, match=r"unknown plant field\(s\) \['payload'\]"):
        plant_core.ideal(3, payload=1.0)


# ------------------------------------------------------------- a 7-DOF arm, the Panda

PANDA_STEPS = 300  # 0.3 s: the push scenario's start, the payload's sag and the filter
# An unknown 1 kg part 8 cm below the hand (the case), link masses off by 5–10 %,
# friction, the Franka limits (87/12 N·m, 1,000 N·m/s), one period of delay, a 2^19-count
# encoder with noise and q̇ from a 200 Hz filtered difference.
PANDA_PLANT = dict(
    payload_mass=1.0,
    payload_com=[0.03, 0.0, 0.08],
    payload_inertia=[2e-3, 2e-3, 1e-3],
    link_scale=[1.05, 0.95, 1.1, 0.9, 1.0, 1.05, 0.95],
    viscous=[0.05] * 7,
    coulomb=[0.3] * 7,
    tau_max=[87.0] * 4 + [12.0] * 3,
    tau_rate=[1000.0] * 7,
    delay=1.0,
    q_step=Q_STEP,
    q_noise=1e-5,
    qd_filter_hz=200.0,
    seed=7.0,
)


@pytest.mark.parametrize("eng", ["chain", pytest.param("mjx", marks=pytest.mark.slow)])
def test_panda_perturbed_plant_equals_mujoco_c(eng):
    rb = robots.get("panda")
    mjm = rb.load()
    m = engine.make_model(mjm, jnp.float64)
    p = scenarios.get("push").build(rb, jnp.float64)
    p = p._replace(plant=plant_core.ideal(7, jnp.float64, **PANDA_PLANT))
    ff = rb.stiffness.feedforward
    cfg = types.Config(
        n_steps=PANDA_STEPS, engine=eng, max_delay=MAX_DELAY, site=rb.site, feedforward=ff
    )
    got = engine.rollout(m, p, cfg)
    ref = mjc.rollout(mjm, p, PANDA_STEPS, site=rb.site, feedforward=ff)
    dp = np.abs(np.asarray(got.obs.p) - ref["p"]).max()
    du = np.abs(np.asarray(got.obs.u) - ref["u"]).max() / np.abs(ref["u"]).max()
    print(f"panda {eng}: |dp| {dp:.2e} m, |du|/max|u| {du:.2e}")
    assert dp <= TOL_M and du <= TOL_U_REL


# ------------------------------------------------------------ the JAX transformations


# The batch steps batch-last arrays (another operation order than one rollout): equal to
# round-off, 1e-12 relative to the largest torque.
BATCH_RTOL = 1e-12


def test_batch_equals_single_calls(arm3_case, arm3_runs):
    """``rollout_batch`` over plants equals one ``rollout`` per plant (two cases that stay
    in their funnel: in reaction mode the h kink turns round-off into visible changes)."""
    rb, _, m, singles, _ = arm3_case
    cfg = types.Config(n_steps=N_STEPS, engine="chain", max_delay=MAX_DELAY, site=rb.site)
    for case in ("friction", "noise"):
        i = list(CASES).index(case)
        one = np.asarray(engine.rollout(m, singles[i], cfg).obs.u)
        many = np.asarray(arm3_runs["chain"].obs.u[i])
        assert np.abs(one - many).max() <= BATCH_RTOL * np.abs(many).max(), case


def _compiles() -> int:
    """Executables compiled through the engine's one program cache (``engine.loop.program``):
    each program's jit cache, summed. A call that leaves it unchanged compiled nothing; a
    program keyed on a value (a new cache entry, or the value static in the jit) adds one."""
    return sum(getattr(f, "_cache_size", lambda: 0)() for _, f in engine.loop._COMPILED.values())


def test_new_plant_values_do_not_recompile(arm3_case):
    """Counted with the compile cache (``_compiles``), not by the absence of a log word."""
    rb, _, m, singles, _ = arm3_case
    cfg = types.Config(n_steps=20, engine="chain", max_delay=MAX_DELAY, site=rb.site)
    engine.rollout(m, singles[0], cfg)
    fn = engine.loop._compiled(m, cfg, batched=False)
    total = _compiles()
    engine.rollout(m, singles[-1], cfg)  # other payload, friction, delay, noise
    assert fn._cache_size() == 1, "the first call did not compile the program counted"
    assert _compiles() == total, "new plant values compiled a program"


# Forward-mode derivative vs central finite differences in float64: step 1e-5 of each
# leaf's scale (truncation ~1e-10 relative), agreement to 1e-5 relative.
FD_STEP_REL = 1e-5
GRAD_RTOL = 1e-5
GRAD_STEPS = 400


def test_gradient_wrt_plant_leaves_matches_finite_differences(arm3_case):
    """d/dθ of a smooth functional of a nominal-mode rollout (no pulse, |ξ| < 1, so h's
    kink at |ξ| = 1 is never crossed) w.r.t. the payload mass, a Coulomb scale and a
    link scale, with a filtered, frictional plant. (No delay here: with one period of
    delay *and* the 100 Hz filter's lag, this arm chatters around rest on the Coulomb
    slope, and central differences stop converging — measured: 1.32, 2.18, 2.21 for
    steps 1e-4, 1e-6, 1e-7 against the tangent's 2.17; each of the two alone is smooth.)"""
    rb, _, m, singles, _ = arm3_case
    base = singles[0]._replace(
        plant=plant_core.ideal(
            3,
            jnp.float64,
            payload_com=[0.02, 0.01, 0.03],
            viscous=[0.05, 0.05, 0.02],
            coulomb=[0.1, 0.2, 0.1],
            armature=[0.01, 0.01, 0.01],
            qd_filter_hz=100.0,
        )
    )
    base = types.replace(base, **{"impact.amplitude": 0.0})
    cfg = types.Config(n_steps=GRAD_STEPS, engine="chain", max_delay=MAX_DELAY, site=rb.site)

    def rollout(x):
        pl = base.plant._replace(
            payload_mass=x[0],
            coulomb=base.plant.coulomb * x[1],
            link_scale=base.plant.link_scale.at[1].set(x[2]),
        )
        return engine.simulate(m, base._replace(plant=pl), cfg)

    def loss(x):
        out = rollout(x)
        return jnp.sum(out.obs.e**2) + 1e-6 * jnp.sum(out.obs.u**2)

    x0 = jnp.array([0.1, 1.0, 0.9])
    assert float(jax.jit(rollout)(x0).summary.max_abs_xi_all) < 1.0
    f = jax.jit(loss)
    jvp = jax.jit(lambda x, v: jax.jvp(loss, (x,), (v,))[1])
    for k in range(3):
        v = jnp.zeros(3).at[k].set(1.0)
        h = FD_STEP_REL * float(x0[k])
        fd = (float(f(x0 + h * v)) - float(f(x0 - h * v))) / (2 * h)
        ad = float(jvp(x0, v))
        print(f"d loss / d x{k}: jvp {ad:.8e}, fd {fd:.8e}")
        assert ad == pytest.approx(fd, rel=GRAD_RTOL)
