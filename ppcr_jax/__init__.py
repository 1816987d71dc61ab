"""ppcr_jax — JAX/MJX simulator of the prescribed-performance, compliant-reaction controller.

Layers (each imports only the ones above it; ``lint-imports`` checks it):

    core        the law, Theorem 1, the scalar system, signals, Params/Config types
    engine      MJX: model quantities, linear algebra, controllers, rollout, program cache
    oracle      the same closed loop on MuJoCo C
    robots      registry; one module per robot; the asset contract
    scenarios   registry; one module per scenario
    analysis    metrics; the stiffness curve / threshold search
    sweep       batched grids on disk (zarr)        tuning   gain tuners
    paper       sections 4.1 and 4.2: figures, report, the paper's stated numbers
    cli         ``ppcr``: one module per command (nothing imports it)

Importing the package adds the XLA CPU flag that 7-DOF rollouts need before JAX's backend
starts (``runtime``). The library never changes JAX's configuration otherwise: enable
float64 yourself (``jax.config.update("jax_enable_x64", True)``, or
``ppcr_jax.runtime.configure("float64")``) — the CLI and the tests do.
"""

from . import runtime as _runtime

_runtime.ensure_xla_flags()

__version__ = "0.1.0"
