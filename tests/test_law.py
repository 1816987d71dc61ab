"""Tests of ``core.law``, ``core.theorem1`` against the paper (sec. 2, 2.2, Theorem 1, Remark 2).

Every reference value is computed here independently (numpy closed forms of (3), (6), (8),
(13), (24), the cubic's polynomial roots, central finite differences, jax autodiff of the
plain closed form) -- never from numbers produced by the function under test.
"""

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ppcr_jax.core import law, theorem1

# ------------------------------------------------------------------------- tolerances

# float64 rounding of sin/cos/polynomials of O(1) arguments (a few ulps of 1).
ULP_TOL = 1e-15
# central-difference step for O(1) functions of xi: balances truncation δ²·|f'''|/6 ≈ 4e-12
# against rounding ε·|f|/δ ≈ 2e-10.
FD_STEP = 1e-6
# |autodiff − central FD| for O(1) functions of xi: ~50× the rounding bound ε·|f|/FD_STEP.
FD_ATOL = 1e-8
# central-difference step relative to each argument's own scale (t: 1/l, e: ρ(t), gains: |g|).
FD_REL = 1e-6
# |autodiff − FD| bound relative to (|grad| + size of v_r's terms / arg scale): ~50× the
# rounding bound ε/FD_REL ≈ 2.2e-10 (truncation is FD_REL² ≈ 1e-12, negligible).
FD_RTOL = 1e-8
# closed form vs jax autodiff/jvp of the same mathematical function: rounding only.
AD_RTOL = 1e-12
# points closer than this to the kink |xi| = 1 are left out of FD checks (the FD stencil is
# FD_STEP·scale wide and a 1e-6 relative change of rho0/rho_inf moves xi by ~1e-6).
KINK_MARGIN = 1e-2
# dense-grid maximum of h vs h_M: grid spacing 3e-5, h quadratic at its max, |h''| < 10.
HMAX_GRID_TOL = 1e-6
# invariant-set roots: h(zeta) = Δ/k to within a few ulps (the brief asks for 1e-12).
ROOT_TOL = 1e-12
# np.roots vs bisection for the cubic's zeta: near Δ = h_M·k both roots sit where h is flat,
# so a root is only determined to ~sqrt(ε/|h''|) ≈ 1e-8; 1e-6 leaves margin.
CUBIC_ROOT_TOL = 1e-6
# subnormal-range slack for h(xi) <= c_h·xi when xi is tiny (e.g. 5e-324).
SUBNORMAL_SLACK = 1e-320

# ------------------------------------------------------- independent closed forms (paper)

XSTAR_CUBIC = float(
    # argmax of the cubic's h on (0, 1): root of h' = (3/4)(3 − 12x² + 5x⁴)
    next(
        r.real
        for r in np.roots([5.0, 0.0, -12.0, 0.0, 3.0])
        if abs(r.imag) < 1e-14 and 0 < r.real < 1
    )
)
H_M = {
    "sine": math.pi / 4.0,  # paper, after (13)
    "cubic": 0.75 * (3 * XSTAR_CUBIC - 4 * XSTAR_CUBIC**3 + XSTAR_CUBIC**5),
}
ARGMAX = {"sine": 0.5, "cubic": XSTAR_CUBIC}
# sup_{xi>0} h(xi)/xi = h'(0) (h concave on (0, 1)): π²/4 for (13), 9/4 for the cubic.
C_H = {"sine": math.pi**2 / 4.0, "cubic": 2.25}
# max_D |h'|: π²/4 (at 0 and ±1) for the sine; 3 (at ±1) for the cubic.
HPRIME_MAX = {"sine": math.pi**2 / 4.0, "cubic": 3.0}


def t_ref(x, kind):
    """T of (6) / the cubic, in numpy."""
    x = np.asarray(x, dtype=float)
    c = np.clip(x, -1.0, 1.0)
    return np.sin(0.5 * np.pi * c) if kind == "sine" else 0.5 * (3 * c - c**3)


def h_ref(x, kind):
    """h of (13) / the cubic, in numpy (0 on D^c (10))."""
    x = np.asarray(x, dtype=float)
    c = np.clip(x, -1.0, 1.0)
    val = (
        0.25 * np.pi * np.sin(np.pi * c) if kind == "sine" else 0.75 * (1 - c * c) * (3 * c - c**3)
    )
    return np.where(np.abs(x) < 1.0, val, 0.0)


def v_paper_sine(x):
    """V of (8)."""
    x = np.asarray(x, dtype=float)
    return np.where(np.abs(x) < 1.0, 0.5 * (1.0 - np.cos(np.pi * x)), 1.0)


def _grid():
    """200001 points on [−3, 3] plus the special points 0, ±1, ±(1 ± 1e-12)."""
    g = np.linspace(-3.0, 3.0, 200001)
    extra = np.array([0.0, 1.0, -1.0, 1 - 1e-12, 1 + 1e-12, -1 + 1e-12, -1 - 1e-12])
    return np.unique(np.concatenate([g, extra]))


GRID = _grid()
SPECIALS = np.array(
    [0.0, 1.0, -1.0, 1e300, -1e300, np.inf, -np.inf, 5e-324, -5e-324, 1.7976931348623157e308]
)

_FUNCS = ("transform", "transform_prime", "potential", "h", "h_dot")


def _eval(kind, x):
    """Values of T, T', V, h, h' and jax.grad of T, T', V, h at x (one jit per kind)."""
    return _EVAL[kind](jnp.asarray(x, dtype=jnp.float64))


def _make_eval(kind):
    def scalar(x):
        out = {f: getattr(law, f)(x, kind) for f in _FUNCS}
        for f in ("transform", "transform_prime", "potential", "h"):
            out["d_" + f] = jax.grad(lambda y, f=f: getattr(law, f)(y, kind))(x)
        return out

    def batched(x):
        return jax.vmap(scalar)(x) if x.ndim else scalar(x)

    return jax.jit(batched)


_EVAL = {kind: _make_eval(kind) for kind in law.KINDS}


@pytest.fixture(scope="module", params=law.KINDS)
def grid_vals(request):
    kind = request.param
    return kind, {k: np.asarray(v) for k, v in _eval(kind, GRID).items()}


# --------------------------------------------------------------- (4), (5), (6): T


def test_transform_mapping_eq4(grid_vals):
    kind, v = grid_vals
    T = v["transform"]
    assert np.all(T[GRID <= -1.0] == -1.0)
    assert np.all(T[GRID >= 1.0] == 1.0)
    inside = np.abs(GRID) <= 1.0
    assert np.all(np.abs(T[inside]) <= 1.0)
    np.testing.assert_allclose(T, t_ref(GRID, kind), rtol=0, atol=ULP_TOL)
    # non-decreasing everywhere, strictly increasing on D
    assert np.all(np.diff(T) >= 0.0)
    d_in = np.diff(T)[(GRID[:-1] > -1.0) & (GRID[1:] < 1.0)]
    assert np.all(d_in > 0.0)


def test_transform_properties_eq5(grid_vals):
    kind, v = grid_vals
    assert float(law.transform(0.0, kind)) == 0.0
    D = np.abs(GRID) < 1.0
    assert np.all(v["transform_prime"][D] > 0.0)
    assert np.all(v["transform_prime"][~D] == 0.0)
    # T' equals autodiff of T away from the kink
    away = np.abs(np.abs(GRID) - 1.0) > KINK_MARGIN
    np.testing.assert_allclose(
        v["transform_prime"][away], v["d_transform"][away], rtol=AD_RTOL, atol=ULP_TOL
    )
    # T'' by jax.grad of transform_prime: < 0 on (0, 1), > 0 on (−1, 0)
    Tpp = v["d_transform_prime"]
    pos = (GRID > 0.0) & (GRID < 1.0)
    neg = (GRID < 0.0) & (GRID > -1.0)
    assert np.all(Tpp[pos] < 0.0)
    assert np.all(Tpp[neg] > 0.0)
    # ... and by central differences of T' (stencil inside the open half-interval)
    xs = GRID[(np.abs(GRID) > 10 * FD_STEP) & (np.abs(GRID) < 1.0 - 10 * FD_STEP)][::50]
    tp = lambda x: np.asarray(_eval(kind, x)["transform_prime"])  # noqa: E731
    fd = (tp(xs + FD_STEP) - tp(xs - FD_STEP)) / (2 * FD_STEP)
    assert np.all(np.sign(fd) == -np.sign(xs))
    np.testing.assert_allclose(fd, np.asarray(_eval(kind, xs)["d_transform_prime"]), atol=FD_ATOL)


# --------------------------------------------------------------- (7)-(13): V and h


def test_potential_eq7_eq8(grid_vals):
    kind, v = grid_vals
    V = v["potential"]
    np.testing.assert_allclose(V, t_ref(GRID, kind) ** 2, rtol=0, atol=ULP_TOL)
    assert np.all((V >= 0.0) & (V <= 1.0))
    assert np.all(V[np.abs(GRID) >= 1.0] == 1.0)
    assert np.all(V[GRID != 0.0] > 0.0)  # positive definite
    if kind == "sine":
        np.testing.assert_allclose(V, v_paper_sine(GRID), rtol=0, atol=ULP_TOL)


def test_h_definition_eq9_eq13(grid_vals):
    kind, v = grid_vals
    hv = v["h"]
    np.testing.assert_allclose(hv, h_ref(GRID, kind), rtol=0, atol=ULP_TOL)
    np.testing.assert_allclose(hv, v["transform_prime"] * v["transform"], rtol=0, atol=ULP_TOL)
    away = np.abs(np.abs(GRID) - 1.0) > KINK_MARGIN
    np.testing.assert_allclose(hv[away], 0.5 * v["d_potential"][away], rtol=0, atol=ULP_TOL)
    np.testing.assert_allclose(v["h_dot"][away], v["d_h"][away], rtol=AD_RTOL, atol=ULP_TOL)


def test_h_zero_outside_eq10(grid_vals):
    _, v = grid_vals
    out = np.abs(GRID) >= 1.0
    assert np.all(v["h"][out] == 0.0)
    assert np.all(v["h_dot"][out] == 0.0)


def test_h_linear_bound_eq11(grid_vals):
    kind, v = grid_vals
    hv = v["h"]
    assert np.all(hv * GRID >= 0.0)  # first and third quadrant
    pos = GRID > 0.0
    ratio = hv[pos] / GRID[pos]
    c_h = ratio.max()
    assert np.isfinite(c_h) and c_h > 0.0
    # sup is h'(0) from the closed form, approached as xi → 0+ (smallest grid xi is 3e-5)
    assert c_h <= C_H[kind] * (1 + ULP_TOL * 10)
    assert c_h >= C_H[kind] * (1 - 1e-8)
    assert np.all(hv[pos] <= c_h * GRID[pos])
    neg = GRID < 0.0
    assert np.all(hv[neg] >= C_H[kind] * GRID[neg])  # odd counterpart


def test_h_bound_eq12(grid_vals):
    kind, v = grid_vals
    hv = v["h"]
    assert law.h_max(kind) == pytest.approx(H_M[kind], rel=ULP_TOL, abs=0)
    assert np.all(np.abs(hv) <= law.h_max(kind))
    assert abs(hv.max() - law.h_max(kind)) <= HMAX_GRID_TOL
    assert abs(hv.min() + law.h_max(kind)) <= HMAX_GRID_TOL
    assert abs(GRID[np.argmax(hv)] - ARGMAX[kind]) < 1e-4
    assert float(theorem1.bound(2.0, kind)) == pytest.approx(2.0 * H_M[kind], rel=ULP_TOL)


@pytest.mark.parametrize("kind", law.KINDS)
def test_potential_c1_at_boundary(kind):
    """V' → 0 from both sides of |xi| = 1 and at |xi| = 1 itself (V is C¹, (7))."""
    eps = 10.0 ** -np.arange(2, 13)
    for s in (1.0, -1.0):
        left = np.asarray(_eval(kind, s * (1.0 - eps))["d_potential"])
        right = np.asarray(_eval(kind, s * (1.0 + eps))["d_potential"])
        at = float(_eval(kind, s)["d_potential"])
        # V' = 2h and |h(1 − ε)| ≤ max|h'|·ε
        assert np.all(np.abs(left) <= 2 * HPRIME_MAX[kind] * eps * (1 + 1e-6) + ULP_TOL)
        assert np.all(np.diff(np.abs(left)) < 0)  # strictly shrinking as ε → 0
        assert np.all(right == 0.0)
        assert abs(at) <= ULP_TOL


@pytest.mark.parametrize("kind", law.KINDS)
def test_no_nan_or_inf_at_special_points(kind):
    v = {k: np.asarray(a) for k, a in _eval(kind, SPECIALS).items()}
    for name, a in v.items():
        assert np.all(np.isfinite(a)), (name, a)
    big = np.abs(SPECIALS) > 1.0
    assert np.all(v["transform"][big] == np.sign(SPECIALS[big]))
    assert np.all(v["potential"][big] == 1.0)
    assert np.all(v["h"][big] == 0.0)
    for name in ("d_transform", "d_potential", "d_h", "d_transform_prime"):
        assert np.all(v[name][big] == 0.0), name
    # and the scalar (unbatched) gradients at 0 and |xi| = 1 exactly
    for x in (0.0, 1.0, -1.0):
        for name, a in _eval(kind, x).items():
            assert np.isfinite(float(a)), (name, x)


@pytest.mark.parametrize("kind", law.KINDS)
@settings(max_examples=200, deadline=None)
@given(x=st.floats(allow_nan=False, allow_infinity=True, width=64))
def test_properties_random_inputs(kind, x):
    v = {k: float(a) for k, a in _eval(kind, x).items()}
    for name, a in v.items():
        assert math.isfinite(a), (name, x, a)
    T, V, hv = v["transform"], v["potential"], v["h"]
    assert -1.0 <= T <= 1.0
    assert T == pytest.approx(float(t_ref(x, kind)), abs=ULP_TOL)
    assert hv == pytest.approx(float(h_ref(x, kind)), abs=ULP_TOL)
    assert V == pytest.approx(T * T, abs=ULP_TOL)
    assert 0.0 <= V <= 1.0
    assert math.copysign(1.0, x) * hv >= 0.0  # h·xi ≥ 0 (0·inf-safe)
    assert abs(hv) <= H_M[kind] * (1 + ULP_TOL)
    if x <= -1.0:
        assert T == -1.0
    if x >= 1.0:
        assert T == 1.0
    if abs(x) >= 1.0:
        assert hv == 0.0 and V == 1.0 and v["transform_prime"] == 0.0
        assert abs(v["d_potential"]) <= ULP_TOL  # exactly 0 for |xi| > 1, cos(π/2) at ±1
    if abs(x) > 1.0:
        assert v["d_h"] == 0.0 and v["d_potential"] == 0.0 and v["d_transform"] == 0.0
    if abs(x) < 1.0:
        assert v["transform_prime"] > 0.0
    if x > 0.0:
        assert hv <= C_H[kind] * x * (1 + 10 * ULP_TOL) + SUBNORMAL_SLACK


# ------------------------------------------------------ gradients vs finite differences


@pytest.mark.parametrize("kind", law.KINDS)
def test_grad_h_and_v_match_central_fd(kind):
    xs = np.linspace(-2.5, 2.5, 4001)
    xs = xs[np.abs(np.abs(xs) - 1.0) > KINK_MARGIN]
    v = _eval(kind, xs)
    for f, d in (("h", "d_h"), ("potential", "d_potential"), ("transform", "d_transform")):
        fp = np.asarray(_eval(kind, xs + FD_STEP)[f])
        fm = np.asarray(_eval(kind, xs - FD_STEP)[f])
        fd = (fp - fm) / (2 * FD_STEP)
        np.testing.assert_allclose(np.asarray(v[d]), fd, rtol=0, atol=FD_ATOL, err_msg=f)


def _random_points(seed, n):
    """n random (t, e, ė, ṗ_d, p̈_d, gains) with xi away from the kink, as numpy arrays."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(0.1, 1.0, n)
    k_s = rng.uniform(0.5, 10.0, n)
    rho_inf = rng.uniform(1e-3, 1e-2, n)
    rho0 = rho_inf * rng.uniform(2.0, 20.0, n)
    l = rng.uniform(1.0, 30.0, n)
    t = rng.uniform(0.0, 5.0, n) / l  # from ρ0 down to ≈ ρ∞
    rho = (rho0 - rho_inf) * np.exp(-l * t) + rho_inf
    xi = rng.uniform(-1.5, 1.5, n)
    xi = np.where(np.abs(np.abs(xi) - 1) < 2 * KINK_MARGIN, 0.5 * xi, xi)
    e = xi * rho
    e_dot = rng.normal(0.0, 1.0, n) * k
    pd_dot = rng.normal(0.0, 0.1, n)
    pd_ddot = rng.normal(0.0, 1.0, n)
    return dict(
        t=t,
        e=e,
        e_dot=e_dot,
        pd_dot=pd_dot,
        pd_ddot=pd_ddot,
        rho=rho,
        k=k,
        k_s=k_s,
        rho0=rho0,
        rho_inf=rho_inf,
        l=l,
    )


_ARGS = ("t", "e", "k", "k_s", "rho0", "rho_inf", "l")


@pytest.mark.parametrize("kind", law.KINDS)
def test_grad_reference_velocity_matches_fd(kind):
    p = _random_points(1, 200)

    def vr(t, e, k, k_s, rho0, rho_inf, l, pd_dot):
        return law.reference_velocity(t, e, pd_dot, law.Gains(k, k_s, rho0, rho_inf, l), kind)

    grads = jax.jit(jax.vmap(jax.grad(vr, argnums=tuple(range(7)))))
    f = jax.jit(jax.vmap(vr))
    base = [jnp.asarray(p[a]) for a in _ARGS] + [jnp.asarray(p["pd_dot"])]
    ad = [np.asarray(g) for g in grads(*base)]
    alpha = np.asarray(law.alpha(p["t"], p["rho0"], p["rho_inf"], p["l"]))
    # magnitude of the terms of v_r (27), for the FD rounding allowance
    size = np.abs(p["pd_dot"]) + (alpha + p["k_s"]) * np.abs(p["e"]) + p["k"] * H_M[kind]
    scale = {"t": 1.0 / p["l"], "e": p["rho"]}
    for i, a in enumerate(_ARGS):
        s = scale.get(a, np.abs(p[a]))
        step = FD_REL * s
        plus, minus = list(base), list(base)
        plus[i] = base[i] + step
        minus[i] = base[i] - step
        fd = (np.asarray(f(*plus)) - np.asarray(f(*minus))) / (2 * step)
        err = np.abs(ad[i] - fd)
        allowed = FD_RTOL * (np.abs(ad[i]) + size / s)
        assert np.all(err <= allowed), (a, float(np.max(err / allowed)))


@pytest.mark.parametrize("kind", law.KINDS)
def test_reference_velocity_dot_matches_jvp(kind):
    p = _random_points(2, 200)
    g = law.Gains(*(jnp.asarray(p[a]) for a in ("k", "k_s", "rho0", "rho_inf", "l")))

    def both(t, e, e_dot, pd_dot, pd_ddot, gains):
        vr = lambda t_, e_, pd_: law.reference_velocity(t_, e_, pd_, gains, kind)  # noqa: E731
        _, tangent = jax.jvp(vr, (t, e, pd_dot), (jnp.ones_like(t), e_dot, pd_ddot))
        closed = law.reference_velocity_dot(t, e, e_dot, pd_ddot, gains, kind)
        return tangent, closed

    tangent, closed = jax.jit(jax.vmap(both))(
        *(jnp.asarray(p[a]) for a in ("t", "e", "e_dot", "pd_dot", "pd_ddot")), g
    )
    tangent, closed = np.asarray(tangent), np.asarray(closed)
    rho = p["rho"]
    xi_dot = np.abs(p["e_dot"]) / rho + p["l"] * np.abs(p["e"]) / rho
    size = (
        np.abs(p["pd_ddot"])
        + p["l"] ** 2 * np.abs(p["e"])
        + (p["l"] + p["k_s"]) * np.abs(p["e_dot"])
        + p["k"] * HPRIME_MAX[kind] * xi_dot
    )
    assert np.all(np.abs(tangent - closed) <= AD_RTOL * size)


def test_performance_alpha_against_autodiff():
    p = _random_points(3, 200)
    t = np.concatenate([p["t"], np.zeros(10)])
    r0, ri, l = (np.concatenate([p[a], p[a][:10]]) for a in ("rho0", "rho_inf", "l"))
    rho_np = (r0 - ri) * np.exp(-l * t) + ri  # (3)
    np.testing.assert_allclose(np.asarray(law.performance(t, r0, ri, l)), rho_np, rtol=AD_RTOL)
    np.testing.assert_allclose(np.asarray(law.performance(0.0, r0, ri, l)), r0, rtol=AD_RTOL)

    perf = lambda t_, a, b, c: law.performance(t_, a, b, c)  # noqa: E731
    d1 = jax.vmap(jax.grad(perf))
    d2 = jax.vmap(jax.grad(jax.grad(perf)))
    alpha_ad = lambda t_, a, b, c: -jax.grad(perf)(t_, a, b, c) / perf(t_, a, b, c)  # noqa: E731
    da = jax.vmap(jax.grad(alpha_ad))
    args = tuple(jnp.asarray(x) for x in (t, r0, ri, l))
    np.testing.assert_allclose(law.performance_dot(*args), d1(*args), rtol=AD_RTOL)
    np.testing.assert_allclose(law.performance_ddot(*args), d2(*args), rtol=AD_RTOL)
    a = np.asarray(law.alpha(*args))
    np.testing.assert_allclose(a, jax.vmap(alpha_ad)(*args), rtol=AD_RTOL)
    np.testing.assert_allclose(law.alpha_dot(*args), da(*args), rtol=AD_RTOL)
    # paper, after (14): 0 < α(t) ≤ α(0) < l, strictly decreasing
    a0 = np.asarray(law.alpha(0.0, r0, ri, l))
    assert np.all((a > 0) & (a <= a0 * (1 + AD_RTOL)) & (a0 < l))
    assert np.all(np.asarray(law.alpha_dot(*args)) < 0)


# ------------------------------------------------------------ Theorem 1 / Remark 2 sets


def _cubic_roots(c):
    """Roots in [0, 1] of (3/4)(3x − 4x³ + x⁵) = c via numpy's polynomial root finder."""
    r = np.roots([0.75, 0.0, -3.0, 0.0, 2.25, -c])
    r = np.sort(r[(np.abs(r.imag) < 1e-9) & (r.real >= -1e-12) & (r.real <= 1 + 1e-12)].real)
    assert r.size == 2, r
    return r


@pytest.mark.parametrize("kind", law.KINDS)
def test_invariant_set_closed_form_eq24(kind):
    rng = np.random.default_rng(4)
    k = rng.uniform(0.1, 5.0, 300)
    delta = rng.uniform(0.0, 0.99, 300) * H_M[kind] * k
    delta[:3] = [0.0, 1e-9 * k[1], 0.999999 * H_M[kind] * k[2]]
    z1, z2 = theorem1.invariant_set(delta, k, kind)
    z1, z2 = np.asarray(z1), np.asarray(z2)
    c = delta / k
    if kind == "sine":
        s = 4 * delta / (np.pi * k)
        ell = np.arcsin(s) / np.pi  # (24)
        tol = ULP_TOL / np.sqrt(1.0 - s * s)  # arcsin' = 1/√(1 − s²) amplifies rounding
        assert np.all(np.abs(z1 - ell) <= tol)
        assert np.all(np.abs(z2 - (1.0 - ell)) <= tol)
    else:
        ref = np.array([_cubic_roots(ci) if ci > 0 else (0.0, 1.0) for ci in c])
        np.testing.assert_allclose(z1, ref[:, 0], rtol=0, atol=CUBIC_ROOT_TOL)
        np.testing.assert_allclose(z2, ref[:, 1], rtol=0, atol=CUBIC_ROOT_TOL)
    hz1 = h_ref(z1, kind)
    hz2 = np.where(z2 < 1.0, h_ref(z2, kind), 0.0)
    np.testing.assert_allclose(hz1, c, rtol=0, atol=ROOT_TOL)
    np.testing.assert_allclose(hz2, c, rtol=0, atol=ROOT_TOL)
    np.testing.assert_allclose(np.asarray(law.h(z1, kind)), c, rtol=0, atol=ROOT_TOL)
    np.testing.assert_allclose(np.asarray(law.h(z2, kind)), c, rtol=0, atol=ROOT_TOL)
    pos = delta > 0
    assert np.all((z1[pos] < ARGMAX[kind]) & (ARGMAX[kind] < z2[pos]) & (z2[pos] < 1.0))
    assert z1[0] == 0.0 and z2[0] == 1.0


@pytest.mark.parametrize("kind", law.KINDS)
def test_remark2_rho0_min(kind):
    rng = np.random.default_rng(5)
    k = rng.uniform(0.1, 2.0, 50)
    delta = rng.uniform(0.01, 0.99, 50) * H_M[kind] * k
    e0 = rng.normal(0.0, 0.05, 50)
    if kind == "sine":
        z2 = 1.0 - np.arcsin(4 * delta / (np.pi * k)) / np.pi
    else:
        z2 = np.array([_cubic_roots(ci)[1] for ci in delta / k])
    got = np.asarray(theorem1.remark2_rho0_min(e0, delta, k, kind))
    np.testing.assert_allclose(got, np.abs(e0) / z2, rtol=1e-7)


# ----------------------------------------------------------------------- bad input


_GOOD = dict(k=0.5, k_s=2.0, rho0=0.05, rho_inf=0.005, l=5.0)
BAD_GAINS = [
    ("k", dict(k=0.0)),
    ("k", dict(k=-1.0)),
    ("k_s", dict(k_s=-0.1)),
    ("rho_inf", dict(rho_inf=0.0)),
    ("rho_inf", dict(rho_inf=-1e-3)),
    ("rho0", dict(rho0=0.005)),
    ("rho0", dict(rho0=0.001)),
    ("l", dict(l=0.0)),
    ("l", dict(l=-2.0)),
]


@pytest.mark.parametrize(("name", "bad"), BAD_GAINS)
def test_validate_gains_names_parameter(name, bad):
    law.validate_gains(law.Gains(**_GOOD))  # the good set passes
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        law.validate_gains(law.Gains(**{**_GOOD, **bad}))
    # array leaves: one bad entry is enough
    leaves = {f: np.full(3, v) for f, v in _GOOD.items()}
    leaves[name] = leaves[name].copy()
    leaves[name][1] = next(iter(bad.values()))
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        law.validate_gains(law.Gains(**leaves))


_NUM = re.compile(r"[-+]?\d+\.?\d*(?:[eE][-+]?\d+)?")


@pytest.mark.parametrize("kind", law.KINDS)
@pytest.mark.parametrize("factor", [1.0, 1.3, 7.0])
def test_invariant_set_rejects_delta_at_or_above_bound(kind, factor):
    k = 0.7
    bound = H_M[kind] * k
    delta = factor * bound if factor != 1.0 else float(law.h_max(kind) * k)
    with pytest.raises(ValueError) as exc:
        theorem1.invariant_set(delta, k, kind)
    msg = str(exc.value)
    assert str(delta) in msg
    nums = [float(s) for s in _NUM.findall(msg)]
    assert any(abs(x - bound) <= ULP_TOL * 10 for x in nums), msg
    with pytest.raises(ValueError, match="k must be > 0"):
        theorem1.invariant_set(0.1, 0.0, kind)
    with pytest.raises(ValueError, match="delta must be >= 0"):
        theorem1.invariant_set(-0.1, 1.0, kind)
    with pytest.raises(ValueError, match="kind"):
        theorem1.invariant_set(0.1, 1.0, "tanh")
