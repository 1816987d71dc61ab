"""Robust tuning: gains whose targets hold for a quantile (or the worst case) of sampled
plants (``core.plantspec``), not for the nominal one.

Why the nominal targets move: the law's model is the nominal robot, so the plant's model
error (an unknown payload's weight, link-mass errors, friction) is a joint disturbance
τ_d — the same channel as an impact (``DESIGN.md`` §9). Theorem 1 then needs
Δ = F·δ(K_v) + Δ_model < h_M·k with Δ_model = max_t |nᵀ J K_v⁻¹ τ_d| (the static
model, worst sign per joint), i.e. the model error takes Δ_model/δ newtons of the
threshold (``model_error``). The sampled-loop limits are those of the spec's largest
delay (``problem.delay_limits``).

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

Units: N, m, s, N/m.
"""

from __future__ import annotations

import dataclasses
import time

import mujoco
import numpy as np

from .. import analysis, robots
from ..analysis.robustness import Targets
from ..core.theorem1 import inner_loop_ratio
from . import robust_search
from .frontend import tune
from .problem import Problem, retarget

__all__ = ["RobustResult", "closest_feasible", "model_error", "tune_robust"]

GRAVITY = 9.81  # [m/s²] (the models' own |g|; the bound needs no more digits)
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


def model_error(problem: Problem, bounds: dict, kv_vec=None) -> dict:
    """The worst joint disturbance the spec's model error adds along the nominal path, and
    what it costs in Theorem 1.

    Args:
      problem: a ``Problem`` (its path over the pulse window, ``path_q``).
      bounds: ``PlantSpec.bounds()`` (payload, payload_com radius, link_mass scale,
        coulomb, viscous).
      kv_vec: K_v (nv,) [N·m·s/rad] (default: the problem's default kv·pattern).
    Returns a dict: tau_d_max_Nm (nv,) the worst |τ_d,j| over the path [N·m] — payload
    weight at the worst com in the ball (the 6 axis points and the centre), link-mass
    errors on each body's own weight, Coulomb + viscous friction at the path's joint
    speeds; delta_model_m_per_s Δ_model on the impact axis n; delta_model_axes_m_per_s on
    x, y, z; delta_per_N_m_per_s δ (static, the pulse's peak); threshold_share_N: what the
    nominal threshold goal must add to F_t so that k covers both — F·δ ≥ F_t·δ + Δ_n and
    F·δ ≥ max_i Δ_i (an unforced axis must keep its funnel under the model error alone).
    """
    rb = problem.robot
    mjm = rb.load()
    d = mujoco.MjData(mjm)
    sid = mujoco.mj_name2id(mjm, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    bid = int(mjm.site_bodyid[sid])
    nv = mjm.nv
    qs = np.asarray(problem.path_q)
    jtn = np.asarray(problem.spec.jtn)
    kv_vec = (
        float(problem.robot.kv) * np.asarray(problem.spec.kv_pattern)
        if kv_vec is None
        else np.asarray(kv_vec, float)
    )
    mp = float(bounds.get("payload", (0.0, 0.0))[1])
    r = float(bounds.get("payload_com", (0.0, 0.0))[1])
    f_link = float(bounds.get("link_mass", (1.0, 1.0))[1]) - 1.0
    coul = float(bounds.get("coulomb", (0.0, 0.0))[1])
    visc = float(bounds.get("viscous", (0.0, 0.0))[1])
    g = np.array([0.0, 0.0, -GRAVITY])
    pts = [np.zeros(3)] + [s * r * e for e in np.eye(3) for s in (1.0, -1.0)]
    qdot = np.gradient(qs, problem.dt, axis=0) if len(qs) > 1 else np.zeros_like(qs)
    jacp = np.zeros((3, nv))
    tau = np.zeros((len(qs), nv))
    Js = np.zeros((len(qs), 3, nv))
    for t, q in enumerate(qs):
        d.qpos[:] = q
        mujoco.mj_forward(mjm, d)
        mujoco.mj_jacSite(mjm, d, Js[t], None, sid)
        worst = np.zeros(nv)
        for c in pts:
            x = d.site_xpos[sid] + d.site_xmat[sid].reshape(3, 3) @ c
            mujoco.mj_jac(mjm, d, jacp, None, x, bid)
            worst = np.maximum(worst, np.abs(jacp.T @ (mp * g)))
        links = np.zeros(nv)
        for b in range(1, mjm.nbody):
            mujoco.mj_jac(mjm, d, jacp, None, d.xipos[b], b)
            links += np.abs(jacp.T @ (mjm.body_mass[b] * g))
        tau[t] = worst + f_link * links + coul + visc * np.abs(qdot[t])
    pulse = np.asarray(problem.spec.pulse)
    # Δ_model on the impact axis n and on each task axis e_i (Theorem 1 holds per axis:
    # with the "any" mode reading an axis without force must keep its funnel too).
    delta_m = float(np.max(np.sum(np.abs(jtn) * tau / kv_vec, axis=1)))
    delta_axes = np.max(np.sum(np.abs(Js) * tau[:, None, :] / kv_vec, axis=2), axis=0)
    delta_u = float(np.max(pulse * np.sum(jtn**2 / kv_vec, axis=1)))
    # Nominal threshold goal: F·δ ≥ max(F_t·δ + Δ_n, max_i Δ_i) (the k Theorem 1 needs)
    share = max(delta_m, float(np.max(delta_axes)) - problem.threshold_N * delta_u) / delta_u
    return {
        "tau_d_max_Nm": tau.max(axis=0).tolist(),
        "delta_model_m_per_s": delta_m,
        "delta_model_axes_m_per_s": delta_axes.tolist(),
        "delta_per_N_m_per_s": delta_u,
        "threshold_share_N": max(share, 0.0),
        "kv": kv_vec.tolist(),
    }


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


def _evaluate(su, problem, gains, plants, spec, targets, forces, progress):
    return robust_search.evaluate(su, problem, [gains], plants, spec, targets, forces, progress)[0]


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
        it (``_shaped``); the result's ``kv_pattern`` is the pattern the gains' kv scales.
      search: when the rounds miss the quantile, also evaluate a grid of ``search``
        levels per tuned gain over their whole feasible box on the tuning plants, in one
        gains × plants batch (``robust_search``; 0: no search). Its best candidate
        replaces the rounds' gains if more plants meet the pair, and every candidate
        enters ``closest_feasible``.
    """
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
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    if shape_kv:
        problem = _shaped(problem, spec, say)
    rb = problem.robot
    su = analysis.setup(rb, problem.scenario, problem.dt)
    lim = robots.limits(rb)
    defaults = {"tau_max": lim.tau_max, "tau_rate": lim.tau_rate, "speed_limit": lim.speed_limit}
    nv = int(su.m.nv)
    plants = spec.sample(samples, nv=nv, seed=seed, defaults=defaults)
    targets = Targets(problem.threshold_N, problem.stiffness_N_per_m)
    need = 1.0 if quantile is None else quantile
    F_t, K_t = problem.threshold_N, problem.stiffness_N_per_m
    err0 = model_error(problem, spec.bounds())
    F_cap = F_REF_SHARE * problem.f_ref_N
    F_goal = min(F_t + err0["threshold_share_N"], F_cap)
    K_goal = K_t
    lo_goal, hi_goal = F_t, F_cap  # bracket of the nominal threshold goal
    history = []
    trials = []  # (TuneResult, RobustnessResult) per round: the candidates of closest_feasible
    best = None
    res = rob = None
    for r in range(rounds):
        say(f"round {r}: nominal goals {F_goal:.2f} N, {K_goal:.0f} N/m")
        prob = retarget(problem, K_goal, F_goal)
        res = tune(m, prob, method, **tune_kwargs)
        rob = _evaluate(su, problem, res.gains, plants, spec, targets, forces, say)
        F_q = _quantile_threshold(rob, quantile)
        ok = ~rob.diverged & rob.reaction_at_ref  # K is a reaction-mode figure
        K_med = float(np.median(rob.K_ref_N_per_m[ok])) if ok.any() else float("nan")
        frac = float(np.mean(rob.meets()))
        rec = {
            "round": r,
            "nominal_goal_threshold_N": F_goal,
            "nominal_goal_stiffness_N_per_m": K_goal,
            "nominal_achieved": res.achieved,
            "nominal_feasible": res.feasible,
            "quantile_threshold_N": F_q,
            "median_K_N_per_m": K_med,
            "fraction_meeting": frac,
            "gains": res.gains,
        }
        history.append(rec)
        trials.append((res, rob))
        say(
            f"round {r}: plants' threshold q = {F_q:.2f} N, median K = {K_med:.0f} N/m, "
            f"{100 * frac:.1f} % meet the targets"
        )
        if best is None or frac > best[0]:
            best = (frac, res, rob)
        if frac >= need:
            break
        # F*_q grows with the nominal goal but jumps where plants lose their nominal mode
        # (threshold 0): bisection on the goal's bracket, not a secant step.
        if F_q < F_t:
            if F_goal >= F_cap * (1 - 1e-9):
                break  # the goal is at its cap and the plants still fall short
            lo_goal = max(lo_goal, F_goal)
        else:
            hi_goal = min(hi_goal, F_goal)
        F_new = 0.5 * (lo_goal + hi_goal)
        ratio = K_t / K_med if np.isfinite(K_med) and K_med > 0 else 1.0
        K_new = K_goal * float(np.clip(ratio, 1.0 / K_STEP_MAX, K_STEP_MAX))
        if hi_goal - lo_goal < GOAL_RESOLUTION_N and abs(K_new / K_goal - 1) < 0.005:
            break  # the goals stopped moving: the loop has converged to what it can reach
        F_goal, K_goal = F_new, K_new
    frac, res, rob = best
    source = f"round {next(i for i, (r_, _) in enumerate(trials) if r_ is res)}"
    binding = closest = searched = None
    requested = {"threshold_N": F_t, "stiffness_N_per_m": K_t, "f_ref_N": problem.f_ref_N}
    chosen = dict(requested)
    cand_robs = [r for _, r in trials]
    cand_gains = [r_.gains for r_, _ in trials]
    cand_source = [f"round {i}" for i in range(len(trials))]
    if frac < need and search:
        searched = {"levels": search, "stages": []}
        center, step = None, robust_search.spacing(search)
        for stage in range(1 + robust_search.REFINES):
            gs, robs, fr = robust_search.search(
                su, problem, plants, spec, targets, forces, search, say, center,
                None if center is None else step,
            )  # fmt: skip
            bands = [robust_search.narrowest_band(r, quantile, PAIR_MIN_THRESHOLD_N) for r in robs]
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
            say(
                f"search stage {stage}: the best of {len(gs)} candidates meets the pair on "
                f"{100 * fr[j]:.1f} %; narrowest K window x{min(bands):.3f}"
            )
            if fr[j] > frac:
                frac, rob, source = (
                    float(fr[j]),
                    robs[j],
                    f"search candidate {len(cand_robs) - len(trials) + j}",
                )
                res = robust_search.nominal_at(m, problem, gs[j], F_t, K_t)
            cand_robs += robs
            cand_gains += gs
            cand_source += [
                f"search candidate {len(cand_source) - len(trials) + i}" for i in range(len(gs))
            ]
            searched.setdefault("fraction_meeting", []).extend(fr.tolist())
            searched.setdefault("narrowest_K_band", []).extend(bands)
            if frac >= need or closest_feasible(cand_robs, F_t, K_t, quantile) is not None:
                break
            # refine around the candidate whose K window is narrowest, at half the step: the
            # window over plants with a threshold (≥ 2 N), then over all reacting plants
            # (when no candidate keeps the quantile's plants in the nominal mode), then the
            # fraction meeting the pair
            key = [
                (
                    robust_search.narrowest_band(r, quantile, PAIR_MIN_THRESHOLD_N),
                    robust_search.narrowest_band(r, quantile),
                    -float(np.mean(r.meets())),
                )
                for r in cand_robs
            ]
            center = cand_gains[min(range(len(key)), key=key.__getitem__)]
            step = 0.5 * step
        fr_all = np.asarray(searched["fraction_meeting"])
        j = int(np.argmax(fr_all))
        searched.update(
            candidates=int(fr_all.size),
            best_fraction_meeting=float(fr_all[j]),
            best_gains=cand_gains[len(trials) + j],
            narrowest_K_band_min=float(
                min(
                    robust_search.narrowest_band(r, quantile, PAIR_MIN_THRESHOLD_N)
                    for r in cand_robs
                )
            ),
            # the same without the 2 N threshold floor (plants with no nominal mode count)
            narrowest_K_band_min_any_threshold=float(
                min(robust_search.narrowest_band(r, quantile) for r in cand_robs)
            ),
            narrowest_K_band_rounds=float(
                min(
                    robust_search.narrowest_band(r, quantile, PAIR_MIN_THRESHOLD_N)
                    for _, r in trials
                )
            ),
        )
    if frac < need:
        binding = _binding(history, res, F_cap, rob, targets, quantile)
        closest = closest_feasible(cand_robs, F_t, K_t, quantile)
        if closest is not None:
            i = closest["round"]
            closest["source"] = source = cand_source[i]
            if i < len(trials):
                res, rob = trials[i]
            else:
                rob = cand_robs[i]
                res = robust_search.nominal_at(
                    m, problem, cand_gains[i], closest["threshold_N"], closest["stiffness_N_per_m"]
                )
            targets = Targets(closest["threshold_N"], closest["stiffness_N_per_m"])
            rob.targets = targets
            chosen.update(
                threshold_N=targets.threshold_N, stiffness_N_per_m=targets.stiffness_N_per_m
            )
            say(
                f"closest feasible pair: {targets.threshold_N:.2f} N, "
                f"{targets.stiffness_N_per_m:.0f} N/m ({source}'s gains, "
                f"{100 * closest['fraction_tuning']:.1f} % of the tuning plants)"
            )
    val = None
    if validate:
        say(f"validation on {validate} fresh plants (seed {seed + 1})")
        fresh = spec.sample(validate, nv=nv, seed=seed + 1, defaults=defaults)
        val = _evaluate(su, problem, res.gains, fresh, spec, targets, forces, say)
        vfrac = float(np.mean(val.meets()))
        if closest is not None:
            closest["fraction_validation"] = vfrac
            closest["validated"] = vfrac >= need
        elif vfrac < need and binding is None:
            binding = "validation"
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
        tuning=rob,
        validation=val,
        feasible=binding is None,
        binding_constraint=binding,
        max_delay=problem.max_delay,
        inner_loop_limit=problem.inner_loop_limit,
        seconds=time.perf_counter() - t0,
        kv_pattern=list(problem.robot.kv_pattern),
        problem=problem,
        source=source,
        search=searched,
    )


def _shaped(problem: Problem, spec, say) -> Problem:
    """``problem`` on a K_v pattern ∝ diag(M) (the path's mean over the pulse window) with
    the old pattern's inner-loop ratio dt·λ_max(M⁻¹K_v), when that lowers the threshold
    share of the spec's model error. A fixed pattern may starve a joint the model error
    loads (the LWR4+'s paper pattern gives its wrist 0.25 and 0.025 N·m·s/rad); where the
    inner loop already binds on that joint, nothing can be gained and the pattern stays.
    The kv scale and its inner-loop box are then the tuner's, on the new pattern
    (``make_problem`` again, same targets and limits)."""

    from .problem import make_problem

    if "kv" not in problem.tune:
        return problem  # the pattern's scale is fixed: moving the pattern would move K_v
    P = np.asarray(problem.robot.kv_pattern, float)
    Ms = np.linalg.inv(np.asarray(problem.spec.minv))
    Mdiag = np.mean(np.diagonal(Ms, axis1=1, axis2=2), 0)
    dt = problem.dt
    r_old = inner_loop_ratio(P, Ms, dt)
    new = Mdiag * (r_old / inner_loop_ratio(Mdiag, Ms, dt))  # same inner-loop ratio
    kv = float(problem.robot.kv)
    b = spec.bounds()
    old_share = model_error(problem, b, kv * P)["threshold_share_N"]
    new_share = model_error(problem, b, kv * new)["threshold_share_N"]
    if not new_share < old_share:
        return problem
    say(
        f"K_v pattern shaped to diag(M): {np.round(P, 4).tolist()} -> {np.round(new, 4).tolist()} "
        f"(model error's threshold share {old_share:.2f} -> {new_share:.2f} N at kv = {kv:g})"
    )
    rb = dataclasses.replace(problem.robot, kv_pattern=tuple(float(v) for v in new))
    return make_problem(
        problem.threshold_N,
        problem.stiffness_N_per_m,
        tune=problem.tune,
        f_ref=problem.f_ref_N,
        scenario=problem.scenario,
        robot=rb,
        dt=problem.dt,
        theorem1=problem.theorem1,
        axis=problem.axis,
        max_delay=problem.max_delay,
    )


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
    if K_t is None:
        where = ""
    elif hi / lo > band:
        where = f", wider than the +-{100 * tol:g} % band (ratio {band:.2f})"
    else:
        med = float(np.median(K[ok]))
        where = (
            f", narrow enough for the +-{100 * tol:g} % band (ratio {band:.2f}) but centred "
            f"at {med:.0f} N/m, {100 * (med / K_t - 1):+.1f} % off K_t = {K_t:g} N/m"
        )
    need = 100.0 if quantile is None else 100 * quantile
    return (
        f"plant_spread: {100 * float(np.mean(rob.meets())):.1f} % of the plants meet both "
        f"targets (the quantile needs {need:g} %): {100 * float(np.mean(miss_thr)):.1f} % miss "
        f"the threshold, {100 * float(np.mean(miss_K)):.1f} % the stiffness band; "
        f"K({rob.f_ref:g} N) 5-95 % = {lo:.0f}-{hi:.0f} N/m (a ratio of {hi / lo:.2f}){where}"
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
