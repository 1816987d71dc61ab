"""The Franka adapter (``ppcr_jax.deploy.franka``): pylibfranka's torque callback (τ − G,
libfranka's rate limiter, the hold command) against ``SimFrankaRobot`` (libfranka and the
arm in MuJoCo C: the plant adds its G back), checked against the plain deployed
``Controller`` loop of ``tests/test_deploy.py``; the rate limiter against a hand-computed
clamp; ``ppcr deploy --sim --franka`` and ``--robot-ip`` (without pylibfranka, and with a
stand-in module of pylibfranka's interface)."""

from __future__ import annotations

import json
import math
import sys
import types

import numpy as np
import pytest
from test_deploy import DEPLOY_TOL_M, _closed_loop, _pulse

from ppcr_jax import cli, robots
from ppcr_jax.core.types import replace
from ppcr_jax.deploy import Controller
from ppcr_jax.deploy.franka import (
    MAX_TORQUE_RATE,
    MISSING,
    FrankaAdapter,
    SimFrankaRobot,
    SimRobotState,
    SimTorques,
    control_loop,
    limit_rate,
    lowpass,
    run_real,
)

# libfranka's largest torque change per 1 ms period [N·m]: (1000 − 1e-3) N·m/s · 1e-3 s.
STEP_NM = 0.999999
# The Panda's stiffness test (threshold ≈ 26 N): at 20 N inside the funnel the rate limit
# never binds; at 40 N (reaction mode) it binds in 37 periods, so that case runs without it.
CASES = {
    "20N-rate-limited": (20.0, True, "proposed"),
    "40N-reaction": (40.0, False, "proposed"),
    "40N-switched": (40.0, False, "switched"),
}


@pytest.fixture
def panda_gains(tmp_path):
    """A gains file of the Panda with its default gains (test_deploy.py's fixture shape)."""
    rb = robots.get("panda")
    g = rb.gains
    path = tmp_path / "panda.json"
    path.write_text(json.dumps({"format": "ppcr-gains/1", "robot": "panda", "dt": 1e-3,
                                "scenario": "pulse",
                                "gains": {"k": g["k"], "ks": g["k_s"], "rho0": g["rho0"],
                                          "rho_inf": g["rho_inf"], "l": g["l"], "kv": rb.kv},
                                "kv_vector": rb.kv_vector().tolist()}))  # fmt: skip
    return path


def test_constants_are_libfrankas():
    assert MAX_TORQUE_RATE * 1e-3 == pytest.approx(STEP_NM, abs=1e-15)
    assert MISSING == "pylibfranka is not installed: pip install ppcr_jax[franka]"


@pytest.mark.parametrize("case", list(CASES))
def test_sim_franka_loop_equals_the_plain_controller_loop(case, panda_gains):
    force_n, limited, law = CASES[case]
    rb = robots.get("panda")
    params = replace(rb.params(), **{"impact.amplitude": force_n})
    n = int(round(rb.stiffness.duration / 1e-3))
    adapter = FrankaAdapter.from_gains(panda_gains, law=law, limit_rate=limited, saturate=limited)
    sim = SimFrankaRobot(force=lambda t, p: _pulse(t, params.impact), pace=False, log=True)
    assert control_loop(adapter, sim, SimTorques, rb.stiffness.duration) == n
    ctrl = Controller.from_gains(panda_gains, limits=False, law=law)
    ref = _closed_loop(ctrl, rb, params, n, 1e-3)
    dev = float(np.abs(sim.p - ref).max())
    print(f"{case}: max |p_adapter - p_controller| = {dev:.2g} m, max |e| {adapter.max_abs_e:.3g}")
    assert dev <= DEPLOY_TOL_M
    assert adapter.faults == 0 and adapter.rate_limited_periods == 0
    assert adapter.saturated_periods == 0
    if force_n > 26.0:  # reaction mode: |e| far outside ρ∞
        assert adapter.max_abs_e > 10 * float(params.gains.rho_inf)
    if law == "switched":  # the detector read −O_F_ext_hat_K
        assert 0.3 < adapter.ctrl.t_contact < 0.5


def test_rate_limiter_matches_a_hand_computed_clamp():
    last = np.array([0.0, 0.0, 0.0, 0.0, 1.0, -2.0, 3.0])
    cmd = np.array([5.0, -5.0, 0.5, -0.5, 1.5, -4.0, 3.0])
    out = np.zeros(7)
    assert limit_rate(cmd, last, out)
    want = [STEP_NM, -STEP_NM, 0.5, -0.5, 1.5, -2.0 - STEP_NM, 3.0]
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-15)
    # a step held: the ramp of libfranka's limiter, k·STEP_NM until it reaches the step
    x = np.zeros(7)
    for k in range(1, 8):
        limit_rate(np.full(7, 5.0), x.copy(), x)
        np.testing.assert_allclose(x, min(k * STEP_NM, 5.0), rtol=0, atol=1e-12)
    assert not limit_rate(np.full(7, 5.0), x.copy(), x)
    # libfranka's low-pass: g = T/(T + 1/(2π f_c)), 100 Hz at 1 ms: g = 0.385869...
    g = 1e-3 / (1e-3 + 1.0 / (2.0 * math.pi * 100.0))
    np.testing.assert_allclose(lowpass(np.ones(7), np.zeros(7), out, 100.0), g, rtol=1e-15)


def _state(q, dq, tau_J_d=None):
    s = SimRobotState()
    s.q[:], s.dq[:] = q, dq
    if tau_J_d is not None:
        s.tau_J_d[:] = tau_J_d
    return s


def test_the_adapters_rate_limit_on_a_step_of_the_demand(panda_gains):
    """A jump of the measured q asks for a large τ − G: sent = the clamp of the unlimited
    adapter's command about the last one (the state's tau_J_d)."""
    q0 = np.asarray(robots.get("panda").q0, float)
    free = FrankaAdapter.from_gains(panda_gains, limit_rate=False, saturate=False)
    lim = FrankaAdapter.from_gains(panda_gains, saturate=False)
    for a in (free, lim):
        a.hold_at(q0)
    st = _state(q0 + 0.05, np.zeros(7))
    want = free.callback(st, 0.0).copy()
    assert np.abs(want).max() > 3 * STEP_NM  # the step the limiter has to cut
    got = lim.callback(st, 0.0)
    np.testing.assert_allclose(got, np.clip(want, -STEP_NM, STEP_NM), rtol=0, atol=1e-12)
    assert lim.rate_limited and lim.rate_limited_periods == 1
    # about the robot's tau_J_d (what it received), as libfranka's limitRate: ±STEP_NM from
    # it toward the request where that is farther, the request where it is not (a limiter
    # that sent zeros, or the last command, would fail)
    prev = np.linspace(-1.0, 1.0, 7)
    twin = FrankaAdapter.from_gains(panda_gains, limit_rate=False, saturate=False)
    twin.hold_at(q0)
    twin.callback(st, 0.0)
    want = twin.callback(_state(q0 + 0.05, np.zeros(7), prev), 1e-3).copy()
    last = want + np.array([0.5, -0.5, 3.0, -3.0, 0.2, 5.0, -5.0])  # 3 within, 4 beyond
    far = np.abs(want - last) > STEP_NM
    got = lim.callback(_state(q0 + 0.05, np.zeros(7), last), 1e-3)
    np.testing.assert_allclose(got[far], last[far] + np.sign(want - last)[far] * STEP_NM,
                               rtol=0, atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(got[~far], want[~far], rtol=0, atol=1e-12)
    assert lim.rate_limited and lim.rate_limited_periods == 2
    # the adapter's scalar output stage is the numpy limit_rate / lowpass, bit for bit
    filt = FrankaAdapter.from_gains(panda_gains, saturate=False, cutoff_frequency=100.0)
    filt.hold_at(q0)
    want = free.callback(_state(q0 + 0.05, np.zeros(7)), 1e-3).copy()
    got = filt.callback(_state(q0 + 0.05, np.zeros(7), prev), 1e-3)  # at free's t
    ref, tmp = np.zeros(7), np.zeros(7)
    limit_rate(lowpass(want, prev, tmp, 100.0), prev, ref)
    np.testing.assert_array_equal(got, ref)


def test_non_finite_state_gives_the_hold_command_and_a_flag(panda_gains):
    q0 = np.asarray(robots.get("panda").q0, float)
    a = FrankaAdapter.from_gains(panda_gains, saturate=False)
    a.hold_at(q0)
    # at rest on the held point the command is τ − G = 0 (e = 0, v_r = 0)
    np.testing.assert_allclose(a.callback(_state(q0, np.zeros(7)), 0.0), 0.0, atol=1e-9)
    sent = a.callback(_state(q0 + 0.05, np.zeros(7), a.sent), 1e-3).copy()
    assert np.abs(sent).max() > 0.5 and a.fault is None
    # NaN in q: the hold command (G at the last finite q) less that G = 0, ramped there
    hold = a.callback(_state(np.full(7, np.nan), np.zeros(7), sent), 1e-3)
    assert a.fault == "non-finite measurement" and a.faults == 1
    np.testing.assert_allclose(hold, sent - np.clip(sent, -STEP_NM, STEP_NM), atol=1e-12)
    # nothing raises out of the callback: no state at all, a non-finite period
    out = a.callback(object(), 1e-3)
    assert a.fault.startswith("AttributeError") and np.all(np.isfinite(out))
    a.callback(_state(q0, np.zeros(7)), float("nan"))
    assert a.fault.startswith("ValueError: non-finite or negative period")
    assert a.faults == 3


def test_the_adapter_saturates_tau_at_tau_max_before_g_is_subtracted(panda_gains):
    """A measured q̇ of 30 rad/s asks the Panda for |τ| up to 7.7 kN·m: the sent τ − G is
    ±τ_max − G on those joints, the unsaturated τ − G on the others, and ``saturated`` is
    set (down at rest). Fails for: no saturation, a flag never set, sending sat(τ − G)
    instead of sat(τ) − G (G ≠ 0 on the Panda's shoulder and elbow)."""
    q0 = np.asarray(robots.get("panda").q0, float)
    tau_max = np.asarray(robots.limits(robots.get("panda")).tau_max)
    sat = FrankaAdapter.from_gains(panda_gains, limit_rate=False)
    free = FrankaAdapter.from_gains(panda_gains, limit_rate=False, saturate=False)
    for a in (sat, free):
        a.hold_at(q0)
        a.callback(_state(q0, np.zeros(7)), 0.0)
    assert not sat.saturated and sat.saturated_periods == 0
    fast = _state(q0, np.full(7, 30.0))
    want = free.callback(fast, 1e-3).copy()  # τ − G, unsaturated
    G = free.ctrl.g_scale * free.ctrl.G
    tau = want + G
    over = np.abs(tau) > tau_max
    assert over.sum() >= 3 and not over.all() and np.abs(G[over]).max() > 1.0
    got = sat.callback(fast, 1e-3)
    assert sat.saturated and sat.saturated_periods == 1 and sat.fault is None
    np.testing.assert_allclose(got[over], np.sign(tau[over]) * tau_max[over] - G[over],
                               rtol=0, atol=1e-12)  # fmt: skip
    np.testing.assert_array_equal(got[~over], want[~over])


def test_adapter_refuses_a_controller_with_its_own_limits(panda_gains):
    with pytest.raises(ValueError, match="limits=False"):
        FrankaAdapter(Controller.from_gains(panda_gains))
    arm3 = robots.get("arm3")
    gains = dict(k=0.06, ks=3.0, rho0=3e-3, rho_inf=3e-4, l=20.0)
    p = arm3.hold_point()
    with pytest.raises(ValueError, match="7 joints"):
        FrankaAdapter(Controller(arm3, gains, arm3.kv_vector(), (p, p, 1.0), 1e-3, limits=False))


def _one_line_error(argv, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_robot_ip_without_pylibfranka_is_one_line(panda_gains, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pylibfranka", None)  # import raises ImportError
    err = _one_line_error(["deploy", "--gains", str(panda_gains), "--robot-ip", "172.16.0.2"],
                          capsys)  # fmt: skip
    assert "pylibfranka is not installed" in err
    with pytest.raises(ValueError, match="pylibfranka is not installed"):
        run_real(FrankaAdapter.from_gains(panda_gains), "172.16.0.2", 1.0)


def test_robot_ip_runs_the_callback_through_pylibfrankas_interface(panda_gains, capsys,
                                                                   monkeypatch):  # fmt: skip
    """A stand-in module with pylibfranka's names (Robot(ip, RealtimeConfig),
    start_torque_control, readOnce/writeOnce, Torques) driving SimFrankaRobot: the real-arm
    path of ``ppcr deploy --robot-ip`` end to end."""
    made = []

    def robot(host, cfg):
        made.append((host, cfg))
        return SimFrankaRobot(pace=False)

    fake = types.ModuleType("pylibfranka")
    fake.Robot, fake.Torques = robot, SimTorques
    fake.RealtimeConfig = types.SimpleNamespace(kEnforce="enforce", kIgnore="ignore")
    monkeypatch.setitem(sys.modules, "pylibfranka", fake)
    argv = ["deploy", "--gains", str(panda_gains), "--robot-ip", "172.16.0.2", "--duration",
            "0.2", "--json"]  # fmt: skip
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert made == [("172.16.0.2", "enforce")]
    assert out["target"] == "real" and out["steps"] == 200 and out["faults"] == 0
    assert out["max_abs_e_m"] < 1e-9  # held its start at rest
    # pylibfranka's own errors (here: no FCI at that address) are one line too
    refused = type("NetworkException", (RuntimeError,), {"__module__": "pylibfranka._pylibfranka"})

    def no_fci(host, cfg):
        raise refused("libfranka: Connection to FCI refused. Please install FCI feature or\n"
                      "enable FCI mode in Desk.")  # fmt: skip

    fake.Robot = no_fci
    err = _one_line_error(argv, capsys)
    assert err.endswith(
        "--robot-ip 172.16.0.2: NetworkException: libfranka: Connection to FCI refused. "
        "Please install FCI feature or enable FCI mode in Desk."
    )


def test_cli_sim_franka_prints_latency(panda_gains, tmp_path, capsys):
    argv = ["deploy", "--gains", str(panda_gains), "--sim", "--franka", "--duration", "0.3",
            "--no-pace", "--json"]  # fmt: skip
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    lt = out["latency_us"]
    assert out["adapter"] == "franka" and out["target"] == "sim" and out["steps"] == 300
    assert all(math.isfinite(lt[k]) for k in ("median", "p99", "max"))
    assert 0 < lt["median"] <= lt["p99"] <= lt["max"]
    assert out["faults"] == 0 and out["overruns"] is None
    # the plain path is unchanged for a Panda file without --franka
    assert cli.main(argv[:4] + ["--duration", "0.05", "--no-pace", "--json"]) == 0
    assert "adapter" not in json.loads(capsys.readouterr().out)
    other = tmp_path / "lwr.json"
    g = {"k": 0.3, "ks": 5.0, "rho_inf": 1e-3, "kv": 1.0, "l": 20.0, "rho0": 0.02}
    other.write_text(json.dumps({"format": "ppcr-gains/1", "robot": "lwr4plus", "dt": 1e-3,
                                 "scenario": "push", "gains": g}))  # fmt: skip
    for bad, words in (
        (["--gains", str(other), "--sim", "--franka"], "the Franka adapter drives the Panda"),
        (["--gains", str(panda_gains), "--sim", "--robot-ip", "h"], "not both"),
    ):
        assert words in _one_line_error(["deploy", *bad], capsys)


def test_the_limiter_holds_libfrankas_rate_where_the_law_jumps(panda_gains):
    """40 N on the Panda (reaction mode): where ξ crosses ±1 the law's h'(ξ) jumps and so
    does M q̈_r (unlimited: 87 N·m in one period, measured); the sent torque never changes
    by more than libfranka's step."""
    rb = robots.get("panda")
    params = replace(rb.params(), **{"impact.amplitude": 40.0})
    sim = SimFrankaRobot(force=lambda t, p: _pulse(t, params.impact), pace=False)
    sent = []

    class Log:
        def __init__(self, tau_J):
            sent.append(np.array(tau_J))
            self.tau_J, self.motion_finished = tau_J, False

    class Requested(FrankaAdapter):
        """The adapter, and beside it the same one without the rate limit, fed the same
        states: what the limiter was asked for in each period, about what it last sent."""

        def hold_at(self, q):
            free.hold_at(q)
            return super().hold_at(q)

        def callback(self, state, period):
            asked.append((free.callback(state, period).copy(), np.array(state.tau_J_d)))
            return super().callback(state, period)

    asked = []
    free = FrankaAdapter.from_gains(panda_gains, limit_rate=False)
    adapter = Requested(Controller.from_gains(panda_gains, robot="panda", limits=False))
    control_loop(adapter, sim, Log, rb.stiffness.duration)
    steps = np.abs(np.diff(np.asarray(sent), axis=0))
    assert adapter.rate_limited_periods > 10 and adapter.faults == 0
    assert steps.max() <= STEP_NM + 1e-12
    # and it sends libfranka's limitRate of the request, not merely a small step (a
    # limiter that sent zeros or held its first command would pass the bound above)
    ref = np.zeros(7)
    for k, (want, last) in enumerate(asked):
        limit_rate(want, last, ref)
        np.testing.assert_allclose(sent[k], ref, rtol=0, atol=1e-12, err_msg=f"period {k}")
    assert max(np.abs(w - s).max() for (w, _), s in zip(asked, sent, strict=True)) > 10.0
