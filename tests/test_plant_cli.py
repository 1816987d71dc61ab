"""The plant flags of ``ppcr tune`` and ``ppcr stiffness`` as a user meets them: bad input is
one line naming the flag or key and exit status 2 (each run fails before compiling), a
payload on a site welded to the world is refused by the engine, and ``ppcr stiffness
--plant`` runs the spec's centre plant."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import jax.numpy as jnp
import pytest
from ppcr_cli import run_ppcr

from ppcr_jax import engine, robots
from ppcr_jax.core import plant as plant_core
from ppcr_jax.core import types

# A subprocess only starts Python and JAX before it fails (≈ 5 s idle), ×10 for a loaded
# 2-core machine running them in parallel.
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


@pytest.fixture(scope="module")
def bad_runs(tmp_path_factory):
    from conftest import _STARTED_WITH, HARNESS_PREFIXES

    env = {k: v for k, v in _STARTED_WITH.items() if not k.startswith(HARNESS_PREFIXES)}
    cwd = tmp_path_factory.mktemp("bad")

    def one(argv):
        return run_ppcr(*argv, env=env, cwd=cwd, timeout=SUBPROCESS_TIMEOUT_S)

    with ThreadPoolExecutor(max_workers=4) as pool:
        return dict(zip(BAD, pool.map(one, [a for a, _ in BAD.values()]), strict=True))


@pytest.mark.parametrize("case", list(BAD))
def test_bad_plant_flags_are_one_line(bad_runs, case):
    out = bad_runs[case]
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, (out.returncode, out.stderr)
    assert len(lines) == 1 and lines[0].startswith("ppcr: error: "), out.stderr
    for word in BAD[case][1]:
        assert word in lines[0], (word, lines[0])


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


def test_stiffness_with_a_plant_runs_its_centre(user_env, tmp_path):
    out = run_ppcr(
        "stiffness",
        "--forces",
        "5,40",
        "--duration",
        "1.3",
        "--plant",
        "payload=0:0.2,delay=0:2",
        "--json",
        env=user_env(),
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["plant"].startswith("payload 0–0.2 kg")
    assert [r["F_N"] for r in data["rows"]] == [5.0, 40.0]
    # The centre plant's delay is 1 period: arm3's own K_v (inner ratio ~0.83) is inside
    # the delay-free limit 1 and beyond the 1-period limit 0.5 — reported and warned about.
    lim = data["loop_limits"]
    assert lim["max_delay"] == 1 and lim["inner_loop_limit"] == pytest.approx(0.5), lim
    assert lim["within"] is False and lim["inner_loop_ratio"] > 0.5, lim
    assert "beyond a sampled-loop limit for the plant's delay of 1" in out.stderr
