"""Safety targets: tune so that a collision with an ISO/TS 15066 body region stays inside
its limits, and find the speed up to which it does.

``tune_safe`` runs the threshold/stiffness tuner (``frontend.tune``), then collides the
tuned gains with the region at the requested speed (``analysis.safety.collide``, the
``collision`` scenario). If the quasi-static force exceeds F_qs, the reaction stiffness is
what moves it (measured on the Panda at 0.1 m/s, clamped hand, by
``benchmarks/safety_sensitivity.py``: k ×½ or ρ∞ ×1.5 change it by < 0.4 %, k_s ×⅓ cuts it
4.5×, K_v ×½ 1.8×; both also set K), so the stiffness target is lowered by the measured
excess and the tuner runs again, up to ``MAX_ROUNDS`` times, while the excess keeps
falling. A transient peak above F_T is not moved by the gains in that way (it is set by
the arm's momentum at contact): it is reported with the largest speed at which the tuned
gains stay inside (``analysis.safety.max_speed``) as the closest point. The result is
feasible only if every target holds: threshold, stiffness, and the region's limits;
otherwise the last point is the closest one and the binding constraint is named.

Before any simulation the speed is checked against the arm's reflected inertia
(``prior``): a rigid arm of effective mass m_R hitting the body at V already gives
F = V·√(μ_c K) (μ_c = m_R clamped, (1/m_H + 1/m_R)⁻¹ free), and no gains brake the arm
much within the contact's first quarter period (≈ 10 ms for a hand), so a speed whose
F exceeds F_T by more than ``INERTIA_MARGIN`` is infeasible at any gains;
F_T/√(μ_c K) is then an upper bound on the feasible speed, and the closest point reported
is the tuned gains' simulated limit speed below it.

The report (``safety.md``, ``safety.json``, ``safety_force.png``) is
``tuning.safety_report.safety_report``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .. import analysis, scenarios
from ..analysis import safety as asafety
from ..core import gainsfile, iso15066, jsonio
from ..core import strategy as strategy_core
from ..core.gainsfile import GAINS_FORMAT
from ..scenarios import collision
from .clamping import Collider, choose_leaves
from .evaluate import gains_params
from .frontend import tune
from .problem import Problem, retarget
from .result import ACCEPT_STIFFNESS_REL, ACCEPT_THRESHOLD_N

__all__ = [
    "INERTIA_MARGIN",
    "MAX_ROUNDS",
    "SafetyResult",
    "inertia_bound",
    "nominal_stiffness",
    "save_gains",
    "load_gains",
    "tune_safe",
]

MAX_ROUNDS = 4
# The inertia prior refuses a speed only when the rigid arm's own peak exceeds F_T by
# this: the controller can brake a little during the contact (measured on the Panda's
# clamped hand: the stiff impedance's peak 553.8 N where V·√(m_R K) = 560 N, −1.1 %).
INERTIA_MARGIN = 0.05
# Each round aims this far inside the violated limit (the forces are not exactly
# proportional to K: measured 0.7-1.0 power on the Panda).
ROUND_MARGIN = 0.9
REPORT_REGIONS = ("hand", "lower_arm", "chest", "back")


@dataclasses.dataclass
class SafetyResult:
    """Outcome of ``tune_safe``.

    result: the last ``TuneResult`` (its targets are the round's; ``targets`` here are
    the user's); region, contact; speed [m/s] or None; collision: the collision metrics
    at ``speed`` (dict) or None; v_max [m/s] and at_v_max (when ``maximize``); feasible;
    binding_constraints (list of {name, message, detail}); rounds (list of dicts);
    prior (list of violated a-priori constraints); scenario ({"scenario": "collision" |
    "clamping", "through_m", "depth_m", "strategy"}); strategy (the post-impact strategy's
    name and leaves, or None); strategy_search (the leaves' grid search, or None).
    """

    result: object
    targets: dict
    region: str
    contact: str
    speed: float | None
    collision: dict | None
    v_max: float | None
    at_v_max: dict | None
    feasible: bool
    binding_constraints: list
    rounds: list
    prior: list
    m_R_kg: float
    scenario: dict | None = None
    strategy: dict | None = None
    strategy_search: dict | None = None

    def to_dict(self) -> dict:
        d = self.result.to_dict()
        reg = iso15066.region(self.region)
        d.update(
            targets=self.targets,
            feasible=self.feasible,
            binding_constraint=(
                self.binding_constraints[0]["name"] if self.binding_constraints else None
            ),
            binding_constraints=self.binding_constraints,
            safety={
                "region": self.region,
                "region_name": reg.name,
                "F_T_N": reg.F_T,
                "F_qs_N": reg.F_qs,
                "K_N_per_m": reg.K,
                "m_H_kg": reg.m_H,
                "m_R_kg": self.m_R_kg,
                "contact": self.contact,
                "depth_m": (self.scenario or {}).get("depth_m", collision.DEPTH_M),
                "scenario": (self.scenario or {}).get("scenario", "collision"),
                "through_m": (self.scenario or {}).get("through_m"),
                "strategy": self.strategy,
                "strategy_search": self.strategy_search,
                "speed_m_per_s": self.speed,
                "collision": self.collision,
                "v_max_m_per_s": self.v_max,
                "at_v_max": self.at_v_max,
                "rounds": self.rounds,
                "prior": self.prior,
            },
        )
        return d


def inertia_bound(robot, region: str, contact: str, axis=None) -> tuple[float, float]:
    """(m_R [kg], μ_c [kg]) at the collision's contact configuration along its motion:
    the peak force of a rigid arm at speed V is V·√(μ_c·K)."""
    g = collision.geometry(robot, axis=axis)
    m_R = asafety.reflected_mass(robot, g.q_contact, g.direction)
    reg = iso15066.region(region)
    mu = m_R if contact == "clamped" else iso15066.reduced_mass(reg.m_H, m_R)
    return m_R, mu


def _prior(robot, region: str, contact: str, speed, axis=None) -> tuple[list, float]:
    reg = iso15066.region(region)
    m_R, mu = inertia_bound(robot, region, contact, axis)
    out = []
    if reg.F_T is None:
        out.append(
            {
                "name": "region_not_permissible",
                "message": f"ISO/TS 15066 A.3.2: transient contact with the {reg.name.lower()} "
                "is not permissible at any speed",
                "detail": {"region": region},
            }
        )
    elif speed is not None:
        F_inertia = speed * math.sqrt(mu * reg.K)
        if F_inertia > (1.0 + INERTIA_MARGIN) * reg.F_T:
            v_bound = reg.F_T / math.sqrt(mu * reg.K)
            out.append(
                {
                    "name": "region_transient_inertia",
                    "message": f"at {speed:g} m/s the arm's reflected mass alone (m_R = "
                    f"{m_R:.3g} kg, mu = {mu:.3g} kg, {contact}) gives {F_inertia:.4g} N > "
                    f"F_T = {reg.F_T:g} N for any gains (no speed above {v_bound:.4g} m/s "
                    "can stay inside)",
                    "detail": {
                        "F_inertia_N": F_inertia,
                        "F_T_N": reg.F_T,
                        "m_R_kg": m_R,
                        "mu_kg": mu,
                        "speed_bound_m_per_s": v_bound,
                    },
                }
            )
    return out, m_R


def _base(problem: Problem, gains: dict):
    """The robot's ``Params`` with ``gains`` (a tuner's gains dict; kv a scale on the
    robot's K_v pattern): the base of every collision."""
    rb = problem.robot
    return gains_params(rb.params(jnp.float64), gains, np.asarray(rb.kv_pattern, dtype=float))


def _violation(reg, row) -> tuple[float, str | None]:
    """Largest ratio force/limit (> 1: violated) and which limit."""
    if row is None or row.get("diverged") or row.get("t_contact") is None:
        return math.inf, "region_collision_failed"
    r_t = row["peak_transient_N"] / reg.F_T
    r_q = row["quasi_static_N"] / reg.F_qs
    return (r_t, "region_transient") if r_t >= r_q else (r_q, "region_quasi_static")


class _Collision(NamedTuple):
    """What each round's gains are collided on: the ``Collider``, the ISO/TS 15066 region
    ``reg`` (``iso15066.region``), the speed [m/s] or None, ``check`` (a speed to check and
    no a-priori violation) and the strategy leaves tuned on a grid."""

    col: Collider
    reg: object
    contact: str
    speed: float | None
    check: bool
    tune_leaves: tuple


class _Rounds(NamedTuple):
    """The state of the rounds: the round's problem (its stiffness target maybe lowered),
    its ``TuneResult``, the collision row at the speed (dict or None), the rounds' records,
    the strategy's leaves (``core.strategy.Strategy`` or None) and the leaves' grid search
    (``clamping.choose_leaves``'s dict or None)."""

    prob: Problem
    res: object
    row: dict | None
    rounds: list
    strategy_params: object
    chosen: dict | None


def tune_safe(
    m,
    problem: Problem,
    region: str,
    *,
    speed: float | None = None,
    contact: str = collision.DEFAULT_CONTACT,
    maximize: bool = False,
    method: str = "grad",
    max_rounds: int = MAX_ROUNDS,
    strategy: str = "none",
    strategy_params=None,
    through: float | None = None,
    tune_leaves=(),
    **kwargs,
) -> SafetyResult:
    """Tune ``problem`` (threshold and stiffness targets) so that, in addition, the
    collision with ``region`` at ``speed`` V [m/s] stays inside F_T and F_qs; with
    ``maximize`` also return the largest speed for the final gains. ``kwargs`` go to the
    tuner (``frontend.tune``). See the module docstring for the rounds and the prior.

    With a post-impact ``strategy`` ("stop", "retract"; leaves ``strategy_params``, a
    ``core.strategy.Strategy``) or a ``through`` distance [m], the collision is the
    clamping scenario (``scenarios.clamping``: the path goes on ``through`` past first
    contact; clamped contact only); ``tune_leaves`` names strategy leaves chosen on a grid
    after each round's gains (``tuning.clamping.choose_leaves``)."""
    reg = iso15066.region(region)
    collision.check_contact(contact)
    col = _collider(m, problem, region, contact, strategy, through)
    strategy_params = _strategy_params(strategy, strategy_params, tune_leaves)
    speed = _checked_speed(speed, col, maximize)
    prior, m_R = _prior(problem.robot, region, contact, speed, problem.axis)
    check = speed is not None and reg.F_T is not None and not prior
    sc = _Collision(col, reg, contact, speed, check, tuple(tune_leaves))
    st = _tune_rounds(m, problem, method, kwargs, sc, strategy_params, max_rounds)
    if tune_leaves and maximize and speed is None and reg.F_T is not None:
        st = _choose_leaves(st, sc, maximize=True)
    v_max, at = _limit_speed(st, sc, maximize, prior)
    row = _closest_on_prior(prior, v_max, at, st.row)
    binding = list(prior)
    if row is not None and not prior:
        binding += _region_binding(sc, row, st.rounds, v_max)
    binding += _target_binding(problem, st, reg)
    if maximize and speed is None and v_max == 0.0:
        binding.append(
            {
                "name": "region_no_speed",
                "message": f"no speed >= {col.speed_min:g} m/s keeps the collision with "
                f"the {reg.name.lower()} inside its limits with these gains",
                "detail": at or {},
            }
        )
    return SafetyResult(
        result=st.res,
        targets=dict(problem.targets),
        region=region,
        contact=contact,
        speed=speed,
        collision=row,
        v_max=v_max,
        at_v_max=at,
        feasible=not binding,
        binding_constraints=binding,
        rounds=st.rounds,
        prior=prior,
        m_R_kg=m_R,
        scenario=col.describe(),
        strategy=_strategy_dict(strategy, st.strategy_params),
        strategy_search=_search_dict(tune_leaves, st.chosen),
    )


def _collider(m, problem: Problem, region: str, contact: str, strategy: str, through):
    """The ``Collider`` of the region on the problem's robot, period, feed-forward, axis
    and engine (the clamping scenario with a strategy or ``through``)."""
    return Collider.make(
        m,
        problem.robot,
        region,
        contact,
        dt=problem.dt,
        feedforward=problem.cfg.feedforward,
        axis=problem.axis,
        strategy=strategy,
        through=through,
        engine=problem.cfg.engine,
    )


def _strategy_params(strategy: str, strategy_params, tune_leaves):
    """The post-impact strategy's leaves (the defaults for a strategy without them; None
    without a strategy); tuned leaves need a strategy (ValueError)."""
    if strategy != "none" and strategy_params is None:
        strategy_params = strategy_core.default(jnp.float64)
    if tune_leaves and strategy == "none":
        raise ValueError(f"--tune {','.join(tune_leaves)} needs --strategy stop|retract")
    return strategy_params


def _checked_speed(speed, col: Collider, maximize: bool) -> float | None:
    """The collision speed [m/s] as a float ≥ the collider's smallest (ValueError if not,
    or if neither a speed nor ``maximize`` is given)."""
    if speed is not None:
        (speed,) = collision.check_speed(speed)
        speed = float(speed)
        if speed < col.speed_min:
            raise ValueError(f"--speed must be >= {col.speed_min:g} m/s, got {speed:g}")
    if speed is None and not maximize:
        raise ValueError("--region needs --speed V or --maximize speed")
    return speed


def _based(prob: Problem, gains: dict, strategy_params):
    """The collision's ``Params``: ``_base`` with the strategy's leaves (if any)."""
    b = _base(prob, gains)
    return b if strategy_params is None else b._replace(strategy=strategy_params)


def _tune_rounds(m, problem, method, kwargs, sc: _Collision, strategy_params, max_rounds):
    """Tune, collide, and lower the stiffness target by the quasi-static excess, up to
    ``max_rounds`` times while the excess keeps falling (a single tune without a check)."""
    st = _Rounds(problem, None, None, [], strategy_params, None)
    for rnd in range(max(1, max_rounds)):
        st = st._replace(res=tune(m, st.prob, method, **kwargs))
        if not sc.check:
            break
        st = _collide_round(st, sc, rnd)
        K_next = _next_stiffness(st, sc)
        if K_next is None:
            break
        st = st._replace(prob=retarget(st.prob, K_next))
    return st


def _choose_leaves(st: _Rounds, sc: _Collision, **how) -> _Rounds:
    """``st`` with the strategy leaves chosen on their grid for the round's gains."""
    base = _based(st.prob, st.res.gains, st.strategy_params)
    chosen = choose_leaves(sc.col, base, sc.tune_leaves, **how)
    return st._replace(
        strategy_params=st.strategy_params._replace(**_leaf_arrays(chosen["leaves"])),
        chosen=chosen,
    )


def _collide_round(st: _Rounds, sc: _Collision, rnd: int) -> _Rounds:
    """The round's collision at the speed (after its leaves' choice) and its record."""
    if sc.tune_leaves:
        st = _choose_leaves(st, sc, speed=sc.speed)
    row = sc.col.hit(_based(st.prob, st.res.gains, st.strategy_params), [sc.speed]).row(0)
    ratio, which = _violation(sc.reg, row)
    record = {
        "round": rnd,
        "stiffness_target_N_per_m": st.prob.stiffness_N_per_m,
        "achieved": st.res.achieved,
        "gains": st.res.gains,
        "speed_m_per_s": sc.speed,
        "peak_transient_N": row.get("peak_transient_N"),
        "quasi_static_N": row.get("quasi_static_N"),
        "violation_ratio": ratio,
        "violated": which if ratio > 1.0 else None,
    }
    return st._replace(row=row, rounds=[*st.rounds, record])


def _next_stiffness(st: _Rounds, sc: _Collision) -> float | None:
    """The next round's stiffness target [N/m], or None to stop: only a quasi-static
    excess follows the reaction stiffness, and a round must lower it by 2 %."""
    ratio, which = _violation(sc.reg, st.row)
    if ratio <= 1.0 or which != "region_quasi_static" or not math.isfinite(ratio):
        return None
    if len(st.rounds) > 1 and ratio > 0.98 * st.rounds[-2]["violation_ratio"]:
        return None
    K_now = st.res.achieved["K_reaction_N_per_m"]
    if not (K_now and math.isfinite(K_now)):
        return None
    return K_now * ROUND_MARGIN / ratio


def _limit_speed(st: _Rounds, sc: _Collision, maximize: bool, prior: list):
    """(v_max [m/s], its collision row) of the final gains when asked for, when the prior
    refused the speed or when the last collision violated a limit; else (None, None)."""
    row = st.row
    need = maximize or bool(prior) or (row is not None and _violation(sc.reg, row)[0] > 1.0)
    if not (need and sc.reg.F_T is not None):
        return None, None
    return sc.col.max_speed(_based(st.prob, st.res.gains, st.strategy_params))


def _closest_on_prior(prior: list, v_max, at, row):
    """Name the simulated closest point below an inertia bound in its prior entry (in
    place); the reported collision is then the one at that speed."""
    for p in prior:
        if p["name"] == "region_transient_inertia":
            p["detail"]["closest_speed_m_per_s"] = v_max
            p["message"] += (
                f"; with the tuned gains the collision stays inside up to {v_max:.4g} m/s"
            )
            row = at
    return row


def _region_binding(sc: _Collision, row: dict, rounds: list, v_max) -> list:
    """The region's violated limit at the speed (empty when inside), with the closest
    speed."""
    reg, speed = sc.reg, sc.speed
    ratio, which = _violation(reg, row)
    if not ratio > 1.0:  # (a NaN ratio binds nothing)
        return []
    lim = reg.F_T if which == "region_transient" else reg.F_qs
    key = "peak_transient_N" if which == "region_transient" else "quasi_static_N"
    got = row.get(key)
    what = "peak transient" if which == "region_transient" else "quasi-static"
    msg = (
        f"{what} force {got:.4g} N > {lim:g} N ({reg.name.lower()}, {sc.contact}, {speed:g} m/s)"
        if got is not None
        else f"the collision at {speed:g} m/s did not run (diverged or no contact)"
    )
    if which == "region_quasi_static" and len(rounds) > 1:
        msg += f" after {len(rounds) - 1} round(s) of lowering the stiffness target"
    msg += f"; closest point: {v_max:.4g} m/s with these gains"
    detail = {"force_N": got, "limit_N": lim, "closest_speed_m_per_s": v_max}
    return [{"name": which, "message": msg, "detail": detail}]


def _target_binding(problem: Problem, st: _Rounds, reg) -> list:
    """The user's own targets that the last round misses (a round may have lowered the
    stiffness target: then the region's quasi-static limit is what binds)."""
    a, targets, res = st.res.achieved, problem.targets, st.res
    out = []
    if abs(a["threshold_N"] - targets["threshold_N"]) > ACCEPT_THRESHOLD_N:
        out.extend(res.binding_constraints or [_target("threshold", a, targets)])
    if abs(a["K_reaction_N_per_m"] / targets["K_reaction_N_per_m"] - 1) > ACCEPT_STIFFNESS_REL:
        if st.prob is not problem:
            out.append(
                {
                    "name": "region_vs_stiffness",
                    "message": f"the quasi-static limit of the {reg.name.lower()} needs a "
                    f"reaction stiffness near {a['K_reaction_N_per_m']:.4g} N/m (target "
                    f"{targets['K_reaction_N_per_m']:g} N/m): the closest point has it",
                    "detail": {"K_N_per_m": a["K_reaction_N_per_m"]},
                }
            )
        else:
            out.extend(res.binding_constraints or [_target("stiffness", a, targets)])
    return out


def _strategy_dict(strategy: str, strategy_params) -> dict | None:
    """The post-impact strategy's name and leaves (floats), or None without one."""
    if strategy_params is None:
        return None
    return {
        "name": strategy,
        **{f: float(getattr(strategy_params, f)) for f in strategy_params._fields},
    }


def _search_dict(tune_leaves, chosen: dict | None) -> dict | None:
    """The leaves' grid search for the report (tuned names, chosen leaves, candidates)."""
    if chosen is None:
        return None
    return {
        "tuned": list(tune_leaves),
        "chosen": chosen["leaves"],
        "candidates": [
            {"leaves": c["leaves"], "objective": c["objective"]} for c in chosen["candidates"]
        ],
    }


def _leaf_arrays(leaves: dict) -> dict:
    return {k: jnp.asarray(v, jnp.float64) for k, v in leaves.items()}


def _target(which, achieved, targets):
    key = "threshold_N" if which == "threshold" else "K_reaction_N_per_m"
    return {
        "name": f"{which}_target",
        "message": f"{which} {achieved[key]:.4g} misses the target {targets[key]:g}",
        "detail": {"achieved": achieved[key], "target": targets[key]},
    }


def nominal_stiffness(problem: Problem, gains: dict, m) -> float:
    """K_nominal [N/m]: the median of F/max|e| at F = ¼ and ½ of the threshold on the
    tuning scenario (two rollouts over its horizon, on model ``m``): the stiffness the
    comparison's stiff impedance gets."""
    rb = problem.robot
    params = gains_params(problem.params, gains, np.asarray(rb.kv_pattern, dtype=float))
    r = analysis.stiffness_curve(
        m,
        params,
        np.array([0.25, 0.5]) * problem.threshold_N,
        problem.axis,
        site=rb.site,
        duration=float(scenarios.get(problem.scenario).duration(rb)),
        feedforward=problem.cfg.feedforward,
        mode_axes=problem.mode_axes,
    )
    return float(r.K_nominal_N_per_m)


# ---------------------------------------------------------------------- gains files


def margins(checks: dict, theorem1: str | None = None) -> dict:
    """Every constraint's margin from ``check_gains``'s dict: (limit − value)/limit, with
    ``enforced`` on the Theorem-1 model the tuner enforced (the others are reported)."""
    out = {}
    for name, c in checks.items():
        if not isinstance(c, dict):
            continue
        if "ratio" in c and "limit" in c:
            v, b = c["ratio"], c["limit"]
        elif "delta_at_target_m_per_s" in c:
            v, b = c["delta_at_target_m_per_s"], c["bound_m_per_s"]
        elif "rho0_min_m" in c:
            v, b = c["rho0_min_m"], c["rho0_m"]
        else:
            continue
        out[name] = {"value": v, "limit": b, "margin": 1 - v / b}
        if name.startswith("theorem1"):
            out[name]["enforced"] = name == f"theorem1_{theorem1}"
    return out


def save_gains(path, problem: Problem, result_dict: dict, robot_source: dict | None = None):
    """Write the tuned gains with the robot, dt, scenario, axis, Theorem-1 model, targets,
    achieved values and every constraint's margin (``margins``) as JSON (``load_gains``
    reads it)."""
    g = result_dict["gains"]
    mg = margins(result_dict.get("checks", {}), problem.theorem1)
    mg["rho_inf_below_rho0"] = {
        "value": g["rho_inf"],
        "limit": g["rho0"],
        "margin": 1 - g["rho_inf"] / g["rho0"],
    }
    d = {
        "format": GAINS_FORMAT,
        "robot": problem.robot.name,
        "robot_file": robot_source,
        "dt": problem.dt,
        "scenario": problem.scenario,
        "axis": problem.axis,
        "theorem1": problem.theorem1,
        "gains": g,
        "kv_vector": (float(g["kv"]) * np.asarray(problem.robot.kv_pattern)).tolist(),
        "targets": result_dict["targets"],
        "achieved": result_dict["achieved"],
        "feasible": result_dict["feasible"],
        "binding_constraints": result_dict.get("binding_constraints", []),
        "margins": mg,
        "safety": result_dict.get("safety"),
        "strategy": (result_dict.get("safety") or {}).get("strategy"),
    }
    robust = result_dict.get("robust")
    if robust is not None:
        # a robust tune (``ppcr tune --plant``): ``achieved`` stays what the last round's
        # nominal tune reached on the model (at its moved goals); the verdict is the
        # plants' (their statistics, the spec, the binding constraint in ``robust``), so
        # ``feasible`` is theirs.
        d["robust"] = robust
        d["feasible"] = bool(robust.get("feasible", False))
    try:
        with open(path, "w") as f:
            f.write(jsonio.dumps(d, indent=1) + "\n")
    except OSError as exc:
        raise ValueError(f"--save: cannot write {path}: {exc.strerror}") from None
    return str(path)


def load_gains(path) -> dict:
    """``core.gainsfile.load`` (the gains file's one validator; kept here for callers)."""
    return gainsfile.load(path)
