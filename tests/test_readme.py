"""The code of README.md and of every docs/*.md page runs as a user would paste it.

Every fenced block tagged ``python`` runs as a script, and every ``bash``/``sh`` block whose
first command starts with ``ppcr `` runs through bash, each in a fresh subprocess, in a
fresh temporary folder, with the environment of a user's shell (conftest's ``user_env``: no
``XLA_FLAGS``, no JAX or package settings; the virtual environment's ``bin`` first on
``PATH``, as after ``. .venv/bin/activate``). A block preceded by the line
``<!-- no-test: REASON -->`` (option synopses, transcripts, templates) is skipped with that
reason, which must not be empty. Test ids name the page and the block's opening line,
``docs/cli.md:L42-bash``. Every relative link and image of these pages must resolve (file
and ``#anchor``), and README.md links every docs page.

A block does not only have to finish: a python line ``EXPR  # … → (a, b)`` (a value the
README states but a script does not print) is run as ``print(EXPR)`` and must give the
stated numbers to the digits shown, and ``OUTPUT_CHECKS`` asserts what a block prints
against the README's own statements and the law's closed forms.
"""

import ast
import dataclasses
import math
import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# The pages whose blocks run here: the landing page and the reference pages it links.
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
# The marker a block's preceding line carries to be skipped here, with its reason:
# ``<!-- no-test: option synopsis -->``. A marker without a reason still skips (and
# ``test_every_no_test_marker_has_a_reason`` fails on it).
NO_TEST = re.compile(r"^<!--\s*no-test\b(?:\s*:(?P<reason>.*?))?\s*-->$")
# The slowest block is a tuning run plus an independent stiffness sweep (≈ 20 s + 10 s warm,
# plus ≈ 60 s of compilation cold, README's own numbers); ×5 for a 2-core machine shared
# with other jobs.
BLOCK_TIMEOUT_S = 450
# How much of a failing block's stdout/stderr the failure message shows (the end of it,
# where the traceback is).
TAIL_CHARS = 4000

FENCE = re.compile(r"^```(\S*)\s*$")
# A python line that states its value in its comment: ``EXPR  # text → (1.5, 2.25)``.
CLAIM = re.compile(r"^(?P<code>[^#]+?)\s*#[^→]*→\s*\((?P<nums>[^()]*)\)\s*$")
# The line an instrumented claim prints: the marker, the README line, the values.
CLAIM_MARK = "README-CLAIM"
FLOAT = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


@dataclasses.dataclass(frozen=True)
class Block:
    line: int  # 1-based line of the opening fence
    lang: str
    source: str
    no_test: bool
    page: str = "README.md"  # the page's path relative to the repository root
    reason: str = ""  # the no-test marker's reason

    @property
    def id(self) -> str:
        return f"{self.page}:L{self.line}-{self.lang}"


def no_test_reason(line: str) -> str | None:
    """The reason of a no-test marker line (``""`` for a bare marker), None if it is none."""
    m = NO_TEST.match(line.strip())
    return None if m is None else (m.group("reason") or "").strip()


def page_name(path: pathlib.Path) -> str:
    return path.relative_to(ROOT).as_posix()


def readme_blocks(text: str, page: str = "README.md") -> list[Block]:
    """Every fenced block of ``text`` (the page ``page``), with its language tag and whether
    the last non-blank line before its opening fence is a ``NO_TEST`` marker (and its
    reason)."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, body = i, []
        i += 1
        while i < len(lines) and not lines[i].startswith("```"):
            body.append(lines[i])
            i += 1
        before = [ln.strip() for ln in lines[:start] if ln.strip()]
        reason = no_test_reason(before[-1]) if before else None
        source = "\n".join(body) + "\n"
        lang = m.group(1).lower()
        blocks.append(Block(start + 1, lang, source, reason is not None, page, reason or ""))
        i += 1  # past the closing fence
    return blocks


def is_ppcr_command(block: Block) -> bool:
    """A bash/sh block whose first command (first line neither blank nor a comment) is
    ``ppcr ...``."""
    if block.lang not in ("bash", "sh", "shell", "console"):
        return False
    cmds = [ln.strip() for ln in block.source.splitlines()]
    cmds = [ln for ln in cmds if ln and not ln.startswith("#")]
    return bool(cmds) and cmds[0].startswith("ppcr ")


def claims(block: Block) -> dict[int, list[str]]:
    """{README line: the stated numbers (as written)} of a python block's claim lines."""
    out = {}
    if block.lang != "python":
        return out
    for i, line in enumerate(block.source.splitlines()):
        m = CLAIM.match(line)
        if m and _is_expression(m.group("code")):
            out[block.line + 1 + i] = [x.strip() for x in m.group("nums").split(",")]
    return out


def _is_expression(code: str) -> bool:
    try:
        tree = ast.parse(code.strip())
    except SyntaxError:
        return False
    return len(tree.body) == 1 and isinstance(tree.body[0], ast.Expr)


def instrumented(block: Block) -> str:
    """The block's source with each claim line ``EXPR  # … → (…)`` replaced by a print of
    EXPR's values (flattened to floats) after ``CLAIM_MARK`` and its README line."""
    lines = block.source.splitlines()
    for number in claims(block):
        i = number - block.line - 1
        code = CLAIM.match(lines[i]).group("code").strip()
        lines[i] = (
            f"print({CLAIM_MARK!r}, {number}, "
            f"*map(float, __import__('numpy').ravel({code})))  # README: {code}"
        )
    return "\n".join(lines) + "\n"


def printed_claims(stdout: str) -> dict[int, list[float]]:
    """{README line: values} from the ``CLAIM_MARK`` lines of an instrumented run."""
    out = {}
    for line in stdout.splitlines():
        if line.startswith(CLAIM_MARK + " "):
            number, *values = line.split()[1:]
            out[int(number)] = [float(v) for v in values]
    return out


def _numbers(line: str) -> list[float]:
    return [float(x) for x in FLOAT.findall(line)]


# The Python API block (README "Python API"): Theorem 1's invariant set for Δ = 0.2, k =
# 0.3, then 4 arm3 pulse rollouts (F = 5, 10, 20, 40 N; k = 0.3, 0.3, 0.4, 0.4).
API_FRAGMENT = "theorem1.invariant_set(delta=0.2, k=0.3)"
API_DELTA, API_K = 0.2, 0.3
API_FORCES_N = (5.0, 10.0, 20.0, 40.0)
API_GAIN_K = (0.3, 0.3, 0.4, 0.4)
# The closed form (23)-(24) h(ζ) = (π/4)·sin(πζ) = Δ/k is solved by arcsin, and the roots
# are printed with repr's 17 digits: round-off only.
ZETA_CLOSED_FORM_TOL = 1e-12
# The README's "Results" table: the nominal-mode threshold of the paper's gains (k = 0.3)
# is 10.79 N, so 5 N and 10 N at k = 0.3 stay nominal (max|ξ| < 1) [N].
README_THRESHOLD_N = 10.79
# The paper's ρ∞ = 1e-3 m with ρ0 = 0.02 m and l = 20 1/s: at the pulse (t ≥ 0.95 s)
# ρ − ρ∞ = 0.019·e^{−19} ≈ 1e-10 m, so max|ξ| = max|e|/ρ∞ to ~1e-7 relative [m], [–].
PAPER_RHO_INF_M = 1e-3
XI_E_REL = 1e-6
# numpy prints both arrays to 8 decimals: each printed value is within half of 1e-8.
PRINT_HALF_UNIT = 0.5e-8
# The robots the README's comment names (robots.register may add more).
README_ROBOTS = {"arm3", "lwr4plus", "panda", "ur5"}
# The landing page's length (issue 31; model projects: optax ~150, MuJoCo ~200 lines).
README_MAX_LINES = 250


def _check_python_api(stdout: str, claimed: dict[int, list[float]]) -> None:
    ((zeta1, zeta2),) = claimed.values()
    # Theorem 1's roots, by the closed form typed here: (π/4)·sin(πζ) = Δ/k, ζ1 < 1/2 < ζ2
    for z in (zeta1, zeta2):
        assert math.pi / 4 * math.sin(math.pi * z) == pytest.approx(
            API_DELTA / API_K, abs=ZETA_CLOSED_FORM_TOL
        ), z
    assert 0 < zeta1 < 0.5 < zeta2 < 1
    assert zeta1 + zeta2 == pytest.approx(1.0, abs=ZETA_CLOSED_FORM_TOL)  # ζ2 = 1 − ζ1
    rest = [ln for ln in stdout.splitlines() if not ln.startswith(CLAIM_MARK)]
    arrays = [ln for ln in rest if ln.lstrip().startswith("[")]
    assert len(arrays) == 1, stdout  # print(max_abs_xi, max_abs_e) on one line
    values = _numbers(arrays[0])
    assert len(values) == 2 * len(API_FORCES_N), arrays[0]  # per rollout
    xi, e = values[:4], values[4:]
    for x, err in zip(xi, e, strict=True):
        printed = PRINT_HALF_UNIT + PRINT_HALF_UNIT / PAPER_RHO_INF_M
        assert x == pytest.approx(err / PAPER_RHO_INF_M, rel=XI_E_REL, abs=printed), (xi, e)
    for F, k, x in zip(API_FORCES_N, API_GAIN_K, xi, strict=True):
        if k == 0.3 and F < README_THRESHOLD_N:
            assert x < 1.0, (F, k, xi)  # nominal
    assert xi[-1] >= 1.0, xi  # 40 N: far above the threshold, reaction
    assert e[0] < e[1] and e[2] < e[3], e  # a larger push moves the arm further
    names = next(ln for ln in rest if ln.startswith("("))
    assert README_ROBOTS <= set(re.findall(r"'(\w+)'", names)), names


# {a fragment of a block's source: the check of what it printed (stdout, its claims)}
OUTPUT_CHECKS = {API_FRAGMENT: _check_python_api}


TEXTS = {page_name(p): p.read_text(encoding="utf-8") for p in PAGES}
BLOCKS = [b for page, text in TEXTS.items() for b in readme_blocks(text, page)]
RUNNABLE = [b for b in BLOCKS if b.lang == "python" or is_ppcr_command(b)]


def test_the_readme_has_runnable_blocks():
    assert any(b.lang == "python" for b in RUNNABLE)
    assert any(b.lang != "python" for b in RUNNABLE)
    # the snippets followed the text to its pages: some run from docs/
    assert any(b.page.startswith("docs/") and not b.no_test for b in RUNNABLE)


def test_every_no_test_marker_has_a_reason():
    """Each ``no-test`` marker of README.md and docs/*.md states why the block is not run,
    and stands right before a fenced block (a marker that marks nothing, or a bare
    ``<!-- no-test -->``, fails)."""
    markers, bad = 0, []
    for page, text in TEXTS.items():
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if "no-test" not in line:
                continue
            reason = no_test_reason(line)
            nxt = next((ln for ln in lines[i + 1 :] if ln.strip()), "")
            if reason is None:
                if line.lstrip().startswith("<!--"):
                    bad.append(f"{page}:{i + 1}: not a marker: {line!r}")
                continue  # prose that names the marker
            markers += 1
            if not reason:
                bad.append(f"{page}:{i + 1}: no reason: {line!r}")
            if not FENCE.match(nxt):
                bad.append(f"{page}:{i + 1}: marks no fenced block (next: {nxt!r})")
    assert not bad, "\n".join(bad)
    assert markers == sum(b.no_test for b in BLOCKS)
    assert markers > 0


# A heading's GitHub anchor: lower case, punctuation dropped, spaces to hyphens.
HEADING = re.compile(r"^#{1,6}\s+(?P<title>.+?)\s*#*\s*$")
LINK = re.compile(r"!?\[[^\]]*\]\((?P<target>[^)\s]+)\)")


def anchors(text: str) -> set[str]:
    """The ``#anchor`` of every heading of a markdown page, outside fenced blocks, as GitHub
    makes them (repeated titles get ``-1``, ``-2``, …)."""
    out, seen, fenced = set(), {}, False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else HEADING.match(line)
        if m:
            slug = re.sub(r"[^\w\- ]", "", m.group("title").lower()).replace(" ", "-")
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def local_links(text: str) -> list[str]:
    """The targets of the page's markdown links and images outside fenced blocks, except
    web addresses."""
    out, fenced = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
            continue
        if not fenced:
            out += [t for t in LINK.findall(line) if not re.match(r"[a-z]+:", t)]
    return out


def test_links_and_images_resolve():
    """Every relative link and image of README.md and docs/*.md names a file that exists
    (relative to its page: docs pages link their images as ``img/...``), and a ``#anchor``
    a heading of that page."""
    bad = []
    for page, text in TEXTS.items():
        here = (ROOT / page).parent
        for target in local_links(text):
            path, _, anchor = target.partition("#")
            dest = (here / path).resolve() if path else ROOT / page
            if not dest.exists():
                bad.append(f"{page}: {target}: no such file")
            elif anchor and dest.suffix == ".md":
                if anchor not in anchors(dest.read_text(encoding="utf-8")):
                    bad.append(f"{page}: {target}: no such heading")
    assert not bad, "\n".join(bad)


def test_the_readme_links_every_docs_page():
    """The landing page stays the way in: each docs page is linked from README.md, and the
    README stays a landing page (issue 31: at most 250 lines)."""
    text = TEXTS["README.md"]
    linked = {(ROOT / t.partition("#")[0]).resolve() for t in local_links(text)}
    missing = [page for page in TEXTS if page != "README.md" and ROOT / page not in linked]
    assert not missing, missing
    assert len(text.splitlines()) <= README_MAX_LINES


def test_output_checks_find_their_blocks():
    """Each output check has exactly one runnable block, and the Python API block states
    Theorem 1's (ζ1, ζ2) as a claim the run checks."""
    for fragment in OUTPUT_CHECKS:
        found = [b for b in RUNNABLE if fragment in b.source and not b.no_test]
        assert len(found) == 1, fragment
    (api,) = [b for b in RUNNABLE if API_FRAGMENT in b.source]
    assert list(claims(api).values()) == [["0.323", "0.677"]], claims(api)


@pytest.mark.parametrize(
    "block",
    [
        pytest.param(b, marks=pytest.mark.skip(reason=f"no-test: {b.reason}")) if b.no_test else b
        for b in RUNNABLE
    ],
    ids=[b.id for b in RUNNABLE],
)
def test_readme_block_runs(block, tmp_path, user_env):
    bindir = os.path.dirname(sys.executable)  # the venv's bin, not resolved past its symlink
    env = user_env()  # with the tests' compilation cache (conftest.SHARED_INPUTS)
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    if block.lang == "python":
        script = tmp_path / "block.py"
        cmd = [sys.executable, str(script)]
    else:
        script = tmp_path / "block.sh"
        cmd = ["bash", "-e", "-o", "pipefail", str(script)]
    script.write_text(instrumented(block), encoding="utf-8")
    try:
        p = subprocess.run(
            cmd,
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=BLOCK_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired as e:
        pytest.fail(
            f"{block.page}:{block.line} ({block.lang}) ran past {BLOCK_TIMEOUT_S} s:\n"
            f"{block.source}\n--- stderr (end) ---\n{(e.stderr or b'')[-TAIL_CHARS:]!r}"
        )
    assert p.returncode == 0, (
        f"{block.page}:{block.line} ({block.lang}) exited {p.returncode}:\n{block.source}\n"
        f"--- stdout (end) ---\n{p.stdout[-TAIL_CHARS:]}\n"
        f"--- stderr (end) ---\n{p.stderr[-TAIL_CHARS:]}"
    )
    # the values the README states in a comment, to the digits it shows
    stated, got = claims(block), printed_claims(p.stdout)
    assert set(got) == set(stated), (stated, p.stdout[-TAIL_CHARS:])
    for number, nums in stated.items():
        assert len(got[number]) == len(nums), (number, nums, got[number])
        for text, value in zip(nums, got[number], strict=True):
            decimals = len(text.split(".")[1]) if "." in text else 0
            half_unit = 0.5 * 10.0**-decimals  # "0.323" means [0.3225, 0.3235]
            assert abs(value - float(text)) <= half_unit, (
                f"{block.page}:{number} states {text}, the code gives {value}"
            )
    for fragment, check in OUTPUT_CHECKS.items():
        if fragment in block.source:
            check(p.stdout, {n: got[n] for n in stated})
