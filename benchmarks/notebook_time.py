#!/usr/bin/env python
"""Cold wall time of each notebook in QUICK mode, against its 3-minute budget.

Each notebook runs top to bottom on a fresh python3 kernel, as ``tests/test_notebooks.py``
runs it (``PPCR_QUICK=1``, ``PPCR_HEADLESS=1``, no ``XLA_FLAGS``/``JAX_*``/``PPCR_*`` from
this shell), but with an empty compilation cache of its own, so compile time counts. Prints
seconds per notebook, the slowest cell, and the ratio against the budget (issue 7: ≤ 180 s
each on the 2-core CI machine). The budget is a target measured here, not in the tests:
the tests run the notebooks next to other test files and would time the neighbours' load.

Usage::

    python benchmarks/notebook_time.py [--only real_robot,...] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import tempfile
import time

import nbformat
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).resolve().parents[1]
BUDGET_S = 180.0  # issue 7: each notebook in QUICK mode on the 2-core CI machine
CELL_TIMEOUT_S = 900  # a benchmark waits longer than the tests' hang guard
HARNESS_PREFIXES = ("XLA_", "JAX_", "PPCR_", "PYTEST_", "MPLBACKEND")


def time_notebook(path: pathlib.Path) -> dict:
    """Run ``path`` cold; its total and slowest cell [s]."""
    nb = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory() as tmp:
        env = {k: v for k, v in os.environ.items() if not k.startswith(HARNESS_PREFIXES)}
        env.update(PPCR_QUICK="1", PPCR_HEADLESS="1", PPCR_JAX_CACHE=os.path.join(tmp, "c"))
        client = NotebookClient(
            nb, timeout=CELL_TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": tmp}}
        )
        cells = []
        t0 = time.perf_counter()
        with client.setup_kernel(env=env):
            for i, cell in enumerate(nb.cells):
                t = time.perf_counter()
                client.execute_cell(cell, i)
                if cell.cell_type == "code":
                    cells.append((i, time.perf_counter() - t))
        total = time.perf_counter() - t0
    slow_i, slow_s = max(cells, key=lambda c: c[1])
    return dict(
        notebook=path.stem,
        wall_s=total,
        budget_s=BUDGET_S,
        wall_over_budget=total / BUDGET_S,
        slowest_cell=slow_i,
        slowest_cell_s=slow_s,
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", default="", help="comma-separated notebook names (default: all)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    paths = sorted((ROOT / "notebooks").glob("*.ipynb"))
    if a.only:
        want = set(a.only.split(","))
        unknown = want - {q.stem for q in paths}
        if unknown:
            p.error(f"--only: no notebook named {sorted(unknown)}; have {[q.stem for q in paths]}")
        paths = [q for q in paths if q.stem in want]
    rows = []
    for path in paths:
        load = os.getloadavg()[0]
        row = time_notebook(path)
        row["load_before"] = load
        rows.append(row)
        print(
            f"{row['notebook']:20s} {row['wall_s']:6.1f} s  ({row['wall_over_budget']:.2f}x of "
            f"{BUDGET_S:.0f} s; slowest cell {row['slowest_cell']}: {row['slowest_cell_s']:.1f} s; "
            f"load {load:.1f})",
            flush=True,
        )
    if a.json:
        print(json.dumps(rows))
    return 0 if all(r["wall_s"] <= BUDGET_S for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
