"""Theorem 1 on the rotation axes of the pose task (issue 28): the torque threshold and K_rot.

The torque analogue of ``stiffness``: a torque pulse τ(t) = profile(t)·τ·a about a unit axis a
(world frame; the hand's own axes are the columns of R_e) with no force (``torque_pulse``:
``Impact.amplitude`` = 0, ``Impact.torque`` = τ·a with the impact's tanh profile, applied
as J_rᵀτ by ``engine.loop``) on ``Config(task="pose")``:

``torque_bound``   Theorem 1's bound τ_bound [N·m]: the torque at which the rotation rows of
                   J K_v⁻¹ J_rᵀ τ·a reach h_M·k_rot on some axis (``core.theorem1.
                   torque_bound``; with ``keep_ks`` the −k_s·ξ term is kept,
                   k·b(k_s·ρ∞/k)), at q (default q0), a jnp function of (q, K_v, rot gains).
``torque_curve``   a batch of torque pulses: per torque the largest |ξ_i| of each rotation
                   axis, the hand's rotation along a, max|θ| = max_t |e_o·a| [rad], the
                   rotational stiffness K_rot = τ / max|θ| [N·m/rad], the mode (reaction once
                   any rotation axis reaches |ξ| = 1) and the torque threshold — the
                   largest τ that keeps every rotation axis inside its funnel — refined by
                   batched bisection (``metrics.bisect_threshold``, the same compiled batch).
``TorqueResult.stiffness_at(τ_ref)``  the reaction-mode K_rot at a reference torque of the
                   grid.

A diverged rollout at or below the bracket's upper end makes the threshold NaN (as for
forces).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..core import theorem1
from ..core.types import Config, Params, broadcast
from ..engine import backends, rollout_batch
from . import metrics

__all__ = [
    "TorqueResult",
    "hand_axis",
    "site_rotation_jacobian",
    "torque_bound",
    "torque_curve",
    "torque_pulse",
]

ROT = slice(3, 6)  # the rotation axes of the pose task's e, ξ, ρ (6,)


def hand_axis(params: Params, i: int) -> np.ndarray:
    """The hand's i-th axis (0, 1, 2 = x, y, z) at the desired orientation: column i of R_d
    (3,) unit, world frame."""
    return np.asarray(params.rot.rd, dtype=float)[:, int(i)]


def torque_pulse(params: Params, torque, axis) -> Params:
    """``params`` with the impact a pure torque pulse: force amplitude 0, ``Impact.torque``
    = torque·axis [N·m] (world frame; the impact's t_on, t_off, steepness), no point.
    ``torque`` () or (n,) (then every leaf of ``params`` needs that leading batch axis)."""
    imp = params.impact
    dt = jnp.asarray(imp.amplitude).dtype
    a = jnp.asarray(_unit(axis), dt)
    tq = jnp.asarray(torque, dt)[..., None] * a
    return params._replace(
        impact=imp._replace(amplitude=jnp.zeros_like(imp.amplitude), point=None, torque=tq)
    )


def _unit(axis) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    if a.shape != (3,) or not np.isfinite(a).all() or not np.linalg.norm(a) > 0:
        raise ValueError(f"axis must be a finite nonzero (3,) vector, got {axis!r}")
    return a / np.linalg.norm(a)


def site_rotation_jacobian(m, site: str, q, engine: str = "chain"):
    """J_r(q) (3, nv) of ``site`` [–] through the engine (jnp, differentiable in q)."""
    eng = backends.make(m, Config(n_steps=1, task="pose", engine=engine, site=site))
    q = jnp.asarray(q)
    _, _, _, Jr = eng.site_pose(eng.stages(*eng.state(q, jnp.zeros_like(q))))
    return Jr


def torque_bound(m, site: str, q, kv, gains, axis, *, keep_ks: bool = False, engine="chain"):
    """Theorem 1's torque bound τ_bound () [N·m] about unit ``axis`` at configuration q.

    Args: m mjx model; site; q (nv,) [rad]; kv (nv,) K_v's diagonal [N·m·s/rad]; gains the
    rotation ``law.Gains`` (k [rad/s], k_s [1/s], ρ∞ [rad]); axis (3,) world frame;
    keep_ks: the bound k·b(k_s·ρ∞/k) that keeps the −k_s·ξ term (≥ h_M·k).
    A jnp function of (q, kv, gains): ``jax.grad`` it for the sensitivities."""
    Jr = site_rotation_jacobian(m, site, q, engine)
    a = jnp.asarray(_unit(axis), Jr.dtype)
    ks, ri = (gains.k_s, gains.rho_inf) if keep_ks else (None, None)
    return theorem1.torque_bound(Jr, kv, a, gains.k, ks, ri)


@dataclasses.dataclass
class TorqueResult:
    """Result of ``torque_curve``.

    torques (n,) [N·m]; axis (3,) unit; max_abs_xi_rot (n, 3) [–]: max over the run of
    |ξ_i| per rotation axis; inside (n,) bool: |e_o,i(t)| < ρ_i(t) on every rotation axis at
    every period (read from e and ρ); max_abs_theta (n,) [rad]: max_t |e_o·a|; max_angle
    (n,) [rad]: max_t ‖e_o‖; stiffness (n,) [N·m/rad] = τ / max_abs_theta; modes (n,)
    "nominal"/"reaction" (any rotation axis); diverged (n,); threshold_Nm (the bracket's
    lower end, NaN when a diverged rollout decides it) and threshold_bracket; n_rollouts.
    """

    torques: np.ndarray
    axis: np.ndarray
    max_abs_xi_rot: np.ndarray
    inside: np.ndarray
    max_abs_theta: np.ndarray
    max_angle: np.ndarray
    stiffness: np.ndarray
    modes: list
    diverged: np.ndarray
    threshold_Nm: float
    threshold_bracket: tuple
    n_rollouts: int

    def stiffness_at(self, torque: float) -> float:
        """K_rot [N·m/rad] at ``torque``, one of ``torques`` (ValueError otherwise)."""
        hit = np.flatnonzero(np.isclose(self.torques, torque, rtol=0, atol=1e-12))
        if hit.size == 0:
            raise ValueError(f"torque {torque} N·m is not on the curve's grid {self.torques}")
        return float(self.stiffness[hit[0]])


def _reduce(ro):
    """The rotation rows of e, ξ, ρ (T, 3) and ``diverged`` of a pose rollout (in-program)."""
    o = ro.obs
    return o.e[:, ROT], o.xi[:, ROT], o.rho[:, ROT], ro.summary.diverged


def torque_curve(
    m,
    params: Params,
    torques,
    axis,
    *,
    duration: float,
    site: str,
    tol: float = 0.01,
    engine: str = "auto",
) -> TorqueResult:
    """Torque pulses of amplitude ``torques`` about ``axis`` on the pose task; K_rot, modes
    and the torque threshold.

    Args:
      m: mjx model (control period = opt.timestep); params: unbatched pose ``Params``
        (``rot`` set; its impact timing kept); torques: (n,) increasing, > 0 [N·m], n ≥ 2;
      axis: (3,) world frame (``hand_axis`` for the hand's); duration [s] > t_off;
      site; tol: threshold resolution [N·m]; engine: ``Config.engine``.
    Returns: ``TorqueResult``; the bisection reuses the compiled batch of size n.
    """
    torques = np.asarray(torques, dtype=float)
    if torques.ndim != 1 or torques.size < 2 or np.any(np.diff(torques) <= 0):
        raise ValueError("torques must be an increasing 1-D list of at least 2 values")
    if np.any(torques <= 0):
        raise ValueError(f"torques must be > 0 N·m, got {torques[torques <= 0]}")
    a = _unit(axis)
    t_off = float(np.max(np.asarray(params.impact.t_off)))
    if not duration > t_off:
        raise ValueError(f"duration must be > the pulse's end t_off = {t_off:g} s, got {duration}")
    dt = float(np.asarray(m.opt.timestep))
    cfg = Config(
        n_steps=int(round(duration / dt)), task="pose", record="full", site=site, engine=engine
    )
    n = torques.size
    batch = broadcast(torque_pulse(params, 0.0, a), n)

    def run(tq):
        out = rollout_batch(m, torque_pulse(batch, tq, a), cfg, reduce=_reduce)
        return jax.tree_util.tree_map(np.asarray, out)

    e, xi, rho, dv = run(torques)
    res = _curve(torques, a, e, xi, rho, dv)
    lo, hi = res.threshold_bracket
    if not (np.isfinite(hi) and lo > 0):
        return res
    bad = False

    def evaluate(tq):
        nonlocal bad
        _, x, _, d = run(tq)
        bad |= bool(np.any(d))
        return np.max(np.abs(x), axis=(1, 2))

    lo, hi, extra = metrics.bisect_threshold(evaluate, lo, hi, batch=n, tol=tol)
    if bad:
        lo = hi = float("nan")
    return dataclasses.replace(
        res, threshold_Nm=lo, threshold_bracket=(lo, hi), n_rollouts=n + extra
    )


def _curve(torques, a, e, xi, rho, dv) -> TorqueResult:
    """``TorqueResult`` of one batch: e, xi, rho (n, T, 3) rotation rows, dv (n,) (host)."""
    xi_max = np.max(np.abs(xi), axis=1)
    worst = np.max(xi_max, axis=1)
    lo, hi = metrics.threshold_from_grid(torques, worst)
    dv = np.asarray(dv, dtype=bool)
    if dv[torques <= hi].any():
        lo = hi = float("nan")
    theta = np.max(np.abs(e @ a), axis=1)
    return TorqueResult(
        torques=torques,
        axis=a,
        max_abs_xi_rot=xi_max,
        inside=np.all(np.abs(e) < rho, axis=(1, 2)),
        max_abs_theta=theta,
        max_angle=np.max(np.linalg.norm(e, axis=-1), axis=1),
        stiffness=torques / theta,
        modes=[metrics.mode_name(x) for x in worst],
        diverged=dv,
        threshold_Nm=lo,
        threshold_bracket=(lo, hi),
        n_rollouts=torques.size,
    )
