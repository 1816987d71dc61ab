"""Import ``mujoco.mjx`` without its optional-backend chatter on stdout.

MJX 3.17 prints "Failed to import warp" to *stdout* when the optional Warp backend is
absent, which would corrupt ``ppcr ... --json``. Every module imports MJX from here.
"""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx  # noqa: F401

__all__ = ["mjx"]
