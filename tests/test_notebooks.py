"""Every notebook runs top to bottom on a fresh kernel (QUICK mode), within its budget,
and is committed small (no embedded outputs)."""

import os
import pathlib
import time

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
# Issue 7: each notebook takes <= 3 min on the 2-core CI machine in QUICK mode.
BUDGET_S = 180.0
# "Committed notebooks are small": sources only, no outputs.
MAX_BYTES = 60_000


def test_there_are_notebooks():
    names = {p.name for p in NOTEBOOKS}
    assert {"invariant_sets.ipynb", "paper_reproduction.ipynb"} <= names


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_committed_without_outputs(path):
    assert path.stat().st_size < MAX_BYTES
    nb = nbformat.read(path, as_version=4)
    assert nb.cells[0].cell_type == "markdown"  # first cell says what it shows, how long
    for c in nb.cells:
        if c.cell_type == "code":
            assert not c.get("outputs"), f"{path.name} has stored outputs"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path):
    nb = nbformat.read(path, as_version=4)
    env = {"PPCR_QUICK": "1", "MPLBACKEND": "Agg"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # the kernel inherits the environment
    try:
        t0 = time.time()
        NotebookClient(
            nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
        ).execute()
        elapsed = time.time() - t0
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    assert elapsed <= BUDGET_S, f"{path.name} took {elapsed:.0f} s"
