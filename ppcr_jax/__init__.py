"""ppcr_jax — JAX/MJX simulator of the prescribed-performance, compliant-reaction controller.

Layers (each imports only the ones before it): ``law`` → ``scalar`` → ``robots`` →
``sim`` → ``metrics`` → ``sweep`` → ``tuning`` → ``cli``. The library never changes JAX's
global configuration: enable float64 yourself (``jax.config.update("jax_enable_x64",
True)``) — the CLI and the tests do.
"""

__version__ = "0.1.0"
