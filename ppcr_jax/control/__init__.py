"""The one numpy controller: law (27)-(28) and the impedance baselines on MuJoCo C.

``NumpyController`` (``control.controller``) is what both numpy loops run: the deployed
controller (``deploy.Controller``: the same class with the robot file's model, limits and
defaults) and the MuJoCo C oracle of the tests (``oracle.mjc.rollout``: its own plant and
integration, this controller at each control period). ``path``: the quintic and Remark 5's
ramps in scalars; ``mat3``: closed-form 3×3 inverse and square root; ``pose``: the pose
task's and the posture term's q̇_r and exact q̈_r (issue 28); ``so3``: the log map and
SO(3)'s left Jacobian in scalars.

No JAX here (``lint-imports``): the layer sits below the oracle, beside the engine.
"""

from .controller import GAINS, IMPEDANCE_FIELDS, LAWS, LEAVES, NumpyController, params_arguments

__all__ = ["GAINS", "IMPEDANCE_FIELDS", "LAWS", "LEAVES", "NumpyController", "params_arguments"]
