"""A robot is one file: a 4-DOF arm defined entirely here (MJCF text + its defaults),
registered through the public API, runs a stiffness curve, a small sweep and a tune —
without any package file knowing it. Checked against MuJoCo C (the oracle loop) and
against the curve's own definition, not against numbers this code produced."""

from __future__ import annotations

import numpy as np
import pytest

from ppcr_jax import analysis, engine, robots, scenarios, sweep
from ppcr_jax.core import theorem1, types
from ppcr_jax.oracle import mjc

# A yaw joint and three pitch joints, 0.5 kg / 0.3 m links (redundant for the 3-D task).
ARM4_XML = """
<mujoco model="test_arm4">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable" eulerdamp="disable"/>
  </option>
  <default><joint type="hinge" damping="0" armature="0" limited="false"/></default>
  <worldbody>
    <body name="l1">
      <joint name="j1" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="1e-3 1e-3 1e-3"/>
      <body name="l2">
        <joint name="j2" axis="0 -1 0"/>
        <inertial pos="0.15 0 0" mass="0.5" diaginertia="4e-4 4e-3 4e-3"/>
        <body name="l3" pos="0.3 0 0">
          <joint name="j3" axis="0 -1 0"/>
          <inertial pos="0.15 0 0" mass="0.5" diaginertia="4e-4 4e-3 4e-3"/>
          <body name="l4" pos="0.3 0 0">
            <joint name="j4" axis="0 -1 0"/>
            <inertial pos="0.1 0 0" mass="0.3" diaginertia="2e-4 1e-3 1e-3"/>
            <site name="tip" pos="0.2 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="j1"/><motor joint="j2"/><motor joint="j3"/><motor joint="j4"/>
  </actuator>
</mujoco>
"""
Q0 = (0.6, 0.7, -0.9, -0.5)  # [rad], away from singularities
DT = 1e-3
# K_v at half the inner-loop limit dt·λ_max(M⁻¹K_v) ≤ 1 (a margin of 2, like the paper's arm3).
INNER_LOOP_MARGIN = 0.5
FORCES = np.arange(0.5, 20.1, 0.5)
# The MJX loop and the MuJoCo C loop agree to round-off (float64, 1 s): measured ~1e-14 m on
# arm3; 1e-9 m leaves room for accumulation and still fails on any modelling difference.
ORACLE_TOL_M = 1e-9
# Two regimes: the funnel's stiffness is an order of magnitude above the reaction's.
MIN_REGIME_RATIO = 10.0


def _arm4() -> robots.Robot:
    base = robots.Robot(
        name="test_arm4",
        description="a 4-DOF test arm defined in tests/test_custom_robot.py",
        mjcf=ARM4_XML,
        site="tip",
        q0=Q0,
        gains={"k": 0.3, "k_s": 5.0, "rho0": 0.02, "rho_inf": 2e-3, "l": 20.0},
        kv_pattern=(1.0, 1.0, 1.0, 1.0),
        kv=1.0,
        task=(None, None, 1.0),  # hold p_e(q0)
        stiffness=robots.StiffnessTest(
            forces="0.5:20.1:0.5", axis="x", duration=1.0, t_on=0.3, t_off=0.4, steepness=100.0
        ),
        impedance_kp=(5000.0, 300.0),
    )
    r = theorem1.inner_loop_ratio(base.kv_vector(1.0), base.inertia(Q0), DT)
    import dataclasses

    return dataclasses.replace(base, kv=INNER_LOOP_MARGIN / r)


@pytest.fixture(scope="module")
def arm4():
    robot = robots.register(_arm4(), replace=True)
    yield robot
    robots.unregister(robot.name)


def test_registered_and_contract_checked(arm4):
    assert arm4.name in robots.names()
    mj = arm4.load()
    assert mj.nq == 4 and mj.nu == 4
    for name in ("pulse", "push", "partial_gravity"):
        assert scenarios.get(name).supports(arm4) is None
    with pytest.raises(ValueError, match="does not support robot 'test_arm4'"):
        scenarios.params("moving_contact", arm4)


@pytest.fixture(scope="module")
def curve(arm4):
    su = analysis.setup(arm4, "pulse", DT)
    analysis.check_gains(arm4, su.params, DT)
    res = analysis.stiffness_curve(
        su.m, su.params, FORCES, "x", site=arm4.site, duration=su.duration
    )
    return su, res


def test_stiffness_curve_two_regimes(curve):
    su, res = curve
    assert not res.diverged.any()
    assert FORCES[0] < res.threshold_N < FORCES[-1]
    assert res.K_nominal_N_per_m / res.K_reaction_N_per_m >= MIN_REGIME_RATIO
    # The threshold is the boundary of the funnel: forces below it stay nominal.
    below = FORCES < res.threshold_N
    assert np.all(res.max_abs_xi[below] < 1.0) and np.all(res.max_abs_xi[~below] >= 1.0)


def test_engine_matches_mujoco_c_oracle(arm4, curve):
    su, _ = curve
    n = int(round(su.duration / DT))
    p = types.replace(su.params, **{"impact.amplitude": 10.0})
    obs = engine.rollout(su.m, p, types.Config(n_steps=n, site=arm4.site)).obs
    ref = mjc.rollout(arm4.load(), p, n, site=arm4.site)
    err = np.max(np.abs(np.asarray(obs.e) - ref["e"]))
    assert err <= ORACLE_TOL_M, err


def test_small_sweep_equals_direct_rollouts(arm4, curve, tmp_path):
    su, res = curve
    spec = sweep.SweepSpec(robot=arm4.name, axes={"force": [1.0, 10.0], "kv": [arm4.kv]})
    assert spec.duration == su.duration and spec.pulse_t_on == arm4.stiffness.t_on
    out = tmp_path / "arm4.zarr"
    sweep.run(spec, out, progress=False)
    ds = sweep.open(out).squeeze("kv", drop=True)
    i = [int(np.argmin(np.abs(FORCES - f))) for f in (1.0, 10.0)]
    np.testing.assert_allclose(ds.max_abs_e.values, res.max_abs_e[i], rtol=1e-12)
    assert ds.mode.values.tolist() == (res.max_abs_xi[i] >= 1.0).astype(int).tolist()


def test_tune_on_custom_robot(arm4, curve):
    """``tuning`` on the 4-DOF arm: a target 20 % above its own curve's threshold and 25 %
    stiffer than its curve at F_ref = 10 N (measured: reached in 2 iterations by moving k_s
    and ρ∞), re-simulated by an independent ``analysis.stiffness_curve`` within the tuner's
    acceptance (1 N, 5 %)."""
    from ppcr_jax import tuning
    from ppcr_jax.tuning.result import ACCEPT_STIFFNESS_REL, ACCEPT_THRESHOLD_N

    su, res = curve
    f_ref = 10.0
    F_t = 1.2 * res.threshold_N
    K_t = 1.25 * float(res.stiffness[np.flatnonzero(FORCES == f_ref)[0]])
    prob = tuning.make_problem(F_t, K_t, robot=arm4, f_ref=f_ref, dt=DT)
    assert prob.prior == () and prob.cfg.site == arm4.site
    out = tuning.tune(tuning.setup(arm4, DT), prob, "grad")
    assert out.feasible, out.binding_constraints
    g = out.gains
    params = types.replace(
        su.params,
        **{
            "gains.k": g["k"],
            "gains.k_s": g["ks"],
            "gains.rho_inf": g["rho_inf"],
            "gains.l": g["l"],
            "kv": arm4.kv_vector(g["kv"]),
        },
    )
    analysis.check_gains(arm4, params, DT)
    forces = np.union1d(FORCES, [f_ref])
    again = analysis.stiffness_curve(
        su.m, params, forces, "x", site=arm4.site, duration=su.duration
    )
    K = float(again.stiffness[np.flatnonzero(forces == f_ref)[0]])
    assert abs(again.threshold_N - F_t) <= ACCEPT_THRESHOLD_N, (again.threshold_N, F_t, g)
    assert abs(K / K_t - 1.0) <= ACCEPT_STIFFNESS_REL, (K, K_t, g)
