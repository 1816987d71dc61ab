"""``ppcr reproduce``: the paper's sections 4.1 and 4.2 — figures, metrics.json, report.md."""

from __future__ import annotations

import pathlib

from .common import add_engine_arg, check_engine


def add_parser(sub) -> None:
    r = sub.add_parser(
        "reproduce", help="the paper's sections 4.1 and 4.2 (simulated LWR4+): figures + report"
    )
    r.add_argument("--out", default="ppcr-reproduction", help="output folder")
    r.add_argument(
        "--quick",
        action="store_true",
        help="coarse grids; LWR4+ with the gravity-only feed-forward alone (about 1-3 min)",
    )
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_engine_arg(r)
    r.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args) -> int:
    from .. import runtime

    engine = check_engine(args.engine)

    runtime.configure("float64")
    from .. import paper

    out = pathlib.Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    mt = paper.run(out, quick=args.quick, progress=not args.no_progress, engine=engine)
    print((out / "report.md").read_text())
    print(f"wrote {out}/ (figures, metrics.json, report.md) in {mt['seconds']:.0f} s")
    return 0
