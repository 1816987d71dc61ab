"""Gain tuners: hit a nominal-mode force threshold and a reaction-mode stiffness.

For any registered robot and any scenario with a force pulse ("pulse", "push"), a user
states how large an impact the robot must absorb while keeping its prescribed
performance — the nominal-mode force threshold F* [N] — and how soft it must be once it is
pushed out of the funnel — the apparent stiffness K = F_ref / max_t |e·n| [N/m] at a
reference impact F_ref (default 40 N) — and gets gains (k, k_s, ρ∞ and optionally kv, l;
kv is a scale on the robot's K_v pattern, K_v = kv·``Robot.kv_pattern``).
Theorem 1 and the discretisation limits hold by construction (a reparametrisation
θ ∈ R^p → gains, never a penalty); Remark 2 (ρ0 ≥ |e(0)|/ζ2) is checked and reported (ρ0
is not tuned).

Modules (each imports only those above it):
  ``theorem1``  the tuner's Theorem-1 algebra on top of ``core.theorem1``: ``Spec``
                (the reparametrisation's data), δ(kv) models, b(k_s·c), k_min,
                ``predicted_threshold``.
  ``problem``   ``Problem``, ``make_problem``, ``setup``; targets, the robot × scenario,
                the nominal path (host IK, ``Robot.inertia``) and the a-priori
                (outcome) constraints ``Problem.prior``.
  ``reparam``   θ ↔ gains (``to_gains``, ``to_theta``) and the gains' boxes.
  ``evaluate``  rollouts of candidate gains (``engine.rollout_batch``, ``jax.jvp`` of
                ``engine.simulate``): ``threshold``, ``stiffness``, ``sensitivities``
                (IFT / ``jax.jvp``), ``check_gains``.
  ``result``    ``TuneResult``, the loss, acceptance and binding constraints.
  ``grad``      the optax-style gradient tuner (``grad_init``, ``grad_update``,
                ``tune_grad``, ``scale_by_gauss_newton``, ``default_optimizer``).
  ``grid``      the grid tuner (``tune_grid``).
  ``frontend``  ``tune`` (either method) and ``resimulate`` (an independent
                ``analysis.stiffness_curve``).
  ``pose``      the pose task (issue 28): ``make_pose_problem``, ``tune_pose`` (the
                position group by ``tune``, the rotation group against a torque
                threshold and K_rot, alternating), ``PoseResult``.
The command line is ``ppcr tune`` (``ppcr_jax.cli.tune``; ``--task pose``: ``pose``).

Importing this package imports JAX but starts no backend (no array is built at import).

Units: N, m, s; k [m/s], k_s, l [1/s], ρ∞ [m], kv [–, scale of the K_v pattern]. float64
only (enable ``jax_enable_x64``; ``ppcr_jax.runtime.configure`` and the CLI do).
"""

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
from .pose import PoseProblem, PoseResult, make_pose_problem, tune_pose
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
    "check_gains",
    "default_optimizer",
    "OPTIMIZERS",
    "PoseProblem",
    "PoseResult",
    "grad_init",
    "grad_update",
    "make_pose_problem",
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
    "tune_pose",
]
