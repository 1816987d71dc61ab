"""Robust grid search: candidate gains × sampled plants in one batch.

``tune_robust``'s rounds move one nominal tune towards the plants; when they do not reach
the quantile, the gains they visited are few and close together. ``search`` evaluates a
grid over the whole feasible log-box of the tuned gains (``levels`` points per gain,
``levels^p`` candidates, fractions [``GRID_EDGE``, 1 − ``GRID_EDGE``] of each box as the
nominal grid tuner, so every candidate satisfies Theorem 1, the discretisation and the
(delay-aware) inner-loop limits by construction) on the same tuning plants, as one
``analysis.robustness_many`` batch of candidates × plants × forces. The candidates then
compete with the rounds' gains: for the requested pair directly, and in
``closest_feasible``.

Units: N, m, s, N/m.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..analysis.robustness import robustness_many
from .evaluate import gains_params
from .grad import tune_grad
from .grid import GRID_EDGE
from .problem import Problem, retarget
from .reparam import _as_dict, _gains5_rows, _theta_to_u, _u_to_theta, to_theta

__all__ = [
    "MAX_CANDIDATES",
    "REFINES",
    "candidates",
    "check_levels",
    "evaluate",
    "narrowest_band",
    "nominal_at",
    "search",
    "spacing",
]

# Local refinements after the global grid, when no candidate offers a pair: each a grid
# of the same levels around the candidate with the narrowest K window, at half the
# previous step (the Panda's 3-level grid came within ×1.19 of the ±8 % window's ×1.17).
REFINES = 2
# levels^p rollouts × plants × forces grow fast: 3 levels of 4 gains is 81 candidates
# (81 × 32 plants × 13 forces ≈ 34k rollouts of the Panda's 1.35 s test, minutes on 2
# cores); more than this many candidates is refused.
MAX_CANDIDATES = 256


def check_levels(levels, n_tuned: int) -> None:
    """ValueError unless ``levels`` (an int >= 2) gives at most ``MAX_CANDIDATES``."""
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 2:
        raise ValueError(f"--search must be an int >= 2 (levels per tuned gain), got {levels!r}")
    if levels**n_tuned > MAX_CANDIDATES:
        raise ValueError(
            f"--search {levels} over {n_tuned} tuned gains is {levels**n_tuned} candidates; at "
            f"most {MAX_CANDIDATES} (fewer levels, or fewer gains in --tune)"
        )


def spacing(levels: int) -> float:
    """The global grid's step in box fractions."""
    return (1.0 - 2.0 * GRID_EDGE) / (levels - 1)


def candidates(problem: Problem, levels: int, center=None, step=None) -> list[dict]:
    """The grid's gain sets ({k, ks, rho_inf, kv, l}), ``levels`` per tuned gain: over
    each box's fractions [``GRID_EDGE``, 1 − ``GRID_EDGE``], or, with ``center`` (a gains
    dict) and ``step`` (box fractions), a local grid center ± step (clipped to those)."""
    p = len(problem.tune)
    check_levels(levels, p)
    if center is None:
        axes = [np.linspace(GRID_EDGE, 1.0 - GRID_EDGE, levels)] * p
    else:
        u0 = _theta_to_u(problem, to_theta(problem, center))
        off = step * np.linspace(-1.0, 1.0, levels)
        axes = [np.clip(u + off, GRID_EDGE, 1.0 - GRID_EDGE) for u in u0]
    U = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, p)
    th = jnp.asarray(_u_to_theta(problem, U), jnp.float64)
    g5 = np.asarray(_gains5_rows(th, problem.spec, problem.tune, problem.theorem1))
    return [_as_dict(g) for g in g5]


def search(
    su, problem: Problem, plants, spec, targets, forces, levels: int, progress=None,
    center=None, step=None,
):  # fmt: skip
    """Evaluate ``candidates(problem, levels, center, step)`` on the N ``plants`` in one
    gains × plants batch. Returns (gains list (G,), ``RobustnessResult`` list (G,),
    fraction (G,) of the plants meeting ``targets``)."""
    gains = candidates(problem, levels, center, step)
    say = progress or (lambda msg: None)
    where = "the whole box" if center is None else f"+-{step:.3g} of the box around a candidate"
    say(f"search: {len(gains)} candidate gain sets ({where}) on the tuning plants, one batch")
    robs = evaluate(su, problem, gains, plants, spec, targets, forces, say)
    frac = np.array([float(np.mean(r.meets())) for r in robs])
    return gains, robs, frac


def evaluate(su, problem: Problem, gains_seq, plants, spec, targets, forces, progress=None):
    """``robustness_many`` of the gain sets ``gains_seq`` ({k, ks, rho_inf, kv, l} each;
    kv a scale on the problem's K_v pattern) on ``plants``, along the problem's axis with
    its F_ref and the spec's largest delay. Returns a ``RobustnessResult`` per gain set."""
    kvp = np.asarray(problem.robot.kv_pattern, float)
    return robustness_many(
        su,
        [gains_params(su.params, g, kvp) for g in gains_seq],
        plants,
        forces=forces,
        axis=problem.axis,
        f_ref=problem.f_ref_N,
        max_delay=spec.max_delay,
        targets=targets,
        progress=progress,
    )


def narrowest_band(rob, quantile: float | None, min_threshold: float = 0.0) -> float:
    """The ratio K_hi/K_lo of the narrowest window of K(F_ref) that holds the ⌈q·N⌉
    plants a quantile needs (all N for the worst case), over the plants that did not
    diverge, left the funnel at F_ref (K is a reaction-mode figure) and have a threshold
    ≥ ``min_threshold`` [N]; inf when fewer plants qualify. A ±10 % band spans
    1.1/0.9 = 1.22: a candidate whose narrowest window is wider meets no K target on that
    quantile, whatever the threshold."""
    ok = ~rob.diverged & rob.reaction_at_ref
    ok &= np.asarray(rob.threshold_N, float) >= min_threshold
    K = np.sort(np.asarray(rob.K_ref_N_per_m, float)[ok])
    n_need = rob.n if quantile is None else int(np.ceil(quantile * rob.n - 1e-9))
    if n_need < 1 or K.size < n_need:
        return float("inf")
    return float(np.min(K[n_need - 1 :] / K[: K.size - n_need + 1]))


def nominal_at(m, problem: Problem, gains: dict, threshold_N: float, stiffness_N_per_m: float):
    """The nominal ``TuneResult`` of fixed ``gains`` aimed at (threshold, K): the gradient
    tuner with zero iterations, started at them — what they reach on the nominal plant and
    every constraint's margin, as the gains file records for a tuned set."""
    prob = retarget(problem, stiffness_N_per_m, threshold_N)
    return tune_grad(m, prob, theta0=to_theta(prob, gains), max_iter=0)
