"""``ppcr ARGV`` as a user runs it: a fresh interpreter, ``python -m ppcr_jax.cli``."""

from __future__ import annotations

import subprocess
import sys

DEFAULT_TIMEOUT_S = 900  # a Panda tune with its report, on a loaded 2-core machine


def run_ppcr(*argv: str, env=None, cwd=None, timeout: float = DEFAULT_TIMEOUT_S):
    """``subprocess.CompletedProcess`` of ``ppcr ARGV`` (text output captured); ``env``
    defaults to a user's environment (``conftest.user_environment()``: the one every
    subprocess of the tests gets)."""
    from conftest import user_environment

    return subprocess.run(
        [sys.executable, "-m", "ppcr_jax.cli", *argv],
        capture_output=True,
        text=True,
        env=user_environment() if env is None else env,
        cwd=cwd,
        timeout=timeout,
    )
