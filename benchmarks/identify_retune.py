"""Helper of benchmarks/identify_retune.sh (issue 21's acceptance: gains re-tuned on the
identified plant, re-simulated on the hidden true one).

  hidden OUT    write OUT/hidden.json (the hidden true Panda plant as a plant file: a 1 kg
                point payload at (0.02, −0.015, 0.04) m in the flange (site) frame, viscous
                0.05 N·m·s/rad and Coulomb 0.3 N·m on every joint, a 1-period delay, q noise
                1e-5 rad, the robot's own torque/rate/speed limits), build the *same* Plant
                from the same numbers, check it leaf by leaf against what ``PlantSpec.sample``
                draws from hidden.json (OUT/hidden_check.json; exit 1 if they differ), and
                record a 20 s 1 kHz log from it (``ident.record``) as OUT/log.csv.
  summary OUT   read the steps' outputs in OUT and write OUT/summary.md (and print it).

Usage: python benchmarks/identify_retune.py hidden|summary OUT
"""

from __future__ import annotations

import json
import pathlib
import re
import sys

import numpy as np

ROBOT = "panda"
DURATION_S = 20.0
# The hidden true plant (every value a point of the plant-spec language).
TRUTH = {
    "payload": 1.0,  # [kg]
    "payload_com": [0.02, -0.015, 0.04],  # [m], the site ("flange") frame
    "viscous": 0.05,  # [N·m·s/rad], every joint
    "coulomb": 0.3,  # [N·m], every joint
    "delay": 1,  # [control periods]
    "q_noise": 1e-5,  # [rad]
    "seed": 21,  # the noise streams of the re-simulations
}
NOTES = """
## Notes

- One plant, two engines: `hidden_check.json` holds the Plant `ident.record` recorded
  from (built by `core.plant.ideal` from the numbers above, with the Panda's own
  tau_max/tau_rate/speed_limit) and confirms every leaf but the noise seed equals each of
  the 8 plants `PlantSpec.sample` draws from `hidden.json` for the robustness call. The
  com is in the site (flange) frame on every side: `core.plant`/`plantspec` say so,
  `oracle.plant._add_payload` maps it through the site's pose, `ident.fit` regresses
  through `site_xmat`; the estimate matches the truth to < 0.01 mm.
- What `identified.json` does not carry: the q noise (not fitted by `ppcr identify`),
  the payload's inertia (the truth is a point mass; the estimate is noise-level, one
  moment slightly negative), and the per-joint friction is reduced to the range of the
  joints' estimates, drawn independently per joint. None of it moved the result here:
  K(40 N) spreads 1,172–1,186 N/m on the hidden plant vs 1,176–1,179 on the 16
  noise-free tuning plants; the threshold is 25.84 vs 25.80 N.
- The re-tuned threshold sits far above the 14 N target (the target is one-sided,
  threshold >= T − 1 N): the unknown 1 kg payload's model error needs a larger k, whose
  Theorem-1 lower bound binds the last round's nominal tune; K(40 N) lands within 2 %.
- The nominal gains (tuned on the model) leave the funnel before any impact on the
  hidden plant (no nominal mode in 8/8 draws: tracking error 1.9 cm vs rho_inf 0.24 mm),
  so their threshold is 0 N, and K(40 N) is 1,417 N/m (+18 %).
- The tune ran with `--validate 0` (as benchmarks/robust_tuning.sh): the independent
  check is the hidden-plant robustness call. The gains file `retuned.json`'s own
  `achieved`/`feasible` fields are those of the last round's *nominal* tune (aiming at
  the moved goals 17.9 N / 965 N/m), not the robust verdict (`retune.json`: feasible).
"""
THRESHOLD_TOL_N = 1.0
STIFFNESS_TOL = 0.1


def hidden(out: pathlib.Path) -> int:
    from ppcr_jax import runtime

    runtime.configure("float64")
    from ppcr_jax import robots
    from ppcr_jax.cli.common import plant_defaults
    from ppcr_jax.core import plant as cp
    from ppcr_jax.core import plantspec
    from ppcr_jax.ident import record
    from ppcr_jax.ident.logs import write_csv

    out.mkdir(parents=True, exist_ok=True)
    spec_path = out / "hidden.json"
    spec_path.write_text(json.dumps(TRUTH, indent=1) + "\n")
    nv = robots.get(ROBOT).load().nv
    lim = plant_defaults(robots.get(ROBOT))
    # The same numbers, as core.plant.ideal overrides (not through plantspec).
    P = cp.ideal(
        nv,
        np.float64,
        payload_mass=TRUTH["payload"],
        payload_com=np.array(TRUTH["payload_com"]),
        viscous=np.full(nv, TRUTH["viscous"]),
        coulomb=np.full(nv, TRUTH["coulomb"]),
        delay=float(TRUTH["delay"]),
        q_noise=TRUTH["q_noise"],
        **{k: np.asarray(v, float) for k, v in lim.items()},
    )
    P = type(P)(*(np.asarray(x) for x in P))
    # What `ppcr robustness --plant hidden.json --samples 8 --seed 5` draws.
    spec = plantspec.load(str(spec_path))
    S = spec.sample(8, nv=nv, seed=5, defaults=lim, dtype=np.float64)
    check = {"spec_text": spec.describe(), "leaves": {}}
    same = True
    for f in cp.Plant._fields:
        if f == "seed":
            continue
        a = np.asarray(getattr(P, f), float)
        b = np.asarray(getattr(S, f), float)
        eq = bool(np.all(b == a[None]))  # inf == inf holds
        same &= eq
        check["leaves"][f] = {"record_plant": a.tolist(), "identical_in_all_8_samples": eq}
    check["noise_seeds_of_the_8_samples"] = np.asarray(S.seed).tolist()
    check["same_plant"] = same
    (out / "hidden_check.json").write_text(json.dumps(check, indent=1, default=str) + "\n")
    print(f"hidden.json: {spec.describe()}; record Plant == spec samples: {same}")
    if not same:
        bad = [f for f, v in check["leaves"].items() if not v["identical_in_all_8_samples"]]
        print(f"differ: {bad}", file=sys.stderr)
        return 1
    log = record.record(ROBOT, P, duration=DURATION_S)
    write_csv(out / "log.csv", log.t, log.q, log.tau, dq=log.dq)
    print(f"wrote {out / 'log.csv'}: {log.t.size} periods of {ROBOT}")
    return 0


# ---------------------------------------------------------------------------- summary


def _load(p: pathlib.Path):
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def _times(out: pathlib.Path) -> dict:
    t = {}
    try:
        lines = (out / "times.txt").read_text().splitlines()
    except OSError:
        return t
    for line in lines:
        m = re.match(r"(\S+) rc=(\d+) wall=([\d.]+) s", line)
        if m:
            t[m.group(1)] = (int(m.group(2)), float(m.group(3)))  # the last run wins
    return t


def _g(x, fmt="{:.3g}"):
    return "—" if x is None else fmt.format(x)


def summary(out: pathlib.Path) -> int:
    T = _times(out)
    ident = _load(out / "identify.json") or {}
    lines = ["# Re-tuning on an identified plant (issue 21's acceptance)", ""]
    lines += [
        "Hidden true Panda plant (`hidden.json`, MuJoCo C in `ident.record`, the JAX chain "
        "engine in `ppcr robustness`): "
        f"payload {TRUTH['payload']} kg at {TRUTH['payload_com']} m (site frame, point mass, "
        f"unknown to the controller), viscous {TRUTH['viscous']} N·m·s/rad and Coulomb "
        f"{TRUTH['coulomb']} N·m on every joint, delay {TRUTH['delay']} period, q noise "
        f"{TRUTH['q_noise']:g} rad, the robot's torque/rate limits. Log: {DURATION_S:g} s "
        "at 1 kHz.",
        "",
        "## Identification (`ppcr identify log.csv`) vs truth",
        "",
        "| quantity | truth | estimate | plant file (`identified.json`) |",
        "|---|---|---|---|",
    ]
    pf = _load(out / "identified.json") or {}
    if ident:
        m, ms = ident.get("payload_mass"), ident.get("payload_mass_se")
        lines.append(
            f"| payload [kg] | {TRUTH['payload']} | {_g(m, '{:.4f}')} ± {_g(ms, '{:.1g}')} | "
            f"{pf.get('payload')} |"
        )
        c = ident.get("payload_com") or [None] * 3
        cs = ident.get("payload_com_se") or [None] * 3
        lines.append(
            f"| payload com [m] | {TRUTH['payload_com']} | "
            f"[{', '.join(_g(x, '{:.4f}') for x in c)}] ± "
            f"[{', '.join(_g(x, '{:.0e}') for x in cs)}] | {pf.get('payload_com')} |"
        )
        for k in ("viscous", "coulomb"):
            v = ident.get(k) or []
            lines.append(
                f"| {k} per joint | {TRUTH[k]} | {', '.join(_g(x, '{:.3f}') for x in v)} | "
                f"{pf.get(k)} |"
            )
        lines.append(f"| delay [periods] | {TRUTH['delay']} | {ident.get('delay')} | "
                     f"{pf.get('delay')} |")  # fmt: skip
        Ic = ident.get("payload_inertia_com")
        if Ic is not None:
            lines.append(
                "| payload inertia about com [kg·m²] | 0 (point mass) | diag "
                f"[{', '.join(_g(Ic[i][i], '{:.1e}') for i in range(3))}] | not carried |"
            )
        lines.append(f"| q noise [rad] | {TRUTH['q_noise']:g} | not fitted | not carried |")
        if ident.get("unidentified"):
            lines += ["", "Unidentified: " + "; ".join(ident["unidentified"])]
    lines += ["", "## The tunes (what each tuner saw)", "",
              "| tune | plants | gains k / k_s / rho_inf / kv | threshold [N] | K(40 N) [N/m] "
              "| verdict |", "|---|---|---|---|---|---|"]  # fmt: skip
    rt, nt = _load(out / "retune.json"), _load(out / "nominal_tune.json")
    if rt:
        g, tp = rt["gains"], rt["tuning_plants"]
        lines.append(
            f"| `--plant identified.json --samples 16` | 16 drawn from identified.json | "
            f"{g['k']:.4g} / {g['ks']:.4g} / {g['rho_inf']:.4g} / {g['kv']:.4g} | "
            f"min {tp['threshold_N']['min']:.2f} | {tp['K_ref_N_per_m']['min']:,.0f}–"
            f"{tp['K_ref_N_per_m']['max']:,.0f} | "
            f"{'feasible' if rt['feasible'] else 'INFEASIBLE'} for "
            f"({rt['targets']['threshold_N']:g} N, {rt['targets']['stiffness_N_per_m']:g} N/m), "
            f"{len(rt['rounds'])} rounds |"
        )
    if nt:
        g, a = nt["gains"], nt["achieved"]
        lines.append(
            f"| nominal (no `--plant`) | the model | "
            f"{g['k']:.4g} / {g['ks']:.4g} / {g['rho_inf']:.4g} / {g['kv']:.4g} | "
            f"{a['threshold_N']:.2f} | {a['K_reaction_N_per_m']:,.0f} | "
            f"{'feasible' if nt['feasible'] else 'INFEASIBLE'} |"
        )
    lines += ["", "## The gains on the hidden plant (`ppcr robustness --plant hidden.json "
              "--samples 8 --seed 5`: 8 noise draws of the one plant)", ""]  # fmt: skip
    lines += [
        "| gains | tuned for (T, K) | threshold min / median [N] (≥ T − 1) | "
        "K(40 N) min / median / max [N/m] (±10 %) | meeting targets |",
        "|---|---|---|---|---|",
    ]
    verdicts = {}
    for name, label in (("retuned", "re-tuned on identified.json"), ("nominal", "nominal")):
        r = _load(out / f"{name}_hidden" / "robustness.json") or _load(out / f"{name}_hidden.json")
        if not r:
            lines.append(f"| {label} | — | — | — | — |")
            continue
        tg = r.get("targets") or {}
        st = r["stats"]
        thr = np.asarray(r["per_plant"]["threshold_N"], float)
        K = np.asarray(r["per_plant"]["K_ref_N_per_m"], float)
        Tt, Kt = tg.get("threshold_N"), tg.get("stiffness_N_per_m")
        frac = st["fraction_meeting_targets"]
        verdicts[name] = frac
        lines.append(
            f"| {label} | {_g(Tt, '{:g}')} N, {_g(Kt, '{:g}')} N/m | "
            f"{np.min(thr):.2f} / {np.median(thr):.2f} | "
            f"{np.min(K):,.0f} / {np.median(K):,.0f} / {np.max(K):,.0f} | "
            f"**{100 * frac:.0f} %** |"
        )
    if "retuned" in verdicts:
        ok = verdicts["retuned"] == 1.0
        lines += ["", f"Acceptance (the re-tuned gains meet their targets on the hidden plant, "
                  f"every draw): **{'PASS' if ok else 'FAIL'}**."]  # fmt: skip
    lines += ["", NOTES.strip()]
    lines += ["", "## Wall time per step (2-core VM, shared)", "", "| step | rc | wall [s] |",
              "|---|---|---|"]  # fmt: skip
    for k, (rc, w) in T.items():
        lines.append(f"| {k} | {rc} | {w:.1f} |")
    text = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(text)
    print(text, end="")
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] not in ("hidden", "summary"):
        print(__doc__, file=sys.stderr)
        return 2
    out = pathlib.Path(argv[1])
    return hidden(out) if argv[0] == "hidden" else summary(out)


if __name__ == "__main__":
    raise SystemExit(main())
