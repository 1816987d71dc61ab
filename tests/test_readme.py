"""README.md's code runs as a user would paste it.

Every fenced block tagged ``python`` runs as a script, and every ``bash``/``sh`` block whose
first command starts with ``ppcr `` runs through bash, each in a fresh subprocess, in a
fresh temporary folder, with the environment of a user's shell (conftest's ``user_env``: no
``XLA_FLAGS``, no JAX or package settings; the virtual environment's ``bin`` first on
``PATH``, as after ``. .venv/bin/activate``). A block preceded by the line
``<!-- no-test -->`` (install commands, long sweeps, option synopses) is skipped.
"""

import dataclasses
import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# The marker a README block's preceding line carries to be skipped here.
NO_TEST = "<!-- no-test -->"
# The slowest block is a tuning run plus an independent stiffness sweep (≈ 20 s + 10 s warm,
# plus ≈ 60 s of compilation cold, README's own numbers); ×5 for a 2-core machine shared
# with other jobs.
BLOCK_TIMEOUT_S = 450
# How much of a failing block's stdout/stderr the failure message shows (the end of it,
# where the traceback is).
TAIL_CHARS = 4000

FENCE = re.compile(r"^```(\S*)\s*$")


@dataclasses.dataclass(frozen=True)
class Block:
    line: int  # 1-based line of the opening fence
    lang: str
    source: str
    no_test: bool

    @property
    def id(self) -> str:
        return f"L{self.line}-{self.lang}"


def readme_blocks(text: str) -> list[Block]:
    """Every fenced block of ``text``, with its language tag and whether the last non-blank
    line before its opening fence is ``NO_TEST``."""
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
        no_test = bool(before) and before[-1] == NO_TEST
        blocks.append(Block(start + 1, m.group(1).lower(), "\n".join(body) + "\n", no_test))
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


BLOCKS = readme_blocks(README.read_text(encoding="utf-8"))
RUNNABLE = [b for b in BLOCKS if b.lang == "python" or is_ppcr_command(b)]


def test_the_readme_has_runnable_blocks():
    assert any(b.lang == "python" for b in RUNNABLE)
    assert any(b.lang != "python" for b in RUNNABLE)


@pytest.fixture(scope="module")
def readme_cache(tmp_path_factory):
    """One compilation cache for all blocks (read by ``ppcr``), so later blocks reuse what
    earlier ones compiled and nothing is written to the user's ``~/.cache``."""
    return str(tmp_path_factory.mktemp("readme-jax-cache"))


@pytest.mark.parametrize(
    "block",
    [pytest.param(b, marks=pytest.mark.skip(reason=NO_TEST)) if b.no_test else b for b in RUNNABLE],
    ids=[b.id for b in RUNNABLE],
)
def test_readme_block_runs(block, tmp_path, user_env, readme_cache):
    bindir = os.path.dirname(sys.executable)  # the venv's bin, not resolved past its symlink
    env = user_env(PPCR_JAX_CACHE=readme_cache)
    env["PATH"] = bindir + os.pathsep + env.get("PATH", "")
    if block.lang == "python":
        script = tmp_path / "block.py"
        cmd = [sys.executable, str(script)]
    else:
        script = tmp_path / "block.sh"
        cmd = ["bash", "-e", "-o", "pipefail", str(script)]
    script.write_text(block.source, encoding="utf-8")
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
            f"README.md:{block.line} ({block.lang}) ran past {BLOCK_TIMEOUT_S} s:\n"
            f"{block.source}\n--- stderr (end) ---\n{(e.stderr or b'')[-TAIL_CHARS:]!r}"
        )
    assert p.returncode == 0, (
        f"README.md:{block.line} ({block.lang}) exited {p.returncode}:\n{block.source}\n"
        f"--- stdout (end) ---\n{p.stdout[-TAIL_CHARS:]}\n"
        f"--- stderr (end) ---\n{p.stderr[-TAIL_CHARS:]}"
    )
