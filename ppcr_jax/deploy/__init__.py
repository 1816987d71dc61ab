"""The tuned controller outside JAX, for the loop next to the robot.

``Controller`` (``deploy.controller``): ``Controller.from_gains("gains.json").step(t, q,
dq) -> tau``, the proposed law (or, ``law=``, the impedance baselines) in numpy on MuJoCo C
with preallocated buffers; the JAX rollout of the same gains is its test.
"""

from .controller import Controller

__all__ = ["Controller"]
