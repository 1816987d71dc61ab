"""The house's structure: no import circles, no module over 700 lines, no function over 120.

Fast (static: grimp's import graph and ``ast``; nothing is compiled or run). Each test's
failure message lists every offender, so a newcomer sees what to cut, split or shorten.
"""

from __future__ import annotations

import ast
import pathlib
import re

import grimp

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = "ppcr_jax"

# The house rule "split a room when it passes ~700 lines": one module, one topic a reader can
# hold; past ~700 lines it holds two, and is cut by what it holds (issue 31).
MAX_MODULE_LINES = 700
# A function longer than this hides its stages: write it as a short list of named stages,
# each a function with one line of docstring (as MJX's ``forward`` is written).
MAX_FUNCTION_LINES = 120

# Functions allowed over the limit ("path::qualname", the path relative to the repository
# root): none. The list may only shrink: an entry that is no longer over the limit (or no
# longer exists) fails the test until it is removed here.
ALLOWLIST: set[str] = set()

# CLI argument registration is exempt: a flat list of ``add_argument`` calls, one per flag,
# reads best as one function however long (splitting it only scatters the flags).
_CLI_DIR = f"{PACKAGE}/cli/"
_CLI_REGISTRATION = re.compile(r"add_parser|register|_add_\w*_args")


def _sources():
    """Every .py file of the package, as (path relative to the repository root, text)."""
    for path in sorted((ROOT / PACKAGE).rglob("*.py")):
        yield path.relative_to(ROOT).as_posix(), path.read_text(encoding="utf-8")


def _functions(tree: ast.AST, prefix: str = ""):
    """(qualname, lines) of every function of ``tree``: methods and nested ones included,
    lines from its ``def`` to its last line (decorators not counted)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            name = prefix + node.name
            yield name, node.end_lineno - node.lineno + 1
            yield from _functions(node, name + ".")
        elif isinstance(node, ast.ClassDef):
            yield from _functions(node, prefix + node.name + ".")
        else:
            yield from _functions(node, prefix)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def test_cycles_finds_a_circle_and_nothing_else():
    """The circle finder itself: a 3-cycle and a 2-cycle found, a chain and a self-import not."""
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": {"d"}, "e": {"f"}, "f": {"e"}}
    graph["g"] = set()
    assert _cycles(graph) == [["a", "b", "c"], ["e", "f"]]


def test_no_import_circles():
    # lint-imports' "layers" contract only forbids a lower layer importing a higher one;
    # modules of the same layer (one folder: core/, engine/, tuning/ ...) may import each
    # other freely, so a circle inside one folder passes it. This test closes that gap.
    # Every direct import counts: at module level, inside a function, or for annotations.
    g = grimp.build_graph(PACKAGE, cache_dir=None)
    graph = {
        m: {i for i in g.find_modules_directly_imported_by(m) if i in g.modules} for m in g.modules
    }
    circles = _cycles(graph)
    assert not circles, "import circles (each a strongly connected component):\n" + "\n".join(
        "  " + " ⇄ ".join(c) for c in circles
    )


def test_no_module_over_700_lines():
    over = {
        path: n for path, text in _sources() if (n := len(text.splitlines())) > MAX_MODULE_LINES
    }
    assert not over, f"modules over {MAX_MODULE_LINES} lines (split them by what they hold):\n" + (
        "\n".join(f"  {p}: {n}" for p, n in sorted(over.items()))
    )


def test_no_function_over_120_lines():
    over, seen = {}, {}
    for path, text in _sources():
        for name, n in _functions(ast.parse(text, filename=path)):
            key = f"{path}::{name}"
            seen[key] = n
            exempt = path.startswith(_CLI_DIR) and _CLI_REGISTRATION.fullmatch(
                name.rsplit(".", 1)[-1]
            )
            if n > MAX_FUNCTION_LINES and not exempt:
                over[key] = n
    new = {k: n for k, n in over.items() if k not in ALLOWLIST}
    stale = sorted(k for k in ALLOWLIST if k not in over)
    msg = []
    if new:
        msg.append(f"functions over {MAX_FUNCTION_LINES} lines (write them as named stages):")
        msg += [f"  {k}: {n}" for k, n in sorted(new.items())]
    if stale:
        msg.append("ALLOWLIST entries no longer over the limit (remove them from ALLOWLIST):")
        msg += [f"  {k}: {seen.get(k, 'not found')}" for k in stale]
    assert not msg, "\n".join(msg)
