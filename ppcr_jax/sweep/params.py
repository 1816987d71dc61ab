"""The sweep's ``Params`` per grid point, and the Dataset variables of a ``Summary``.

Variables of the Dataset (one dimension per swept parameter, in ``axes`` order):
max_abs_xi [–]: what the scenario reads the mode from (``Scenario.mode_axes``: |ξ| on the
disturbance axis from its onset, or any |ξ_i| over the whole run); max_abs_e [m] on the
disturbance axis from its onset (over all axes and times for a scenario without one,
partial_gravity); stiffness K = F_E/max_abs_e [N/m] (NaN without a force pulse or for
F_E = 0); mode (0 nominal, 1 reaction: max_abs_xi ≥ 1) — the same reading as
``ppcr stiffness``; peak_force [N]; return_time [s] = max(0, last instant with any
|ξ_i| ≥ 1 − end of the disturbance) (0 if never in reaction, inf if still in reaction at
the last step — as ``metrics.return_time``; the end is ``Scenario.end``: t_off of the
pulse/wall, 0 for partial_gravity, the instant of the peak contact force for
moving_contact); diverged (state non-finite or |q̇| > ``MAX_JOINT_SPEED``, or any value
non-finite); singular (σ_min/σ_max of J < ``SINGULAR_INV_COND`` somewhere). A diverged
rollout is flagged and the sweep carries on.
"""

from __future__ import annotations

import numpy as np

from ..core.types import GAIN_PATHS
from .spec import STRATEGY_AXES, SweepSpec

# Where a swept value goes in ``Params`` (kv is a scale on the robot's K_v pattern).
_PATHS = {
    "force": "impact.amplitude",
    "axis": "impact.direction",
    "kv": "kv",
    **GAIN_PATHS,
    **{a: f"strategy.{a}" for a in STRATEGY_AXES},
}


def base_params(spec: SweepSpec, dtype):
    """The scenario's ``Params`` (unbatched, ``dtype``) before the swept values; with a
    plant spec, its centre plant."""
    from .. import scenarios

    sc = scenarios.get(spec.scenario)
    timing = {"t_on": spec.pulse_t_on, "t_off": spec.pulse_t_off} if sc.force else {}
    base = scenarios.params(sc, spec.robot, dtype, **timing)
    if spec.strategy != "none":
        from ..core import strategy as strategy_core

        base = base._replace(strategy=strategy_core.default(dtype, **spec.strategy_params))
    base = spec.task_params(base, dtype)  # Params.rot / Params.posture (None: unchanged)
    ps = spec.plant_spec
    if ps is None:
        return base
    nv = int(base.q0.shape[-1])
    return base._replace(plant=ps.nominal(nv, _limits(spec.robot), dtype=dtype))


def _limits(robot) -> dict:
    from .. import robots

    lim = robots.limits(robots.get(robot))
    return {"tau_max": lim.tau_max, "tau_rate": lim.tau_rate, "speed_limit": lim.speed_limit}


_SAMPLED: dict = {}  # (spec JSON, dtype) -> Plant: a sweep's chunks share one draw


def plants(spec: SweepSpec, dtype=None):
    """The sampled plants of ``spec``'s ``plant`` axis: ``Plant`` leaves with a leading
    axis of length max(index) + 1 (sample k of ``PlantSpec.sample``), or None."""
    import json

    ps = spec.plant_spec
    if ps is None or "plant" not in spec.axes:
        return None
    key = (json.dumps(spec.to_dict()), str(dtype))
    if key not in _SAMPLED:
        _SAMPLED.clear()
        _SAMPLED[key] = _draw(spec, ps, dtype)
    return _SAMPLED[key]


def _draw(spec, ps, dtype):
    from .. import robots

    nv = int(robots.get(spec.robot).load().nv)
    n = int(np.max(spec.axes["plant"])) + 1
    return ps.sample(n, nv=nv, seed=spec.plant_seed, defaults=_limits(spec.robot), dtype=dtype)


def disturbance_end(spec: SweepSpec, base, s=None):
    """End of the disturbance [s] that return_time counts from (``Scenario.end``; for
    moving_contact each rollout's instant of peak contact force, from the summary ``s``)."""
    from .. import scenarios

    return scenarios.get(spec.scenario).end(base, s)


def chunk_params(spec: SweepSpec, base, idx: np.ndarray):
    """Batched ``Params`` for the flat inner-grid indices ``idx``."""
    from .. import robots
    from ..core.types import AXES, broadcast, replace

    B = idx.size
    batch = broadcast(base, B)
    if not spec.inner_dims:
        return batch
    sub = np.unravel_index(idx, spec.inner_shape)
    upd = {}
    for d, ix in zip(spec.inner_dims, sub, strict=True):
        vals = spec.axes[d][ix]
        if d == "plant":
            import jax

            sampled = plants(spec, batch.q0.dtype)
            k = vals.astype(np.int64)
            batch = batch._replace(plant=jax.tree.map(lambda x, k=k: x[k], sampled))
        elif d == "axis":
            upd[_PATHS[d]] = np.array([AXES[v] for v in vals])
        elif d == "kv":
            upd[_PATHS[d]] = vals[:, None] * np.asarray(robots.get(spec.robot).kv_pattern)
        else:
            upd[_PATHS[d]] = vals
    return replace(batch, **upd)


def variables(spec: SweepSpec, base, s, n: int, forces) -> dict:
    """Dataset variables (numpy, length n) from a batch ``Summary`` (``base``: the
    scenario's unbatched ``Params``)."""
    from .. import robots, scenarios

    f = {
        k: np.asarray(getattr(s, k))[:n].astype(np.float64)
        for k in s._fields
        if k not in ("singular", "diverged")
    }
    sc = scenarios.get(spec.scenario)
    any_axis = sc.mode_axes(robots.get(spec.robot)) == "any"
    xi = f["max_abs_xi_all"] if any_axis else f["max_abs_xi"]
    has_axis = sc.force or float(np.asarray(base.wall.stiffness)) > 0
    e = f["max_abs_e"] if has_axis else f["max_abs_e_all"]
    finite = np.all([np.isfinite(v) for v in f.values()], axis=0)
    diverged = np.asarray(s.diverged)[:n].astype(bool) | ~finite
    if forces is None:
        K = np.full(n, np.nan)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            K = np.where(forces > 0, forces / e, np.nan)
    last = f["last_reaction_t"]
    ret = np.where(last >= 0, np.maximum(last - disturbance_end(spec, base, f), 0.0), 0.0)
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
