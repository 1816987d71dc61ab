"""Metrics of rollouts, and the one stiffness curve / threshold search every caller uses.

``metrics``    per-rollout reductions (first peak, return time, threshold from a grid,
               batched bisection of a threshold)
``stiffness``  ``setup`` (robot × scenario → model, Params, defaults), ``check_gains``
               (discretisation and inner-loop limits), ``stiffness_curve``,
               ``curve_from_summary``, ``refine_threshold``
``rotation_metrics``  the hand's rotation angle over a rollout (pose task: from e; any
               task: from q by MuJoCo C kinematics) and its max / after-pulse / end values
``rotation``   Theorem 1 on the rotation axes: ``torque_bound``, the torque-pulse curve
               ``torque_curve`` (torque threshold, K_rot = τ/max|θ|), ``torque_pulse``
"""

from .rotation import TorqueResult, torque_curve
from .rotation_metrics import rotation_angles, rotation_summary
from .stiffness import (
    REACTION_MIN_FORCE_N,
    Setup,
    StiffnessResult,
    check_gains,
    curve_from_summary,
    loop_limits,
    refine_threshold,
    setup,
    stiffness_curve,
)

__all__ = [
    "REACTION_MIN_FORCE_N",
    "Setup",
    "StiffnessResult",
    "TorqueResult",
    "check_gains",
    "loop_limits",
    "curve_from_summary",
    "refine_threshold",
    "rotation_angles",
    "rotation_summary",
    "setup",
    "stiffness_curve",
    "torque_curve",
]
