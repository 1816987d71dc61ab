"""The tuners' result: ``TuneResult``, the loss, acceptance, binding constraints."""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from .evaluate import check_gains
from .problem import Constraint, Problem
from .reparam import _EXP, _as_dict, _bounds, _fractions
from .theorem1 import predicted_threshold

log = logging.getLogger(__package__)  # one logger for the package (``ppcr tune`` sets it up)

# A tuned set "cannot move" a target when every elasticity |∂log target/∂log g| is below
# this: a 10 % change of any tuned gain moves the target by < 0.5 %. Measured at the
# paper's gains: ∂log F*/∂log k ≈ 0.97, ∂log F*/∂log k_s ≈ 0.01, ∂log K/∂log k_s ≈ 0.26,
# and l has ≈ 0 on both at l = 20 (e^{−l·t_on} = 6e-9).
MIN_ELASTICITY = 0.05
# Stop tolerances, tighter than the acceptance so that a fresh 3-s re-simulation lands
# inside it: its threshold is the lower end of a 0.1 N bracket (0.8 + 0.1 < 1 N), and its
# K at F_ref comes from the same pulse as the tuner's (half the ±5 % band left for the
# longer horizon and for F_ref's own rounding).
TOL_THRESHOLD_N = 0.8
TOL_STIFFNESS_REL = 0.025
ACCEPT_THRESHOLD_N = 1.0  # a result counts as feasible inside these
ACCEPT_STIFFNESS_REL = 0.05
KS_TINY = 1e-2  # k_s below this [1/s] counts as pushing against positivity
SATURATION = 0.02  # a gain within 2 % (in log-box fraction) of a bound "touches" it
# Loss of a point whose F_ref impact stays nominal (no reaction stiffness to measure):
# above any reaction-mode point (100 ↔ K off by a factor e^10), finite so that the
# backtracking accepts steps that lower F* (measured: with ∞, a start at k = 2, where
# F* = 71 N > F_ref, rejected every step).
LOSS_NOMINAL = 100.0
_BINDING_NAMES = {  # (gain, side) → constraint that the bound stands for
    ("k", "lo"): "theorem1",
    ("k", "hi"): "discretisation",
    ("rho_inf", "lo"): "discretisation",
    ("rho_inf", "hi"): "rho_inf_box",
    ("kv", "lo"): "kv_box",
    ("kv", "hi"): "inner_loop_discretisation",
    ("ks", "lo"): "ks_positivity",
}


@dataclasses.dataclass
class TuneResult:
    """Outcome of a tuner. ``to_dict()`` is the CLI's JSON object.

    gains: all gains {k, ks, rho_inf, kv, l, rho0}; achieved: {threshold_N,
    K_reaction_N_per_m} (tuner's own rollouts, short horizon); targets; feasible;
    binding_constraint (None when feasible) and binding_constraints (all, with
    messages); theorem1_predicted_threshold_N; iterations; rollouts; seconds; method;
    tune; checks (``check_gains``); history (per-iteration records).
    """

    gains: dict
    achieved: dict
    targets: dict
    feasible: bool
    converged: bool
    binding_constraint: str | None
    binding_constraints: list
    theorem1_predicted_threshold_N: float
    iterations: int
    rollouts: int
    seconds: float
    method: str
    tune: tuple
    checks: dict
    history: list = dataclasses.field(default_factory=list)

    def to_dict(self, history: bool = False) -> dict:
        d = {
            "gains": self.gains,
            "achieved": self.achieved,
            "targets": self.targets,
            "feasible": self.feasible,
            "converged": self.converged,
            "binding_constraint": self.binding_constraint,
            "binding_constraints": self.binding_constraints,
            "theorem1_predicted_threshold_N": self.theorem1_predicted_threshold_N,
            "iterations": self.iterations,
            "rollouts": self.rollouts,
            "seconds": self.seconds,
            "method": self.method,
            "tune": list(self.tune),
            "checks": self.checks,
        }
        if history:
            d["history"] = self.history
        return d


def _within(problem: Problem, F, K, tol_F, tol_K) -> bool:
    return bool(
        np.isfinite(F)
        and np.isfinite(K)
        and abs(F - problem.threshold_N) <= tol_F
        and abs(K / problem.stiffness_N_per_m - 1.0) <= tol_K
    )


def _loss(problem: Problem, F, K) -> float:
    """(log F*/F_t)² + (log K/K_t)²; ``LOSS_NOMINAL`` + (log F*/F_t)² while F_ref is still
    nominal (K = ∞), so that lowering F* towards F_ref counts as descent."""
    if not (np.isfinite(F) and F > 0):
        return float("inf")
    if not (np.isfinite(K) and K > 0):
        return LOSS_NOMINAL + math.log(F / problem.threshold_N) ** 2
    return math.log(F / problem.threshold_N) ** 2 + math.log(K / problem.stiffness_N_per_m) ** 2


def _binding(problem: Problem, g: dict, grad_theta=None) -> list:
    """Bounds that the final point sits on (and, with a gradient, pushes against)."""
    out = []
    fr = _fractions(problem, g)
    for i, name in enumerate(problem.tune):
        u = fr[name]
        if name in _EXP:  # unbounded: only k_s → 0 (positivity) can bind
            side = "lo" if (name == "ks" and g[name] < KS_TINY) else None
        else:
            side = "lo" if u < SATURATION else "hi" if u > 1 - SATURATION else None
        if side is None:
            continue
        if grad_theta is not None:
            gi = float(grad_theta[i])
            if (side == "lo" and gi <= 0) or (side == "hi" and gi >= 0):
                continue  # descent would move it inside: not binding
        cname = _BINDING_NAMES[(name, side)]
        if name == "k" and side == "lo" and problem.theorem1 == "off":
            cname = "k_box"
        lo, hi = (0.0, math.inf) if name in _EXP else _bounds(problem, g)[name]
        out.append(
            Constraint(
                cname,
                f"{name} = {g[name]:.5g} sits on its {'lower' if side == 'lo' else 'upper'} "
                f"bound {lo if side == 'lo' else hi:.5g} ({cname})",
                {"gain": name, "value": g[name], "bound": lo if side == "lo" else hi},
            )
        )
    return out


def _finish(problem, orig, method, g5, F, K, it, counter, t0, history, grad_theta=None):
    g = _as_dict(g5)
    converged = _within(orig, F, K, TOL_THRESHOLD_N, TOL_STIFFNESS_REL)
    inside = _within(orig, F, K, ACCEPT_THRESHOLD_N, ACCEPT_STIFFNESS_REL)
    feasible = inside and not orig.prior
    active = _binding(problem, g, grad_theta)
    binding = []
    if not feasible:
        binding = list(orig.prior) + active
        if not binding:
            if len(problem.tune) < 2:
                binding.append(
                    Constraint(
                        "tuned_set",
                        f"one tuned gain ({problem.tune[0]}) cannot meet two targets",
                        {},
                    )
                )
            else:
                binding.append(
                    Constraint("not_converged", "no constraint is active; more iterations?", {})
                )
    gains = dict(g)
    gains["rho0"] = float(problem.spec.rho0)
    checks = check_gains(orig, g)
    checks["active_bounds"] = [dataclasses.asdict(c) for c in active]
    return TuneResult(
        gains=gains,
        achieved={"threshold_N": float(F), "K_reaction_N_per_m": float(K)},
        targets=orig.targets,
        feasible=bool(feasible),
        converged=bool(converged and not orig.prior),
        binding_constraint=binding[0].name if binding else None,
        binding_constraints=[dataclasses.asdict(c) for c in binding],
        theorem1_predicted_threshold_N=predicted_threshold(problem, g),
        iterations=int(it),
        rollouts=int(counter.rollouts),
        seconds=float(time.perf_counter() - t0),
        method=method,
        tune=problem.tune,
        checks=checks,
        history=history,
    )


def _elasticity_check(problem: Problem, g5, dlogF_dlogg, dlogK_dlogg):
    """Raise ValueError if a target has a ~zero row in ∂(log F*, log K)/∂ log g."""
    names = problem.tune
    for row, what, hint in (
        (dlogF_dlogg, "the threshold", "k or kv"),
        (dlogK_dlogg, "the stiffness", "ks or kv"),
    ):
        if np.max(np.abs(row)) < MIN_ELASTICITY:
            vals = ", ".join(f"{n}: {v:+.3f}" for n, v in zip(names, row, strict=True))
            raise ValueError(
                f"--tune {','.join(names)} cannot move {what}: every |d log target / d log "
                f"gain| < {MIN_ELASTICITY} ({vals}); tune {hint}"
            )


def _log_record(r, callback):
    g = r["gains"]
    log.info(
        "iter %3d  loss %.3e  F* %8.3f N  K %9.1f N/m  k %.4g ks %.4g rho_inf %.4g kv %.4g "
        "l %.4g  (%d rollouts, %.1f s)",
        r["iteration"],
        r["loss"],
        r["threshold_N"],
        r["K_reaction_N_per_m"],
        g["k"],
        g["ks"],
        g["rho_inf"],
        g["kv"],
        g["l"],
        r["rollouts"],
        r["seconds"],
    )
    if callback is not None:
        callback(r)
