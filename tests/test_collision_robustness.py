"""The ISO/TS 15066 collision over sampled plants (``analysis.collision_robustness``):
each plant's forces against MuJoCo C's closed loop with the same plant, and the plant's
reflected mass with a payload against Pinocchio plus the payload's own point-mass term."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from pinocchio_terms import pinocchio_model

from ppcr_jax import engine, robots
from ppcr_jax.analysis import safety
from ppcr_jax.analysis.collision_robustness import collision_robustness, reflected_mass_plant
from ppcr_jax.core import plantspec
from ppcr_jax.oracle import mjc
from ppcr_jax.scenarios import collision

# MuJoCo C vs the JAX engine on the same perturbed collision (the bar of test_safety's
# collision oracle and of the plant oracle).
FORCE_REL = 1e-6
# Two float64 rigid-body codes (Pinocchio's CRBA + a point mass by hand vs MuJoCo C with the
# payload merged into the site body): round-off.
MASS_REL = 1e-9
SPEED = 0.25  # [m/s]
SPEC = "payload=0.2:0.6,payload_com=0.05,coulomb=0:0.05,delay=0:2,seed=4"


@pytest.fixture(scope="module")
def arm3_case():
    rb = robots.get("arm3")
    m = engine.make_model(rb.load(), jnp.float64, dt=1e-3)
    spec = plantspec.parse(SPEC)
    defaults = {"tau_max": None, "tau_rate": None, "speed_limit": None}
    plants = spec.sample(3, nv=3, seed=1, defaults=defaults)
    res = collision_robustness(
        m, rb, rb.params(jnp.float64), plants, "hand", SPEED, "free", dt=1e-3, max_delay=2
    )
    return rb, plants, res


def test_forces_per_plant_equal_mujoco_c(arm3_case):
    rb, plants, res = arm3_case
    P = jax.tree_util.tree_map(np.asarray, plants)
    p = collision.collision_params(rb, "hand", SPEED, "free", jnp.float64)
    n_steps = collision.n_steps(SPEED, 1e-3, "free")
    for i in range(3):
        one = p._replace(plant=type(P)(*(x[i] for x in P)))
        ref = mjc.rollout(
            rb.load(), one, n_steps, site=rb.site, feedforward=rb.stiffness.feedforward
        )
        t = np.arange(n_steps) * 1e-3
        mr = safety.contact_metrics(t, ref["force"][None], ref["xi"][None])
        for name in ("peak_transient_N", "quasi_static_N"):
            a, b = float(getattr(res.metrics, name)[i]), float(getattr(mr, name)[0])
            assert abs(a - b) <= FORCE_REL * max(abs(b), 1.0), (i, name, a, b)
    # the plants differ, and so do their peaks (a wrong plant index would show)
    pk = res.metrics.peak_transient_N
    assert np.ptp(pk) > 1e3 * FORCE_REL * pk.max()
    assert res.inside.shape == (3,) and res.stats()["n_plants"] == 3


def _point_payload_mR(name, q, d, mp, c_site):
    """m_R with a point payload mp [kg] at c_site (site frame): Pinocchio's M plus
    mp·J_cᵀJ_c, J_c = J_v − [R c]× J_ω at the site (LOCAL_WORLD_ALIGNED)."""
    pm, frame = pinocchio_model(name), robots.get(name).site
    pd = pm.createData()
    Mp = pin.crba(pm, pd, q)
    M = np.triu(Mp) + np.triu(Mp, 1).T
    pin.computeJointJacobians(pm, pd, q)
    pin.updateFramePlacements(pm, pd)
    fid = pm.getFrameId(frame)
    J = pin.getFrameJacobian(pm, pd, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    r = pd.oMf[fid].rotation @ np.asarray(c_site, float)
    rx = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    Jc = J[:3] - rx @ J[3:]
    M = M + mp * Jc.T @ Jc
    Jd = J[:3].T @ d
    return 1.0 / (Jd @ np.linalg.solve(M, Jd))


@pytest.mark.parametrize("name", ["arm3", "panda"])
def test_reflected_mass_with_a_payload_matches_pinocchio(name):
    rb = robots.get(name)
    g = collision.geometry(rb)
    nv = rb.load().nv
    spec = plantspec.PlantSpec.from_dict({"payload": 1.2, "payload_com": [0.03, -0.02, 0.05]})
    P = spec.nominal(nv, dtype=jnp.float64)
    d = np.asarray(g.direction, float) / np.linalg.norm(g.direction)
    got = reflected_mass_plant(rb, g.q_contact, g.direction, P)
    want = _point_payload_mR(name, np.asarray(g.q_contact, float), d, 1.2, (0.03, -0.02, 0.05))
    assert got == pytest.approx(want, rel=MASS_REL)
    nominal = reflected_mass_plant(rb, g.q_contact, g.direction)
    assert nominal == pytest.approx(
        safety.reflected_mass(rb, g.q_contact, g.direction), rel=MASS_REL
    )
    assert got > nominal * (1 + 1e-3)  # the payload makes the arm heavier along the motion


def test_cli_robustness_region_reports_the_collision(arm3_case, tmp_path, capsys):
    """``ppcr robustness --region`` in process (the fixture's compiled collision program:
    same speed, contact and delay bound): the JSON's collision block is the plants' own."""
    import json

    from ppcr_jax import cli

    argv = ["robustness", "--robot", "arm3", "--scenario", "pulse", "--plant", SPEC]
    argv += ["--samples", "3", "--seed", "1", "--forces", "10,40"]
    argv += ["--region", "hand", "--contact", "free", "--speed", str(SPEED), "--json"]
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    c = out["collision"]
    _, _, res = arm3_case
    assert c["stats"]["region"] == "hand" and c["stats"]["contact"] == "free"
    # the same plants (seed 1) as the fixture, so the same forces
    np.testing.assert_allclose(
        c["per_plant"]["peak_transient_N"], res.metrics.peak_transient_N, rtol=FORCE_REL
    )
    assert c["stats"]["reflected_mass_kg"]["max"] > c["stats"]["reflected_mass_nominal_kg"]
