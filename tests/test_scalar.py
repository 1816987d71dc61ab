"""Tests of ``ppcr_jax.core.scalar``: Theorem 1 and Remark 3 of the paper, checked by simulation.

The closed loop is ξ̇ = [−k h(ξ) + d(t)]/ρ(t) − k_s ξ (16). References are the paper's
statements and closed forms written out here (ζ1, ζ2 of (24) / the cubic's polynomial
roots, ln|ξ(t_e)|/k_s), never numbers produced by the code under test.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ppcr_jax.core import law, scalar, signals, theorem1

# ------------------------------------------------------------------- constants

XSTAR_CUBIC = math.sqrt((12.0 - math.sqrt(84.0)) / 10.0)  # root of h' = ¾(3 − 12x² + 5x⁴)
H_M = {
    "sine": math.pi / 4.0,
    "cubic": 0.75 * (3 * XSTAR_CUBIC - 4 * XSTAR_CUBIC**3 + XSTAR_CUBIC**5),
}
# max_D |h'(ξ)| (π²/4 for (13), 3 at |ξ| = 1 for the cubic): sets the stiffness k·max|h'|/ρ.
HPRIME_MAX = {"sine": math.pi**2 / 4.0, "cubic": 3.0}

N_STEPS = 3000  # steps per Theorem-1 rollout
N_DRAWS = 150  # random gain sets per kind (× 19 disturbance/initial-state rows each)
L_MAX = 30.0  # upper end of the l range [1/s]
# dt·L ≤ DT_FACTOR with L = k·max|h'|/ρ∞ + l + k_s ≥ max|∂ė/∂e| (so dt·k·π²/(4ρ∞) ≤ 0.2).
DT_FACTOR = 0.2
# Discretisation tolerance on max|ξ| − ζ2: one RK4 step's local error, (dt·L)⁵/5! for |ξ| ≤ 1.
# Errors cannot pile up at the boundary: there the exact field points inward by ≥ k_s ζ2.
XI_TOL = DT_FACTOR**5 / 120.0
ESCAPE_FACTOR = 1.3  # Δ = 1.3 × (the bound) for the escape rows
SHARP_OFFSET = 1e-2  # k_s = 0 rows start at ξ0 = ζ2 ± this to show ζ2 is sharp
# a k_s = 0 row started just inside ζ2 settles on the stable root ζ1 (rate k h'(ζ1)/ρ, over
# ≥ 40 time constants here): allowed distance of its final ξ from ζ1.
SETTLE_TOL = 1e-3
# Remark 3: besides the sampling interval dt of the first-return index, RK4's global error
# on the linear reaction-mode dynamics changes ln|ξ| by ≪ 1e-9 over the ≤ 5000 steps.
R3_RK4_TOL = 1e-9
N_SMALL = 400  # steps of the small batching/divergence rollouts (one shape: fewer compiles)
# vmapped vs single rollout: same ops per lane, only XLA's fusion/ordering may differ.
BATCH_TOL = 1e-12


def _invariant_set_ref(delta, k, kind):
    """(ζ1, ζ2): (24) for the sine; roots in [0, 1] of ¾(3x − 4x³ + x⁵) = Δ/k for the cubic."""
    c = np.asarray(delta, dtype=float) / np.asarray(k, dtype=float)
    if kind == "sine":
        ell = np.arcsin(4.0 * c / np.pi) / np.pi
        return ell, 1.0 - ell
    z = []
    for ci in np.atleast_1d(c):
        r = np.roots([0.75, 0.0, -3.0, 0.0, 2.25, -ci])
        r = np.sort(r[(np.abs(r.imag) < 1e-9) & (r.real >= 0) & (r.real <= 1)].real)
        assert r.size == 2
        z.append(r)
    z = np.array(z)
    return z[:, 0], z[:, 1]


def _gains(k, k_s, rho0, rho_inf, l):
    return law.Gains(*(jnp.asarray(np.asarray(x, dtype=float)) for x in (k, k_s, rho0, rho_inf, l)))


def _summary_fn(kind):
    """One jitted vmap of scalar.rollout returning per-row summaries (keeps memory small)."""

    def one(g, e0, d, dt):
        tr = scalar.rollout(g, e0, d, dt, kind)
        return jnp.max(jnp.abs(tr.xi)), tr.xi[-1], tr.diverged

    return jax.jit(jax.vmap(one))


# -------------------------------------------------------------------- Theorem 1

HOLDS = (1, 3, 10, 30, 100, 300, 1000, 10, 100)  # bounded_random hold lengths [steps]
TELEGRAPH = 2  # the last two of HOLDS are used as sign(·)·Δ telegraph signals


@jax.jit
def _unit_signals(key):
    """scalar.bounded_random(·, N_DRAWS·N_STEPS, 1, hold) for every hold, in one compile."""
    keys = jax.random.split(key, len(HOLDS))
    return jnp.stack(
        [
            scalar.bounded_random(kk, N_DRAWS * N_STEPS, 1.0, h)
            for kk, h in zip(keys, HOLDS, strict=True)
        ]
    )


def _theorem_batch(kind, seed):
    rng = np.random.default_rng(seed)
    n = N_DRAWS
    k = rng.uniform(0.1, 1.0, n)
    k_s = rng.uniform(0.5, 10.0, n)
    rho_inf = rng.uniform(1e-3, 1e-2, n)
    rho0 = rho_inf * rng.uniform(2.0, 20.0, n)
    dt = DT_FACTOR / (HPRIME_MAX[kind] * k / rho_inf + L_MAX + k_s)
    horizon = N_STEPS * dt
    # l ≥ 5/horizon so that ρ has decayed to within 19·e⁻⁵ρ∞ ≈ 0.13ρ∞ of ρ∞ by the end
    l_lo = np.maximum(1.0, 5.0 / horizon)
    assert np.all(l_lo < L_MAX) and all(N_STEPS % h == 0 for h in HOLDS)
    l = np.exp(rng.uniform(np.log(l_lo), np.log(L_MAX)))
    assert np.all(dt * k * np.pi**2 / (4 * rho_inf) <= DT_FACTOR)
    delta = rng.uniform(0.01, 0.99, n) * H_M[kind] * k
    z1, z2 = _invariant_set_ref(delta, k, kind)

    # disturbance families, each (n, N_STEPS), with the initial u = ξ0/ζ2 for each row
    t = np.arange(N_STEPS)[None, :] * dt[:, None]
    D = delta[:, None]
    fam, us = [], []
    for sign, u in ((1, 1.0), (-1, -1.0), (1, -1.0), (-1, 1.0)):  # constants ±Δ
        fam.append(np.broadcast_to(sign * D, (n, N_STEPS)))
        us.append(np.full(n, u))
    H = horizon[:, None]
    for sign in (1, -1):  # the paper's pulse, rescaled to the horizon, amplitude Δ
        fam.append(np.asarray(signals.pulse(t, sign * D, 0.3 * H, 0.4 * H, 100.0 / H)))
        us.append(rng.uniform(-1, 1, n))
    # bounded_random: one long unit-bound signal per hold, cut into rows (every hold divides
    # N_STEPS, so no level straddles two rows) and scaled by each row's Δ; the last
    # TELEGRAPH ones are turned into ±Δ telegraph signals.
    units = np.asarray(_unit_signals(jax.random.PRNGKey(seed))).reshape(len(HOLDS), n, N_STEPS)
    for i, unit in enumerate(units):
        fam.append(D * (np.sign(unit) if i >= len(HOLDS) - TELEGRAPH else unit))
        us.append(rng.uniform(-1, 1, n))
    n_fam = len(fam)
    d_thm = np.concatenate(fam)
    u = np.concatenate(us)
    idx = np.tile(np.arange(n), n_fam)
    e0_thm = z2[idx] * rho0[idx] * u

    # sharpness rows (k_s = 0, d = +Δ): ξ0 = ζ2 + offset must escape, ζ2 − offset must not
    d_sharp = np.concatenate([np.broadcast_to(D, (n, N_STEPS))] * 2)
    e0_sharp = np.concatenate([(z2 + SHARP_OFFSET) * rho0, (z2 - SHARP_OFFSET) * rho0])
    # escape rows from e0 = 0: (a) Δ = 1.3(h_M k + k_s ρ∞) for every draw; (b) Δ = 1.3 h_M k
    esc_a = ESCAPE_FACTOR * (H_M[kind] * k + k_s * rho_inf)
    esc_b = ESCAPE_FACTOR * H_M[kind] * k
    d_esc = np.concatenate(
        [
            np.broadcast_to(esc_a[:, None], (n, N_STEPS)),
            np.broadcast_to(esc_b[:, None], (n, N_STEPS)),
        ]
    )

    rows = np.concatenate([idx, np.tile(np.arange(n), 4)])
    k_s_rows = np.concatenate([k_s[idx], np.zeros(2 * n), k_s, k_s])
    g = _gains(k[rows], k_s_rows, rho0[rows], rho_inf[rows], l[rows])
    e0 = np.concatenate([e0_thm, e0_sharp, np.zeros(2 * n)])
    d = np.concatenate([d_thm, d_sharp, d_esc])
    assert np.all(np.abs(d_thm) <= D[idx])  # every Theorem-1 signal respects |d| ≤ Δ
    mx, last, div = _summary_fn(kind)(g, jnp.asarray(e0), jnp.asarray(d), jnp.asarray(dt[rows]))
    mx, last, div = np.asarray(mx), np.asarray(last), np.asarray(div)
    nt = n * n_fam
    return dict(
        n_thm=nt,
        mx_thm=mx[:nt],
        z2_thm=z2[idx],
        div=div,
        mx_up=mx[nt : nt + n],
        mx_dn=mx[nt + n : nt + 2 * n],
        last_dn=last[nt + n : nt + 2 * n],
        z1=z1,
        z2=z2,
        mx_esc_a=mx[nt + 2 * n : nt + 3 * n],
        mx_esc_b=mx[nt + 3 * n :],
        weak_ks=k_s * rho_inf <= 0.1 * H_M[kind] * k,
    )


@pytest.fixture(scope="module", params=law.KINDS)
def theorem(request):
    return request.param, _theorem_batch(request.param, seed=10 + law.KINDS.index(request.param))


def test_theorem1_invariance(theorem):
    """|d| ≤ Δ < h_M k and ξ(0) ∈ D0 ⇒ |ξ(t)| ≤ ζ2 for all t (Theorem 1, (22))."""
    kind, r = theorem
    assert r["n_thm"] >= 2000
    assert not np.any(r["div"])
    margin = r["mx_thm"] - r["z2_thm"]
    print(f"[{kind}] Theorem 1: {r['n_thm']} rollouts, worst max|xi| - zeta2 = {margin.max():.3e}")
    assert np.all(margin <= XI_TOL), margin.max()
    assert np.all(r["mx_thm"] < 1.0)  # nominal mode throughout (2)


def test_theorem1_zeta2_is_sharp(theorem):
    """With k_s = 0 and d = Δ, ζ2 is an unstable equilibrium: just outside escapes D."""
    kind, r = theorem
    assert np.all(r["mx_up"] > 1.0)
    assert np.all(r["mx_dn"] <= r["z2"] - SHARP_OFFSET + XI_TOL)
    assert np.all(np.abs(r["last_dn"] - r["z1"]) <= SETTLE_TOL)


def test_theorem1_escape_above_bound(theorem):
    """Constant Δ above the bound drives ξ out of D.

    For |ξ| ≤ 1, k h(ξ) + k_s ρ ξ ≤ h_M k + k_s ρ, so once ρ ≈ ρ∞ a constant Δ = 1.3(h_M k +
    k_s ρ∞) gives ξ̇ ≥ 0.3 h_M k/ρ > 0 on all of D: every draw escapes. The bare 1.3 h_M k
    (πk/4 · 1.3 for the sine) is only sufficient where k_s ρ∞ is small compared with
    0.3 h_M k (else a stable equilibrium k h(ξ) + k_s ρ∞ ξ = Δ exists inside D); it is
    asserted for the draws with k_s ρ∞ ≤ 0.1 h_M k.
    """
    kind, r = theorem
    esc_a = int(np.sum(r["mx_esc_a"] > 1.0))
    weak = r["weak_ks"]
    esc_b = int(np.sum(r["mx_esc_b"][weak] > 1.0))
    print(
        f"[{kind}] escape: {esc_a}/{N_DRAWS} (1.3(h_M k + k_s rho_inf)), "
        f"{esc_b}/{int(weak.sum())} (1.3 h_M k, k_s rho_inf <= 0.1 h_M k), "
        f"{int(np.sum(r['mx_esc_b'] > 1.0))}/{N_DRAWS} (1.3 h_M k, all draws)"
    )
    assert esc_a == N_DRAWS
    assert weak.sum() >= 10 and esc_b == weak.sum()


# --------------------------------------------------------------------- Remark 3


@pytest.mark.parametrize("kind", law.KINDS)
def test_remark3_return_time(kind):
    """After d vanishes at t_e in reaction mode, |ξ| returns below 1 after ln|ξ(t_e)|/k_s.

    Outside D, h = 0 and (16) with d = 0 is exactly ξ̇ = −k_s ξ (α cancels between ė and
    ρ̇), so the formula is exact; t_e is still taken late (α(t_e) ≤ 4e-3·k_s).
    """
    rng = np.random.default_rng(20 + law.KINDS.index(kind))
    n, n_steps = 200, 6000
    k = rng.uniform(0.2, 0.5, n)
    k_s = rng.uniform(2.0, 10.0, n)
    rho_inf = rng.uniform(5e-3, 1e-2, n)
    rho0 = rho_inf * rng.uniform(2.0, 20.0, n)
    l = rng.uniform(5.0, 30.0, n)
    dt = DT_FACTOR / (HPRIME_MAX[kind] * k / rho_inf + l + k_s)
    sign = rng.choice([-1.0, 1.0], n)
    big = sign * (1.5 * H_M[kind] * k + rng.uniform(2.0, 8.0, n) * k_s * rho_inf)
    n_e = np.ceil((12.0 / l + 1.0) / dt).astype(int)
    t_e = n_e * dt
    alpha_te = (
        l * (rho0 - rho_inf) * np.exp(-l * t_e) / ((rho0 - rho_inf) * np.exp(-l * t_e) + rho_inf)
    )
    assert np.all(alpha_te <= 4e-3 * k_s)
    steps = np.arange(n_steps)[None, :]
    d = np.where(steps < n_e[:, None], big[:, None], 0.0)

    def one(g, d_, dt_):
        return scalar.rollout(g, 0.0, d_, dt_, kind).xi

    xi = np.asarray(
        jax.jit(jax.vmap(one))(_gains(k, k_s, rho0, rho_inf, l), jnp.asarray(d), jnp.asarray(dt))
    )
    xi_te = xi[np.arange(n), n_e]
    assert np.all(np.abs(xi_te) > 1.5)  # pushed well into reaction mode
    assert np.all(np.sign(xi_te) == sign)
    inside = (np.abs(xi) < 1.0) & (np.arange(n_steps + 1)[None, :] > n_e[:, None])
    assert np.all(inside.any(axis=1))  # returned within the horizon
    j = np.argmax(inside, axis=1)
    t_sim = (j - n_e) * dt  # first sample back in D, measured from t_e
    t_formula = np.asarray(theorem1.remark3_return_time(jnp.asarray(xi_te), jnp.asarray(k_s)))
    t_paper = np.log(np.abs(xi_te)) / k_s  # Remark 3, written out
    np.testing.assert_allclose(t_formula, t_paper, rtol=1e-14)
    # the true crossing lies in (t_sim − dt, t_sim]
    slack = R3_RK4_TOL / k_s
    assert np.all(t_paper <= t_sim + slack)
    assert np.all(t_paper >= t_sim - dt - slack)
    err = np.abs(t_sim - t_paper)
    print(
        f"[{kind}] Remark 3: worst |t_sim - ln|xi(t_e)|/k_s| = {err.max():.3e} s "
        f"({(err / dt).max():.3f} dt); return times {t_paper.min():.3f}-{t_paper.max():.3f} s"
    )


def test_remark3_formula_zero_inside():
    assert float(theorem1.remark3_return_time(0.5, 2.0)) == 0.0
    assert float(theorem1.remark3_return_time(-math.e, 2.0)) == pytest.approx(0.5, rel=1e-15)


# ------------------------------------------------------- batching and recompilation


def _small_batch(m, seed):
    rng = np.random.default_rng(seed)
    return dict(
        k=rng.uniform(0.1, 1.0, m),
        k_s=rng.uniform(0.5, 10.0, m),
        rho_inf=(ri := rng.uniform(1e-3, 1e-2, m)),
        rho0=ri * rng.uniform(2, 20, m),
        l=rng.uniform(1.0, 30.0, m),
    )


@pytest.mark.parametrize("kind", law.KINDS)
def test_vmap_over_gains_equals_loop(kind):
    m, n = 4, N_SMALL
    p = _small_batch(m, 30)
    dt = DT_FACTOR / (HPRIME_MAX[kind] * p["k"] / p["rho_inf"] + L_MAX + p["k_s"])
    e0 = 0.5 * p["rho0"] * np.linspace(-1, 1, m)
    d = np.asarray(scalar.bounded_random(jax.random.PRNGKey(3), n, 0.5 * H_M[kind], 7))
    d = d[None, :] * p["k"][:, None]
    fields = ("k", "k_s", "rho0", "rho_inf", "l")
    g = _gains(*(p[f] for f in fields))
    batched = jax.vmap(lambda g_, e_, d_, dt_: scalar.rollout(g_, e_, d_, dt_, kind))(
        g, jnp.asarray(e0), jnp.asarray(d), jnp.asarray(dt)
    )
    for i in range(m):
        gi = law.Gains(*(float(p[f][i]) for f in fields))
        single = scalar.rollout(gi, float(e0[i]), jnp.asarray(d[i]), float(dt[i]), kind)
        for name in ("t", "e", "xi"):
            a, b = np.asarray(getattr(batched, name)[i]), np.asarray(getattr(single, name))
            np.testing.assert_allclose(a, b, rtol=BATCH_TOL, atol=0, err_msg=name)
        np.testing.assert_array_equal(np.asarray(batched.mode[i]), np.asarray(single.mode))
        assert bool(batched.diverged[i]) is False and bool(single.diverged) is False


def test_new_gain_values_do_not_recompile():
    """Counted with the jitted function's own cache: ``scalar._rollout._cache_size()``."""
    n = 777  # a length no other test uses, so the first call below must compile
    d = jnp.zeros(n)
    g1 = law.Gains(k=0.5, k_s=2.0, rho0=0.05, rho_inf=0.005, l=5.0)
    g2 = law.Gains(k=0.9, k_s=7.0, rho0=0.09, rho_inf=0.002, l=17.0)
    before = scalar._rollout._cache_size()
    a = scalar.rollout(g1, 0.01, d, 1e-4)
    after_first = scalar._rollout._cache_size()
    b = scalar.rollout(g2, -0.03, d + 0.1, 3e-4)
    c = scalar.rollout(g2._replace(k=jnp.asarray(0.3)), 0.02, 0.5 * d, 2e-4)
    after = scalar._rollout._cache_size()
    assert after_first == before + 1
    assert after == after_first, "new gain/e0/dt/d values recompiled scalar._rollout"
    assert not np.array_equal(np.asarray(a.e), np.asarray(b.e))
    assert np.isfinite(np.asarray(c.e)).all()


# ---------------------------------------------------------------------- bad input

_GOOD = dict(k=0.5, k_s=2.0, rho0=0.05, rho_inf=0.005, l=5.0)
BAD = [
    ("k", dict(k=0.0)),
    ("k", dict(k=-0.5)),
    ("k_s", dict(k_s=-1e-3)),
    ("rho_inf", dict(rho_inf=0.0)),
    ("rho_inf", dict(rho_inf=-0.01)),
    ("rho0", dict(rho0=0.005)),
    ("rho0", dict(rho0=0.004)),
    ("l", dict(l=0.0)),
    ("l", dict(l=-1.0)),
]


@pytest.mark.parametrize("kind", law.KINDS)
@pytest.mark.parametrize(("name", "bad"), BAD)
def test_rollout_rejects_bad_gains(kind, name, bad):
    d = jnp.zeros(10)
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        scalar.rollout(law.Gains(**{**_GOOD, **bad}), 0.0, d, 1e-3, kind)
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        law.validate_gains(law.Gains(**{**_GOOD, **bad}))


@pytest.mark.parametrize("kind", law.KINDS)
@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan")])
def test_rollout_rejects_bad_dt(kind, dt):
    with pytest.raises(ValueError, match=r"^dt\b"):
        scalar.rollout(law.Gains(**_GOOD), 0.0, jnp.zeros(10), dt, kind)


def test_rollout_rejects_bad_kind_method_shape():
    g = law.Gains(**_GOOD)
    with pytest.raises(ValueError, match="kind"):
        scalar.rollout(g, 0.0, jnp.zeros(10), 1e-3, "tanh")
    with pytest.raises(ValueError, match="method"):
        scalar.rollout(g, 0.0, jnp.zeros(10), 1e-3, "sine", "rk45")
    with pytest.raises(ValueError, match="shape"):
        scalar.rollout(g, 0.0, jnp.zeros((2, 10)), 1e-3)


@pytest.mark.parametrize("kind", law.KINDS)
def test_divergence_flag_and_isolation_in_batch(kind):
    n = N_SMALL
    bad = law.Gains(k=1e6, k_s=1e3, rho0=0.05, rho_inf=0.005, l=5.0)
    tr = scalar.rollout(bad, 0.01, jnp.zeros(n), 10.0, kind)
    assert bool(tr.diverged) is True
    assert not np.all(np.isfinite(np.asarray(tr.e)))
    # the same divergent row inside a batch of good rows
    p = _small_batch(3, 40)
    dt_good = DT_FACTOR / (HPRIME_MAX[kind] * p["k"] / p["rho_inf"] + L_MAX + p["k_s"])
    cols = {f: np.append(p[f], getattr(bad, f)) for f in ("k", "k_s", "rho0", "rho_inf", "l")}
    g = _gains(**cols)
    dts = np.append(dt_good, 10.0)
    e0 = np.array([0.3, -0.2, 0.1, 0.01]) * np.append(p["rho0"], 1.0)
    d = np.asarray(scalar.bounded_random(jax.random.PRNGKey(1), n, 0.05, 5))
    d = np.broadcast_to(d, (4, n))
    run = jax.vmap(lambda g_, e_, d_, dt_: scalar.rollout(g_, e_, d_, dt_, kind))
    mixed = run(g, jnp.asarray(e0), jnp.asarray(d), jnp.asarray(dts))
    # the same batch with the divergent row replaced by a copy of row 0
    swap = np.array([0, 1, 2, 0])
    clean = run(
        _gains(**{f: v[swap] for f, v in cols.items()}),
        jnp.asarray(e0[swap]),
        jnp.asarray(d[swap]),
        jnp.asarray(dts[swap]),
    )
    np.testing.assert_array_equal(np.asarray(mixed.diverged), [False, False, False, True])
    assert not np.any(np.asarray(clean.diverged))
    np.testing.assert_array_equal(np.asarray(mixed.e[:3]), np.asarray(clean.e[:3]))
    np.testing.assert_array_equal(np.asarray(mixed.xi[:3]), np.asarray(clean.xi[:3]))
    assert np.all(np.isfinite(np.asarray(mixed.e[:3])))
    for i in range(3):
        gi = law.Gains(*(float(cols[f][i]) for f in ("k", "k_s", "rho0", "rho_inf", "l")))
        single = scalar.rollout(gi, float(e0[i]), jnp.asarray(d[i]), float(dts[i]), kind)
        np.testing.assert_allclose(np.asarray(mixed.e[i]), np.asarray(single.e), rtol=BATCH_TOL)
