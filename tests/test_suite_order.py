"""The default run's schedule: the longest test files start first on the xdist workers.

``conftest.LONGEST_FIRST`` sorts the collection; ``--dist loadfile`` hands whole files to the
workers, in collection order only with ``--no-loadscope-reorder`` (pytest-xdist >= 3.8;
without it xdist hands out the files with the most tests first and a long file with few
tests can start last, alone, while the other worker idles).
"""

from __future__ import annotations

import importlib.metadata
import shlex
import tomllib

from conftest import LONGEST_FIRST, ROOT

# pytest-xdist's first release with --no-loadscope-reorder (pyproject's test extra).
XDIST_MIN = (3, 8)


def test_longest_first_names_test_files():
    missing = [n for n in LONGEST_FIRST if not (ROOT / "tests" / n).is_file()]
    assert not missing, missing  # a renamed file would silently drop out of the order
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)


def test_default_run_keeps_the_collection_order():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    addopts = shlex.split(pyproject["tool"]["pytest"]["ini_options"]["addopts"])
    assert addopts[addopts.index("--dist") + 1] == "loadfile", addopts
    assert "--no-loadscope-reorder" in addopts and "--loadscope-reorder" not in addopts
    version = importlib.metadata.version("pytest-xdist")
    assert tuple(int(x) for x in version.split(".")[:2]) >= XDIST_MIN, version
    extra = pyproject["project"]["optional-dependencies"]["test"]
    assert f"pytest-xdist>={XDIST_MIN[0]}.{XDIST_MIN[1]}" in extra, extra


def test_collection_is_sorted_longest_first(request):
    """This session's items (the whole collection a worker got) start with LONGEST_FIRST's
    files, in that order, each file's tests together."""
    files = list(dict.fromkeys(item.path.name for item in request.session.items))
    head = [n for n in files if n in LONGEST_FIRST]
    assert files[: len(head)] == head == [n for n in LONGEST_FIRST if n in files], files
