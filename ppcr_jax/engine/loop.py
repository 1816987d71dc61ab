"""The closed loop: one rollout of the controller on an arm (either engine), and its program cache.

One control period = ``substeps`` physics steps of MuJoCo's semi-implicit Euler. At the
start of a period the engine's position and velocity stages run once (``model.stages``);
the controller (``controllers.REGISTRY[cfg.controller]``) reads the quantities of that
state, and the same pass is then finished (``model.finish``). There is no second forward
pass per step. The engine (``cfg.engine``: MJX or the structure-of-arrays ``chain``) is
chosen at trace time through ``backends.make``; both give the same rollout (oracle tests).
Functions here are unbatched; ``rollout_batch`` vmaps over ``Params``.

The external force F acts at the site (J_pᵀF); with ``Impact.point``/``Impact.torque``
(issue 28) the impact's wrench is F and τ = r × F_impact + profile·torque, r = R_e·point,
applied as J_pᵀF + J_rᵀτ (``_applied``); with both None the program is today's. For
``Config.task == "pose"`` the controller's e, ξ, ρ (and ``Obs.e/xi/rho``) have 6 entries
[x, y, z, rx, ry, rz]; the ``Summary``'s axis metrics and max_abs_e_all read the position
axes [m], max_abs_xi_all and the reaction mode all six.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core import checks, law, theorem1
from ..core import plant as plant_core
from ..core import strategy as strategy_core
from ..core.plant import PlantSummary
from ..core.signals import external_force, impact_force, pulse, surface_step
from ..core.types import (
    MAX_JOINT_SPEED,
    SINGULAR_INV_COND,
    Config,
    Obs,
    Params,
    Rollout,
    Summary,
    validate_pose,
)
from . import backends, chain, controllers, linalg, model
from . import plant as plant_engine

__all__ = ["clear_cache", "engine_ran", "program", "rollout", "rollout_batch", "simulate"]


def _summary_init(dtype):
    z = jnp.zeros((), dtype)
    return Summary(
        max_abs_e=z,
        max_abs_xi=z,
        max_abs_xi_all=z,
        max_abs_e_all=z,
        peak_force=z,
        t_peak_force=z,
        reaction_time=z,
        last_reaction_t=-jnp.ones((), dtype),
        min_inv_cond=jnp.ones((), dtype),
        max_abs_u=z,
        singular=jnp.zeros((), bool),
        diverged=jnp.zeros((), bool),
    )


def _axis(params: Params):
    """(unit axis, onset time) that the summary's axis metrics refer to."""
    imp_on = params.impact.amplitude != 0
    n = jnp.where(imp_on, params.impact.direction, params.wall.normal)
    t0 = jnp.where(imp_on, params.impact.t_on, params.wall.t_on)
    return n, t0


def _position(v):
    """The position axes of a task vector: v itself (3,) for "position", v[:3] for "pose"."""
    return v if v.shape[0] == 3 else v[:3]


def _summary_update(s: Summary, o: Obs, params: Params, dt, diverged):
    n, t0 = _axis(params)
    after = o.t >= t0
    e_ax = jnp.abs(linalg.dot(_position(o.e), n))
    xi_ax = jnp.abs(linalg.dot(_position(o.xi), n))
    fmag = linalg.norm(o.force)
    xi_max = linalg.max_abs(o.xi)
    react = xi_max >= 1.0
    better = fmag > s.peak_force
    return Summary(
        max_abs_e=jnp.maximum(s.max_abs_e, jnp.where(after, e_ax, 0.0)),
        max_abs_xi=jnp.maximum(s.max_abs_xi, jnp.where(after, xi_ax, 0.0)),
        max_abs_xi_all=jnp.maximum(s.max_abs_xi_all, xi_max),
        max_abs_e_all=jnp.maximum(s.max_abs_e_all, linalg.max_abs(_position(o.e))),
        peak_force=jnp.where(better, fmag, s.peak_force),
        t_peak_force=jnp.where(better, o.t, s.t_peak_force),
        reaction_time=s.reaction_time + jnp.where(react, dt, 0.0),
        last_reaction_t=jnp.where(react, o.t, s.last_reaction_t),
        min_inv_cond=jnp.minimum(s.min_inv_cond, o.inv_cond),
        max_abs_u=jnp.maximum(s.max_abs_u, linalg.max_abs(o.u)),
        singular=s.singular | (o.inv_cond < SINGULAR_INV_COND),
        diverged=s.diverged | diverged,
    )


def _obs(t, p, e, xi, rho, F, u, x, J, env, dtype) -> Obs:
    """What a period records: the controller's p, e, ξ, ρ and J (the plant's own in the
    ideal loop), the external force F, the applied torque u and the true state x. e, ξ, ρ
    have the task's axis count (3 or 6); pd = p − e on the position axes."""
    return Obs(
        t=t,
        p=p,
        pd=p - _position(e),
        e=e,
        xi=xi,
        rho=rho * jnp.ones(e.shape[0], dtype),
        force=F,
        u=u,
        q=x[0],
        qd=x[1],
        inv_cond=linalg.inv_cond(J),
        surface=env[0],
    )


def _stage(eng, x, t, params, env, t_contact):
    """The plant's stage at its state x and period start t: (d, p, J, M, L = chol(M), the
    external force F at p, the first-contact instant updated)."""
    d = eng.stages(*x)
    p, J = eng.site(d)
    M = eng.mass(d)
    L = linalg.cholesky(M)
    F = external_force(t, p, params, env[0])
    touched = linalg.norm(F) > params.impedance.contact_threshold
    t_contact = jnp.where((t_contact == jnp.inf) & touched, t, t_contact)
    return d, p, J, M, L, F, t_contact


def _wrench_torque(eng, d, t, params):
    """J_rᵀτ (nv,) [N·m] of the impact's torque about the site, τ = r × F_imp + profile·torque
    with r = R_e·``Impact.point`` (``Impact.point``/``torque``); None when both are None."""
    imp = params.impact
    if imp.point is None and imp.torque is None:
        return None
    _, R, _, Jr = eng.site_pose(d)
    tau = jnp.zeros(3, Jr.dtype)
    if imp.point is not None:
        r = linalg.matvec(R, imp.point.astype(R.dtype))
        tau = tau + jnp.cross(r, impact_force(t, imp))
    if imp.torque is not None:
        tau = tau + pulse(t, 1.0, imp.t_on, imp.t_off, imp.steepness) * imp.torque
    return linalg.matvec(Jr.T, tau)


def _applied(eng, d, t, F, J, params):
    """The joint torque of the external wrench at the site: J_pᵀF (+ J_rᵀτ, ``_wrench_torque``)
    (nv,) [N·m]."""
    qfrc = linalg.matvec(J.T, F)
    extra = _wrench_torque(eng, d, t, params)
    return qfrc if extra is None else qfrc + extra


def _finish(eng, d, u, F, J, M, L, t, params):
    """``eng.finish`` with the external force F at the site; with ``Impact.point``/``torque``
    the whole wrench J_pᵀF + J_rᵀτ through ``finish_applied``."""
    if params.impact.point is None and params.impact.torque is None:
        return eng.finish(d, u, F, J, M, L)
    return eng.finish_applied(d, u, _applied(eng, d, t, F, J, params), M, L)


def _substeps(eng, x_new, env_new, t, t_contact, params, cfg, h, dtype, finish):
    """Physics steps 1..substeps−1 of a control period (the control held): each re-reads
    the external force at its own state; ``finish(d, F, J, M, L, x, t) -> x'`` integrates
    one."""
    if cfg.substeps == 1:
        return x_new, env_new

    def sub(c, j):
        xc, ec = c
        tj = t + j.astype(dtype) * h
        dc = eng.stages(*xc)
        pj, Jj = eng.site(dc)
        Fj = external_force(tj, pj, params, ec[0])
        ec = surface_step(ec, Fj, tj, t_contact, params.wall, h)
        Mj = eng.mass(dc)
        return (finish(dc, Fj, Jj, Mj, linalg.cholesky(Mj), xc, tj), ec), None

    (x_new, env_new), _ = jax.lax.scan(sub, (x_new, env_new), jnp.arange(1, cfg.substeps))
    return x_new, env_new


def _traj_init(cfg: Config, dtype):
    """Remark 5's timer (``core.strategy``), or None with the paper's law (no leaves: the
    program of strategy "none" is the one without a strategy)."""
    return None if cfg.strategy == "none" else strategy_core.init(dtype)


def _traj_update(cfg: Config, params: Params, traj, t, dt, e, xi):
    """The timer after the period at t whose e and ξ the controller returned (reaction
    mode: max_i |ξ_i| ≥ 1, the law's own mode signal)."""
    if traj is None:
        return None
    react = linalg.max_abs(xi) >= 1.0
    e2 = linalg.dot(e, e)
    retract = cfg.strategy == "retract"
    return strategy_core.update(traj, params.strategy, t, dt, react, e2, retract)


def _freeze(x_new, x, diverged):
    """(next state, ok): a diverged rollout is frozen at its last good state — flagged,
    never NaN."""
    ok = (
        jnp.isfinite(linalg.dot(x_new[0], x_new[0]))  # NaN/inf in any entry
        & (linalg.max_abs(x_new[1]) < MAX_JOINT_SPEED)  # False for NaN too
        & ~diverged
    )
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), x_new, x), ok


def _typed(carry_new, carry, out, dtype):
    """Keep the carry's dtypes: with x64 on, MJX's own constants are float64 and would
    promote a float32 model's state (for true float32 arithmetic run without x64)."""
    carry_new = jax.tree_util.tree_map(lambda n, o: n.astype(o.dtype), carry_new, carry)
    if out is not None:
        out = jax.tree_util.tree_map(
            lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, out
        )
    return carry_new, out


# The engines the traced rollouts ran on: id(model) -> (model, {Config.engine asked: the
# names of the engine objects built}), written where the loop builds its engine, so that
# what the commands report (``engine_ran``) is what ran, not what the resolver says.
_RAN: dict = {}


def _engine(m, cfg: Config):
    """``backends.make(m, cfg)``, its ``name`` recorded for ``engine_ran``."""
    eng = backends.make(m, cfg)
    hit = _RAN.get(id(m))
    if hit is None or hit[0] is not m:
        hit = (m, {})
        _RAN[id(m)] = hit
    hit[1].setdefault(cfg.engine, set()).add(eng.name)
    return eng


def engine_ran(m, engine: str) -> str | None:
    """The engine ("chain" or "mjx") that the rollouts of model ``m`` asked for with
    ``Config.engine == engine`` were traced with since ``clear_cache``; None if none was
    (names joined by "+" if, against the design, several were)."""
    hit = _RAN.get(id(m))
    names = hit[1].get(engine) if hit is not None and hit[0] is m else None
    return "+".join(sorted(names)) if names else None


def _parts(m, cfg: Config):
    """(init, period) of the rollout: ``init(params) -> carry`` and
    ``period(params, carry, i) -> (carry, obs or None)``, both unbatched."""
    eng = _engine(m, cfg)
    control = controllers.REGISTRY[cfg.controller]
    h = m.opt.timestep
    dt = h * cfg.substeps
    dtype = h.dtype

    # The scan carries only the state x = eng.state(q, q̇) (MJX: (q, q̇); chain: also the
    # joints' sin/cos): every other quantity is recomputed from it each step (carrying and
    # freezing MJX's whole Data measured ≈ 4 % slower on arm3).
    def period(params, carry, i):
        x, summ, t_contact, env, traj = carry
        t = i.astype(dtype) * dt
        d, p, J, M, L, F, t_contact = _stage(eng, x, t, params, env, t_contact)
        st = controllers.State(
            t=t,
            p=p,
            J=J,
            M=M,
            L=L,
            bias=eng.bias(d),
            q=x[0],
            qd=x[1],
            t_contact=t_contact,
            traj=traj,
        )
        u, e, xi, rho = control(eng, d, st, params, cfg)
        traj = _traj_update(cfg, params, traj, t, dt, e, xi)
        obs = _obs(t, p, e, xi, rho, F, u, x, J, env, dtype)
        x_new = _finish(eng, d, u, F, J, M, L, t, params)
        env_new = surface_step(env, F, t, t_contact, params.wall, h)

        def finish(dc, Fj, Jj, Mj, Lj, xc, tj):
            return _finish(eng, dc, u, Fj, Jj, Mj, Lj, tj, params)

        x_new, env_new = _substeps(eng, x_new, env_new, t, t_contact, params, cfg, h, dtype, finish)
        x_next, ok = _freeze(x_new, x, summ.diverged)
        summ = _summary_update(summ, obs, params, dt, ~ok)
        out = obs if cfg.record == "full" else None
        return _typed((x_next, summ, t_contact, env_new, traj), carry, out, dtype)

    def init(params):
        x0 = eng.state(params.q0.astype(dtype), jnp.zeros(m.nv, dtype))
        zero = jnp.zeros((), dtype)
        inf = jnp.asarray(jnp.inf, dtype)
        return (x0, _summary_init(dtype), inf, (zero, zero), _traj_init(cfg, dtype))

    return init, period


def _plant_summary_init(dtype):
    z = jnp.zeros((), dtype)
    return PlantSummary(
        saturation_time=z,
        rate_limited_time=z,
        max_speed_ratio=z,
        over_speed=jnp.zeros((), bool),
        max_abs_u_cmd=z,
        max_abs_e_settled=z,
        max_abs_xi_before=z,
    )


def _parts_plant(m, cfg: Config):
    """(init, period) of the rollout with a perturbed plant (``Params.plant``, the steps
    of ``core.plant``): the controller reads its model (the nominal one, with the known
    part of the payload) at the measured state; the plant integrates its own inertias,
    friction and the delayed, rate-limited, saturated torque at the true state. The carry
    adds the measurement filter's state, the delay buffer (D, nv) and the last torque."""
    base = _engine(m, cfg)
    control = controllers.REGISTRY[cfg.controller]
    h = m.opt.timestep
    dt = h * cfg.substeps
    dtype = h.dtype
    nv, D = int(m.nv), cfg.max_delay

    def engines(pl):
        known = pl.payload_known
        ctrl = plant_engine.perturb(
            base, payload=(known * pl.payload_mass, pl.payload_com, known * pl.payload_inertia)
        )
        plant = plant_engine.perturb(
            base,
            payload=(pl.payload_mass, pl.payload_com, pl.payload_inertia),
            link_scale=pl.link_scale,
            armature=pl.armature,
        )
        return ctrl, plant

    def period(params, carry, i):
        x, summ, psumm, t_contact, env, meas, buf, u_prev, traj = carry
        pl = params.plant
        ctrl, eng = engines(pl)
        t = i.astype(dtype) * dt
        noise = plant_core.noise(pl.seed, i, nv, dtype)
        (q_m, qd_m), meas = plant_core.measure(pl, x[0], x[1], noise, meas, i, dt)
        # The controller's view: its model at the measured state.
        dc = ctrl.stages(*ctrl.state(q_m, qd_m))
        pc, Jc = ctrl.site(dc)
        Mc = ctrl.mass(dc)
        # The plant: its own inertias at the true state.
        d, p, J, M, L, F, t_contact = _stage(eng, x, t, params, env, t_contact)
        st = controllers.State(
            t=t,
            p=pc,
            J=Jc,
            M=Mc,
            L=linalg.cholesky(Mc),
            bias=ctrl.bias(dc),
            q=q_m,
            qd=qd_m,
            t_contact=t_contact,
            traj=traj,
        )
        u_cmd, e, xi, rho = control(ctrl, dc, st, params, cfg)
        traj = _traj_update(cfg, params, traj, t, dt, e, xi)
        u, buf, rate_limited, saturated = plant_core.actuate(pl, u_cmd, buf, u_prev, i, dt)
        obs = _obs(t, pc, e, xi, rho, F, u, x, Jc, env, dtype)

        def finish(dj, Fj, Jj, Mj, Lj, xc, tj):
            # JᵀF (+ J_rᵀτ) − τ_f(q̇) at the start of a physics step, the friction's slope
            # implicit
            qd = xc[1]
            qfrc = _applied(eng, dj, tj, Fj, Jj, params) - plant_core.friction(pl, qd)
            return eng.finish_applied(dj, u, qfrc, Mj, Lj, plant_core.friction_slope(pl, qd))

        x_new = finish(d, F, J, M, L, x, t)
        env_new = surface_step(env, F, t, t_contact, params.wall, h)

        x_new, env_new = _substeps(eng, x_new, env_new, t, t_contact, params, cfg, h, dtype, finish)
        x_next, ok = _freeze(x_new, x, summ.diverged)
        summ = _summary_update(summ, obs, params, dt, ~ok)
        ratio = linalg.max_abs(x[1] / pl.speed_limit)
        before = t < params.impact.t_on
        settled = before & (t >= plant_core.SETTLE_RHO_TAU / jnp.max(params.gains.l))
        psumm = PlantSummary(
            saturation_time=psumm.saturation_time + jnp.where(saturated, dt, 0.0),
            rate_limited_time=psumm.rate_limited_time + jnp.where(rate_limited, dt, 0.0),
            max_speed_ratio=jnp.maximum(psumm.max_speed_ratio, ratio),
            over_speed=psumm.over_speed | (ratio > 1.0),
            max_abs_u_cmd=jnp.maximum(psumm.max_abs_u_cmd, linalg.max_abs(u_cmd)),
            max_abs_e_settled=jnp.maximum(
                psumm.max_abs_e_settled, jnp.where(settled, linalg.max_abs(e), 0.0)
            ),
            max_abs_xi_before=jnp.maximum(
                psumm.max_abs_xi_before, jnp.where(before, linalg.max_abs(xi), 0.0)
            ),
        )
        out = obs if cfg.record == "full" else None
        carry_new = (x_next, summ, psumm, t_contact, env_new, meas, buf, u, traj)
        return _typed(carry_new, carry, out, dtype)

    def init(params):
        q0 = params.q0.astype(dtype)
        x0 = base.state(q0, jnp.zeros(m.nv, dtype))
        zero = jnp.zeros((), dtype)
        zv = jnp.zeros(nv, dtype)
        return (
            x0,
            _summary_init(dtype),
            _plant_summary_init(dtype),
            jnp.asarray(jnp.inf, dtype),
            (zero, zero),
            (q0, zv),
            jnp.zeros((D, nv), dtype),
            zv,
            _traj_init(cfg, dtype),
        )

    return init, period


def _split(m, params: Params, cfg: Config):
    """(init, period, unpack) for ``params``: the ideal loop (``Params.plant`` None) or the
    perturbed one; ``unpack(carry) -> (summary, plant summary or None)``."""
    if params.plant is None:
        init, period = _parts(m, cfg)
        return init, period, lambda c: (c[1], None)
    init, period = _parts_plant(m, cfg)
    return init, period, lambda c: (c[1], c[2])


def _rollout(m, params: Params, cfg: Config):
    init, period, unpack = _split(m, params, cfg)
    carry, obs = jax.lax.scan(
        lambda c, i: period(params, c, i), init(params), jnp.arange(cfg.n_steps)
    )
    summ, psumm = unpack(carry)
    return Rollout(obs=obs, summary=summ, plant=psumm)


def _rollout_batch(m, params: Params, cfg: Config):
    """``vmap(_rollout)`` with the batch as the trailing axis of every carried and
    intermediate array (structure of arrays): the scan steps [..., batch] arrays, so each
    per-rollout scalar is one contiguous [batch] vector. Returns batch-leading leaves."""
    init, period, unpack = _split(m, params, cfg)

    def last(x):
        return jnp.moveaxis(x, 0, -1)

    def first(x):
        return jnp.moveaxis(x, -1, 0)

    pT = jax.tree_util.tree_map(last, params)
    carry0 = jax.vmap(init, in_axes=-1, out_axes=-1)(pT)
    body = jax.vmap(period, in_axes=(-1, -1, None), out_axes=-1)
    carry, obs = jax.lax.scan(lambda c, i: body(pT, c, i), carry0, jnp.arange(cfg.n_steps))
    summ, psumm = jax.tree_util.tree_map(first, unpack(carry))
    obs = None if obs is None else jax.tree_util.tree_map(first, obs)
    return Rollout(obs=obs, summary=summ, plant=psumm)


# ------------------------------------------------------------------------- public API

# The one program cache: compiled programs per (model, cfg, name). The model is closed
# over rather than traced: MJX's tree scans index the model's arrays, and as compile-time
# constants they fold away (measured: 1.7x faster on arm3, ~100x on the LWR4+ than a
# traced model). Params stay traced, so new gain values never recompile. The cache holds a
# reference to each model so that its id is never reused; ``clear_cache()`` empties it.
_COMPILED: dict = {}


def program(m, cfg: Config, name: str, make):
    """The compiled program ``name`` for (model ``m``, ``cfg``), built once by ``make()``.

    ``make`` returns a jitted function that closes over ``m`` and ``cfg`` (e.g. the
    tuner's forward-mode derivative of ``simulate``); later calls return the same object,
    so the program compiles once per input shape. ``name`` must identify the program.
    """
    key = (id(m), cfg, name)
    hit = _COMPILED.get(key)
    if hit is None or hit[0] is not m:
        hit = (m, make())
        _COMPILED[key] = hit
    return hit[1]


def simulate(m, params: Params, cfg: Config) -> Rollout:
    """The rollout as a plain traceable function (not jitted, not validated): compose it
    with ``jax.jvp``/``jax.vmap`` inside your own jitted program (use ``program`` to cache
    it). ``rollout`` is this, validated and compiled."""
    return _rollout(m, params, cfg)


def _compiled(m, cfg: Config, batched: bool, reduce=None):
    def make():
        def one(params):
            out = _rollout(m, params, cfg)
            return out if reduce is None else reduce(out)

        def batch(params):
            out = _rollout_batch(m, params, cfg)
            return out if reduce is None else jax.vmap(reduce)(out)

        return jax.jit(batch if batched else one)

    return program(m, cfg, ("batch" if batched else "single", reduce), make)


def clear_cache() -> None:
    """Forget every compiled program (and the models they and the chain engine hold)."""
    _COMPILED.clear()
    _RAN.clear()
    chain.clear_cache()


def rollout(m, params: Params, cfg: Config) -> Rollout:
    """Simulate one closed-loop rollout (jitted; vmap over ``params`` for batches).

    Args:
      m: ``mjx.Model`` from ``make_model`` (its ``opt.timestep`` is the physics step).
      params: ``Params`` (unbatched leaves; e.g. ``robots.get(name).params()``).
      cfg: ``Config`` (static).
    Returns:
      ``Rollout``: ``obs`` stacked over ``cfg.n_steps`` control periods (or None) and
      the ``Summary``.
    Raises:
      ValueError: on concrete bad input — gains (``law.validate_gains``), K_v ≤ 0, a
        control period too coarse for k and ρ∞ (``theorem1.check_discretisation``), unknown site.
    """
    if checks.is_concrete(params):
        _validate(m, params, cfg)
    return _compiled(m, cfg, batched=False)(params)


def _check_rot_discretisation(gains, dt) -> None:
    """``theorem1.check_discretisation`` for ``Params.rot.gains`` (the message names them):
    the rotation axes are the same sampled scalar loop. Measured on the Panda after a 14 N
    pulse: k = 1 rad/s, ρ∞ = 2 mrad at 1 kHz (r = 1.23) settles into a period-2 limit cycle
    (|q̇| 0.5 rad/s, |u| 200 N·m for good); r = 0.99 and r = 0.62 come to rest."""
    try:
        theorem1.check_discretisation(gains.k, gains.rho_inf, dt)
    except ValueError as err:
        raise ValueError(f"Params.rot.gains: {err}") from None


def _validate(m, params: Params, cfg: Config) -> None:
    law.validate_gains(params.gains)
    checks.positive("kv", params.kv)
    if cfg.controller == "proposed":
        dt = float(np.asarray(m.opt.timestep)) * cfg.substeps
        theorem1.check_discretisation(params.gains.k, params.gains.rho_inf, dt)
    validate_pose(params, cfg, int(m.nv))
    if cfg.controller == "proposed" and params.rot is not None:
        _check_rot_discretisation(params.rot.gains, dt)
    nq = int(m.nq)
    if np.shape(params.q0)[-1:] != (nq,):
        raise ValueError(f"q0 must have shape (..., {nq}), got {np.shape(params.q0)}")
    model.site_id(m, cfg.site)
    eng = backends.make(m, cfg)  # an engine that does not cover the model raises here
    if cfg.strategy != "none":
        horizon = float(np.asarray(m.opt.timestep)) * cfg.substeps * cfg.n_steps
        strategy_core.validate(params.strategy, params.task, cfg.strategy, horizon)
    if params.plant is not None:
        plant_core.validate(params.plant, int(m.nv), cfg.max_delay)
        if np.any(np.asarray(params.plant.payload_mass) > 0):
            plant_engine.check_payload_site(eng)


def rollout_batch(m, params: Params, cfg: Config, *, reduce=None):
    """``rollout`` vmapped over a leading batch axis of every ``params`` leaf (jitted once
    per batch size, ``cfg`` and ``reduce``; new values never recompile). Use ``broadcast``
    to build the batch. ``reduce``: an optional traceable ``Rollout -> pytree`` applied to
    each rollout inside the compiled program (e.g. a few fields of ``obs``), so that only
    its result leaves the device; pass the same function object to reuse the program.
    Raises ``ValueError`` on concrete bad input, like ``rollout``."""
    if checks.is_concrete(params):
        _validate(m, params, cfg)
    return _compiled(m, cfg, batched=True, reduce=reduce)(params)
