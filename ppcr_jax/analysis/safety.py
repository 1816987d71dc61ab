"""Collisions with ISO/TS 15066 body regions: forces per rollout, speed limits, the table.

``contact_metrics``    peak transient force (first 0.5 s of contact), quasi-static force
                       (after it), return time, from a rollout's trace.
``reflected_mass``     m_R = 1/(dᵀ J M⁻¹ Jᵀ d), the arm's effective mass along d [kg].
``collide``            batched rollouts of the ``collision`` scenario at several speeds.
``max_speed``          the largest path speed whose collision stays inside a region's
                       limits (batched bracketing, then two refinements).
``speed_table``        per region: Annex A's rigid-robot speed, the speed of the stiff
                       impedance at the same nominal stiffness, the speed of the gains.

Every speed comes from the same scenario code (``scenarios.collision``): the rigid
formula's m_R is taken at the scenario's contact configuration along its direction of
motion. Units: N, m, s, kg.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from .. import robots
from ..core import iso15066
from ..core.types import Config, Params, replace
from ..engine import rollout_batch
from ..scenarios import collision

__all__ = [
    "BATCH",
    "SPEED_MAX",
    "SPEED_MIN",
    "CollisionMetrics",
    "collide",
    "contact_metrics",
    "max_speed",
    "reflected_mass",
    "speed_table",
]

# Speeds searched by ``max_speed`` [m/s]: below SPEED_MIN the path takes 4.7 s to reach the
# body (9.4 s in all) and counts as "no safe speed"; above SPEED_MAX no arm here moves.
SPEED_MIN = 0.02
SPEED_MAX = 3.0
# Rollouts per batched call: one compiled program per (model, controller) serves every
# speed, region and gain (the horizon is the one of SPEED_MIN).
BATCH = 16
REFINEMENTS = 2  # bracket 16 geometric speeds, then 2 × 16 linear: ≈ 0.2 % resolution
# First contact: ‖F‖ above this [N] (the wall force is exactly 0 off contact; the
# engine's own contact instant uses ``Impedance.contact_threshold`` = 0.01 N, which the
# spring crosses within the same control period at any speed searched here).
CONTACT_FORCE_N = 1e-9


@dataclasses.dataclass(frozen=True)
class CollisionMetrics:
    """Per rollout (arrays of shape (B,)): t_contact [s] (NaN: never touched),
    peak_transient_N (max ‖F‖ over the first ``TRANSIENT_S`` of contact), quasi_static_N
    (max ‖F‖ after it; 0 if contact ended before), t_end_contact [s], return_time_s (from
    the end of contact to the last sample in reaction mode, 0 if it never left the
    funnel after it; NaN if still in reaction mode at the end), returned (bool),
    diverged (bool)."""

    speed: np.ndarray
    t_contact: np.ndarray
    peak_transient_N: np.ndarray
    quasi_static_N: np.ndarray
    t_end_contact: np.ndarray
    return_time_s: np.ndarray
    returned: np.ndarray
    diverged: np.ndarray

    def inside(self, region: iso15066.Region) -> np.ndarray:
        """(B,) bool: peak transient ≤ F_T and quasi-static ≤ F_qs, not diverged."""
        return inside(self, region)

    def row(self, i: int) -> dict:
        return row(self, i)


def inside(res, region: iso15066.Region) -> np.ndarray:
    """(B,) bool of metrics ``res`` (``CollisionMetrics``, ``ClampingMetrics``): its
    peak_transient_N ≤ F_T and quasi_static_N ≤ F_qs, touched, not diverged."""
    F_T = region.F_T if region.F_T is not None else 0.0
    return (
        (res.peak_transient_N <= F_T)
        & (res.quasi_static_N <= region.F_qs)
        & ~res.diverged
        & np.isfinite(res.t_contact)
    )


def row(res, i: int) -> dict:
    """Rollout ``i`` of a metrics dataclass as a dict of Python numbers (NaN/inf: None)."""
    return {f.name: _py(getattr(res, f.name)[i]) for f in dataclasses.fields(res)}


def run_rows(m, rows, cfg, reduce):
    """``rollout_batch`` over a list of unbatched ``Params``, ``BATCH`` at a time (the last
    chunk padded with its last row, so one program serves every call), with ``reduce``;
    each leaf of the result concatenated over the rows, numpy."""
    outs = []
    for i in range(0, len(rows), BATCH):
        chunk = rows[i : i + BATCH]
        pad = chunk + [chunk[-1]] * (BATCH - len(chunk))
        P = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *pad)
        res = rollout_batch(m, P, cfg, reduce=reduce)
        k = len(chunk)
        outs.append(jax.tree_util.tree_map(lambda x, k=k: np.asarray(x)[:k], res))
    return jax.tree_util.tree_map(lambda *x: np.concatenate(x), *outs)


def _py(x):
    x = np.asarray(x).item()
    return None if isinstance(x, float) and not math.isfinite(x) else x


def contact_metrics(t, force, xi, diverged=None, speed=None) -> CollisionMetrics:
    """Collision metrics from traces.

    Args:
      t (S,) or (B, S) [s]; force (B, S, 3) [N] (the body's force on the arm); xi (B, S, 3);
      diverged (B,) bool; speed (B,) [m/s] (recorded only).
    """
    fmag = np.linalg.norm(np.asarray(force, dtype=float), axis=-1)
    react = np.any(np.abs(np.asarray(xi)) >= 1.0, axis=-1)
    return _metrics(t, fmag, react, diverged, speed)


def _trace(rollout):
    """What the metrics need of one rollout, reduced on the device (``rollout_batch``'s
    ``reduce``): ‖F‖ (S,), any |ξ_i| ≥ 1 (S,), diverged ()."""
    obs = rollout.obs
    return (
        jnp.linalg.norm(obs.force, axis=-1),
        jnp.any(jnp.abs(obs.xi) >= 1.0, axis=-1),
        rollout.summary.diverged,
    )


def _metrics(t, fmag, react, diverged=None, speed=None) -> CollisionMetrics:
    """``contact_metrics`` from ‖F‖ (B, S) [N] and the reaction-mode flags (B, S)."""
    fmag = np.asarray(fmag, dtype=float)
    react = np.asarray(react, bool)
    B, S = fmag.shape
    t = np.broadcast_to(np.asarray(t, dtype=float).reshape(-1, S), (B, S))
    touch = fmag > CONTACT_FORCE_N
    out = {k: np.full(B, np.nan) for k in ("t_contact", "peak", "qs", "t_end", "ret")}
    returned = np.zeros(B, bool)
    for b in range(B):
        idx = np.flatnonzero(touch[b])
        if idx.size == 0:
            continue
        tc, te = t[b, idx[0]], t[b, idx[-1]]
        tr = (t[b] >= tc) & (t[b] < tc + collision.TRANSIENT_S)
        after = t[b] >= tc + collision.TRANSIENT_S
        out["t_contact"][b], out["t_end"][b] = tc, te
        out["peak"][b] = fmag[b, tr].max()
        out["qs"][b] = fmag[b, after].max() if after.any() else 0.0
        late = react[b] & (t[b] >= te)
        if not late.any():
            out["ret"][b], returned[b] = 0.0, True
        elif not react[b, -1]:
            out["ret"][b], returned[b] = t[b, late][-1] - te, True
    return CollisionMetrics(
        speed=np.full(B, np.nan) if speed is None else np.asarray(speed, dtype=float),
        t_contact=out["t_contact"],
        peak_transient_N=out["peak"],
        quasi_static_N=out["qs"],
        t_end_contact=out["t_end"],
        return_time_s=out["ret"],
        returned=returned,
        diverged=np.zeros(B, bool) if diverged is None else np.asarray(diverged, bool),
    )


def reflected_mass(robot, q, direction) -> float:
    """m_R = 1/(dᵀ Λ⁻¹ d) [kg], Λ⁻¹ = J M⁻¹ Jᵀ (translational J of the robot's site at
    q (nq,) [rad], M from MuJoCo C); d (3,) is normalised here."""
    rb = robots.get(robot)
    model = rb.load()
    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(q, dtype=float)
    mujoco.mj_forward(model, data)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, sid)
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    Jd = jacp.T @ d
    return float(1.0 / (Jd @ np.linalg.solve(rb.inertia(q), Jd)))


def _config(
    robot, dt: float, controller: str, feedforward: str, engine: str = "auto", task="position"
) -> Config:
    # one horizon for both contact types (the clamped one, the longer), so that a
    # controller's program serves every speed, region and contact
    return Config(
        n_steps=collision.n_steps(SPEED_MIN, dt, "clamped"),
        controller=controller,
        feedforward=feedforward,
        record="full",
        site=robots.get(robot).site,
        engine=engine,
        task=task,
    )


def collide(
    m,
    robot,
    base: Params,
    speeds,
    region: str,
    contact: str = collision.DEFAULT_CONTACT,
    *,
    dt: float,
    controller: str = "proposed",
    feedforward: str | None = None,
    kp: float | None = None,
    traces: bool = False,
    axis: str | None = None,
    engine: str = "auto",
    task: str = "position",
):
    """Collide at each of ``speeds`` [m/s] with ``base``'s gains (and K_v, ...).

    ``m``: the robot's model at control period ``dt`` [s]; ``controller``: "proposed" or
    "impedance" (then K_p = ``kp`` [N/m]); ``axis``: the collision's (see
    ``scenarios.collision``); rows run ``BATCH`` at a time, on one compiled
    program whose horizon is the one of ``SPEED_MIN``. Diverged rollouts are flagged.
    ``task``: ``Config.task`` ("pose": ``base.rot`` set, the proposed law only; R_d and
    the posture's q_n are the path start's, ``scenarios.collision``; the reaction mode is
    any of the six axes out of its funnel).
    Returns ``CollisionMetrics``; with ``traces``, (metrics, t (S,) [s], ‖F‖ (B, S) [N]).
    """
    rb = robots.get(robot)
    v = collision.check_speed(speeds)
    if np.any(v < SPEED_MIN * (1 - 1e-9)):
        raise ValueError(f"--speed must be >= {SPEED_MIN:g} m/s here, got {v.min():g}")
    cfg = _config(rb, dt, controller, feedforward or rb.stiffness.feedforward, engine, task)
    rows = []
    for V in v:
        p = collision.collision_params(rb, region, float(V), contact, base=base, axis=axis)
        if kp is not None:
            p = replace(p, **{"impedance.kp_high": kp, "impedance.delay": 1e9})
        rows.append(p)
    t = np.arange(cfg.n_steps) * dt
    fmag, react, div = run_rows(m, rows, cfg, _trace)
    res = _metrics(t, fmag, react, div, v)
    return (res, t, fmag) if traces else res


def max_speed(m, robot, base: Params, region: str, contact=collision.DEFAULT_CONTACT, **kw):
    """(v_max [m/s], ``CollisionMetrics`` row at v_max as a dict or None) for the gains of
    ``base``: the largest speed in [SPEED_MIN, SPEED_MAX] below which every tested speed's
    collision with ``region`` stays inside its limits, to ≈ 0.2 % (0 when SPEED_MIN already
    violates them; SPEED_MAX when no tested speed does).

    The peak force is not monotone in the speed at the 1 % level: where the first contact
    falls inside a control period moves the peak by up to ±6 % from one speed to the next
    (measured on the Panda's clamped hand near 280 N; also with 10 physics substeps, so it
    is the control period's sampling, not the physics step). The search therefore keeps
    the speed *before the first failure* of every grid (16 geometric speeds, then
    ``REFINEMENTS`` × 16 linear ones between the last inside and the first outside), never
    an inside point above a failure; the row says ``non_monotone`` when some grid had an
    inside speed above a failing one. ``kw`` go to ``collide``."""
    reg = iso15066.region(region)
    return search_speed(lambda v: collide(m, robot, base, v, region, contact, **kw), reg)


def search_speed(run, reg: iso15066.Region, lo: float = SPEED_MIN, hi: float = SPEED_MAX):
    """``max_speed``'s search over [lo, hi] with ``run(speeds) -> metrics`` (anything with
    ``inside(region)`` and ``row(i)``, e.g. ``CollisionMetrics``, ``ClampingMetrics``)."""
    if reg.F_T is None:
        return 0.0, None  # transient contact not permissible (skull, face)
    grid = np.geomspace(lo, hi, BATCH)
    res = run(grid)
    ok = res.inside(reg)
    non_monotone = _non_monotone(ok)
    if not ok[0]:
        return 0.0, dict(res.row(0), non_monotone=non_monotone)
    if ok.all():
        return hi, dict(res.row(BATCH - 1), non_monotone=non_monotone)
    j = int(np.flatnonzero(~ok)[0])
    lo, hi, best = grid[j - 1], grid[j], res.row(j - 1)
    for _ in range(REFINEMENTS):
        g = np.linspace(lo, hi, BATCH + 2)[1:-1]
        r = run(g)
        okr = r.inside(reg)
        non_monotone = non_monotone or _non_monotone(okr)
        f = int(np.flatnonzero(~okr)[0]) if not okr.all() else len(g)
        if f > 0:
            lo, best = g[f - 1], r.row(f - 1)
        hi = g[f] if f < len(g) else hi
    return float(lo), dict(best, non_monotone=non_monotone)


def _non_monotone(ok) -> bool:
    """True when an inside speed follows an outside one in an ascending grid."""
    ok = np.asarray(ok, bool)
    return bool(np.any(~ok[:-1] & ok[1:]))


def speed_table(
    m,
    robot,
    base: Params,
    regions,
    contact=collision.DEFAULT_CONTACT,
    *,
    dt: float,
    kp_nominal: float,
    feedforward: str | None = None,
    axis: str | None = None,
    also=(),
    engine: str = "auto",
) -> list[dict]:
    """One row per region key: Annex A's rigid-robot speed (m_R from Λ at the contact
    configuration along the motion, μ with the region's m_H), the speed at which the stiff
    impedance with K_p = ``kp_nominal`` [N/m] stays inside, and the speed at which the
    gains of ``base`` do, with the forces at each simulated limit, for ``contact``; the
    contact types in ``also`` add the same two speeds under ``row[that contact]``."""
    rb = robots.get(robot)
    g = collision.geometry(rb, axis=axis)
    m_R = reflected_mass(rb, g.q_contact, g.direction)
    rows = []
    kw = dict(dt=dt, feedforward=feedforward, axis=axis, engine=engine)
    for key in regions:
        reg = iso15066.region(key)
        row = {
            "region": key,
            "name": reg.name,
            "F_T_N": reg.F_T,
            "F_qs_N": reg.F_qs,
            "K_N_per_m": reg.K,
            "m_H_kg": reg.m_H,
            "m_R_kg": m_R,
            "mu_kg": iso15066.reduced_mass(reg.m_H, m_R),
        }
        if reg.F_T is None:
            row.update(
                v_rigid_m_per_s=0.0,
                v_rigid_clamped_m_per_s=0.0,
                v_impedance_m_per_s=0.0,
                v_tuned_m_per_s=0.0,
                note="transient contact not permissible (ISO/TS 15066 A.3.2)",
            )
            rows.append(row)
            continue
        row["v_rigid_m_per_s"] = iso15066.rigid_speed_limit(reg.F_T, reg.K, reg.m_H, m_R)
        # the same energy balance for a body that cannot move (m_H → ∞, μ = m_R)
        row["v_rigid_clamped_m_per_s"] = reg.F_T / math.sqrt(m_R * reg.K)
        for c in (contact,) + tuple(x for x in also if x != contact):
            v_imp, at_imp = max_speed(
                m, rb, base, key, c, controller="impedance", kp=kp_nominal, **kw
            )
            v_tun, at_tun = max_speed(m, rb, base, key, c, **kw)
            sim = {
                "v_impedance_m_per_s": v_imp,
                "v_tuned_m_per_s": v_tun,
                "impedance_at_limit": at_imp,
                "tuned_at_limit": at_tun,
            }
            if c == contact:
                row.update(sim)
            else:
                row[c] = sim
        rows.append(row)
    return rows
