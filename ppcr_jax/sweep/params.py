"""The sweep's ``sim.Params`` per grid point, and the Dataset variables of a ``Summary``.

Variables of the Dataset (one dimension per swept parameter, in ``axes`` order):
max_abs_e [m] and max_abs_xi [–] on the disturbance axis from its onset (over all axes and
times for partial_gravity), stiffness K = F_E/max_abs_e [N/m] (NaN without a force axis
or for F_E = 0), mode (0 nominal, 1 reaction: max_abs_xi ≥ 1), peak_force [N],
return_time [s] = max(0, last instant with any |ξ_i| ≥ 1 − end of the disturbance)
(0 if never in reaction, inf if still in reaction at the last step — as
``metrics.return_time``; the end is t_off of the pulse/wall, 0 for partial_gravity, the
instant of the peak contact force for moving_contact),
diverged (state non-finite or |q̇| > ``sim.MAX_JOINT_SPEED``, or any value non-finite),
singular (σ_min/σ_max of J < ``sim.SINGULAR_INV_COND`` somewhere). A diverged rollout is
flagged and the sweep carries on.
"""

from __future__ import annotations

import numpy as np

from .spec import FORCE_SCENARIOS, SweepSpec

# Where a swept value goes in ``sim.Params`` (kv is expanded to K_v = kv·I).
_PATHS = {
    "force": "impact.amplitude",
    "axis": "impact.direction",
    "k": "gains.k",
    "ks": "gains.k_s",
    "rho0": "gains.rho0",
    "rho_inf": "gains.rho_inf",
    "l": "gains.l",
    "kv": "kv",
}
# Scenario partial_gravity: the controller's gravity model is this times G.
PARTIAL_GRAVITY_SCALE = 0.6


def base_params(spec: SweepSpec, dtype):
    """The scenario's ``sim.Params`` (unbatched, ``dtype``) before the swept values."""
    from .. import sim

    p = sim.default_params(spec.robot, dtype)
    if spec.scenario in ("push", "moving_contact"):
        from .. import lwr

        if spec.scenario == "moving_contact":
            return lwr.moving_params(dtype)
        p = lwr.push_params(float(p.impact.amplitude), dtype=dtype)
    if spec.scenario in FORCE_SCENARIOS:
        return sim.replace(p, **{"impact.t_on": spec.pulse_t_on, "impact.t_off": spec.pulse_t_off})
    if spec.scenario == "wall":
        from .. import experiments

        return experiments.wall_params(p)
    return sim.replace(p, **{"impact.amplitude": 0.0, "g_scale": PARTIAL_GRAVITY_SCALE})


def disturbance_end(spec: SweepSpec, s=None):
    """End of the disturbance [s] that return_time counts from; for moving_contact the
    instant of each rollout's peak contact force (needs the summary fields ``s``)."""
    if spec.scenario == "moving_contact":
        return s["t_peak_force"]
    from ..experiments import WALL_CONTACT_T, WALL_DURATION

    return {
        "pulse": spec.pulse_t_off,
        "push": spec.pulse_t_off,
        "wall": WALL_CONTACT_T + WALL_DURATION,
        "partial_gravity": 0.0,
    }[spec.scenario]


def chunk_params(spec: SweepSpec, base, idx: np.ndarray):
    """Batched ``sim.Params`` for the flat inner-grid indices ``idx``."""
    from .. import experiments, sim

    B = idx.size
    batch = sim.broadcast(base, B)
    if not spec.inner_dims:
        return batch
    sub = np.unravel_index(idx, spec.inner_shape)
    upd = {}
    for d, ix in zip(spec.inner_dims, sub, strict=True):
        vals = spec.axes[d][ix]
        if d == "axis":
            upd[_PATHS[d]] = np.array([experiments.AXES[v] for v in vals])
        elif d == "kv":
            upd[_PATHS[d]] = vals[:, None] * np.ones(np.shape(base.kv))
        else:
            upd[_PATHS[d]] = vals
    return sim.replace(batch, **upd)


def variables(spec: SweepSpec, s, n: int, forces) -> dict:
    """Dataset variables (numpy, length n) from a batch ``sim.Summary``."""
    f = {
        k: np.asarray(getattr(s, k))[:n].astype(np.float64)
        for k in s._fields
        if k not in ("singular", "diverged")
    }
    if spec.scenario == "partial_gravity":
        e, xi = f["max_abs_e_all"], f["max_abs_xi_all"]
    else:
        e, xi = f["max_abs_e"], f["max_abs_xi"]
    finite = np.all([np.isfinite(v) for v in f.values()], axis=0)
    diverged = np.asarray(s.diverged)[:n].astype(bool) | ~finite
    if forces is None:
        K = np.full(n, np.nan)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            K = np.where(forces > 0, forces / e, np.nan)
    last = f["last_reaction_t"]
    ret = np.where(last >= 0, np.maximum(last - disturbance_end(spec, f), 0.0), 0.0)
    t_final = (spec.n_steps - 1) * spec.dt
    ret = np.where(last >= t_final - 0.5 * spec.dt, np.inf, ret)  # never back inside
    return {
        "max_abs_e": e,
        "max_abs_xi": xi,
        "stiffness": K,
        "mode": (xi >= 1.0).astype(np.int8),
        "peak_force": f["peak_force"],
        "return_time": ret,
        "diverged": diverged,
        "singular": np.asarray(s.singular)[:n].astype(bool),
    }
