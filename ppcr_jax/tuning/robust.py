"""Robust tuning: gains whose targets hold for a quantile (or the worst case) of sampled
plants (``core.plantspec``), not for the nominal one.

Why the nominal targets move: the law's model is the nominal robot, so the plant's model
error is a joint disturbance τ_d that takes Δ_model/δ newtons of Theorem 1's threshold
(``robust_model.model_error``, re-exported here). The sampled-loop limits are those of
the spec's largest delay (``problem.delay_limits``).

The tuner (``tune_robust``) is an outer loop around the nominal tuners (``grad`` or
``grid``, unchanged): round 0 asks the nominal plant for F_t + Δ_model/δ (Theorem 1 with
the model error) and K_t; each round then measures the tuned gains on the ``samples``
tuning plants (``analysis.robustness``, one batch of plants × forces), moves the nominal
targets by what the plants lost — F_goal up when F*_q < F_t (F*_q the (1 − q) quantile
of the plants' thresholds, or their minimum for ``worst``), down otherwise, and
K_goal ·= K_t / median K — and
re-tunes, until the fraction of plants meeting both targets reaches q (the threshold goal by
bisection of its bracket [F_t, 0.9·F_ref]: F*_q jumps where plants lose their nominal mode;
K by the ratio, at most ×2 a round, over the plants in reaction mode at F_ref). The gains are then
validated on ``validate`` fresh plants (another seed) that the tuner never saw.

When the quantile is not reached and ``search`` is given, a grid over the tuned gains'
whole feasible box is evaluated on the tuning plants as one gains × plants batch
(``robust_search``); its best candidate replaces the rounds' gains if more plants meet
the pair. When the quantile is still not reached (the pair is infeasible on this spec),
``closest_feasible`` reads every candidate's per-plant (threshold, K) — each round's gains
and each search candidate are one candidate — and
returns the pair nearest to the targets (relative distance, the threshold only lowered)
that ≥ q of the tuning plants meet with a margin (``PAIR_MARGIN_*``); those gains are then
validated on the fresh plants against that pair, and the binding constraint of the
requested pair is named.

``tune_robust`` is that list of stages: ``_check_args``, ``_prepare`` (the K_v pattern,
the tuning plants), ``_rounds`` (``_round_record``, ``_next_goals``), ``_search``,
``_binding`` and ``_closest`` when the quantile is missed, ``_validate``.

Units: N, m, s, N/m.
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import numpy as np

from .. import analysis, robots
from ..analysis.robustness import Targets
from . import robust_model, robust_search
from .frontend import tune
from .problem import Problem, retarget
from .robust_model import model_error

__all__ = ["RobustResult", "closest_feasible", "model_error", "tune_robust"]

MAX_ROUNDS = 10
# The nominal threshold goal never goes below the target itself, nor above this share of
# F_ref (the a-priori reaction-mode constraint of ``problem``).
F_REF_SHARE = 0.9
# The goal's bracket is bisected down to this [N] (the targets' tolerance is 1 N).
GOAL_RESOLUTION_N = 0.25
# K_goal moves by at most this factor per round (the plants' median K is a noisy guide).
K_STEP_MAX = 2.0
# The closest feasible pair is read off the tuning plants with these margins on the
# targets' tolerances (1 N, ±10 %), so that fresh plants meet it too: 32 tuning plants
# put the quantile's count within a plant or two of the validation's.
PAIR_MARGIN_THRESHOLD_N = 0.5
PAIR_MARGIN_STIFFNESS_REL = 0.02
# A threshold target at or below the targets' 1 N tolerance asks for nothing.
PAIR_MIN_THRESHOLD_N = 2.0
# Candidate stiffness targets: K_t · 2^x for x in [-1, 1] (a 0.5 % grid).
PAIR_K_GRID = np.exp2(np.linspace(-1.0, 1.0, 277))


@dataclasses.dataclass
class RobustResult:
    """Outcome of ``tune_robust``; ``to_dict()`` is the CLI's JSON object.

    gains: the robust gains {k, ks, rho_inf, kv, l, rho0}; nominal: the last round's
    ``TuneResult``; rounds: per round the nominal goals, what the nominal plant reached
    and the tuning plants' quantile threshold, median K and fraction meeting the targets;
    model_error: ``model_error`` at the final gains; tuning, validation: the stats of
    ``analysis.robustness`` on the tuning and the fresh plants; feasible: the requested
    pair meets the quantile (tuning and validation); binding_constraint: why not (None
    when feasible). requested: the targets asked for; closest: when infeasible, the
    closest feasible pair (``closest_feasible``) — then ``gains``, ``nominal``,
    ``targets`` and ``validation`` are those of that pair (None: no candidate's gains
    reach any pair). source: where the gains come from ("round i", or "search candidate
    j" of ``search``, the grid evaluated when the rounds missed: levels, candidates, each
    candidate's fraction meeting the requested pair).
    """

    gains: dict
    targets: dict
    quantile: float | None
    nominal: object
    rounds: list
    model_error: dict
    tuning: object
    validation: object
    feasible: bool
    binding_constraint: str | None
    max_delay: int
    inner_loop_limit: float
    seconds: float
    kv_pattern: list | None = None
    problem: object = None
    requested: dict | None = None
    closest: dict | None = None
    source: str = ""
    search: dict | None = None

    def to_dict(self) -> dict:
        return {
            "gains": self.gains,
            "kv_pattern": self.kv_pattern,
            "kv_vector": None
            if self.kv_pattern is None
            else (float(self.gains["kv"]) * np.asarray(self.kv_pattern)).tolist(),
            "targets": self.targets,
            "requested_targets": self.requested or self.targets,
            "closest_feasible": self.closest,
            "gains_from": self.source,
            "search": self.search,
            "quantile": self.quantile,
            "worst_case": self.quantile is None,
            "feasible": self.feasible,
            "binding_constraint": self.binding_constraint,
            "rounds": self.rounds,
            "model_error": self.model_error,
            "max_delay": self.max_delay,
            "inner_loop_limit": self.inner_loop_limit,
            "tuning_plants": self.tuning.stats(),
            "validation_plants": None if self.validation is None else self.validation.stats(),
            "validation_failing": [] if self.validation is None else self.validation.failing(),
            "nominal": self.nominal.to_dict(),
            "seconds": self.seconds,
        }


class _Candidate(NamedTuple):
    """A gain set measured on the tuning plants: where it comes from ("round i" or "search
    candidate j"), its gains, its ``RobustnessResult``, its nominal ``TuneResult`` (rounds
    only; a search candidate's is made when it is chosen, ``robust_search.nominal_at``)."""

    source: str
    gains: dict
    rob: object
    nominal: object = None


@dataclasses.dataclass
class _Best:
    """The gains chosen so far: the fraction of tuning plants meeting the pair, their
    nominal ``TuneResult`` and ``RobustnessResult``, and their candidate's source."""

    frac: float
    res: object
    rob: object
    source: str


class _Goals(NamedTuple):
    """A round's nominal goals: threshold F [N], stiffness K [N/m], and the bracket
    [lo, hi] [N] the threshold goal is bisected in."""

    F: float
    K: float
    lo: float
    hi: float


@dataclasses.dataclass
class _Run:
    """What the stages of ``tune_robust`` share: the tuner's model ``m``, the (shaped)
    problem, the spec and the analysis ``Setup``, the tuning plants and the sampling
    defaults, the requested targets (F_t [N], K_t [N/m]), the quantile and the fraction it
    needs, the goal's cap 0.9·F_ref [N], the robustness grid's forces, the status line."""

    m: object
    problem: Problem
    spec: object
    su: object
    nv: int
    defaults: dict
    plants: object
    targets: Targets
    quantile: float | None
    need: float
    F_cap: float
    forces: object
    say: object

    @property
    def F_t(self) -> float:
        return self.problem.threshold_N

    @property
    def K_t(self) -> float:
        return self.problem.stiffness_N_per_m

    def evaluate(self, gains, plants, targets):
        """``robust_search.evaluate`` of one gain set on ``plants``."""
        p = self.problem
        return robust_search.evaluate(
            self.su, p, [gains], plants, self.spec, targets, self.forces, self.say
        )[0]


def _quantile_threshold(res, quantile):
    thr = res.threshold_N[~res.diverged]
    if not thr.size:
        return 0.0
    return float(thr.min() if quantile is None else np.quantile(thr, 1.0 - quantile))


def tune_robust(
    m,
    problem: Problem,
    spec,
    *,
    quantile: float | None = 0.95,
    samples: int = 32,
    validate: int = 256,
    seed: int = 0,
    method: str = "grad",
    rounds: int = MAX_ROUNDS,
    forces=None,
    progress=None,
    shape_kv: bool = True,
    search: int = 0,
    **tune_kwargs,
) -> RobustResult:
    """Tune ``problem``'s targets to hold on the ``quantile`` of plants drawn from
    ``spec`` (None: the worst case), then validate on ``validate`` fresh plants.

    Args:
      m: the tuner's ``mjx.Model`` (``problem.setup``); problem: from ``make_problem``
        with ``max_delay = spec.max_delay``; spec: a ``PlantSpec``.
      quantile: in (0, 1] — the fraction of plants that must meet both targets
        (threshold ≥ target − 1 N, K within ±10 %); None: every tuning plant (worst).
      samples: tuning plants; validate: fresh plants for the final check (0: none);
      seed: the tuning plants' seed (validation: seed + 1); method: "grad" or "grid";
      rounds: at most this many nominal tunes; forces: the robustness grid [N].
      progress: callable(str) for status lines; tune_kwargs: to the nominal tuner.
      shape_kv: let the K_v pattern move per joint where the spec's model error asks for
        it (``robust_model.shaped``); the result's ``kv_pattern`` is the pattern the
        gains' kv scales.
      search: when the rounds miss the quantile, also evaluate a grid of ``search``
        levels per tuned gain over their whole feasible box on the tuning plants, in one
        gains × plants batch (``robust_search``; 0: no search). Its best candidate
        replaces the rounds' gains if more plants meet the pair, and every candidate
        enters ``closest_feasible``.
    """
    _check_args(problem, spec, quantile, samples, search)
    t0 = time.perf_counter()
    run = _prepare(m, problem, spec, quantile, samples, seed, forces, progress, shape_kv)
    history, cands, best = _rounds(run, rounds, method, tune_kwargs)
    searched = _search(run, cands, best, search) if best.frac < run.need and search else None
    binding = closest = None
    targets = run.targets
    if best.frac < run.need:
        binding = _binding(history, best.res, run.F_cap, best.rob, run.targets, quantile)
        closest, targets = _closest(run, cands, best)
    val, binding = _validate(run, best, targets, validate, seed + 1, closest, binding)
    problem = run.problem
    requested = {"threshold_N": run.F_t, "stiffness_N_per_m": run.K_t, "f_ref_N": problem.f_ref_N}
    chosen = dict(requested)
    if closest is not None:
        chosen.update(threshold_N=targets.threshold_N, stiffness_N_per_m=targets.stiffness_N_per_m)
    res = best.res
    kv_vec = float(res.gains["kv"]) * np.asarray(problem.robot.kv_pattern, float)
    return RobustResult(
        gains=res.gains,
        targets=chosen,
        requested=requested,
        closest=closest,
        quantile=quantile,
        nominal=res,
        rounds=history,
        model_error=model_error(problem, spec.bounds(), kv_vec),
        tuning=best.rob,
        validation=val,
        feasible=binding is None,
        binding_constraint=binding,
        max_delay=problem.max_delay,
        inner_loop_limit=problem.inner_loop_limit,
        seconds=time.perf_counter() - t0,
        kv_pattern=list(problem.robot.kv_pattern),
        problem=problem,
        source=best.source,
        search=searched,
    )


def _check_args(problem: Problem, spec, quantile, samples, search) -> None:
    """ValueError for a quantile outside (0, 1], samples < 1, a spec whose delay exceeds
    the problem's limits, or search levels ``robust_search`` refuses (before any rollout)."""
    if quantile is not None and not 0.0 < quantile <= 1.0:
        raise ValueError(f"--quantile must be in (0, 1], got {quantile}")
    if not isinstance(samples, int) or samples < 1:
        raise ValueError(f"--samples must be an int >= 1, got {samples!r}")
    if spec.max_delay > problem.max_delay:
        raise ValueError(
            f"the plant spec's delay reaches {spec.max_delay} periods but the problem's "
            f"limits are for {problem.max_delay}; make_problem(max_delay={spec.max_delay})"
        )
    if search:
        robust_search.check_levels(search, len(problem.tune))


def _prepare(m, problem, spec, quantile, samples, seed, forces, progress, shape_kv) -> _Run:
    """The shaped K_v pattern (``robust_model.shaped``), the analysis setup and the tuning
    plants."""
    say = progress or (lambda msg: None)
    if shape_kv:
        problem = robust_model.shaped(problem, spec, say)
    rb = problem.robot
    su = analysis.setup(rb, problem.scenario, problem.dt)
    lim = robots.limits(rb)
    defaults = {"tau_max": lim.tau_max, "tau_rate": lim.tau_rate, "speed_limit": lim.speed_limit}
    nv = int(su.m.nv)
    return _Run(
        m=m,
        problem=problem,
        spec=spec,
        su=su,
        nv=nv,
        defaults=defaults,
        plants=spec.sample(samples, nv=nv, seed=seed, defaults=defaults),
        targets=Targets(problem.threshold_N, problem.stiffness_N_per_m),
        quantile=quantile,
        need=1.0 if quantile is None else quantile,
        F_cap=F_REF_SHARE * problem.f_ref_N,
        forces=forces,
        say=say,
    )


def _rounds(run: _Run, rounds: int, method: str, tune_kwargs) -> tuple:
    """Nominal tunes whose goals move by what the tuning plants lose, until the quantile is
    met or the goals stop moving; (history: a record per round, the rounds' candidates,
    the best of them)."""
    share = model_error(run.problem, run.spec.bounds())["threshold_share_N"]
    goals = _Goals(min(run.F_t + share, run.F_cap), run.K_t, run.F_t, run.F_cap)
    history, cands, best = [], [], None
    for r in range(rounds):
        run.say(f"round {r}: nominal goals {goals.F:.2f} N, {goals.K:.0f} N/m")
        res = tune(run.m, retarget(run.problem, goals.K, goals.F), method, **tune_kwargs)
        rob = run.evaluate(res.gains, run.plants, run.targets)
        rec = _round_record(r, goals, res, rob, run.quantile)
        history.append(rec)
        cands.append(_Candidate(f"round {r}", res.gains, rob, res))
        frac = rec["fraction_meeting"]
        run.say(
            f"round {r}: plants' threshold q = {rec['quantile_threshold_N']:.2f} N, median K = "
            f"{rec['median_K_N_per_m']:.0f} N/m, {100 * frac:.1f} % meet the targets"
        )
        if best is None or frac > best.frac:
            best = _Best(frac, res, rob, f"round {r}")
        if frac >= run.need:
            break
        goals = _next_goals(run, goals, rec["quantile_threshold_N"], rec["median_K_N_per_m"])
        if goals is None:
            break
    return history, cands, best


def _round_record(r: int, goals: _Goals, res, rob, quantile) -> dict:
    """A round's record: its nominal goals, what the nominal plant reached, the tuning
    plants' quantile threshold F*_q [N], median K(F_ref) [N/m] (over the plants in
    reaction mode at F_ref: K is a reaction-mode figure) and fraction meeting the pair."""
    ok = ~rob.diverged & rob.reaction_at_ref
    return {
        "round": r,
        "nominal_goal_threshold_N": goals.F,
        "nominal_goal_stiffness_N_per_m": goals.K,
        "nominal_achieved": res.achieved,
        "nominal_feasible": res.feasible,
        "quantile_threshold_N": _quantile_threshold(rob, quantile),
        "median_K_N_per_m": float(np.median(rob.K_ref_N_per_m[ok])) if ok.any() else float("nan"),
        "fraction_meeting": float(np.mean(rob.meets())),
        "gains": res.gains,
    }


def _next_goals(run: _Run, goals: _Goals, F_q: float, K_med: float) -> _Goals | None:
    """The next round's goals, or None when the loop stops (the threshold goal at its cap
    with the plants still short, or both goals no longer moving). F*_q grows with the
    goal but jumps where plants lose their nominal mode (threshold 0): bisection on the
    goal's bracket, not a secant step; K_goal ·= K_t / median K, at most ×``K_STEP_MAX``."""
    lo, hi = goals.lo, goals.hi
    if F_q < run.F_t:
        if goals.F >= run.F_cap * (1 - 1e-9):
            return None  # the goal is at its cap and the plants still fall short
        lo = max(lo, goals.F)
    else:
        hi = min(hi, goals.F)
    ratio = run.K_t / K_med if np.isfinite(K_med) and K_med > 0 else 1.0
    K_new = goals.K * float(np.clip(ratio, 1.0 / K_STEP_MAX, K_STEP_MAX))
    if hi - lo < GOAL_RESOLUTION_N and abs(K_new / goals.K - 1) < 0.005:
        return None  # the goals stopped moving: the loop has converged to what it can reach
    return _Goals(0.5 * (lo + hi), K_new, lo, hi)


def _search(run: _Run, cands: list, best: _Best, levels: int) -> dict:
    """``robust_search``'s grid of ``levels`` per tuned gain on the tuning plants, then up
    to ``REFINES`` local grids, until a candidate meets the quantile or offers a pair;
    its candidates join ``cands`` and the best one replaces ``best`` if more plants meet
    the pair. Returns the search's record (its stages, every candidate's fraction)."""
    n_rounds = len(cands)
    searched = {"levels": levels, "stages": []}
    center, step = None, robust_search.spacing(levels)
    for stage in range(1 + robust_search.REFINES):
        gs, robs, fr = robust_search.search(
            run.su, run.problem, run.plants, run.spec, run.targets, run.forces, levels, run.say,
            center, None if center is None else step,
        )  # fmt: skip
        bands = [robust_search.narrowest_band(r, run.quantile, PAIR_MIN_THRESHOLD_N) for r in robs]
        j = int(np.argmax(fr))
        searched["stages"].append(
            {
                "center": center,
                "step": None if center is None else step,
                "candidates": len(gs),
                "best_fraction_meeting": float(fr[j]),
                "narrowest_K_band_min": min(bands),
            }
        )
        run.say(
            f"search stage {stage}: the best of {len(gs)} candidates meets the pair on "
            f"{100 * fr[j]:.1f} %; narrowest K window x{min(bands):.3f}"
        )
        first = len(cands) - n_rounds  # the search candidates so far
        if fr[j] > best.frac:
            best.frac, best.rob, best.source = (
                float(fr[j]),
                robs[j],
                f"search candidate {first + j}",
            )
            best.res = robust_search.nominal_at(run.m, run.problem, gs[j], run.F_t, run.K_t)
        cands += [
            _Candidate(f"search candidate {first + i}", g, r)
            for i, (g, r) in enumerate(zip(gs, robs, strict=True))
        ]
        searched.setdefault("fraction_meeting", []).extend(fr.tolist())
        searched.setdefault("narrowest_K_band", []).extend(bands)
        robs_all = [c.rob for c in cands]
        offered = closest_feasible(robs_all, run.F_t, run.K_t, run.quantile) is not None
        if best.frac >= run.need or offered:
            break
        center = _refine_center(cands, run.quantile).gains
        step = 0.5 * step
    searched.update(_search_summary(searched, cands, n_rounds, run.quantile))
    return searched


def _refine_center(cands: list, quantile) -> _Candidate:
    """The candidate a local grid is centred on: the narrowest K window over plants with a
    threshold (≥ 2 N), then over all reacting plants (when no candidate keeps the
    quantile's plants in the nominal mode), then the largest fraction meeting the pair."""
    key = [
        (
            robust_search.narrowest_band(c.rob, quantile, PAIR_MIN_THRESHOLD_N),
            robust_search.narrowest_band(c.rob, quantile),
            -float(np.mean(c.rob.meets())),
        )
        for c in cands
    ]
    return cands[min(range(len(key)), key=key.__getitem__)]


def _search_summary(searched: dict, cands: list, n_rounds: int, quantile) -> dict:
    """The search's totals: candidates, the best fraction and its gains, the narrowest K
    window over every candidate (with and without the 2 N threshold floor) and over the
    rounds' gains alone."""
    fr_all = np.asarray(searched["fraction_meeting"])
    j = int(np.argmax(fr_all))
    band = robust_search.narrowest_band
    return dict(
        candidates=int(fr_all.size),
        best_fraction_meeting=float(fr_all[j]),
        best_gains=cands[n_rounds + j].gains,
        narrowest_K_band_min=float(min(band(c.rob, quantile, PAIR_MIN_THRESHOLD_N) for c in cands)),
        # the same without the 2 N threshold floor (plants with no nominal mode count)
        narrowest_K_band_min_any_threshold=float(min(band(c.rob, quantile) for c in cands)),
        narrowest_K_band_rounds=float(
            min(band(c.rob, quantile, PAIR_MIN_THRESHOLD_N) for c in cands[:n_rounds])
        ),
    )


def _closest(run: _Run, cands: list, best: _Best):
    """When the quantile is missed: ``closest_feasible`` over every candidate; if a pair is
    offered, ``best`` becomes its candidate's gains (a search candidate's nominal record
    aimed at the pair). Returns (the closest record or None, the targets to validate)."""
    closest = closest_feasible([c.rob for c in cands], run.F_t, run.K_t, run.quantile)
    if closest is None:
        return None, run.targets
    c = cands[closest["round"]]
    closest["source"] = best.source = c.source
    best.rob = c.rob
    if c.nominal is not None:
        best.res = c.nominal
    else:
        F, K = closest["threshold_N"], closest["stiffness_N_per_m"]
        best.res = robust_search.nominal_at(run.m, run.problem, c.gains, F, K)
    targets = Targets(closest["threshold_N"], closest["stiffness_N_per_m"])
    best.rob.targets = targets
    run.say(
        f"closest feasible pair: {targets.threshold_N:.2f} N, "
        f"{targets.stiffness_N_per_m:.0f} N/m ({c.source}'s gains, "
        f"{100 * closest['fraction_tuning']:.1f} % of the tuning plants)"
    )
    return closest, targets


def _validate(run: _Run, best: _Best, targets, validate: int, seed: int, closest, binding):
    """The chosen gains on ``validate`` fresh plants (``seed``) against ``targets``;
    (the ``RobustnessResult`` or None, the binding constraint: "validation" when the
    requested pair met the quantile on the tuning plants but not on the fresh ones)."""
    if not validate:
        return None, binding
    run.say(f"validation on {validate} fresh plants (seed {seed})")
    fresh = run.spec.sample(validate, nv=run.nv, seed=seed, defaults=run.defaults)
    val = run.evaluate(best.res.gains, fresh, targets)
    vfrac = float(np.mean(val.meets()))
    if closest is not None:
        closest["fraction_validation"] = vfrac
        closest["validated"] = vfrac >= run.need
    elif vfrac < run.need and binding is None:
        binding = "validation"
    return val, binding


def _binding(history, res, F_cap, rob, targets, quantile) -> str:
    """Why the quantile was not reached, as a name with its numbers: the plants' K spread
    (their thresholds meet the target but K(F_ref) spans more than the ±tol band), the
    reaction-mode cap on the nominal goal (the plants need a nominal threshold beyond
    0.9·F_ref), or the nominal tuner's own binding constraint."""
    last = history[-1]
    F_q = _quantile_threshold(rob, quantile)
    ok = ~rob.diverged & rob.reaction_at_ref
    if F_q >= targets.threshold_N - targets.threshold_tol_N and ok.any():
        return _spread_message(rob, targets, quantile)
    if last["nominal_goal_threshold_N"] >= F_cap * (1 - 1e-9):
        return (
            f"reaction_mode_at_f_ref: the plants' threshold stays below the target with the "
            f"nominal goal at its cap 0.9 * F_ref = {F_cap:g} N"
        )
    if not res.feasible and res.binding_constraint:
        return f"nominal:{res.binding_constraint}"
    return "plant_spread"


def _spread_message(rob, targets, quantile) -> str:
    """``plant_spread`` with its numbers: the plants meeting both targets against the
    quantile's need, the share missing each target on its own (a plant may miss both, and
    two 5 % tails on different plants leave 90 %), and where K(F_ref)'s 5-95 % range sits
    against the ±tol band around K_t (too wide, or narrow enough but off centre)."""
    ok = ~rob.diverged & rob.reaction_at_ref
    thr, K = rob.threshold_N, rob.K_ref_N_per_m
    live = ~rob.diverged
    miss_thr = live & ~dataclasses.replace(targets, stiffness_N_per_m=None).meets(thr, K)
    miss_K = live & ~dataclasses.replace(targets, threshold_N=None).meets(thr, K)
    lo, hi = np.quantile(K[ok], [0.05, 0.95])
    tol, K_t = targets.stiffness_tol, targets.stiffness_N_per_m
    band = (1 + tol) / (1 - tol)
    ratio = hi / lo
    if K_t is None:
        where = ""
    elif ratio > band:
        where = f" > {band:.3f}: wider than the +-{100 * tol:g} % band"
    else:
        med = float(np.median(K[ok]))
        where = (
            f" <= {band:.3f}: narrow enough for the +-{100 * tol:g} % band but centred "
            f"at {med:.0f} N/m, {100 * (med / K_t - 1):+.1f} % off K_t = {K_t:g} N/m"
        )
    need = 100.0 if quantile is None else 100 * quantile
    return (
        f"plant_spread: {100 * float(np.mean(rob.meets())):.1f} % of the plants meet both "
        f"targets (the quantile needs {need:g} %): {100 * float(np.mean(miss_thr)):.1f} % miss "
        f"the threshold, {100 * float(np.mean(miss_K)):.1f} % the stiffness band; "
        f"K({rob.f_ref:g} N) 5-95 % = {lo:.0f}-{hi:.0f} N/m, a ratio of {ratio:.3f}{where}"
    )


def closest_feasible(candidates, F_t: float, K_t: float, quantile: float | None):
    """The (threshold, K(F_ref)) pair nearest to (``F_t``, ``K_t``) that some candidate's
    plants meet, or None.

    Args:
      candidates: ``RobustnessResult`` per gain set (the tuning rounds', then the search
        candidates'), each over the same tuning plants.
      F_t, K_t: the requested threshold [N] and stiffness [N/m]; quantile: the fraction of
        plants that must meet the pair (None: all).

    A pair (F, K) is met by a plant when its threshold ≥ F − (1 N − ``PAIR_MARGIN_
    THRESHOLD_N``) and |K_i/K − 1| ≤ 10 % − ``PAIR_MARGIN_STIFFNESS_REL`` (the targets'
    tolerances, tightened). For each candidate and each K on ``K_t · PAIR_K_GRID`` the
    largest such F is the ⌈q·N⌉-th largest threshold among the plants in K's band, so the
    search needs no simulation. Distance: √((max(0, F_t − F)/F_t)² + ((K − K_t)/K_t)²) —
    a higher threshold than asked is no cost, F = min(F_t, F_max). Pairs with
    F < ``PAIR_MIN_THRESHOLD_N`` are not offered.

    Returns: {"threshold_N", "stiffness_N_per_m", "round" (index into ``candidates``;
    ``tune_robust`` adds "source"),
    "distance_rel", "fraction_tuning"} or None.
    """
    tol_F = Targets().threshold_tol_N - PAIR_MARGIN_THRESHOLD_N
    tol_K = Targets().stiffness_tol - PAIR_MARGIN_STIFFNESS_REL
    best = None
    Ks = K_t * PAIR_K_GRID
    for i, rob in enumerate(candidates):
        live = ~rob.diverged
        thr = np.asarray(rob.threshold_N, float)[live]
        K = np.asarray(rob.K_ref_N_per_m, float)[live]
        n_need = rob.n if quantile is None else int(np.ceil(quantile * rob.n - 1e-9))
        for Kc in Ks:
            band = np.sort(thr[np.abs(K - Kc) <= tol_K * Kc])[::-1]
            if band.size < n_need or n_need < 1:
                continue
            F = min(F_t, float(band[n_need - 1]) + tol_F)
            if F < PAIR_MIN_THRESHOLD_N:
                continue
            d = float(np.hypot(max(0.0, F_t - F) / F_t, (Kc - K_t) / K_t))
            if best is None or d < best["distance_rel"] - 1e-12:
                check = Targets(F, float(Kc)).meets(rob.threshold_N, rob.K_ref_N_per_m)
                best = {
                    "threshold_N": F,
                    "stiffness_N_per_m": float(Kc),
                    "round": i,
                    "distance_rel": d,
                    "fraction_tuning": float(np.mean(check & live)),
                }
    return best
