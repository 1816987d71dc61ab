"""The engines (MJX and the structure-of-arrays ``chain``): per-step model quantities,
small linear algebra, the controllers, the rollout and its one compiled-program cache.

``backends``     the engine interface: ``make(m, cfg)`` → MJX or Chain (``cfg.engine``);
                 ``dynamics_terms`` → ``Terms`` (the controller's quantities at one state)
``chain``        fixed-base trees of hinges in scalar arithmetic (the default where it applies)
``model``        ``make_model``, MJX's stages, J, M, C(q, q̇)v, G, J̇v
``linalg``       unrolled Cholesky/solve, damped pseudo-inverse, 3 × 3 eigenvalues
``controllers``  ``REGISTRY``: "proposed" (27)-(28), "impedance", "switched"
``loop``         ``rollout``, ``rollout_batch``, ``simulate``, ``program``, ``clear_cache``
"""

from .backends import Terms, dynamics_terms
from .loop import clear_cache, program, rollout, rollout_batch, simulate
from .model import make_model

__all__ = [
    "Terms",
    "clear_cache",
    "dynamics_terms",
    "make_model",
    "program",
    "rollout",
    "rollout_batch",
    "simulate",
]
