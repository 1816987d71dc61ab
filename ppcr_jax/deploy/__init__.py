"""The tuned controller outside JAX, for the loop next to the robot.

``Controller`` (``deploy.controller``): ``Controller.from_gains("gains.json").step(t, q,
dq) -> tau``, the proposed law (or, ``law=``, the impedance baselines) in numpy on MuJoCo C
with preallocated buffers: ``control.NumpyController`` (the one numpy controller, which
the MuJoCo C oracle drives too) given the robot file's model, limits and defaults; the JAX
rollout of the same gains is its test.

``FrankaAdapter`` (``deploy.franka``): that controller as pylibfranka's torque callback on a
Franka arm (τ − G, libfranka's torque-rate limiter, the hold command), ``SimFrankaRobot``
(libfranka and the arm as a MuJoCo C plant) and ``run_real`` (pylibfranka, an optional
extra imported only there).
"""

from .controller import Controller
from .franka import FrankaAdapter, SimFrankaRobot

__all__ = ["Controller", "FrankaAdapter", "SimFrankaRobot"]
