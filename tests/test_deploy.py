"""The deployed controller (``ppcr_jax.deploy.Controller``, numpy on MuJoCo C) in closed
loop with a MuJoCo C plant, against the JAX rollout of the same gains: the issue's
≤ 1e-9 m over the stiffness test of arm3, the LWR4+ and the Panda.

The plant loop here is written in the test (``mj_step``, the pulse on the site through
Jᵀ F at the start of each period, as ``engine.rollout`` defines it); the reference is the
default engine's rollout. Also: a gains file drives it, the output stage clips as stated,
a non-finite measurement gives the hold command without raising, and the torque and
torque-rate limits act as stated (each test names the wrong output stage it catches)."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from ppcr_jax import analysis, engine, robots
from ppcr_jax.core.types import Config, replace
from ppcr_jax.deploy import Controller

# The bound; the JAX engines agree with MuJoCo C to ~1e-12 m on these rollouts.
DEPLOY_TOL_M = 1e-9
# Each robot's stiffness test at one force in reaction mode (the law's nonlinear part
# acts): arm3 40 N (threshold 10.8 N), LWR4+ 40 N, Panda 40 N (threshold ≈ 26 N).
CASES = {"arm3": "pulse", "lwr4plus": "push", "panda": "pulse"}
FORCE_N = 40.0
# The clamping case: arm3's approach to the body meets a period-2 limit cycle in z from
# 0.35 s (tests/test_strategy.py), which amplifies round-off between any two
# implementations (MuJoCo C's oracle vs the engine: 2.4e-9 m; measured here 2.2e-9 m);
# the strategy's own error would be of the order of its path (cm).
CLAMP_TOL_M = 1e-8


def _pulse(t, imp):
    s = float(imp.steepness)
    mag = (
        0.5
        * float(imp.amplitude)
        * (math.tanh(s * (t - float(imp.t_on))) - math.tanh(s * (t - float(imp.t_off))))
    )
    return mag * np.asarray(imp.direction, dtype=float)


def _closed_loop(ctrl: Controller, rb, params, n, dt, force=None):
    """MuJoCo C plant + the deployed controller: the site position at each period start.
    ``force(t, p) -> F`` (3,) [N] on the site (default: the params' pulse)."""
    force = force or (lambda t, p: _pulse(t, params.impact))
    m = rb.load()
    m.opt.timestep = dt
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(params.q0, float)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    J = np.zeros((3, m.nv))
    p = np.zeros((n, 3))
    for i in range(n):
        t = i * dt
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, J, None, sid)
        p[i] = d.site_xpos[sid]
        F = force(t, p[i])
        d.ctrl[:] = ctrl.step(t, d.qpos, d.qvel, F)  # F: the switched law's detector
        d.qfrc_applied[:] = J.T @ F
        mujoco.mj_step(m, d)
    return p


@pytest.mark.parametrize("name", list(CASES))
def test_deployed_controller_equals_the_jax_rollout(name):
    su = analysis.setup(name, CASES[name])
    rb = su.robot
    params = replace(su.params, **{"impact.amplitude": FORCE_N})
    n = int(round(su.duration / su.dt))
    ref = engine.rollout(
        su.m, params, Config(n_steps=n, site=rb.site, feedforward=su.feedforward)
    ).obs
    assert (
        float(np.abs(np.asarray(ref.xi)).max()) > 1.0
    )  # reaction mode: the law's h(ξ) = 0 part too
    ctrl = Controller.from_params(rb, params, su.dt, su.feedforward, limits=False)
    p = _closed_loop(ctrl, rb, params, n, su.dt)
    np.testing.assert_allclose(p, np.asarray(ref.p), rtol=0, atol=DEPLOY_TOL_M)


def test_from_gains_file_runs_the_files_gains(tmp_path):
    rb = robots.get("lwr4plus")  # its q0 is regular (arm3's stretched q0 is singular)
    g = {"k": 0.3, "ks": 5.0, "rho_inf": 1e-3, "kv": 1.0, "l": 20.0, "rho0": 0.02}
    path = tmp_path / "g.json"
    kv = rb.kv_vector(1.0).tolist()
    path.write_text(
        json.dumps({"format": "ppcr-gains/1", "robot": "lwr4plus", "dt": 1e-3,
                    "scenario": "push", "gains": g, "kv_vector": kv})
    )  # fmt: skip
    ctrl = Controller.from_gains(path, limits=False)
    assert ctrl.k == 0.3 and np.all(ctrl.kv == kv) and ctrl.dt == 1e-3
    with pytest.raises(ValueError, match="holds gains of robot 'lwr4plus', not 'panda'"):
        Controller.from_gains(path, robot="panda")
    # holding p_e(q0) at rest from q0: the command is the gravity torque (e = 0, v_r = 0)
    tau = ctrl.step(0.0, np.asarray(rb.q0, float), np.zeros(7)).copy()
    m = rb.load()
    d = mujoco.MjData(m)
    d.qpos[:] = rb.q0
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(tau, d.qfrc_bias, rtol=0, atol=1e-9)


# The proposed law of the output-stage tests: the Panda holding p_e(q0).
HOLD_GAINS = dict(k=0.06, ks=3.0, rho0=3e-3, rho_inf=3e-4, l=20.0)


def _panda_pair():
    """The Panda's held point with the robot file's limits, and the same without them."""
    rb = robots.get("panda")
    p = rb.hold_point()
    return rb, [
        Controller(rb, HOLD_GAINS, rb.kv_vector(), (p, p, 1.0), 1e-3, limits=limits)
        for limits in (True, False)
    ]


def test_torque_limit_saturates_at_tau_max():
    """A command past τ_max (a measured q̇ of 30 rad/s: |τ| up to 7.7 kN·m) comes out at
    ±τ_max exactly on those joints, unchanged on the others, and sets ``saturated``;
    at rest it is untouched and the flag is down. Fails for: no clip, a flag never set
    (or always set), a clip at another bound."""
    rb, (ctrl, free) = _panda_pair()
    tau_max = np.asarray(robots.limits(rb).tau_max)
    q0 = np.asarray(rb.q0, float)
    rest = ctrl.step(0.0, q0, np.zeros(7)).copy()
    np.testing.assert_array_equal(rest, free.step(0.0, q0, np.zeros(7)))
    assert not ctrl.saturated and not ctrl.rate_limited
    ctrl, free = _panda_pair()[1]  # the first step of each: no rate limit yet
    want = free.step(0.0, q0, np.full(7, 30.0)).copy()
    over = np.abs(want) > tau_max
    assert over.sum() >= 3 and not over.all()  # the limit is reached, not everywhere
    got = ctrl.step(0.0, q0, np.full(7, 30.0))
    assert ctrl.saturated and not ctrl.rate_limited
    np.testing.assert_array_equal(got[over], np.sign(want[over]) * tau_max[over])
    np.testing.assert_array_equal(got[~over], want[~over])


def test_rate_limit_moves_by_the_allowed_step_toward_the_request():
    """Rate limit τ_rate·dt about the last output: a request within it comes out as asked
    (flag down); one beyond it moves by exactly ±τ_rate·dt toward the request on those
    joints, and as asked on the others (flag up). Fails for: a limiter that outputs zeros,
    holds the last output, clips about zero instead of about the last output, or never
    sets the flag."""
    rb, (ctrl, free) = _panda_pair()
    step = np.asarray(robots.limits(rb).tau_rate) * 1e-3
    q0 = np.asarray(rb.q0, float)
    first = ctrl.step(0.0, q0, np.zeros(7)).copy()
    free.step(0.0, q0, np.zeros(7))
    # within the rate (|Δτ| ≤ 0.16 N·m): the request itself
    want = free.step(1e-3, q0 + 1e-5, np.zeros(7)).copy()
    assert np.all(np.abs(want - first) < step) and np.abs(want - first).max() > 1e-3
    second = ctrl.step(1e-3, q0 + 1e-5, np.zeros(7)).copy()
    assert not ctrl.rate_limited and not ctrl.saturated
    np.testing.assert_array_equal(second, want)
    # beyond it on 6 joints (a jump of the measured q asks for up to 250 N·m)
    want = free.step(2e-3, q0 + 0.05, np.zeros(7)).copy()
    far = np.abs(want - second) > step
    assert far.sum() >= 3 and not far.all()
    third = ctrl.step(2e-3, q0 + 0.05, np.zeros(7))
    assert ctrl.rate_limited
    np.testing.assert_array_equal(third[far], second[far] + np.sign(want - second)[far] * step[far])
    np.testing.assert_array_equal(third[~far], want[~far])


def test_bad_measurement_gives_the_hold_command():
    rb, (ctrl, _) = _panda_pair()
    q0 = np.asarray(rb.q0, float)
    ctrl.step(0.0, q0 + 0.05, np.zeros(7))
    # NaN in q: the hold command (gravity at the last finite q), flagged, no exception
    hold = ctrl.step(1e-3, np.full(7, np.nan), np.zeros(7))
    assert ctrl.fault == "non-finite measurement" and np.all(np.isfinite(hold))
    m = rb.load()
    d = mujoco.MjData(m)
    d.qpos[:] = q0 + 0.05
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(hold, d.qfrc_bias, rtol=0, atol=1e-9)
    assert ctrl.step(2e-3, q0, np.zeros(7)) is not None and ctrl.fault is None


def test_cli_deploy_sim_prints_latency(tmp_path, capsys):
    from ppcr_jax import cli

    gains = tmp_path / "g.json"
    rb = robots.get("lwr4plus")
    g = {"k": 0.3, "ks": 5.0, "rho_inf": 1e-3, "kv": 1.0, "l": 20.0, "rho0": 0.02}
    gains.write_text(json.dumps({"format": "ppcr-gains/1", "robot": "lwr4plus", "dt": 1e-3,
                                 "scenario": "push", "gains": g,
                                 "kv_vector": rb.kv_vector(1.0).tolist()}))  # fmt: skip
    argv = ["deploy", "--gains", str(gains), "--sim", "--duration", "0.3", "--no-pace", "--json"]
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["steps"] == 300 and out["faults"] == 0 and out["overruns"] is None
    assert 0 < out["latency_us"]["median"] <= out["latency_us"]["p99"] <= out["latency_us"]["max"]
    for bad, words in (
        (["--gains", str(gains)], "--sim is required"),
        (["--gains", str(tmp_path / "none.json"), "--sim"], "--gains: cannot read"),
        (["--gains", str(gains), "--sim", "--duration", "0"], "--duration must be > 0 s"),
    ):
        assert cli.main(["deploy", *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], err


class _ClampedBody:
    """``scenarios.clamping``'s body as a force on the site: a spring K in front of a rigid
    surface, released ``wall.retreat_delay`` after first contact, then walking away at
    ``retreat_speed`` (one explicit step per period, as ``engine.rollout``)."""

    def __init__(self, params, dt):
        w = params.wall
        self.K, self.n, self.pt = float(w.stiffness), np.asarray(w.normal), np.asarray(w.point)
        self.delay, self.speed = float(w.retreat_delay), float(w.retreat_speed)
        self.thr, self.dt = float(params.impedance.contact_threshold), dt
        self.s, self.t_c = 0.0, math.inf

    def __call__(self, t, p):
        F = self.K * max(float((self.pt - self.s * self.n - p) @ self.n), 0.0) * self.n
        if self.t_c == math.inf and np.linalg.norm(F) > self.thr:
            self.t_c = t
        if t >= self.t_c + self.delay:
            self.s += self.dt * self.speed
        return F


@pytest.mark.parametrize(
    "name, leaves",
    [("stop", {"t_p": 0.1}), ("retract", {"t_p": 0.1, "d_r": 0.03, "t_n": 0.3})],
    ids=["stop", "retract+resume"],
)
def test_deployed_strategy_equals_the_jax_rollout(name, leaves):
    """arm3's clamped hand at 0.2 m/s, the path going on 0.05 m (tests/test_strategy.py's
    case): the deployed timer, time scaling and retraction against the JAX rollout."""
    from ppcr_jax.core import strategy
    from ppcr_jax.scenarios import clamping

    su = analysis.setup("arm3", "pulse")
    p = clamping.clamping_params("arm3", "hand", 0.2, through=0.05)
    p = p._replace(strategy=strategy.default(**leaves))
    n = clamping.n_steps(0.2, su.dt, 0.05)
    ref = engine.rollout(su.m, p, Config(n_steps=n, strategy=name)).obs
    pd = np.asarray(ref.pd)
    assert np.linalg.norm(pd[-1] - np.asarray(p.task.pf)) > 0.005  # the strategy acted
    ctrl = Controller.from_params("arm3", p, su.dt, "full", limits=False, strategy=name)
    got = _closed_loop(ctrl, robots.get("arm3"), p, n, su.dt, _ClampedBody(p, su.dt))
    np.testing.assert_allclose(got, np.asarray(ref.p), rtol=0, atol=CLAMP_TOL_M)
    assert ctrl.t_stop < math.inf and (("t_n" in leaves) == (ctrl.t_resume < math.inf))


# The impedance baselines (law="impedance" | "switched"): the deployed law against the chain
# engine's rollout of the same Params, through one compiled program per robot (the switched
# law; the constant impedance is the switched one whose switch never comes, delay 1e9 s).
# Measured 6.7e-16 m on both robots: the impedance is stiff (K_p = 28 kN/m on arm3,
# 254 kN/m on the Panda), so nothing amplifies round-off; the proposed law's bound holds.
BASELINE_TOL_M = DEPLOY_TOL_M
# The switch after the first contact (‖F‖ > 0.01 N): inside the pulse, so that K_p_low acts
# under load (arm3's pulse 0.95-1.05 s: contact at 0.909 s, switch at 0.959 s; the Panda's
# 0.5-0.8 s: contact at 0.362 s, its default 0.2 s switches at 0.562 s).
BASELINE_DELAY_S = {"arm3": 0.05, "panda": 0.2}


@pytest.mark.parametrize("name", list(BASELINE_DELAY_S))
def test_deployed_impedance_baselines_equal_the_jax_rollout(name):
    from ppcr_jax.deploy.controller import impedance_defaults

    su = analysis.setup(name, "pulse")
    rb = su.robot
    n = int(round(su.duration / su.dt))
    # the gains a gains file's controller gets (impedance_defaults) are the JAX side's
    imp = su.params.impedance
    for k, v in impedance_defaults(rb).items():
        assert float(getattr(imp, k)) == v, k
    cfg = Config(n_steps=n, site=rb.site, controller="switched", engine="chain")
    got = {}
    for law, delay in (("impedance", 1e9), ("switched", BASELINE_DELAY_S[name])):
        params = replace(su.params, **{"impact.amplitude": FORCE_N, "impedance.delay": delay})
        ref = engine.rollout(su.m, params, cfg).obs
        ctrl = Controller.from_params(rb, params, su.dt, limits=False, law=law)
        got[law] = _closed_loop(ctrl, rb, params, n, su.dt)
        dev = float(np.abs(got[law] - np.asarray(ref.p)).max())
        print(f"{name} {law}: max |p - p_jax| = {dev:.2g} m")
        assert dev <= BASELINE_TOL_M
        assert ctrl.t_contact + delay < su.duration or law == "impedance"
    # the switch acted: K_p_low under the pulse moves the hand by cm, not round-off
    assert float(np.abs(got["switched"] - got["impedance"]).max()) > 1e-3


def test_limits_the_robot_file_does_not_know_are_not_applied():
    """arm3 knows no limit, the LWR4+ no torque rate: limits=True applies what is known (an
    unknown one read as NaN would clip every torque to NaN and the plant would reset). The
    command is driven past the LWR4+'s τ_max (a measured q̇ of 30 rad/s), and changes by far
    more than any rate per period."""
    for name in ("arm3", "lwr4plus"):
        rb = robots.get(name)
        p = rb.hold_point()
        q0 = np.asarray(rb.q0, float)
        nv = len(q0)
        taus, flags = [], []
        for limits in (True, False):
            ctrl = Controller(rb, HOLD_GAINS, rb.kv_vector(), (p, p, 1.0), 1e-3, limits=limits)
            ctrl.step(0.0, q0, np.zeros(nv))
            taus.append(ctrl.step(1e-3, q0 + 1e-3, np.full(nv, 30.0)).copy())
            flags.append((ctrl.saturated, ctrl.rate_limited))
        assert np.all(np.isfinite(taus[0])), name
        lim = robots.limits(rb)
        if lim.tau_max is None:
            np.testing.assert_array_equal(taus[0], taus[1])
            assert flags[0] == (False, False), name
        else:
            tau_max = np.asarray(lim.tau_max)
            assert np.any(np.abs(taus[1]) > tau_max), name  # the limit is reached
            np.testing.assert_array_equal(taus[0], np.clip(taus[1], -tau_max, tau_max))
            assert flags[0] == (True, False), name  # saturated; no rate known


def test_shared_names_are_cores():
    """``ppcr_jax.names`` (what the numpy controller validates) holds core's words."""
    from ppcr_jax import control, names
    from ppcr_jax.core import strategy, types

    assert names.CONTROLLERS == types.CONTROLLERS == control.LAWS
    assert names.FEEDFORWARDS == types.FEEDFORWARDS
    assert names.STRATEGIES == strategy.STRATEGIES
    assert names.MAX_JOINT_SPEED == types.MAX_JOINT_SPEED
    assert control.LEAVES == strategy.Strategy._fields
    assert control.IMPEDANCE_FIELDS == types.Impedance._fields
