"""The names every layer shares, in a module that imports nothing.

The JAX side (``core.types``, ``core.strategy``), the numpy controller (``control``) and
the MuJoCo C oracle (``oracle``) validate the same words; they are written once here.
``core.types`` and ``core.strategy`` import them from here (and re-export them).

Units: MAX_JOINT_SPEED [rad/s].
"""

__all__ = ["CONTROLLERS", "FEEDFORWARDS", "MAX_JOINT_SPEED", "STRATEGIES", "TASKS"]

# The laws of ``engine.controllers.REGISTRY``: (27)-(28), the impedance baselines.
CONTROLLERS = ("proposed", "impedance", "switched")
# The proposed law's feed-forward: (28) in full, or gravity only.
FEEDFORWARDS = ("full", "gravity")
# The task kinds of the proposed law (issue 28): the hand's position (3-D, the paper's),
# or its whole pose (6-D: position and the rotation vector of R_e R_dᵀ).
TASKS = ("position", "pose")
# Remark 5's post-impact strategies (``core.strategy``'s leaves).
STRATEGIES = ("none", "stop", "retract")
# |q̇| at or above which a rollout counts as diverged (then frozen) [rad/s].
MAX_JOINT_SPEED = 1.0e3
