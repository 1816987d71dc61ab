"""``ppcr ARGV`` as a user runs it: a fresh interpreter, ``python -m ppcr_jax.cli``
(``run_ppcr``); or, for cases that fail before compiling (bad input), the same entry point
``cli.main`` in the test's own process (``run_main``: no interpreter to start, ~5 s of CPU
saved per case)."""

from __future__ import annotations

import contextlib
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


def run_main(*argv: str, capsys, cwd=None) -> subprocess.CompletedProcess:
    """``ppcr ARGV`` through ``cli.main`` in this process, in folder ``cwd`` (default: stay),
    its output read by pytest's ``capsys`` fixture: the fields of ``run_ppcr``'s result
    (returncode, stdout, stderr as Python wrote them; a C library's own writes to the file
    descriptors are not seen: keep one ``run_ppcr`` case per command for those). argparse's
    errors exit (``SystemExit(2)``), a command's ``ValueError`` returns 2."""
    from ppcr_jax import cli

    capsys.readouterr()  # only this run's output
    with contextlib.chdir(cwd) if cwd is not None else contextlib.nullcontext():
        try:
            rc = cli.main(list(argv))
        except SystemExit as exc:
            rc = 0 if exc.code is None else exc.code
    out = capsys.readouterr()
    return subprocess.CompletedProcess(["ppcr", *argv], rc, out.out, out.err)
