"""Record (or compare) the project's science numbers, so a refactor can show "same science".

Runs, each in a fresh process through the public CLI:
  ppcr stiffness --json                          (arm3, paper Fig. 6)
  ppcr stiffness --robot lwr4plus --json         (section 4.2 push test)
  ppcr reproduce --quick  -> metrics.json        (timings dropped)
  ppcr tune --threshold 20 --stiffness 650 --json  (gains, 4 printed digits)

Usage:
  python benchmarks/science.py record OUT.json
  python benchmarks/science.py compare BASELINE.json [NEW.json]   (NEW: run now)

``compare`` prints every number that differs by more than REL_TOL (relative) and ABS_TOL
(absolute) — or, for the tuner's gains, in its 4 printed significant digits — and exits 1
if any does.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile

# Same science means equal to round-off: float64 rollouts of the same program agree to
# ~1e-15; 1e-9 leaves room for a reordered sum in a restructured (but equivalent) program.
REL_TOL = 1e-9
# Numbers that are themselves round-off (a final |e| of 1e-16 m, a joint range of 3e-19
# deg) have no relative precision: they differ only if also by more than ABS_TOL (in the
# quantities' SI units / degrees; 1e-12 is above the ~1e-16 of float64 round-off at these
# scales and far below anything physical: ρ∞ is ~1e-3 m, forces ~1-100 N).
ABS_TOL = 1e-12
TUNER_DIGITS = 4  # the tuner's gains are compared at the digits its report prints
# keys whose values are timings or paths, not science
SKIP = ("seconds", "time_s", "wall_s", "figures", "compile_s", "elapsed")


def _run(args: list[str]) -> str:
    env = dict(os.environ)
    out = subprocess.run(
        [sys.executable, "-m", "ppcr_jax.cli", *args],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    )
    return out.stdout


def record() -> dict:
    res = {}
    res["stiffness_arm3"] = json.loads(_run(["stiffness", "--json"]))
    res["stiffness_lwr4plus"] = json.loads(_run(["stiffness", "--robot", "lwr4plus", "--json"]))
    with tempfile.TemporaryDirectory() as tmp:
        _run(["reproduce", "--quick", "--no-progress", "--out", tmp])
        with open(os.path.join(tmp, "metrics.json")) as f:
            res["reproduce_quick_metrics"] = json.load(f)
    tune = json.loads(
        _run(["tune", "--threshold", "20", "--stiffness", "650", "--json", "--quiet"])
    )
    res["tune_20_650"] = tune
    return res


def _flatten(x, prefix=""):
    if isinstance(x, dict):
        for k, v in x.items():
            if any(s in str(k) for s in SKIP):
                continue
            yield from _flatten(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _flatten(v, f"{prefix}[{i}]")
    else:
        yield prefix, x


def _sig(x: float, digits: int) -> float:
    return float(f"{x:.{digits - 1}e}")


def compare(old: dict, new: dict, sections=None) -> list[str]:
    bad = []
    for sec in sections or old:
        a = dict(_flatten(old.get(sec, {})))
        b = dict(_flatten(new.get(sec, {})))
        for key, va in a.items():
            if key not in b:
                bad.append(f"{sec}: {key} missing in new")
                continue
            vb = b[key]
            if isinstance(va, bool) or not isinstance(va, int | float):
                if va != vb:
                    bad.append(f"{sec}: {key}: {va!r} -> {vb!r}")
                continue
            if vb is None or isinstance(vb, str):
                bad.append(f"{sec}: {key}: {va!r} -> {vb!r}")
                continue
            if sec.startswith("tune") and "gains" in key:
                if _sig(va, TUNER_DIGITS) != _sig(vb, TUNER_DIGITS):
                    bad.append(f"{sec}: {key}: {va:.6g} -> {vb:.6g} (4 digits differ)")
                continue
            if sec.startswith("tune"):
                continue  # iteration logs, rollouts counts: not science
            if math.isnan(va) and math.isnan(vb):
                continue
            scale = max(abs(va), abs(vb), 1e-300)
            if abs(va - vb) / scale > REL_TOL and abs(va - vb) > ABS_TOL:
                bad.append(f"{sec}: {key}: {va!r} -> {vb!r} (rel {abs(va - vb) / scale:.2e})")
    return bad


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in ("record", "compare"):
        print(__doc__)
        return 2
    if argv[0] == "record":
        res = record()
        with open(argv[1], "w") as f:
            json.dump(res, f, indent=1, allow_nan=True)
        print(f"wrote {argv[1]}")
        return 0
    with open(argv[1]) as f:
        old = json.load(f)
    if len(argv) > 2:
        with open(argv[2]) as f:
            new = json.load(f)
    else:
        new = record()
    bad = compare(old, new)
    n = sum(1 for s in old for _ in _flatten(old[s]))
    for line in bad:
        print(line)
    print(
        f"{n} numbers compared, {len(bad)} differ (rel tol {REL_TOL:g}, abs tol {ABS_TOL:g}; "
        "tuner 4 digits)"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
