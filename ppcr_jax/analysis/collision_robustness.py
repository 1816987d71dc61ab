"""Robustness of given gains in an ISO/TS 15066 collision over sampled plants: the collision
of ``scenarios.collision`` (a body region's spring on the path, free or clamped) at one
speed on N perturbed plants at once, each plant's peak transient and quasi-static force
against the region's limits, and the rigid-robot figures of Annex A with each plant's own
reflected mass (an unknown payload makes the arm heavier along the motion: the nominal
model's m_R is optimistic).

Units: N, m, s, kg.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from .. import robots
from ..core import iso15066
from ..core import plant as plant_core
from ..core.types import Config, Params
from ..engine import rollout_batch
from ..scenarios import collision
from .robustness import QUANTILES, _take
from .safety import BATCH, CollisionMetrics, _metrics, _trace

__all__ = ["CollisionRobustness", "collision_robustness", "reflected_mass_plant"]


def reflected_mass_plant(robot, q, direction, plant=None) -> float:
    """m_R = 1/(dᵀ J M⁻¹ Jᵀ d) [kg] of the *plant* at q (nq,) [rad] along d (3,): M and J
    of the robot's MuJoCo C model with ``plant``'s payload merged into the site body and
    its link scales and armature applied (``oracle.plant.models``, the oracle's own
    route); ``plant``: an unbatched ``Plant`` (None: the nominal model, as
    ``safety.reflected_mass``)."""
    from ..oracle import plant as oracle_plant

    rb = robots.get(robot)
    model = rb.load()
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    if plant is not None:
        P = plant_core.Plant(*(np.asarray(x, float) for x in plant))
        model = oracle_plant.models(model, P, sid)[1]
    data = mujoco.MjData(model)
    data.qpos[:] = np.asarray(q, dtype=float)
    mujoco.mj_forward(model, data)
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, sid)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    Jd = jacp.T @ d
    return float(1.0 / (Jd @ np.linalg.solve(M, Jd)))


@dataclasses.dataclass
class CollisionRobustness:
    """Per plant (arrays of length N): ``metrics`` (``CollisionMetrics``), inside (bool:
    peak transient ≤ F_T and quasi-static ≤ F_qs, not diverged), reflected_mass_kg (the
    plant's m_R at the contact configuration along the motion), v_rigid_m_per_s (Annex A's
    rigid-robot speed with that m_R); and what they were computed for."""

    robot: str
    region: str
    region_name: str
    contact: str
    speed_m_per_s: float
    F_T_N: float | None
    F_qs_N: float
    reflected_mass_nominal_kg: float
    metrics: CollisionMetrics
    inside: np.ndarray
    reflected_mass_kg: np.ndarray
    v_rigid_m_per_s: np.ndarray
    n_rollouts: int

    @property
    def n(self) -> int:
        return int(self.inside.size)

    def stats(self) -> dict:
        """Worst case and quantiles of each force, the fraction inside (JSON-ready)."""

        def dist(x, worst):
            x = np.asarray(x, float)
            x = x[np.isfinite(x)]
            if not x.size:
                return {"worst": None}
            out = {"worst": float(worst(x)), "min": float(x.min()), "max": float(x.max())}
            for q in QUANTILES:
                out[f"q{int(round(q * 100)):02d}"] = float(np.quantile(x, q))
            return out

        mt = self.metrics
        return {
            "n_plants": self.n,
            "region": self.region,
            "region_name": self.region_name,
            "contact": self.contact,
            "speed_m_per_s": self.speed_m_per_s,
            "F_T_N": self.F_T_N,
            "F_qs_N": self.F_qs_N,
            "peak_transient_N": dist(mt.peak_transient_N, np.max),
            "quasi_static_N": dist(mt.quasi_static_N, np.max),
            "reflected_mass_kg": dist(self.reflected_mass_kg, np.max),
            "reflected_mass_nominal_kg": self.reflected_mass_nominal_kg,
            "v_rigid_m_per_s": dist(self.v_rigid_m_per_s, np.min),
            "fraction_inside": float(np.mean(self.inside)),
            "fraction_no_contact": float(np.mean(~np.isfinite(mt.t_contact))),
            "fraction_diverged": float(np.mean(mt.diverged)),
        }

    def to_dict(self, plants) -> dict:
        mt = self.metrics
        return {
            "stats": self.stats(),
            "failing": self.failing(plants),
            "per_plant": {
                "peak_transient_N": mt.peak_transient_N.tolist(),
                "quasi_static_N": mt.quasi_static_N.tolist(),
                "t_contact_s": [None if not np.isfinite(x) else float(x) for x in mt.t_contact],
                "inside": self.inside.tolist(),
                "diverged": mt.diverged.tolist(),
                "reflected_mass_kg": self.reflected_mass_kg.tolist(),
                "v_rigid_m_per_s": self.v_rigid_m_per_s.tolist(),
            },
        }

    def failing(self, plants) -> list[dict]:
        """The plants outside the limits: index, forces, payload and delay (JSON-ready)."""
        P = jax.tree_util.tree_map(np.asarray, plants)
        mt = self.metrics
        out = []
        for i in np.flatnonzero(~self.inside):
            why = []
            if mt.diverged[i]:
                why.append("diverged")
            elif not np.isfinite(mt.t_contact[i]):
                why.append("no contact")
            else:
                if self.F_T_N is None or mt.peak_transient_N[i] > self.F_T_N:
                    why.append(f"transient {mt.peak_transient_N[i]:.1f} N > F_T")
                if mt.quasi_static_N[i] > self.F_qs_N:
                    why.append(f"quasi-static {mt.quasi_static_N[i]:.1f} N > F_qs")
            out.append(
                {
                    "plant": int(i),
                    "peak_transient_N": float(mt.peak_transient_N[i]),
                    "quasi_static_N": float(mt.quasi_static_N[i]),
                    "payload_kg": float(P.payload_mass[i]),
                    "delay_periods": int(P.delay[i]),
                    "why": "; ".join(why),
                }
            )
        return out


def collision_robustness(
    m,
    robot,
    params: Params,
    plants: plant_core.Plant,
    region: str,
    speed: float,
    contact: str = collision.DEFAULT_CONTACT,
    *,
    dt: float,
    axis: str | None = None,
    max_delay: int = 0,
    feedforward: str | None = None,
    engine: str = "auto",
    progress=None,
) -> CollisionRobustness:
    """The ISO/TS 15066 collision with ``region`` at ``speed`` [m/s] and ``params``'s gains
    on each of the N ``plants``.

    Args:
      m: the robot's model at control period ``dt`` [s] (``engine.make_model``).
      robot: name or ``Robot``; params: unbatched ``Params`` with the gains (its
        ``plant`` is ignored); plants: a ``Plant`` with leaves of leading axis N.
      region: an ``iso15066.REGIONS`` key; contact: "free" | "clamped"; axis: the
        collision's (``scenarios.collision``); max_delay: ``Config.max_delay`` (≥ the
        plants' largest delay); feedforward: default the robot's stiffness test's.
      progress: an optional callable(str).
    Returns:
      ``CollisionRobustness``; rollouts run ``safety.BATCH`` plants at a time on one
      compiled program (the last chunk padded).
    """
    rb = robots.get(robot)
    reg = iso15066.region(region)
    (v,) = collision.check_speed(speed)
    collision.check_contact(contact)
    P = jax.tree_util.tree_map(np.asarray, plants)
    N = int(np.shape(P.payload_mass)[0])
    plant_core.validate(P, int(m.nv), max_delay, dt)
    cfg = Config(
        n_steps=collision.n_steps(float(v), dt, contact),
        record="full",
        site=rb.site,
        feedforward=feedforward or rb.stiffness.feedforward,
        max_delay=int(max_delay),
        engine=engine,
    )
    base = collision.collision_params(
        rb, region, float(v), contact, base=params._replace(plant=None), axis=axis
    )
    dtype = jnp.asarray(base.kv).dtype
    say = progress or (lambda msg: None)
    say(f"{N} plants: {contact} {reg.name.lower()} collision at {float(v):g} m/s")
    fmag, react, div = [], [], []
    bt = jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(jnp.asarray(x), (BATCH,) + jnp.shape(x)), base
    )
    for i in range(0, N, BATCH):
        idx = np.minimum(np.arange(i, i + BATCH), N - 1)
        bt = bt._replace(
            plant=jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), _take(P, idx))
        )
        f, r, d = rollout_batch(m, bt, cfg, reduce=_trace)
        k = min(BATCH, N - i)
        fmag.append(np.asarray(f)[:k])
        react.append(np.asarray(r)[:k])
        div.append(np.asarray(d)[:k])
    t = np.arange(cfg.n_steps) * dt
    mt = _metrics(t, np.concatenate(fmag), np.concatenate(react), np.concatenate(div), [v] * N)
    g = collision.geometry(rb, axis=axis)
    m_R = np.array(
        [reflected_mass_plant(rb, g.q_contact, g.direction, _take(P, i)) for i in range(N)]
    )
    if reg.F_T is None:
        v_rigid = np.zeros(N)
    else:
        v_rigid = np.array([iso15066.rigid_speed_limit(reg.F_T, reg.K, reg.m_H, x) for x in m_R])
    return CollisionRobustness(
        robot=rb.name,
        region=region,
        region_name=reg.name,
        contact=contact,
        speed_m_per_s=float(v),
        F_T_N=reg.F_T,
        F_qs_N=reg.F_qs,
        reflected_mass_nominal_kg=reflected_mass_plant(rb, g.q_contact, g.direction),
        metrics=mt,
        inside=mt.inside(reg),
        reflected_mass_kg=m_R,
        v_rigid_m_per_s=v_rigid,
        n_rollouts=N,
    )
