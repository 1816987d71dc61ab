"""Test configuration: float64 everywhere and a persistent compilation cache.

MJX compilation dominates the suite's time, so compiled executables are cached on disk
(``.jax_cache`` at the repo root, or ``$PPCR_JAX_CACHE``) and re-used by later runs.
"""

import os
import pathlib

import pytest

# The environment the test process started with, before this file changes it: what a user's
# shell would hand to a Jupyter kernel or a README command (see ``user_env`` below).
_STARTED_WITH = dict(os.environ)

ROOT = pathlib.Path(__file__).resolve().parents[1]
os.environ.setdefault("PPCR_JAX_CACHE", str(ROOT / ".jax_cache"))

# As an application would: ``import ppcr_jax`` adds the XLA CPU flag before JAX starts,
# ``runtime.configure`` enables x64 and the persistent compilation cache.
from ppcr_jax import runtime  # noqa: E402

jax = runtime.configure("float64")
# The tests store programs that took over half a second to compile (the package: 1 s).
CACHE_MIN_COMPILE_S = 0.5
jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_S)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


@pytest.fixture(autouse=True)
def _tests_cache_threshold():
    """A test that runs ``cli.main`` in-process (``runtime.configure``) sets the package's
    1 s threshold; the next tests in this worker get the tests' own back."""
    yield
    if jax.config.jax_persistent_cache_min_compile_time_secs != CACHE_MIN_COMPILE_S:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_S)


# What configures JAX/XLA, matplotlib or this package, or is pytest's own: a user's fresh
# kernel or shell has none of these unless they set them, so ``user_env`` drops them even if
# they were set before the tests started.
HARNESS_PREFIXES = ("XLA_", "JAX_", "PPCR_", "PYTEST_", "MPLBACKEND")


# The one input every subprocess gets: the tests' compilation cache (a documented setting
# of the package, ``runtime``; where compiled programs are stored changes no result). A CLI
# program that one test's ``ppcr`` compiled is then loaded by the next test's ``ppcr`` (and
# by the README's blocks and the notebooks) instead of being compiled again in every
# subprocess, and nothing is written to the user's ``~/.cache``.
SHARED_INPUTS = {"PPCR_JAX_CACHE": os.environ["PPCR_JAX_CACHE"]}


def user_environment(**inputs: str) -> dict[str, str]:
    """A clean environment for a subprocess that must run as a user's would (``ppcr``, a
    notebook kernel, a README snippet): the environment the tests started with, minus
    ``HARNESS_PREFIXES`` and everything set above (XLA_FLAGS), plus ``SHARED_INPUTS`` (the
    compilation cache's folder) and exactly the given inputs. ``ppcr_cli.run_ppcr`` uses it
    by default."""
    env = {k: v for k, v in _STARTED_WITH.items() if not k.startswith(HARNESS_PREFIXES)}
    env.update(SHARED_INPUTS)
    env.update(inputs)
    return env


@pytest.fixture
def user_env():
    """``make(**inputs)``: ``user_environment`` as a fixture."""
    return user_environment


# The test files that take longest (seconds of a cold run on the 2-core machine, measured
# with --durations=0), first: ``--dist loadfile --no-loadscope-reorder`` (pyproject's
# addopts) hands out whole files in collection order, so a long file collected last would
# run alone at the end while the other worker idles. (Without ``--no-loadscope-reorder``
# xdist hands out the files with the most tests first and this order is lost.) Every other
# file keeps its place after these. test_plant_cli and test_robot_files run their bad-input
# cases in-process now (~30 s each alone, from ~130 s): after the long ones.
LONGEST_FIRST = (
    "test_readme.py",
    "test_notebooks.py",
    "test_strategy.py",
    "test_robustness.py",
    "test_pose.py",
    "test_pose_numpy.py",
    "test_tuning.py",
    "test_safety.py",
    "test_plant.py",
    "test_robust_tuning.py",
    "test_gains_file.py",
    "test_builtin_urdf_robots.py",
    "test_reproduce.py",
    "test_plant_cli.py",
    "test_robot_files.py",
)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))  # stable: files keep order
