"""``python -m ppcr_jax.sweep ARGS`` = ``ppcr sweep ARGS``."""

from .command import main

if __name__ == "__main__":
    raise SystemExit(main())
