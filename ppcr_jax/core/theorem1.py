"""Theorem 1, Remarks 2-3 and the discretisation limits: the paper's guarantees as host-side
algebra (numpy; ``remark3_return_time`` is jnp so it can sit inside a rollout).

Symbols: h_M = max |h| (12); Δ the disturbance bound; ζ1 < ζ2 the roots of h(|ξ|) = Δ/k
(17)-(24); D0 = {|ξ| ≤ ζ2} the invariant set.

Discretisation (not in the paper, but what a sampled controller must respect):
- outer loop: inside the funnel the slope of v_r in e is k·h'(0)/ρ = k·π²/(4ρ) for the sine,
  largest at ρ = ρ∞; explicit Euler at the control period dt resolves it while
  r = k·π²·dt/(4ρ∞) (``discretisation_ratio``) stays well below 2; we require
  r ≤ ``DISCRETISATION_LIMIT`` = 1 (a factor-2 margin, so the loop does not ring).
- inner loop: the torque −K_v s_q is computed from the velocity at the start of the period,
  so the joint-velocity loop is explicit in K_v: dt·λ_max(M⁻¹K_v) ≤ ``INNER_LOOP_LIMIT``
  (``inner_loop_ratio``), or the arm chatters and diverges.

Rotation axes (issue 28, task "pose"): the task error dynamics ė = ν_r + J s_q (s_q = q̇ − q̇_r)
carry the disturbance d = J s_q; under a constant external wrench w = [F; τ] at the site the
inner loop M ṡ_q + (C + K_v) s_q = Jᵀw settles at s_q = K_v⁻¹Jᵀw (the paper's (38)-(40)),
so Δ ≈ |J K_v⁻¹ Jᵀ w| per axis (``wrench_disturbance``). For a torque τ·a about the hand
(w = [0; τ·a]) its rotation rows are Δ_rot = τ·|J_r K_v⁻¹ J_rᵀ a| [rad/s]
(``torque_disturbance``; ė_o = J_l(e_o)⁻¹ J_r s_q and J_l = I at e_o = 0), and Theorem 1
holds on every rotation axis while Δ_rot,i < h_M·k_rot,i: τ < τ_bound
(``torque_bound``, the torque analogue of the force threshold bound). All four are pure jnp
and differentiable in (J, K_v, gains).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .law import _H_ARGMAX, _check_kind, h, h_max

__all__ = [
    "DISCRETISATION_LIMIT",
    "INNER_LOOP_LIMIT",
    "bound",
    "check_discretisation",
    "check_inner_loop",
    "delay_limits",
    "discretisation_ratio",
    "inner_loop_limit_delayed",
    "inner_loop_ratio",
    "invariant_set",
    "remark2_rho0_min",
    "remark3_return_time",
    "sampled_loop_limits",
    "torque_bound",
    "torque_bounds",
    "torque_disturbance",
    "wrench_disturbance",
]

# Largest admissible k·π²·dt/(4ρ∞): explicit Euler on the outer loop's slope kπ²/(4ρ) is
# stable below 2; a factor-2 margin so the discrete loop does not ring.
DISCRETISATION_LIMIT = 1.0
# Largest admissible dt·λ_max(M⁻¹K_v): explicit Euler on the inner loop's rate is stable
# below 2; the same factor-2 margin (measured on arm3 at 1 kHz: K_v = 25·I chatters,
# K_v ≥ 60·I diverges, K_v = 15·I — the paper's — has r ≈ 0.8).
INNER_LOOP_LIMIT = 1.0


def bound(k, kind: str = "sine"):
    """Theorem 1's disturbance bound h_M·k (17) (= πk/4 for the sine) [units of d]."""
    return h_max(kind) * k


def _bisect(f, lo, hi, iters=80):
    """Fixed-iteration bisection for a sign change of f on [lo, hi] (f(lo) < 0 < f(hi))."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        lo = np.where(fm < 0, mid, lo)
        hi = np.where(fm < 0, hi, mid)
    return 0.5 * (lo + hi)


def invariant_set(delta, k, kind: str = "sine"):
    """Roots ζ1 < ζ2 of h(|ξ|) = Δ/k (Theorem 1); D0 = {|ξ| ≤ ζ2} (22).

    For the sine, closed form (23)-(24): ζ2 = 1 − ℓ, ζ1 = ℓ, ℓ = arcsin(4Δ/(πk))/π.
    For other kinds, bisection of h on [0, x*] and [x*, 1] (x* = argmax h) to ~1e-15.

    Args:
      delta: disturbance bound Δ ≥ 0 [units of d], scalar or array (host values).
      k: gain k > 0, broadcastable with ``delta``.
    Returns:
      (zeta1, zeta2): numpy arrays (0-d for scalar inputs) with 0 ≤ ζ1 < ζ2 ≤ 1.
    Raises:
      ValueError: k ≤ 0, Δ < 0, or Δ ≥ h_M·k (no invariant set), naming both numbers.
    """
    _check_kind(kind)
    delta = np.asarray(delta, dtype=float)
    k = np.asarray(k, dtype=float)
    if np.any(~(k > 0)):
        raise ValueError(f"k must be > 0, got k = {k}")
    if np.any(~(delta >= 0)):
        raise ValueError(f"delta must be >= 0, got delta = {delta}")
    hk = h_max(kind) * k
    if np.any(delta >= hk):
        raise ValueError(
            f"Theorem 1 needs delta < h_M*k: delta = {delta} >= h_M*k = {hk} "
            f"(h_M = {h_max(kind):.6g} for kind={kind!r}, k = {k}); no invariant set exists"
        )
    c = delta / k
    if kind == "sine":
        ell = np.arcsin(4.0 * c / np.pi) / np.pi
        return ell, 1.0 - ell
    xs = _H_ARGMAX[kind]
    hn = lambda x: np.asarray(h(jnp.asarray(x, dtype=jnp.float64), kind), dtype=float)  # noqa: E731
    lo0, hi0 = np.zeros_like(c), np.full_like(c, xs)
    z1 = _bisect(lambda x: hn(x) - c, lo0, hi0)
    z2 = _bisect(lambda x: c - hn(x), np.full_like(c, xs), np.ones_like(c))
    z1 = np.where(c == 0, 0.0, z1)
    z2 = np.where(c == 0, 1.0, z2)
    return z1, z2


def remark2_rho0_min(e0, delta, k, kind: str = "sine"):
    """Remark 2: smallest admissible ρ0 = |e(0)|/ζ2 so that ξ(0) ∈ D0 [m]."""
    _, z2 = invariant_set(delta, k, kind)
    return np.abs(np.asarray(e0, dtype=float)) / z2


def remark3_return_time(xi_te, k_s):
    """Remark 3: time to return to |ξ| < 1 after the disturbance vanishes at t_e [s].

    Outside D the unforced loop is ξ̇ = −k_s ξ, so |ξ(t)| = |ξ(t_e)| e^{−k_s (t − t_e)}
    reaches 1 after ln|ξ(t_e)|/k_s. Zero if already nominal (|ξ(t_e)| < 1).
    """
    a = jnp.abs(xi_te)
    return jnp.where(a > 1.0, jnp.log(jnp.maximum(a, 1.0)) / k_s, 0.0)


def discretisation_ratio(k, rho_inf, dt, kind: str = "sine"):
    """r = k·h'(0)·dt/ρ∞ — for the sine k·π²·dt/(4ρ∞) — the outer loop's step ratio.

    Args: k [m/s], rho_inf [m], dt [s] (broadcast; numpy or jnp arrays).
    Returns: r (broadcast shape) [–]; admissible while r ≤ ``DISCRETISATION_LIMIT``.
    """
    return k * _h_slope0(kind) * dt / rho_inf


def _h_slope0(kind: str) -> float:
    """h'(0): π²/4 for the sine, 9/4 for the cubic."""
    return {"sine": np.pi**2 / 4.0, "cubic": 2.25}[_check_kind(kind)]


def check_discretisation(k, rho_inf, dt, limit: float = DISCRETISATION_LIMIT) -> None:
    """Refuse a control period too coarse for the funnel.

    Raises ``ValueError`` saying which dt would do when r = k·π²·dt/(4ρ∞) > ``limit``
    anywhere. Host-side; k, rho_inf broadcast.
    """
    k = np.asarray(k, dtype=float)
    rho_inf = np.asarray(rho_inf, dtype=float)
    r = np.asarray(discretisation_ratio(k, rho_inf, dt))
    if np.any(r > limit):
        worst = np.unravel_index(np.argmax(r), r.shape) if r.ndim else ()
        kw = np.broadcast_to(k, r.shape)[worst]
        rw = np.broadcast_to(rho_inf, r.shape)[worst]
        dt_ok = limit * dt / float(discretisation_ratio(kw, rw, dt))
        raise ValueError(
            f"dt = {dt:g} s is too coarse for k = {kw:g}, rho_inf = {rw:g}: "
            f"k*pi^2*dt/(4*rho_inf) = {np.max(r):.3g} > {limit:g}; "
            f"use dt <= {dt_ok:.3g} s (or physics substeps / a larger rho_inf)"
        )


def inner_loop_ratio(kv, M, dt):
    """r = dt·λ_max(M⁻¹K_v), the inner loop's step ratio (K_v = diag(kv)).

    Args: kv (nv,) [N·m·s/rad]; M (..., nv, nv) joint-space inertia at one or more
    configurations (e.g. along the task) [kg·m², kg]; dt [s].
    Returns: r [–], the worst over the leading axes of M; admissible while
    r ≤ ``INNER_LOOP_LIMIT``.
    """
    kv = np.asarray(kv, dtype=float)
    M = np.asarray(M, dtype=float)
    s = np.sqrt(kv)
    # λ(M⁻¹K) = λ(K^½ M⁻¹ K^½): symmetric, so eigvalsh.
    A = s[:, None] * np.linalg.inv(M) * s[None, :]
    return float(dt * np.max(np.linalg.eigvalsh(0.5 * (A + np.swapaxes(A, -1, -2)))))


def inner_loop_limit_delayed(delay: int) -> float:
    """The largest stable inner-loop ratio r with the torque applied ``delay`` control
    periods late: s_{i+1} = s_i − r·s_{i−d} is stable iff r < 2 sin(π/(2(2d + 1)))
    (2 for d = 0, 1 for d = 1, 0.618 for d = 2; the roots of z^{d+1} − z^d + r reach the
    unit circle there). Tested against ``numpy.roots``."""
    d = int(delay)
    if d < 0:
        raise ValueError(f"delay must be >= 0 control periods, got delay = {delay}")
    return float(2.0 * np.sin(np.pi / (2.0 * (2 * d + 1))))


def delay_limits(max_delay: int = 0) -> tuple[float, float]:
    """(discretisation limit, inner-loop limit) for a loop whose torque arrives up to
    ``max_delay`` control periods late: the delay-free limits (``DISCRETISATION_LIMIT``,
    ``INNER_LOOP_LIMIT``, each half of the explicit step's stability limit 2) scaled by the
    delayed loop's stability limit 2 sin(π/(2(2d + 1))) over 2
    (``inner_loop_limit_delayed``): the same factor-2 margin (d = 1: 0.5, d = 2: 0.309)."""
    r = inner_loop_limit_delayed(max_delay) / inner_loop_limit_delayed(0)
    return float(DISCRETISATION_LIMIT) * r, float(INNER_LOOP_LIMIT) * r


def sampled_loop_limits(k, rho_inf, kv, M, dt, max_delay: int = 0, kind: str = "sine") -> dict:
    """Both sampled-loop ratios of gains against their limits for a delay of up to
    ``max_delay`` control periods (``delay_limits``), as a JSON-ready dict.

    Args: k [m/s], rho_inf [m] (scalars); kv (nv,) [N·m·s/rad]; M (..., nv, nv) [kg·m²]
    (the worst over its leading axes is taken); dt [s]; max_delay [periods].
    Returns: {"max_delay", "discretisation_ratio", "discretisation_limit",
    "inner_loop_ratio", "inner_loop_limit", "within"} (ratios [–]; ``within``: both ratios
    at or below their limits).
    """
    disc_lim, inner_lim = delay_limits(max_delay)
    r_d = float(discretisation_ratio(float(k), float(rho_inf), float(dt), kind))
    r_i = inner_loop_ratio(kv, M, dt)
    return {
        "max_delay": int(max_delay),
        "discretisation_ratio": r_d,
        "discretisation_limit": disc_lim,
        "inner_loop_ratio": r_i,
        "inner_loop_limit": inner_lim,
        "within": bool(r_d <= disc_lim and r_i <= inner_lim),
    }


def check_inner_loop(kv, M, dt, limit: float = INNER_LOOP_LIMIT) -> None:
    """Refuse a K_v whose explicit inner loop diverges at the control period dt.

    Raises ``ValueError`` naming the largest admissible scale of ``kv`` (r is linear in
    K_v, so kv·limit/r is the K_v that works).
    """
    r = inner_loop_ratio(kv, M, dt)
    if r > limit:
        kv = np.asarray(kv, dtype=float)
        ok = kv * limit / r
        raise ValueError(
            f"K_v = diag({np.array2string(kv, precision=4, separator=', ')}) N m s/rad is too "
            f"stiff for dt = {dt:g} s: dt*lambda_max(M^-1 K_v) = {r:.3g} > {limit:g}, so "
            f"the explicit inner loop diverges; use K_v <= "
            f"{np.array2string(ok, precision=4, separator=', ')} (a scale <= "
            f"{limit / r:.3g} times this one) or a smaller dt"
        )


def wrench_disturbance(J, kv, wrench):
    """Δ = J K_v⁻¹ Jᵀ w (6,): the steady-state task disturbance d = J s_q of a wrench at the site.

    Args: J (6, nv) [J_p; J_r] (rows [m/rad; –]); kv (nv,) the diagonal of K_v
    [N·m·s/rad]; wrench w = [F; τ] (6,) [N; N·m].
    Returns: (6,) [m/s; rad/s] — position rows ṗ, rotation rows ω of the disturbance.
    """
    return jnp.matmul(J, jnp.matmul(jnp.swapaxes(J, -1, -2), wrench) / kv)


def torque_disturbance(Jr, kv, axis):
    """δ_rot = J_r K_v⁻¹ J_rᵀ a (3,) [rad/s per N·m]: Δ_rot of a unit torque about unit ``axis``.

    Args: Jr (3, nv) the rotational Jacobian of the site [–]; kv (nv,) [N·m·s/rad];
    axis (3,) unit, world frame. The torque τ·a gives Δ_rot = τ·|δ_rot| per rotation axis.
    """
    return jnp.matmul(Jr, jnp.matmul(jnp.swapaxes(Jr, -1, -2), axis) / kv)


def _ks_capacity(k, k_s, rho_inf, kind: str):
    """The largest disturbance an axis absorbs: h_M·k (17), or with k_s, ρ∞ given the bound
    that keeps the −k_s·ξ term of (16), k·b(k_s·ρ∞/k) with b(a) = max_ζ∈[0,1] h(ζ) + a·ζ
    (sine: ζ* = arccos(−4a/π²)/π, clipped a hair inside [−1, 1]; never below h_M·k)."""
    if k_s is None:
        return h_max(kind) * k
    if _check_kind(kind) != "sine":
        raise ValueError(f"the k_s form of the bound is for the sine only, got kind={kind!r}")
    a = k_s * rho_inf / k
    z = jnp.arccos(jnp.clip(-4.0 * a / jnp.pi**2, -1.0 + 1e-9, 1.0)) / jnp.pi
    return k * (h(z, kind) + a * z)


def torque_bounds(Jr, kv, axis, k, k_s=None, rho_inf=None, kind: str = "sine"):
    """Theorem 1 per rotation axis i: τ_i = cap_i / |δ_rot,i| (3,) [N·m], the torque about
    ``axis`` at which Δ_rot,i reaches the axis's capacity (h_M·k_i = πk_i/4 for the sine; with
    ``k_s`` and ``rho_inf``: k·b(k_s·ρ∞/k), see ``_ks_capacity``); inf where δ_rot,i = 0.

    Args: Jr (3, nv); kv (nv,) [N·m·s/rad]; axis (3,) unit (world frame); k [rad/s],
    k_s [1/s], rho_inf [rad] of the rotation gains (scalars or (3,)).
    """
    d = jnp.abs(torque_disturbance(Jr, kv, axis))
    cap = _ks_capacity(k, k_s, rho_inf, kind) * jnp.ones_like(d)
    pos = d > 0
    return jnp.where(pos, cap / jnp.where(pos, d, 1.0), jnp.inf)


def torque_bound(Jr, kv, axis, k, k_s=None, rho_inf=None, kind: str = "sine"):
    """τ_bound = min_i ``torque_bounds`` () [N·m]: below it every rotation axis has Theorem 1's
    invariant set (|ξ_i| ≤ ζ2 < 1) under a torque about unit ``axis``."""
    return jnp.min(torque_bounds(Jr, kv, axis, k, k_s, rho_inf, kind))
