"""Remark 5's post-impact strategy, driven by the law's own mode signal.

The paper's law is designed for a brief impact; if the contact persists, the desired
position keeps advancing and the contact force keeps rising even at low stiffness
(Remark 5: a post-impact strategy that abandons the desired trajectory is mandatory). The
law already has a contact detector: leaving the funnel (max_i |ξ_i| ≥ 1) is its reaction
mode, and the tuned threshold is the force that triggers it. The strategies
(``Config.strategy``, a program option):

  none     the paper's law: p_d(t) = quintic(t) (the default; this module is not used).
  stop     once the contact has persisted ``t_p`` (below), the path's time
           scaling σ = dτ/dt ramps from 1 to 0 over ``t_s`` with the quintic smoothstep
           S(u) = 10u³ − 15u⁴ + 6u⁵, so p_d, ṗ_d and p̈_d stay continuous and the
           feed-forward bounded: p_d = quintic(τ), ṗ_d = quintic′(τ)·σ,
           p̈_d = quintic″(τ)·σ² + quintic′(τ)·σ̇.
  retract  stop, then p_d moves back along the path's direction û = (p_f − p_0)/‖p_f − p_0‖
           by ``d_r`` over ``t_r`` (the same smoothstep): p_d −= d_r·S((t − t_stop −
           t_s)/t_r)·û.

Resumption (both): once the stop (and the retraction) is complete and the nominal mode
has held ``t_n`` without a break, σ ramps back to 1 over ``t_s`` and the retraction back
to 0 over ``t_r``; ``t_n = inf`` (the default) never resumes. One cycle: after a
resumption the timer does not re-arm (a second persistent contact is not handled).

Closed forms (u_s = (t − t_stop)/t_s, u_r = (t − t_resume)/t_s, each clipped to [0, 1]
inside S; A(u) = ∫₀ᵘ S = 5u⁴/2 − 3u⁵ + u⁶ on [0, 1] and u − ½ beyond):
τ = t − t_s·A(u_s) + t_s·A(u_r), σ = 1 − S(u_s) + S(u_r). Before a trigger (t_stop = ∞)
``desired`` selects the paper's quintic(t) itself, so a strategy that never triggers
gives the arithmetic of ``none`` exactly: bit for bit when XLA emits no fused
multiply-adds (``--xla_cpu_max_isa=SSE4_2``); with FMA, XLA contracts a·b + c
differently in the two programs and the rollouts differ by round-off (measured on arm3:
≤ 4e-11 relative in u, 1.5e-11 in the apparent stiffness) — tests/test_strategy.py.

The timer: a persistent contact is the reaction mode with an error that does not recede.
The timer counts consecutive control periods in reaction mode (max_i |ξ_i| ≥ 1) whose
‖e‖ is not smaller than the previous period's; the count × dt ≥ t_p − dt/2 triggers
(t_p = 0.2 s at dt = 1 ms: after exactly 200 periods), and the stop starts at the next
period. Why not the reaction mode alone: after a brief impact the law stays in reaction
mode while e decays at the slow compliant rate (k_s + α), 0.7-1.0 s after arm3's 0.1 s
pulses of 15-60 N, but e recedes from the moment the push ends; while a contact persists
and the path advances, ‖e‖ grows every period (measured on arm3's 0.1 s pulses of
11-150 N: the longest such run is 0.056-0.127 s, the arm's inertia carrying e past the
pulse's end; hence the default t_p = 0.2 s). A contact that holds an arm already at
rest (‖e‖ constant) does not trigger it: the strategy is for a path that goes on.

Differentiable: t_s, d_r, t_r through the smooth profiles (for a fixed trigger instant);
not t_p and t_n (they move an integer count: the rollout is piecewise
constant in them — tune them on a grid).

Every function is unbatched and pure ``jax.numpy``. Units: s, m.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..names import STRATEGIES
from .quintic import quintic

__all__ = [
    "DEFAULTS",
    "STRATEGIES",
    "Strategy",
    "StrategyState",
    "default",
    "desired",
    "init",
    "update",
    "validate",
]

# The strategies' names are written once, in ``ppcr_jax.names``.


class Strategy(NamedTuple):
    """The strategy's ``Params`` leaves (each (), float).

    t_p [s]: how long a contact persists before the stop (> 0; see the timer above);
    t_s [s]: the stop's ramp (> 0); d_r [m]: retraction distance along the path back
    (≥ 0; ``retract`` only); t_r [s]: the retraction's duration (> 0); t_n [s]:
    nominal-mode time before resuming (> 0; inf: never).
    """

    t_p: jax.Array
    t_s: jax.Array
    d_r: jax.Array
    t_r: jax.Array
    t_n: jax.Array


class StrategyState(NamedTuple):
    """Carried per rollout: n_react (consecutive periods in reaction mode with a
    non-receding ‖e‖), e2_prev [m²] (the previous period's ‖e‖²), t_stop [s] (the stop's
    start; inf: not triggered), n_nominal (periods in nominal mode since the stop and
    retraction completed), t_resume [s] (inf: not resumed)."""

    n_react: jax.Array
    e2_prev: jax.Array
    t_stop: jax.Array
    n_nominal: jax.Array
    t_resume: jax.Array


# Defaults: stop once the contact has persisted 0.2 s (the paper's 0.1 s pulse never
# triggers it: its longest non-receding reaction run is ≤ 0.127 s up to 150 N, see the
# module docstring), a 0.3 s ramp, 2 cm of retraction over 0.5 s, no resumption.
DEFAULTS = {"t_p": 0.2, "t_s": 0.3, "d_r": 0.02, "t_r": 0.5, "t_n": float("inf")}


def default(dtype=None, **kw) -> Strategy:
    """``Strategy`` with ``DEFAULTS`` overridden by ``kw`` (t_p=..., ...)."""
    bad = set(kw) - set(DEFAULTS)
    if bad:
        raise ValueError(
            f"unknown strategy parameter {sorted(bad)[0]!r}; allowed: {', '.join(DEFAULTS)}"
        )
    vals = {**DEFAULTS, **kw}
    dtype = dtype or jnp.result_type(float)
    return Strategy(**{k: jnp.asarray(vals[k], dtype) for k in Strategy._fields})


def init(dtype) -> StrategyState:
    z = jnp.zeros((), dtype)
    inf = jnp.asarray(jnp.inf, dtype)
    return StrategyState(n_react=z, e2_prev=inf, t_stop=inf, n_nominal=z, t_resume=inf)


def _smooth(u):
    """S(u) = 10u³ − 15u⁴ + 6u⁵ on [0, 1] (0 before, 1 after) and S′, S″ (in u)."""
    c = jnp.clip(u, 0.0, 1.0)
    S = c * c * c * (10.0 + c * (-15.0 + 6.0 * c))
    dS = 30.0 * c * c * (1.0 + c * (-2.0 + c))
    ddS = 60.0 * c * (1.0 + c * (-3.0 + 2.0 * c))
    return S, dS, ddS


def _integral(u):
    """A(u) = ∫₀ᵘ S: 5u⁴/2 − 3u⁵ + u⁶ on [0, 1], u − ½ beyond (0 before)."""
    c = jnp.clip(u, 0.0, 1.0)
    return c**4 * (2.5 + c * (-3.0 + c)) + jnp.maximum(u - 1.0, 0.0)


def _phase(t, t0, T):
    """u = (t − t0)/T, or −1 while t0 = ∞ (not yet): the double-``where`` keeps every
    derivative finite (∂u/∂T = −(t − t0)/T² would be ∞ there, and 0·∞ a NaN gradient)."""
    on = t0 < jnp.inf
    return jnp.where(on, (t - jnp.where(on, t0, t)) / T, -1.0)


def _profile(t, t0, T):
    """(S, Ṡ, S̈) in time of the smoothstep that starts at t0 and lasts T."""
    S, dS, ddS = _smooth(_phase(t, t0, T))
    return S, dS / T, ddS / (T * T)


def desired(t, task, sp: Strategy, st: StrategyState, retract: bool):
    """p_d, ṗ_d, p̈_d [m, m/s, m/s²], each (3,), of the time-scaled (and retracted) path.

    Before the trigger (t_stop = ∞) this is ``quintic(t, task)`` selected as is,
    so a strategy that never triggers gives the rollout of "none" to the last bit (the
    closed forms would give the same values, but a different program may round
    differently).

    Args:
      t: time [s] (a traced scalar: the law differentiates ṗ_d through it); task: the
        ``Task``; sp: ``Strategy``; st: ``StrategyState`` (its instants are constants
        here); retract: static (``Config.strategy == "retract"``).
    """
    Ts = sp.t_s
    tau = t - Ts * _integral(_phase(t, st.t_stop, Ts)) + Ts * _integral(_phase(t, st.t_resume, Ts))
    S1, dS1, _ = _profile(t, st.t_stop, Ts)
    S2, dS2, _ = _profile(t, st.t_resume, Ts)
    sigma = 1.0 - S1 + S2
    sigma_dot = dS2 - dS1
    pos, vel, acc = quintic(tau, task)
    pd, pd_dot = pos, vel * sigma
    pd_ddot = acc * (sigma * sigma) + vel * sigma_dot
    if retract:
        dp = task.pf - task.p0
        n = jnp.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2])
        u_hat = dp / jnp.where(n > 0, n, 1.0)
        R1, dR1, ddR1 = _profile(t, st.t_stop + Ts, sp.t_r)
        R2, dR2, ddR2 = _profile(t, st.t_resume, sp.t_r)
        pd = pd - sp.d_r * (R1 - R2) * u_hat
        pd_dot = pd_dot - sp.d_r * (dR1 - dR2) * u_hat
        pd_ddot = pd_ddot - sp.d_r * (ddR1 - ddR2) * u_hat
    on = st.t_stop < jnp.inf
    return tuple(
        jnp.where(on, a, b) for a, b in zip((pd, pd_dot, pd_ddot), quintic(t, task), strict=True)
    )


def update(st: StrategyState, sp: Strategy, t, dt, react, e2, retract: bool) -> StrategyState:
    """The timer after the control period at t [s] (period dt [s]) whose mode was
    ``react`` (bool: max_i |ξ_i| ≥ 1) and whose error had ‖e‖² = ``e2`` [m²]. A stop
    triggers once n_react·dt ≥ t_p − dt/2 and starts at t + dt; the resumption likewise
    once the stop (and retraction) is complete and the nominal mode has held t_n."""
    dtype = st.t_stop.dtype
    n_react = jnp.where(react & (e2 >= st.e2_prev), st.n_react + 1.0, 0.0)
    fire = (st.t_stop == jnp.inf) & (n_react * dt >= sp.t_p - 0.5 * dt)
    t_stop = jnp.where(fire, t + dt, st.t_stop)
    done_at = t_stop + sp.t_s + (sp.t_r if retract else 0.0)
    waiting = (t >= done_at) & (st.t_resume == jnp.inf)
    n_nominal = jnp.where(waiting & ~react, st.n_nominal + 1.0, 0.0)
    resume = waiting & (n_nominal * dt >= sp.t_n - 0.5 * dt)
    t_resume = jnp.where(resume, t + dt, st.t_resume)
    return StrategyState(
        n_react=n_react.astype(dtype),
        e2_prev=jnp.asarray(e2, dtype),
        t_stop=t_stop.astype(dtype),
        n_nominal=n_nominal.astype(dtype),
        t_resume=t_resume.astype(dtype),
    )


def validate(sp: Strategy | None, task, name: str, horizon: float) -> None:
    """``ValueError`` naming the parameter unless strategy ``name`` can run: its leaves
    given (``Params.strategy``), t_p in (0, horizon), t_s, t_r, t_n > 0, d_r ≥ 0, and a
    path to leave (p_f ≠ p_0; a hold point has none). Concrete (host) values only."""
    import numpy as np

    if name not in STRATEGIES:
        raise ValueError(f"--strategy must be one of {', '.join(STRATEGIES)}, got {name!r}")
    if name == "none":
        return
    if sp is None:
        raise ValueError(
            f"strategy {name!r} needs Params.strategy (core.strategy.default() or the "
            "--t-p/--t-s/--retract/--t-r/--t-n flags)"
        )
    v = {f: np.asarray(getattr(sp, f), float) for f in Strategy._fields}
    for f in Strategy._fields:
        if np.any(np.isnan(v[f])):
            raise ValueError(f"--{f.replace('_', '-')} must be a number, got NaN")
    if np.any(v["t_p"] <= 0) or np.any(v["t_p"] >= horizon):
        bad = v["t_p"][(v["t_p"] <= 0) | (v["t_p"] >= horizon)].ravel()[0]
        raise ValueError(f"--t-p must be in (0, {horizon:g}) s (inside the horizon), got {bad:g}")
    for f in ("t_s", "t_r", "t_n"):
        if np.any(v[f] <= 0):
            raise ValueError(f"--{f.replace('_', '-')} must be > 0 s, got {v[f].min():g}")
    for f in ("t_s", "t_r"):
        if not np.all(np.isfinite(v[f])):
            raise ValueError(f"--{f.replace('_', '-')} must be finite, got inf")
    if np.any(v["d_r"] < 0) or not np.all(np.isfinite(v["d_r"])):
        raise ValueError(
            f"--retract (d_r) must be a finite distance >= 0 m, got {v['d_r'].min():g}"
        )
    dp = np.asarray(task.pf, float) - np.asarray(task.p0, float)
    if np.any(np.linalg.norm(dp, axis=-1) == 0):
        raise ValueError(
            f"strategy {name!r} needs a path to leave: this scenario holds a point "
            "(task.pf == task.p0); use --strategy none"
        )
