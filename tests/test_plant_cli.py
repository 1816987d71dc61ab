"""The plant flags of ``ppcr tune`` and ``ppcr stiffness`` as a user meets them: bad input is
one line naming the flag or key and exit status 2 (each run fails before compiling), a
payload on a site welded to the world is refused by the engine, and ``ppcr stiffness
--plant`` runs the spec's centre plant (the same numbers as the library on
``spec.nominal``, not the ideal plant's).

The bad-input cases run through ``cli.main`` in this process (capsys: the exit status and
the one line on stderr); one case per command also runs as a user's shell does (a fresh
``ppcr`` interpreter, its real stdout/stderr)."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest
from ppcr_cli import run_main, run_ppcr

from ppcr_jax import analysis, engine, robots
from ppcr_jax.core import plant as plant_core
from ppcr_jax.core import plantspec, types

# A subprocess only starts Python and JAX before it fails (≈ 5 s idle), ×10 for a loaded
# 2-core machine.
SUBPROCESS_TIMEOUT_S = 120

TUNE = ["tune", "--threshold", "20", "--stiffness", "650"]
BAD = {
    "quantile above 1": (
        TUNE + ["--plant", "payload=0:1", "--quantile", "1.5"],
        ["--quantile", "(0, 1]"],
    ),
    "quantile 0": (TUNE + ["--plant", "payload=0:1", "--quantile", "0"], ["--quantile", "(0, 1]"]),
    "quantile and worst": (
        TUNE + ["--plant", "payload=0:1", "--quantile", "0.9", "--worst"],
        ["--quantile", "--worst"],
    ),
    "quantile without plant": (TUNE + ["--quantile", "0.9"], ["--quantile", "--plant"]),
    "search without plant": (TUNE + ["--search", "3"], ["--search", "--plant"]),
    "search of one level": (
        TUNE + ["--plant", "payload=0:1", "--search", "1"],
        ["--search", ">= 2"],
    ),
    "delay beyond D": (TUNE + ["--plant", "delay=0:40"], ["delay", "16"]),
    "unknown key": (TUNE + ["--plant", "payload_mas=1"], ["payload_mas"]),
    "negative mass": (TUNE + ["--plant", "payload=-0.5"], ["payload", "-0.5"]),
    "reversed range": (TUNE + ["--plant", "coulomb=0.5:0"], ["coulomb", "reversed"]),
    "robustness speed without region": (
        ["robustness", "--plant", "payload=0:1", "--speed", "0.2"],
        ["--speed", "--region"],
    ),
    "robustness region without speed": (
        ["robustness", "--plant", "payload=0:1", "--region", "hand"],
        ["--region hand", "--speed"],
    ),
    "robustness unknown region": (
        ["robustness", "--plant", "payload=0:1", "--region", "elbow", "--speed", "0.2"],
        ["elbow", "hand"],
    ),
    "robustness bad contact": (
        [
            "robustness",
            "--plant",
            "payload=0:1",
            "--region",
            "hand",
            "--speed",
            "0.2",
            "--contact",
            "glued",
        ],
        ["contact", "glued"],
    ),
    "stiffness plant and plot": (
        ["stiffness", "--plant", "payload=0.5", "--plot", "figs"],
        ["--plot", "--plant"],
    ),
}


# One case per command that also runs in a fresh ``ppcr`` process (what a shell shows).
IN_A_SHELL = ("unknown key", "robustness unknown region")


def assert_one_line(out, words):
    """Exit status 2, nothing on stdout, one ``ppcr: error:`` line naming ``words``."""
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert out.stdout == "", out.stdout
    assert len(lines) == 1 and lines[0].startswith("ppcr: error: "), out.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])


@pytest.mark.parametrize("case", list(BAD))
def test_bad_plant_flags_are_one_line(case, capsys, tmp_path):
    argv, words = BAD[case]
    assert_one_line(run_main(*argv, capsys=capsys, cwd=tmp_path), words)
    assert list(tmp_path.iterdir()) == []  # as a user's run in a fresh folder: nothing written


@pytest.mark.parametrize("case", IN_A_SHELL)
def test_bad_plant_flag_in_a_shell_is_one_line(case, user_env, tmp_path):
    argv, words = BAD[case]
    out = run_ppcr(*argv, env=user_env(), cwd=tmp_path, timeout=SUBPROCESS_TIMEOUT_S)
    assert_one_line(out, words)


SITE_ON_WORLD = """
<mujoco>
  <option timestep="0.001"><flag constraint="disable" contact="disable"/></option>
  <worldbody>
    <site name="ee" pos="0.3 0 0"/>
    <body name="l1"><joint name="j1" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"/></body>
  </worldbody>
  <actuator><motor joint="j1"/></actuator>
</mujoco>
"""


def test_payload_on_a_site_welded_to_the_world_is_refused():
    mjm = robots.load_xml(SITE_ON_WORLD, site="ee")
    m = engine.make_model(mjm, jnp.float64)
    rb = robots.get("arm3")
    p = rb.params(jnp.float64)._replace(q0=jnp.zeros(1), kv=jnp.ones(1))
    p = p._replace(plant=plant_core.ideal(1, jnp.float64, payload_mass=0.5))
    cfg = types.Config(n_steps=5, engine="chain")
    with pytest.raises(ValueError, match=r"plant\.payload_mass must be 0 here.*welded"):
        engine.rollout(m, p, cfg)


PLANT = "payload=0:0.2,delay=0:2"
CENTRE_FORCES = [5.0, 40.0]  # [N]: one in each mode of arm3's Fig. 6
CENTRE_DURATION_S = 1.3
# The CLI and the library below run the same compiled program on the same numbers.
CENTRE_REL_TOL = 1e-12
IDEAL_K_DIFFERS_REL = 5e-3  # the ideal plant's K differs from the centre's by more (≥ 1.5 %)
THRESHOLD_TOL_N = 0.1  # ``analysis.stiffness_curve``'s threshold resolution (its ``tol``)


def direct_stiffness(centre: bool):
    """The library's stiffness curve of arm3's pulse on ``PLANT``'s centre plant
    (``spec.nominal``; ``centre=False``: the ideal plant), with the spec's ``max_delay``,
    without the CLI."""
    su = analysis.setup("arm3", "pulse", dt=1e-3)
    spec = plantspec.parse(PLANT)
    params = su.params
    if centre:
        lim = robots.limits(su.robot)  # the robot's own limits, as ``PlantSpec.sample``'s
        defaults = {"tau_max": lim.tau_max, "tau_rate": lim.tau_rate}
        defaults["speed_limit"] = lim.speed_limit
        params = params._replace(plant=spec.nominal(int(su.m.nv), defaults))
    return analysis.stiffness_curve(
        su.m, params, np.array(CENTRE_FORCES), "x", site=su.site, duration=CENTRE_DURATION_S,
        feedforward=su.feedforward, mode_axes=su.mode_axes, max_delay=spec.max_delay,
        engine="chain",
    )  # fmt: skip


def test_stiffness_with_a_plant_runs_its_centre(capsys, tmp_path):
    """``ppcr stiffness --plant SPEC`` simulates ``spec.nominal`` (the centre of each range):
    its threshold and stiffnesses are the library's on that plant, which differ from the
    ideal plant's (so a CLI that ignored ``--plant`` fails here)."""
    argv = ["stiffness", "--forces", ",".join(f"{f:g}" for f in CENTRE_FORCES), "--duration",
            str(CENTRE_DURATION_S), "--plant", PLANT, "--engine", "chain", "--json"]  # fmt: skip
    out = run_main(*argv, capsys=capsys, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["plant"].startswith("payload 0–0.2 kg")
    assert [r["F_N"] for r in data["rows"]] == CENTRE_FORCES
    centre, ideal = direct_stiffness(True), direct_stiffness(False)
    k_cli = [r["K_N_per_m"] for r in data["rows"]]
    k_centre = [r["K_N_per_m"] for r in centre.rows()]
    np.testing.assert_allclose(k_cli, k_centre, rtol=CENTRE_REL_TOL)
    assert [r["mode"] for r in data["rows"]] == [r["mode"] for r in centre.rows()]
    assert data["threshold_N"] == pytest.approx(centre.threshold_N, rel=CENTRE_REL_TOL)
    assert data["threshold_bracket_N"] == pytest.approx(list(centre.threshold_bracket))
    # The centre plant (0.1 kg payload, 1 period of delay) shows in the numbers: on the ideal
    # plant K is 59 % (5 N) and 1.5 % (40 N) higher and the threshold 0.43 N (measured),
    # far beyond the tolerances above.
    k_ideal = np.array([r["K_N_per_m"] for r in ideal.rows()])
    assert np.all(np.abs(k_ideal / np.array(k_centre) - 1) > IDEAL_K_DIFFERS_REL), k_ideal
    assert abs(ideal.threshold_N - centre.threshold_N) > THRESHOLD_TOL_N, ideal.threshold_N
    # The centre plant's delay is 1 period: arm3's own K_v (inner ratio ~0.83) is inside
    # the delay-free limit 1 and beyond the 1-period limit 0.5 — reported and warned about.
    lim = data["loop_limits"]
    assert lim["max_delay"] == 1 and lim["inner_loop_limit"] == pytest.approx(0.5), lim
    assert lim["within"] is False and lim["inner_loop_ratio"] > 0.5, lim
    assert "beyond a sampled-loop limit for the plant's delay of 1" in out.stderr
