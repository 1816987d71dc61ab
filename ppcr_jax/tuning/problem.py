"""The tuning problem: targets, tuned set, path data and a-priori (outcome) constraints.

Any registered robot (``robots.get``) and any registered scenario with a force pulse
(``Scenario.force``: "pulse", "push", ...). The pulse's timing, axis and edges, the
feed-forward variant and how the mode is read come from the scenario on that robot
(``scenarios.params``, ``Scenario.feedforward``/``mode_axes``); on arm3 "pulse" is the
paper's Fig. 6 experiment (section 4.1): an x-pulse at 0.95-1.05 s on the quintic.

Targets
  F*  the largest pulse amplitude F_E that stays nominal (max_t |ξ(t)·n| < 1 for the
      scenario's "axis" mode reading, max_t,i |ξ_i| < 1 for "any").
  K   F_ref / max_t |e(t)·n| at F_E = F_ref, which must be a reaction-mode impact.

Outcome constraints checked before any simulation (``Problem.prior``):
  reaction_mode_at_f_ref   K is measured in reaction mode, so F_target must stay below
                           F_ref by ``REACTION_MARGIN``.
  stiffness_floor          in reaction mode ė ≤ d, so max|e| ≤ ρ(t_on) + F_ref∫δ_t dt and
                           K ≥ K_floor for every admissible gain (K_v fixed ⇒ a floor).
  theorem1_discretisation  k_min(kv) ≥ k_max: Theorem 1 and the discretisation limit
                           cannot both hold for F_target.

kv is a scale on the robot's K_v pattern: K_v = kv·``Robot.kv_pattern`` (arm3: pattern I,
paper kv = 15; LWR4+: pattern diag(25, 50, 25, 25, 2.5, 0.25, 0.025), paper kv = 1).

Units: N, m, s; k [m/s], k_s, l [1/s], ρ∞ [m], kv [–, a scale of the pattern's N·m·s/rad].
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from .. import engine, robots, scenarios
from ..core import law
from ..core import theorem1 as core_theorem1
from ..core.signals import pulse, quintic
from ..core.types import AXES, Config, Params, replace
from ..robots import ik
from .theorem1 import (
    BOUND_EPS,
    DEFAULT_THEOREM1,
    K_OFF_FRACTION,
    KIND,
    THEOREM1_MODELS,
    Spec,
    _delta_jit,
    _kv_for_theorem1,
)

GAINS = ("k", "ks", "rho_inf", "kv", "l")
DEFAULT_TUNE = ("k", "ks", "rho_inf")
# The built-in scenarios with a force pulse (any registered one with ``Scenario.force`` works).
SCENARIOS = ("pulse", "push")
F_REF_DEFAULT = 40.0
# K is measured at F_ref in reaction mode; with F* close to F_ref the escape comes late in
# the pulse and max|e| is a few ρ∞ (K at 11 N for F* = 10.8 N is 1577 N/m vs 654 at 40 N),
# so the target threshold must stay 10 % below F_ref.
REACTION_MARGIN = 0.1
RHO_INF_MAX_FRACTION = 0.5  # ρ∞ ≤ ρ0/2 keeps ρ0 > ρ∞ with room for the funnel to shrink
# Lower end of kv's box when kv is tuned, as a fraction of the robot's default scale
# (arm3: 15 × 1/15 = 1, i.e. K_v ≥ 1·I; the LWR4+: 1/15 of the paper's K_v), and never
# above half the inner-loop bound.
KV_MIN_FRACTION = 1.0 / 15.0
# The tuner's rollouts end this long after the pulse (or at the scenario's horizon if that
# is sooner): max|e| and max|ξ| peak by t_off + 0.1 s in every case seen.
HORIZON_AFTER_PULSE_S = 0.3
# The path data (J, M) are sampled every control period inside the pulse window
# [t_on − before, t_off + after] and every ``PATH_STRIDE`` periods elsewhere [s, s, –].
WINDOW_BEFORE_S = 0.1
WINDOW_AFTER_S = 0.3
PATH_STRIDE = 10


@dataclasses.dataclass(frozen=True)
class Constraint:
    """A violated or binding constraint: ``name`` (see module doc), a one-line
    ``message`` with the numbers, and the numbers in ``detail``."""

    name: str
    message: str
    detail: dict


@dataclasses.dataclass(frozen=True)
class Problem:
    """A tuning problem (host data; the ``mjx.Model`` is passed separately).

    Attributes:
      threshold_N, stiffness_N_per_m, f_ref_N: targets F*, K and the reference impact.
      tune: tuned gains (subset of ``GAINS``, in ``GAINS`` order).
      scenario: the scenario's name; robot: the ``robots.Robot``; dt [s], theorem1: as
        given to ``make_problem``.
      params: the scenario's ``Params`` on the robot (its gains for the fixed ones).
      cfg: ``Config`` of the tuner's rollouts (summary, short horizon, the scenario's
        feed-forward).
      mode_axes: "axis" or "any", how the scenario reads the mode (which ``Summary``
        field, max_abs_xi or max_abs_xi_all, decides nominal vs reaction).
      spec: ``theorem1.Spec`` of the reparametrisation.
      e0: e(0) = p_e(q0) − p_d(0) [m]; lam_min_M: min eigenvalue of M along the path.
      prior: constraints violated before any simulation (empty: none).
      axis: "x" | "y" | "z", the pulse's direction (default: the robot's stiffness axis).
      max_delay: the control delay [periods] the sampled-loop limits are derived for;
        inner_loop_limit: the inner loop's limit on dt·λ_max(M⁻¹K_v) for it
        (``delay_limits``); path_q: (W, nq) the nominal path's configurations over the
        pulse window [rad].
    """

    threshold_N: float
    stiffness_N_per_m: float
    f_ref_N: float
    tune: tuple
    scenario: str
    robot: robots.Robot
    dt: float
    theorem1: str
    params: Params
    cfg: Config
    mode_axes: str
    spec: Spec
    e0: np.ndarray
    lam_min_M: float
    prior: tuple
    axis: str = "x"
    max_delay: int = 0
    inner_loop_limit: float = core_theorem1.INNER_LOOP_LIMIT
    path_q: np.ndarray | None = None

    @property
    def targets(self) -> dict:
        return {
            "threshold_N": self.threshold_N,
            "K_reaction_N_per_m": self.stiffness_N_per_m,
            "f_ref_N": self.f_ref_N,
        }


def setup(robot="arm3", dt: float = 1e-3):
    """The float64 ``mjx.Model`` of ``robot`` (name or ``Robot``) at control period ``dt``
    [s] that the tuners run on."""
    _require_x64()
    return engine.make_model(robots.get(robot).load(), jnp.float64, dt=dt)


def _require_x64():
    if not jax.config.jax_enable_x64:
        raise ValueError(
            "tuning needs float64: call jax.config.update('jax_enable_x64', True) first"
        )


def _parse_tune(tune) -> tuple:
    if isinstance(tune, str):
        names = [t.strip() for t in tune.split(",") if t.strip()]
    else:
        names = [str(t) for t in tune]
    if not names:
        raise ValueError(f"--tune must name at least one of {', '.join(GAINS)}")
    bad = [n for n in names if n not in GAINS]
    if bad:
        raise ValueError(f"--tune: unknown gain {bad[0]!r}; choose from {', '.join(GAINS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"--tune lists a gain twice: {','.join(names)}")
    return tuple(g for g in GAINS if g in names)


def _positive_target(name, value):
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return v


class _PathData(NamedTuple):
    """The nominal path's host data (``_path``); W periods in the pulse window, S sampled
    points of the whole path."""

    jtn: np.ndarray  # (W, nv) J(q_t)ᵀ n
    minv: np.ndarray  # (W, nv, nv) M(q_t)⁻¹
    pulse: np.ndarray  # (W,) |F(t)| / F_E
    M: np.ndarray  # (S, nv, nv) M(q) at every sampled point of the whole path
    lam_min: float  # min eigenvalue of M over the path [kg·m²]
    e0: np.ndarray  # (3,) e(0) = p_e(q0) − p_d(0) [m]
    q_win: np.ndarray  # (W, nq) the window's configurations [rad]


def _path(robot: robots.Robot, params: Params, dt, duration) -> _PathData:
    """Nominal path (IK of p_d(t) from q0) of the scenario, sampled every control period
    in the pulse window and every ``PATH_STRIDE`` periods elsewhere (``_PathData``).
    M is ``robot.inertia`` (MuJoCo C), J the site's translational Jacobian.
    """
    model = robot.load()
    data = mujoco.MjData(model)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.site)
    task = jax.tree_util.tree_map(np.asarray, params.task)
    imp = jax.tree_util.tree_map(np.asarray, params.impact)
    n = np.asarray(imp.direction, dtype=float)
    t_all = np.arange(int(round(duration / dt))) * dt
    t0w, t1w = float(imp.t_on) - WINDOW_BEFORE_S, float(imp.t_off) + WINDOW_AFTER_S
    q = np.asarray(params.q0, dtype=float)
    jtn, minv, t_win, Ms, q_win = [], [], [], [], []
    nv = model.nv
    for i, t in enumerate(t_all):
        in_win = t0w <= t <= t1w
        if not (in_win or i % PATH_STRIDE == 0):
            continue
        pd = np.asarray(quintic(t, task)[0])
        q = ik.ik_position(model, robot.site, pd, q).q
        M = robot.inertia(q)
        Ms.append(M)
        if in_win:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            jacp = np.zeros((3, nv))
            mujoco.mj_jacSite(model, data, jacp, None, sid)
            jtn.append(jacp.T @ n)
            minv.append(np.linalg.inv(M))
            t_win.append(t)
            q_win.append(q.copy())
    prof = np.abs(
        np.asarray(pulse(np.array(t_win), 1.0, imp.t_on, imp.t_off, imp.steepness), dtype=float)
    )
    Ms = np.array(Ms)
    lam_min = float(np.min(np.linalg.eigvalsh(Ms)[:, 0]))
    e0 = robot.hold_point(params.q0) - np.asarray(quintic(0.0, task)[0])
    return _PathData(np.array(jtn), np.array(minv), prof, Ms, lam_min, e0, np.array(q_win))


# The delay-aware limits live with Theorem 1 (``core.theorem1.delay_limits``).
delay_limits = core_theorem1.delay_limits


class _Request(NamedTuple):
    """A validated ``make_problem`` request (targets [N, N/m, N], dt [s])."""

    threshold_N: float
    stiffness_N_per_m: float
    f_ref_N: float
    tune: tuple
    scenario: scenarios.Scenario
    robot: robots.Robot
    theorem1: str
    dt: float
    max_delay: int


class _Setting(NamedTuple):
    """The scenario on the robot: its ``Params`` (pulse along ``axis``), the tuner's
    rollout ``Config`` and the path checks' span ``duration`` [s]."""

    params: Params
    axis: str
    cfg: Config
    duration: float


def make_problem(
    threshold,
    stiffness,
    *,
    tune=DEFAULT_TUNE,
    f_ref=F_REF_DEFAULT,
    scenario: str = "pulse",
    robot="arm3",
    dt: float = 1e-3,
    theorem1: str = DEFAULT_THEOREM1,
    duration: float | None = None,
    axis: str | None = None,
    max_delay: int = 0,
    engine: str = "auto",
) -> Problem:
    """Validate the request and build the ``Problem`` (no rollout; ~1 s of IK on host).

    Args:
      threshold: target nominal-mode threshold F* [N] > 0.
      stiffness: target reaction stiffness K at ``f_ref`` [N/m] > 0.
      tune: gains to tune, a subset of ``GAINS`` (list or "k,ks,rho_inf"); kv is a scale
        on the robot's K_v pattern (K_v = kv·``Robot.kv_pattern``).
      f_ref: reference impact of the stiffness [N] > 0.
      scenario: a registered scenario with a force pulse ("pulse", "push", ...).
      robot: a registered robot's name or a ``robots.Robot``.
      dt: control period [s].
      theorem1: Theorem-1 disturbance model, one of ``THEOREM1_MODELS``.
      duration: the trajectory's span used for the path checks [s] (default: the
        scenario's horizon on the robot).
      axis: "x", "y" or "z": the pulse's direction (default: the robot's stiffness axis).
      max_delay: the largest control delay [periods] of the plant: the discretisation
        and inner-loop limits are those of ``delay_limits(max_delay)``.
      engine: the rollouts' engine (``Config.engine``).
    Raises:
      ValueError: non-positive targets, unknown gain/robot/scenario/model, a scenario
        without a force pulse, or fixed gains that violate the discretisation limits
        (naming the parameter).
    """
    _require_x64()
    req = _validate(threshold, stiffness, f_ref, tune, scenario, robot, theorem1, dt, max_delay)
    setting = _setting(req, axis, duration, engine)
    path = _path(req.robot, setting.params, req.dt, setting.duration)
    prob = _assemble(req, setting, path)
    _check_fixed(prob)
    prob = _with_kv_lo(prob, _kv_lo_box(prob))
    return dataclasses.replace(prob, prior=tuple(_prior_constraints(prob)))


def _validate(threshold, stiffness, f_ref, tune, scenario, robot, theorem1, dt, max_delay):
    """``make_problem``'s arguments checked (ValueError naming the flag) as a ``_Request``."""
    F_t = _positive_target("--threshold", threshold)
    K_t = _positive_target("--stiffness", stiffness)
    f_ref = _positive_target("--f-ref", f_ref)
    names = _parse_tune(tune)
    sc = _pulse_scenario(scenario)
    try:
        rb = robots.get(robot)
    except ValueError as exc:
        raise ValueError(f"--robot: {exc}") from None
    sc.check(rb)
    if theorem1 not in THEOREM1_MODELS:
        raise ValueError(
            f"--theorem1 must be one of {', '.join(THEOREM1_MODELS)}, got {theorem1!r}"
        )
    _positive_target("dt", dt)
    if not (isinstance(max_delay, int) and max_delay >= 0):
        raise ValueError(f"max_delay must be an int >= 0 (control periods), got {max_delay!r}")
    return _Request(F_t, K_t, f_ref, names, sc, rb, theorem1, dt, max_delay)


def _pulse_scenario(scenario: str) -> scenarios.Scenario:
    """The registered scenario ``scenario``, which must have a force pulse."""

    def with_force():
        return ", ".join(n for n in scenarios.names() if scenarios.get(n).force)

    try:
        sc = scenarios.get(scenario)
    except ValueError:
        raise ValueError(
            f"--scenario must be a registered scenario with a force pulse ({with_force()}), "
            f"got {scenario!r}"
        ) from None
    if not sc.force:
        raise ValueError(
            f"--scenario {sc.name!r} has no force pulse; the tuner needs one ({with_force()})"
        )
    return sc


def _setting(req: _Request, axis, duration, engine: str) -> _Setting:
    """The scenario's ``Params`` on the robot with the pulse along ``axis``, the tuner's
    short-horizon summary ``Config`` and the path checks' span."""
    sc, rb, dt = req.scenario, req.robot, req.dt
    params = scenarios.params(sc, rb, jnp.float64)
    axis = rb.stiffness.axis if axis is None else axis
    if axis not in AXES:
        raise ValueError(f"--axis must be one of x, y, z, got {axis!r}")
    params = replace(params, **{"impact.direction": AXES[axis]})
    horizon = float(sc.duration(rb))
    duration = horizon if duration is None else _positive_target("duration", duration)
    t_end = min(horizon, float(params.impact.t_off) + HORIZON_AFTER_PULSE_S)
    cfg = Config(
        n_steps=int(round(t_end / dt)),
        feedforward=sc.feedforward(rb),
        kind=KIND,
        record="summary",
        site=rb.site,
        engine=engine,
    )
    return _Setting(params, axis, cfg, duration)


def _spec(req: _Request, params: Params, path: _PathData, limit: float, inner_limit: float):
    """The reparametrisation's ``Spec``: the gains' boxes from the discretisation limit
    (k, ρ∞) and the inner-loop limit along the path and at q0 (kv), and the path data."""
    rb, dt, names = req.robot, req.dt, req.tune
    g = params.gains
    kv_pattern = np.asarray(rb.kv_pattern, dtype=float)
    rho0 = float(g.rho0)
    fixed = np.array([float(g.k), float(g.k_s), float(g.rho_inf), float(rb.kv), float(g.l)])
    rho_inf_hi = RHO_INF_MAX_FRACTION * rho0 if "rho_inf" in names else fixed[2]
    k_hi = (
        limit
        * rho_inf_hi
        / core_theorem1.discretisation_ratio(1.0, 1.0, dt, KIND)
        / (1.0 + BOUND_EPS)
    )
    # inner loop: dt·λ_max(M⁻¹K_v) ≤ L along the whole path and at q0 (where the rollout
    # starts and ``analysis.check_gains`` checks it: on arm3 p_e(q0) ≠ p_d(0), and q0's
    # λ_max is the larger; without it the grid tuner returned kv 18.35 > 18.04); linear in kv
    M_all = np.concatenate([path.M, rb.inertia(np.asarray(params.q0, float))[None]])
    inner_unit = core_theorem1.inner_loop_ratio(kv_pattern, M_all, dt)
    kv_hi = inner_limit / inner_unit / (1.0 + BOUND_EPS)
    spec = Spec(
        f_guard=req.threshold_N,
        dt=dt,
        limit=limit,
        rho0=rho0,
        rho_inf_hi=rho_inf_hi,
        k_hi=k_hi,
        kv_lo=min(KV_MIN_FRACTION * rb.kv, 0.5 * kv_hi),
        kv_hi=kv_hi,
        fixed=fixed,
        kv_pattern=kv_pattern,
        jtn=path.jtn,
        minv=path.minv,
        pulse=path.pulse,
        h_m=law.h_max(KIND),
    )
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), spec)


def _assemble(req: _Request, setting: _Setting, path: _PathData) -> Problem:
    """The ``Problem`` of the request (no a-priori constraints yet; kv's box as built)."""
    limit, inner_limit = delay_limits(req.max_delay)
    return Problem(
        threshold_N=req.threshold_N,
        stiffness_N_per_m=req.stiffness_N_per_m,
        f_ref_N=req.f_ref_N,
        tune=req.tune,
        scenario=req.scenario.name,
        robot=req.robot,
        dt=float(req.dt),
        theorem1=req.theorem1,
        params=setting.params,
        cfg=setting.cfg,
        mode_axes=req.scenario.mode_axes(req.robot),
        spec=_spec(req, setting.params, path, limit, inner_limit),
        e0=np.asarray(path.e0),
        lam_min_M=path.lam_min,
        prior=(),
        axis=setting.axis,
        max_delay=req.max_delay,
        inner_loop_limit=inner_limit,
        path_q=path.q_win,
    )


def _kv_lo_box(prob: Problem) -> float:
    """Lower end of kv's box before Theorem 1: ``KV_MIN_FRACTION`` of the robot's default
    scale, never above half the inner-loop bound."""
    return min(KV_MIN_FRACTION * prob.robot.kv, 0.5 * float(prob.spec.kv_hi))


def _with_kv_lo(prob: Problem, kv_lo_box: float) -> Problem:
    """``prob`` with kv's lower bound: the box's ``kv_lo_box`` or, when kv is tuned with
    Theorem 1 on, the kv below which k's box [k_min(kv), k_cap] would be empty (k_min(kv)
    grows as kv shrinks; k fixed: Theorem 1 bounds kv instead of k)."""
    names, theorem1 = prob.tune, prob.theorem1
    prob = dataclasses.replace(prob, spec=prob.spec._replace(kv_lo=jnp.float64(kv_lo_box)))
    if "kv" in names and ("k" in names or theorem1 != "off"):
        k_cap = 0.999 * float(prob.spec.k_hi) if "k" in names else float(prob.spec.fixed[0])
        model, factor = ("static", K_OFF_FRACTION) if theorem1 == "off" else (theorem1, 1.0)
        kv_lo = _kv_for_theorem1(prob, k_cap, model, factor)
        prob = dataclasses.replace(prob, spec=prob.spec._replace(kv_lo=jnp.float64(kv_lo)))
    return prob


def _check_fixed(prob: Problem):
    """Fixed gains must themselves respect the discretisation limits (bad input)."""
    fx = np.asarray(prob.spec.fixed)
    L, dt = float(prob.spec.limit), prob.dt
    if "kv" not in prob.tune and fx[3] > float(prob.spec.kv_hi) * (1 + 2 * BOUND_EPS):
        raise ValueError(
            f"fixed kv = {fx[3]:g} (K_v = kv * the K_v pattern of {prob.robot.name}) breaks "
            f"the inner-loop limit dt*lambda_max(M^-1 K_v) <= "
            f"{prob.inner_loop_limit:g} along the path (kv <= "
            f"{float(prob.spec.kv_hi):.3g}); tune kv or lower it"
        )
    if "k" not in prob.tune and "rho_inf" not in prob.tune:
        core_theorem1.check_discretisation(fx[0], fx[2], dt, L)


# ------------------------------------------------------------ a-priori feasibility


def _prior_constraints(prob: Problem) -> list:
    out = []
    sp = prob.spec
    F_t, K_t, f_ref = prob.threshold_N, prob.stiffness_N_per_m, prob.f_ref_N
    f_cap = (1.0 - REACTION_MARGIN) * f_ref
    if F_t > f_cap:
        out.append(
            Constraint(
                "reaction_mode_at_f_ref",
                f"target threshold {F_t:g} N is not below F_ref = {f_ref:g} N by "
                f"{REACTION_MARGIN:.0%} (<= {f_cap:g} N): the stiffness at F_ref would not be "
                "measured in reaction mode",
                {"threshold_N": F_t, "f_ref_N": f_ref, "max_threshold_N": f_cap},
            )
        )
    fx = np.asarray(sp.fixed)
    tuned = prob.tune
    kv_best = float(sp.kv_hi) if "kv" in tuned else fx[3]
    if prob.theorem1 != "off":
        d = float(_delta_jit(jnp.asarray(kv_best * np.asarray(sp.kv_pattern)), sp, prob.theorem1))
        k_min = F_t * d / float(sp.h_m)
        k_cap = float(sp.k_hi) if "k" in tuned else fx[0]
        if k_min >= k_cap:
            f_max = float(sp.h_m) * k_cap / d
            what = (
                f"the discretisation limit with rho_inf <= {float(sp.rho_inf_hi):g} m needs "
                f"k <= {float(sp.k_hi):.4g}"
                if "k" in tuned
                else f"k is fixed at {fx[0]:g}"
            )
            out.append(
                Constraint(
                    "theorem1_discretisation" if "k" in tuned else "theorem1",
                    f"Theorem 1 needs k > F*delta/h_M = {k_min:.4g} m/s for {F_t:g} N "
                    f"(delta = {d:.4g} m/s/N at kv = {kv_best:.3g}), but {what}: "
                    f"at most {f_max:.3g} N is reachable",
                    {"k_min": k_min, "k_max": k_cap, "max_threshold_N": f_max},
                )
            )
    # stiffness floor: in reaction mode ė <= d, so max e <= rho(t_on) + F_ref ∫ δ_t dt
    kv_low = float(sp.kv_lo) if "kv" in tuned else fx[3]
    kvv = kv_low * np.asarray(sp.kv_pattern)
    impulse = prob.dt * float(
        np.sum(np.asarray(sp.pulse) * np.sum(np.asarray(sp.jtn) ** 2 / kvv, axis=-1))
    )
    rho_hi = float(sp.rho_inf_hi) if "rho_inf" in tuned else fx[2]
    t_on = float(prob.params.impact.t_on)
    decay = 1.0 if "l" in tuned else math.exp(-fx[4] * t_on)  # l → 0 keeps ρ at ρ0
    rho_on = rho_hi + (float(sp.rho0) - rho_hi) * decay
    K_floor = f_ref / (rho_on + f_ref * impulse)
    if K_t < K_floor:
        out.append(
            Constraint(
                "stiffness_floor",
                f"target stiffness {K_t:g} N/m is below the floor {K_floor:.4g} N/m: in "
                f"reaction mode max|e| <= rho(t_on) + F_ref*int(delta dt) = {rho_on:.3g} + "
                f"{f_ref * impulse:.4g} m for every admissible gain with kv >= {kv_low:.3g}",
                {"K_floor_N_per_m": K_floor, "rho_on_m": rho_on, "impulse_m_per_N": impulse},
            )
        )
    return out


def retarget(prob: Problem, stiffness: float, threshold: float | None = None) -> Problem:
    """``prob`` with another stiffness target [N/m] and, if given, threshold target [N]
    (Theorem 1's guarded force and kv's Theorem-1 bound follow it; the a-priori
    constraints are re-checked); the path data do not depend on them, so no IK runs."""
    K_t = _positive_target("--stiffness", stiffness)
    new = dataclasses.replace(prob, stiffness_N_per_m=K_t, prior=())
    if threshold is not None:
        F_t = _positive_target("--threshold", threshold)
        new = dataclasses.replace(
            new, threshold_N=F_t, spec=new.spec._replace(f_guard=jnp.float64(F_t))
        )
        new = _with_kv_lo(new, _kv_lo_box(prob))
    return dataclasses.replace(new, prior=tuple(_prior_constraints(new)))


def _closest_problem(prob: Problem) -> Problem:
    """The same problem with targets moved onto what the prior constraints allow."""
    F_t, K_t = prob.threshold_N, prob.stiffness_N_per_m
    for c in prob.prior:
        if "max_threshold_N" in c.detail:
            F_t = min(F_t, 0.95 * c.detail["max_threshold_N"])  # room for conservatism
        if c.name == "stiffness_floor":
            K_t = max(K_t, 1.02 * c.detail["K_floor_N_per_m"])
    spec = prob.spec._replace(f_guard=jnp.float64(F_t))
    return dataclasses.replace(prob, threshold_N=F_t, stiffness_N_per_m=K_t, spec=spec, prior=())
