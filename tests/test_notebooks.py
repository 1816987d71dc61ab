"""Every notebook runs top to bottom on a fresh kernel (QUICK mode) and is committed small
(no embedded outputs).

The kernel runs as a user's Jupyter starts it: its environment is the one the tests started
with minus everything that configures JAX/XLA, matplotlib or this package (conftest's
``user_env``: no ``XLA_FLAGS``, no ``MPLBACKEND``, so ipykernel picks its inline backend), plus
the notebooks' own documented inputs, passed explicitly.
"""

import os
import pathlib
import time

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
# Issue 7's budget (each notebook <= 3 min cold on the 2-core CI machine in QUICK mode) is
# a speed target: ``benchmarks/notebook_time.py`` measures it, cold and alone. Here the
# notebooks share the machine with the other test files, so a wall-clock assertion would
# time the neighbours (CI once failed a 182 s run of a notebook that took 113 s alone).
BUDGET_S = 180.0
# A hang guard, not a budget: a cell that takes twice the whole notebook's budget has
# wedged (nbclient's own default would wait 600 s per cell before the test could fail).
CELL_TIMEOUT_S = int(2 * BUDGET_S)
# Kernel start (python, ipykernel, zmq handshake) on a loaded 2-core machine: nbclient's
# default of 60 s, named here.
STARTUP_TIMEOUT_S = 60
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


def notebook_inputs() -> dict[str, str]:
    """The notebooks' documented inputs: QUICK mode; headless (no ipywidgets comms: nbclient
    has no front end, and its stand-in for the Output widget trades comm messages with the
    busy kernel, which headless runs of ``interact`` are known to wedge on); the tests'
    compilation cache (JAX keys entries on XLA_FLAGS, so the harness's own entries are not
    reused by a kernel without its flags)."""
    return {
        "PPCR_QUICK": "1",
        "PPCR_HEADLESS": "1",
        "PPCR_JAX_CACHE": os.environ["PPCR_JAX_CACHE"],
    }


def run(nb, folder, env) -> float:
    """Execute ``nb`` on a fresh python3 kernel in ``folder`` with exactly ``env``; seconds."""
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        startup_timeout=STARTUP_TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(folder)}},  # the kernel's working folder
    )
    t0 = time.time()
    # ``env`` replaces (not extends) the kernel's environment: jupyter_client's provisioner
    # copies it instead of os.environ.
    client.execute(env=env)
    return time.time() - t0


def test_kernel_has_a_users_environment(tmp_path, user_env):
    probe = "import os\nprint(sorted(k for k in os.environ if k.startswith(('XLA_', 'PPCR_'))))"
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(probe)])
    assert "XLA_FLAGS" in os.environ  # the harness's own flag, set by conftest
    run(nb, tmp_path, user_env(**notebook_inputs()))
    assert nb.cells[0].outputs[0]["text"].strip() == str(sorted(notebook_inputs()))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, user_env):
    nb = nbformat.read(path, as_version=4)
    elapsed = run(nb, tmp_path, user_env(**notebook_inputs()))
    print(f"{path.name}: {elapsed:.0f} s (budget {BUDGET_S:.0f} s: benchmarks/notebook_time.py)")
