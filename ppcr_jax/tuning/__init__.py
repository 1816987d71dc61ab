"""Gain tuners: hit a nominal-mode force threshold and a reaction-mode stiffness.

A user states how large an impact the robot must absorb while keeping its prescribed
performance — the nominal-mode force threshold F* [N] — and how soft it must be once it is
pushed out of the funnel — the apparent stiffness K = F_ref / max_t |e·n| [N/m] at a
reference impact F_ref (default 40 N) — and gets gains (k, k_s, ρ∞ and optionally K_v, l).
Theorem 1 and the discretisation limits hold by construction (a reparametrisation
θ ∈ R^p → gains, never a penalty); Remark 2 (ρ0 ≥ |e(0)|/ζ2) is checked and reported (ρ0
is not tuned).

Modules (each imports only those above it):
  ``theorem1``  Theorem-1 / discretisation algebra: δ(kv) models, b(k_s·c), k_min,
                ``discretisation_ratio``, ``predicted_threshold``.
  ``problem``   ``Problem``, ``make_problem``, ``setup``; targets, the nominal path (host
                IK) and the a-priori (outcome) constraints ``Problem.prior``.
  ``reparam``   θ ↔ gains (``to_gains``, ``to_theta``) and the gains' boxes.
  ``evaluate``  rollouts of candidate gains: ``threshold``, ``stiffness``,
                ``sensitivities`` (IFT / ``jax.jvp``), ``check_gains``.
  ``result``    ``TuneResult``, the loss, acceptance and binding constraints.
  ``grad``      the optax-style gradient tuner (``grad_init``, ``grad_update``,
                ``tune_grad``, ``scale_by_gauss_newton``, ``default_optimizer``).
  ``grid``      the grid tuner (``tune_grid``).
  ``frontend``  ``tune`` (either method) and ``resimulate`` (an independent sweep).
  ``command``   ``ppcr tune`` (``add_parser``, ``cmd_tune``).

Importing this package starts no JAX (``ppcr``'s parser imports it to register
``ppcr tune``; XLA flags must act first): JAX and the simulator are imported on first use.

Units: N, m, s; k [m/s], k_s, l [1/s], ρ∞ [m], kv [N·m·s/rad]. float64 only (enable
``jax_enable_x64``; the CLI does).
"""

from .command import add_parser, cmd_tune
from .evaluate import check_gains, sensitivities, stiffness, threshold
from .frontend import METHODS, resimulate, tune
from .grad import (
    OPTIMIZERS,
    GradState,
    default_optimizer,
    grad_init,
    grad_update,
    scale_by_gauss_newton,
    tune_grad,
)
from .grid import GRID_LEVELS, tune_grid
from .problem import DEFAULT_TUNE, GAINS, SCENARIOS, Problem, make_problem, setup
from .reparam import to_gains, to_theta
from .result import TuneResult
from .theorem1 import THEOREM1_MODELS, predicted_threshold

__all__ = [
    "DEFAULT_TUNE",
    "GAINS",
    "GRID_LEVELS",
    "GradState",
    "METHODS",
    "Problem",
    "SCENARIOS",
    "THEOREM1_MODELS",
    "TuneResult",
    "add_parser",
    "check_gains",
    "cmd_tune",
    "default_optimizer",
    "OPTIMIZERS",
    "grad_init",
    "grad_update",
    "make_problem",
    "predicted_threshold",
    "resimulate",
    "scale_by_gauss_newton",
    "sensitivities",
    "setup",
    "stiffness",
    "threshold",
    "to_gains",
    "to_theta",
    "tune",
    "tune_grad",
    "tune_grid",
]
