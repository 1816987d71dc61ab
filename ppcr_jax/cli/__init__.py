"""``ppcr`` — the command line. Thin: parse, call the library, print or write.

One module per command (``stiffness``, ``sweep``, ``tune``, ``robustness``, ``reproduce``,
``deploy``),
each with ``add_parser(subparsers)`` and its ``cmd_*``. Bad input prints one line
``ppcr: error: ...`` on stderr and exits with status 2. Nothing in the library imports
this package; importing it starts no JAX (``--devices`` must act before JAX does).
"""

from __future__ import annotations

import sys

from . import deploy, identify, reproduce, robustness, stiffness, sweep, tune
from .common import Parser

__all__ = ["build_parser", "main"]

_COMMANDS = (stiffness, sweep, tune, robustness, reproduce, deploy, identify)


def build_parser() -> Parser:
    """The ``ppcr`` parser with every command registered."""
    p = Parser(prog="ppcr", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for cmd in _COMMANDS:
        cmd.add_parser(sub)
    return p


def main(argv=None) -> int:
    """Run ``ppcr`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:
        sys.stderr.write(f"ppcr: error: {exc}\n")
        return 2
