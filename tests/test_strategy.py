"""Remark 5's post-impact strategy (``core.strategy``) and the clamping scenario.

Checked against what is independent of the code under test:

* "none" itself: a strategy that never triggers gives the same rollout — bit for bit when
  XLA emits no fused multiply-adds (a fresh interpreter with ``--xla_cpu_max_isa=SSE4_2``),
  and to round-off with the default codegen; the paper's brief pulse (shorter than T_p)
  keeps its max |ξ| and stiffness per force;
* MuJoCo C: ``oracle.mjc.rollout(strategy=...)`` drives the numpy controller
  (``control.NumpyController``), which implements the timer, the time scaling and the
  retraction in scalar Python; the clamping scenario with ``stop`` and ``retract``
  (and a resumption) on both engines against it;
* closed forms: the smoothstep's integral (the path's time τ) against quadrature, the
  clamping metrics against a hand-made trace;
* finite differences for the gradient through the strategy's smooth leaves, and a finite
  (zero) gradient while it has not triggered;
* the transformations: vmap over strategy leaves = single calls, no recompilation when
  only leaves change.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ppcr_jax import analysis, cli, engine, robots
from ppcr_jax.analysis import clamping as aclamp
from ppcr_jax.core import strategy
from ppcr_jax.core.types import Config, broadcast, replace
from ppcr_jax.oracle import mjc
from ppcr_jax.scenarios import clamping

jax.config.update("jax_enable_x64", True)
ROOT = pathlib.Path(__file__).resolve().parents[1]

# MJX / chain vs MuJoCo C on the clamping: the bounds (measured ≤ 1e-12 m).
ORACLE_TOL_M = 1e-6
ORACLE_FORCE_REL = 1e-6
# Untriggered strategy vs "none" with XLA's default (FMA-contracting) codegen: the same
# arithmetic compiled into two programs rounds differently (measured 1.5e-11 relative in
# K on arm3's pulses); the issue's bound for the brief pulse is 1e-9.
ROUNDOFF_REL = 1e-9
# Finite differences of the rollout in the strategy's smooth leaves (float64, central,
# step 1e-6 of the leaf): truncation O(h²) and round-off O(eps/h) ≈ 1e-10 relative.
FD_STEP_REL = 1e-6
FD_REL = 1e-5
FD_ABS = 1e-9  # round-off of the difference quotient: eps·|p|/h ≈ 1e-16·0.6/6e-7
RETRACTING_STEP = 1200  # [periods] an instant inside the retraction of the default leaves
# The integral of the smoothstep against a 20,001-point trapezoid rule: O(h²) ≈ 1e-9.
QUAD_TOL = 1e-8

# arm3's clamped hand at 0.2 m/s (at ≤ 0.1 m/s the paper's gains meet a period-2 limit
# cycle in z on the slow approach, from 0.27 s, strategy or not, which amplifies round-off
# between the engines and MuJoCo C to 1e-4 m; at 0.2 m/s they agree to 2.4e-9 m).
ARM3_SPEED = 0.2  # [m/s]
ARM3_THROUGH = 0.05  # [m]: arm3 reaches p_c ± 0.05 m along x, not 0.1 (its workspace is small)


@pytest.fixture(scope="module")
def arm3():
    return analysis.setup("arm3", "pulse")


@pytest.fixture(scope="module")
def clamp_case(arm3):
    """arm3's clamped hand at 0.2 m/s, the path going on 0.05 m: its Params and horizon."""
    p = clamping.clamping_params("arm3", "hand", ARM3_SPEED, through=ARM3_THROUGH)
    n = clamping.n_steps(ARM3_SPEED, 1e-3, ARM3_THROUGH)
    return p, n


def test_smoothstep_integral_is_the_quadrature_of_the_ramp():
    u = np.linspace(-0.5, 2.0, 20001)
    S = np.asarray(strategy._smooth(jnp.asarray(u))[0])
    A_quad = np.concatenate([[0.0], np.cumsum(0.5 * (S[1:] + S[:-1]) * np.diff(u))])
    A = np.asarray(strategy._integral(jnp.asarray(u)))
    np.testing.assert_allclose(A, A_quad, rtol=0, atol=QUAD_TOL)
    # S' and S'' of the smoothstep against differences of S
    dS = np.asarray(strategy._smooth(jnp.asarray(u))[1])
    np.testing.assert_allclose(dS[1:-1], np.gradient(S, u)[1:-1], rtol=0, atol=1e-6)


_BIT_SCRIPT = textwrap.dedent(
    """
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    from ppcr_jax import analysis, engine
    from ppcr_jax.core import strategy, types
    su = analysis.setup("arm3", "pulse")
    # no contact (F = 0) and a pulse below the threshold (10 N)
    b = types.replace(types.broadcast(su.params, 2), **{"impact.amplitude": np.array([0.0, 10.0])})
    ref = engine.rollout_batch(su.m, b, types.Config(n_steps=1500))
    same = 0
    for name in ("stop", "retract"):
        bs = b._replace(strategy=types.broadcast(strategy.default(), 2))
        out = engine.rollout_batch(su.m, bs, types.Config(n_steps=1500, strategy=name))
        for i in range(2):
            same += all(
                np.array_equal(np.asarray(x)[i], np.asarray(y)[i])
                for x, y in zip(jax.tree.leaves(ref.obs), jax.tree.leaves(out.obs))
            )
    print("bit-identical", same, "of 4")
    """
)


def test_untriggered_strategy_is_bit_identical_without_fma(user_env):
    env = user_env(XLA_FLAGS="--xla_cpu_max_isa=SSE4_2")
    r = subprocess.run(
        [sys.executable, "-c", _BIT_SCRIPT], capture_output=True, text=True, env=env, timeout=600
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "bit-identical 4 of 4", r.stdout


def test_brief_pulse_keeps_xi_and_stiffness_per_force(arm3):
    """The paper's 0.1 s pulses (5-60 N, reaction mode above ≈ 11 N) never trigger the
    default T_p = 0.2 s: max |ξ| and K per force as without a strategy."""
    forces = np.arange(5.0, 61.0, 5.0)
    ref = analysis.stiffness_curve(arm3.m, arm3.params, forces, "x")
    p = arm3.params._replace(strategy=strategy.default())
    for name in ("stop", "retract"):
        res = analysis.stiffness_curve(arm3.m, p, forces, "x", strategy=name)
        np.testing.assert_allclose(res.max_abs_xi, ref.max_abs_xi, rtol=ROUNDOFF_REL)
        np.testing.assert_allclose(res.stiffness, ref.stiffness, rtol=ROUNDOFF_REL)
        assert res.threshold_N == ref.threshold_N
    assert ref.modes.count("reaction") >= 9  # the test covers the reaction mode


@pytest.mark.parametrize(
    "name, leaves",
    [("stop", {"t_p": 0.1}), ("retract", {"t_p": 0.1, "d_r": 0.03, "t_n": 0.3})],
    ids=["stop", "retract+resume"],
)
@pytest.mark.parametrize("engine_name", ["chain", "mjx"])
def test_clamping_matches_mujoco_c(clamp_case, name, leaves, engine_name):
    p, n = clamp_case
    p = p._replace(strategy=strategy.default(**leaves))
    m = engine.make_model(robots.get("arm3").load())
    out = engine.rollout(m, p, Config(n_steps=n, strategy=name, engine=engine_name)).obs
    ref = mjc.rollout(robots.get("arm3").load(), p, n, strategy=name)
    # the strategy acted: p_d left the paper's quintic (stopped 7.7 mm short of the path's
    # end; retracted by d_r, then resumed towards it)
    p0, pf, T = np.asarray(p.task.p0), np.asarray(p.task.pf), float(p.task.duration)
    quintic = np.array([mjc._quintic(t, p0, pf, T)[0] for t in ref["t"]])
    dev = np.linalg.norm(ref["pd"] - quintic, axis=-1)
    assert dev.max() > 0.005 + leaves.get("d_r", 0.0)
    if "t_n" in leaves:
        assert dev[-1] < dev.max() - 0.01  # the resumption brought p_d back
    np.testing.assert_allclose(np.asarray(out.p), ref["p"], rtol=0, atol=ORACLE_TOL_M)
    np.testing.assert_allclose(np.asarray(out.pd), ref["pd"], rtol=0, atol=ORACLE_TOL_M)
    F = np.linalg.norm(ref["force"], axis=-1)
    assert F.max() > 10.0
    np.testing.assert_allclose(
        np.linalg.norm(np.asarray(out.force), axis=-1), F, rtol=0, atol=ORACLE_FORCE_REL * F.max()
    )


def test_stop_lowers_the_quasi_static_force(arm3):
    """The physics of Remark 5 on arm3: the path that goes on keeps pushing (the
    quasi-static force grows with the distance), the stop and the retraction do not."""
    m, rb = arm3.m, robots.get("arm3")
    p = arm3.params._replace(strategy=strategy.default(t_p=0.1))
    kw = dict(dt=1e-3, through=ARM3_THROUGH)
    res = {
        name: aclamp.clamp(m, rb, p, [ARM3_SPEED], "hand", strategy=name, **kw).row(0)
        for name in ("none", "stop", "retract")
    }
    none, stop, retract = res["none"], res["stop"], res["retract"]
    # at the release the force follows how far p_d sits inside the body: 5 cm (none), 4.2 cm
    # (stopped 7.7 mm short of the path's end), 4.2 − 3 cm (retracted; measured 8.8, 7.4,
    # 3.7 N)
    end = {k: r["quasi_static_end_N"] for k, r in res.items()}
    assert end["stop"] < 0.9 * end["none"] and end["retract"] < 0.6 * end["stop"], end
    assert (
        stop["quasi_static_N"] <= none["quasi_static_N"]
        and retract["quasi_static_N"] <= stop["quasi_static_N"]
    )


def test_clamping_metrics_of_a_hand_made_trace():
    dt = 0.01
    t = np.arange(0, 5, dt)
    f = np.zeros_like(t)
    on = (t >= 1.0) & (t < 3.0)  # contact from 1 s; released at 1 + 2 = 3 s
    f[on] = 300.0 * np.exp(-(t[on] - 1.0) / 0.1) + 100.0  # transient decays to 100 N
    f[(t >= 2.0) & (t < 3.0)] = 50.0  # then 50 N until the release
    react = (t >= 1.0) & (t < 3.5)
    r = aclamp.clamping_metrics(t, f[None], react[None], 2.0, F_qs=140.0).row(0)
    assert r["t_contact"] == pytest.approx(1.0)
    assert r["peak_transient_N"] == pytest.approx(400.0)
    assert r["quasi_static_N"] == pytest.approx(100.0 + 300.0 * np.exp(-5.0), rel=1e-12)
    assert r["quasi_static_end_N"] == 50.0
    # ‖F‖ ≤ 140 N from the first sample with 300·exp(-(t-1)/0.1) + 100 ≤ 140
    t_below = 0.1 * np.log(300.0 / 40.0)
    assert r["t_below_qs_s"] == pytest.approx(np.ceil(round(t_below / dt, 9)) * dt, abs=1e-12)
    assert r["return_time_s"] == pytest.approx(3.49 - 2.99)


def test_gradient_through_the_smooth_leaves_matches_finite_differences(clamp_case):
    p, n = clamp_case
    m = engine.make_model(robots.get("arm3").load())
    cfg = Config(n_steps=n, strategy="retract", record="full")

    def final(leaves):
        sp = strategy.default(**{k: v for k, v in leaves.items()})
        out = engine.simulate(m, p._replace(strategy=sp), cfg)
        # during the retraction (stop from ≈ 0.67 s, ramp to 0.97 s, retraction to 1.47 s)
        return out.obs.p[RETRACTING_STEP] @ jnp.asarray(p.wall.normal)

    f = jax.jit(final)
    # t_s off the control grid: with t_s a multiple of dt the retraction starts exactly on
    # a period, where the smoothstep's third derivative jumps (0 → 60): the rollout is
    # then only C¹ in t_s there, and a central difference averages the two one-sided
    # derivatives that AD picks one of (measured 8e-5 relative at t_s = 0.3 s)
    x0 = {"t_s": jnp.asarray(0.3005), "d_r": jnp.asarray(0.02), "t_r": jnp.asarray(0.5)}
    g = jax.jit(jax.grad(final))(x0)
    for k in x0:
        h = FD_STEP_REL * float(x0[k])
        up = f({**x0, k: x0[k] + h})
        dn = f({**x0, k: x0[k] - h})
        fd = float(up - dn) / (2 * h)
        assert np.isfinite(float(g[k]))
        assert float(g[k]) == pytest.approx(fd, rel=FD_REL, abs=FD_ABS), (k, float(g[k]), fd)


def test_gradient_is_zero_not_nan_before_a_trigger(arm3):
    cfg = Config(n_steps=300, strategy="retract")  # no contact in the first 0.3 s

    def loss(leaves):
        sp = strategy.default(**leaves)
        return engine.simulate(arm3.m, arm3.params._replace(strategy=sp), cfg).summary.max_abs_e_all

    g = jax.jit(jax.grad(loss))(
        {k: jnp.asarray(v) for k, v in strategy.DEFAULTS.items() if k != "t_n"}
    )
    assert all(float(v) == 0.0 for v in g.values()), g


def _compiles() -> int:
    """Executables compiled through the engine's one program cache (``engine.loop.program``):
    each program's jit cache, summed. A call that leaves it unchanged compiled nothing; a
    program keyed on a value (a new cache entry, or the value static in the jit) adds one."""
    return sum(getattr(f, "_cache_size", lambda: 0)() for _, f in engine.loop._COMPILED.values())


def test_vmap_over_leaves_equals_single_calls_and_never_recompiles(clamp_case):
    """Counted with the compile cache (``_compiles``): three t_p values, one program."""
    p, n = clamp_case
    m = engine.make_model(robots.get("arm3").load())
    cfg = Config(n_steps=n, strategy="stop", record="summary")
    t_p = np.array([0.2, 0.3, 0.5])
    batch = broadcast(p._replace(strategy=strategy.default()), 3)
    batch = replace(batch, **{"strategy.t_p": t_p})
    out = engine.rollout_batch(m, batch, cfg).summary
    fn = engine.loop._compiled(m, cfg, batched=False)
    total = None
    for i, v in enumerate(t_p):
        one = engine.rollout(m, p._replace(strategy=strategy.default(t_p=v)), cfg).summary
        np.testing.assert_allclose(
            float(one.peak_force), float(out.peak_force[i]), rtol=ROUNDOFF_REL
        )
        total = _compiles() if total is None else total  # after the first single call
        assert _compiles() == total, f"t_p = {v} compiled a program"
    assert fn._cache_size() == 1  # three leaf values, one program


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--strategy", "bogus"], "--strategy must be one of none, stop, retract"),
        (["--strategy", "stop", "--t-p", "0"], "--t-p must be in (0, 3)"),
        (["--strategy", "stop", "--t-p", "5"], "--t-p must be in (0, 3)"),
        (["--strategy", "retract", "--retract", "-0.1"], "--retract (d_r) must be"),
        (["--t-p", "0.3"], "--t-p goes with --strategy"),
        (["--strategy", "stop", "--t-s", "0"], "--t-s must be > 0"),
        (
            ["--robot", "lwr4plus", "--scenario", "push", "--strategy", "stop"],
            "needs a path to leave",
        ),
        (["--region", "hand", "--speed", "0.25", "--through", "-1"], "--through must be"),
        (["--region", "nose", "--speed", "0.25"], "region"),
    ],
)
def test_bad_strategy_input_exits_2_with_one_line(capsys, argv, words):
    rc = cli.main(
        ["stiffness", "--forces", "5,10", *argv] if "--region" not in argv else ["stiffness", *argv]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("ppcr: error: ") and words in err[0], err


def test_sweep_spec_strategy_axes_and_bad_input():
    from ppcr_jax.sweep import SweepSpec

    s = SweepSpec(scenario="wall", strategy="stop", axes={"t_p": [0.2, 0.4]})
    assert s.strategy_params["t_s"] == strategy.DEFAULTS["t_s"]
    assert SweepSpec.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    for kw, words in (
        (dict(axes={"t_p": [0.2]}), "t_p needs strategy = stop | retract"),
        (dict(strategy="halt"), "strategy must be one of"),
        (dict(strategy="stop", axes={"t_p": [0.0, 0.2]}), "t_p must be > 0"),
        (dict(strategy="stop", axes={"t_p": [0.2, 9.0]}), "--t-p must be in (0, 3)"),
        (dict(strategy="stop", strategy_params={"t_x": 1.0}), "unknown strategy parameter"),
    ):
        with pytest.raises(ValueError, match=None) as exc:
            SweepSpec(scenario="wall", **kw)
        assert words in str(exc.value), (kw, str(exc.value))


def test_tune_with_strategy_saves_it_and_the_gains_file_resimulates(tmp_path, capsys):
    """ppcr tune --region hand --strategy stop --tune ...,t_p on arm3: T_p chosen on its
    grid, the gains file carries the strategy, and ppcr stiffness --gains re-simulates the
    same clamping from the file alone."""
    gains = tmp_path / "g.json"
    argv = [
        "tune", "--robot", "arm3", "--threshold", "20", "--stiffness", "650",
        "--tune", "k,ks,rho_inf,t_p", "--region", "hand", "--speed", str(ARM3_SPEED),
        "--strategy", "stop", "--through", str(ARM3_THROUGH), "--save", str(gains), "--json",
    ]  # fmt: skip
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    s = out["safety"]
    assert s["scenario"] == "clamping" and s["through_m"] == ARM3_THROUGH
    search = s["strategy_search"]
    assert search["tuned"] == ["t_p"] and len(search["candidates"]) == 3
    # the chosen T_p is the candidate with the smallest excess over the limits
    best = max(search["candidates"], key=lambda c: c["objective"])
    assert s["strategy"]["t_p"] == best["leaves"]["t_p"] == search["chosen"]["t_p"]
    saved = json.loads(gains.read_text())
    assert saved["strategy"]["name"] == "stop" and saved["strategy"]["t_p"] == s["strategy"]["t_p"]
    speed = str(ARM3_SPEED)
    assert (
        cli.main(
            ["stiffness", "--gains", str(gains), "--region", "hand", "--speed", speed, "--json"]
        )
        == 0
    )
    re = json.loads(capsys.readouterr().out)
    assert re["strategy"]["name"] == "stop" and re["through_m"] == ARM3_THROUGH
    row = re["rows"][0]
    for key in ("peak_transient_N", "quasi_static_N"):
        assert row[key] == pytest.approx(s["collision"][key], rel=ROUNDOFF_REL), key


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--tune", "k,t_p"], "--tune t_p needs --strategy stop|retract"),
        (["--strategy", "stop"], "--strategy goes with --region"),
        (
            ["--region", "hand", "--speed", "0.2", "--contact", "free", "--strategy", "stop"],
            "--strategy/--through go with --contact clamped",
        ),
        (
            ["--region", "hand", "--speed", "0.2", "--strategy", "stop", "--tune", "k,d_r"],
            "--tune d_r,t_r goes with --strategy retract",
        ),
    ],
)
def test_bad_tune_strategy_input_exits_2_with_one_line(capsys, argv, words):
    rc = cli.main(["tune", "--robot", "arm3", "--threshold", "20", "--stiffness", "650", *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert words in err[0], err


@pytest.mark.slow
@pytest.mark.parametrize("name", ["stop", "retract"])
def test_panda_clamping_with_strategy_matches_mujoco_c(name):
    """The issue's case on the Panda (hand clamped at 0.25 m/s, the path going on 0.2 m)
    with each strategy, the default engine against MuJoCo C."""
    rb = robots.get("panda")
    # inputs: the nominally tuned (14 N, 1,200 N/m) gains of benchmarks/results/robust/
    # panda_nominal_gains.json (the robot's derived defaults leave the funnel on this 0.4 m
    # path before the contact: max |ξ| 1,280, flagged diverged)
    g = json.loads((ROOT / "benchmarks/results/robust/panda_nominal_gains.json").read_text())
    base = replace(
        rb.params(),
        **{f"gains.{k}": g["gains"][k] for k in ("k", "rho_inf", "l", "rho0")},
        **{"gains.k_s": g["gains"]["ks"], "kv": np.asarray(g["kv_vector"])},
    )
    p = clamping.clamping_params("panda", "hand", 0.25, base=base)
    p = p._replace(strategy=strategy.default())
    n = clamping.n_steps(0.25, 1e-3)
    m = engine.make_model(rb.load())
    cfg = Config(n_steps=n, strategy=name, site=rb.site, feedforward=rb.stiffness.feedforward)
    out = engine.rollout(m, p, cfg).obs
    ref = mjc.rollout(
        rb.load(), p, n, strategy=name, site=rb.site, feedforward=rb.stiffness.feedforward
    )
    np.testing.assert_allclose(np.asarray(out.p), ref["p"], rtol=0, atol=ORACLE_TOL_M)
    F = np.linalg.norm(ref["force"], axis=-1)
    assert F.max() > 100.0
    np.testing.assert_allclose(
        np.linalg.norm(np.asarray(out.force), axis=-1), F, rtol=0, atol=ORACLE_FORCE_REL * F.max()
    )
