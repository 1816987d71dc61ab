"""The 3-DOF arm under the proposed law in MJX: geometry, the paper's Fig. 6, the JAX
transformations we promise (vmap, no recompiles), flags for singular/diverged runs, and
refusal of too-coarse control periods.

Compiled rollouts are shared through module-scoped fixtures (compilation dominates).
"""

import json
import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ppcr_jax import cli, engine, robots
from ppcr_jax.analysis import metrics
from ppcr_jax.core import checks, theorem1, types

# The paper's section 4.1: q(0) = [45, 53, -35.4] deg gives p_e(0) ≈ [0.55, 0.55, 0.55] m; the paper
# rounds to 1 cm... the check value is stated to 2 decimals, so 1 mm is the honest margin.
Q0_POSITION_TOL_M = 1e-3
# The paper's Fig. 6 acceptance window (issue 3), not our own output.
THRESHOLD_RANGE_N = (9.0, 13.0)
K_NOMINAL_RANGE = (20_000.0, 35_000.0)
K_REACTION_RANGE = (450.0, 800.0)
# vmap vs a loop of single calls: identical programs up to XLA's batching of reductions.
VMAP_TOL = 1e-12


@pytest.fixture(scope="module")
def model():
    return engine.make_model(robots.get("arm3").load(), jnp.float64)


@pytest.fixture(scope="module")
def stiffness_json(capsys_module=None):
    """``ppcr stiffness --json`` on the paper's Fig. 6 grid, run in-process once."""
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["stiffness", "--json"])
    assert rc == 0
    return json.loads(buf.getvalue())


def test_initial_configuration_puts_site_at_paper_position():
    mj = robots.get("arm3").load()
    d = mujoco.MjData(mj)
    d.qpos[:] = robots.get("arm3").q0
    mujoco.mj_kinematics(mj, d)
    assert np.allclose(d.site_xpos[0], [0.55, 0.55, 0.55], atol=Q0_POSITION_TOL_M)


def test_model_has_paper_masses_and_inertias():
    mj = robots.get("arm3").load()
    assert np.allclose(mj.body_mass[1:], [1.0, 1.0, 1.0])
    # I_z1 (link 1 turns about z only), then (I_x, I_y, I_z) of links 2 and 3.
    assert np.isclose(mj.body_inertia[1, 2], 4.15e-4)
    assert np.allclose(mj.body_inertia[2], [4.15e-4, 2.1e-2, 2.1e-2])
    assert np.allclose(mj.body_inertia[3], [4.15e-4, 0.39e-2, 0.39e-2])
    assert np.allclose(mj.body_ipos[2:], [[0.25, 0, 0], [0.25, 0, 0]])
    assert mj.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT


def test_fig6_reproduces_paper(stiffness_json):
    out = stiffness_json
    lo, hi = THRESHOLD_RANGE_N
    assert lo <= out["threshold_N"] <= hi
    assert K_NOMINAL_RANGE[0] <= out["K_nominal_N_per_m"] <= K_NOMINAL_RANGE[1]
    assert K_REACTION_RANGE[0] <= out["K_reaction_N_per_m"] <= K_REACTION_RANGE[1]
    rows = out["rows"]
    assert [r["F_N"] for r in rows] == list(np.arange(5.0, 61.0))
    assert not any(r["diverged"] for r in rows)
    # Modes switch exactly once, at the threshold, and K = F/max|e| row by row.
    modes = [r["mode"] for r in rows]
    first_reaction = modes.index("reaction")
    assert set(modes[:first_reaction]) == {"nominal"} and set(modes[first_reaction:]) == {
        "reaction"
    }
    assert rows[first_reaction - 1]["F_N"] <= out["threshold_N"] < rows[first_reaction]["F_N"]
    for r in rows:
        assert np.isclose(r["K_N_per_m"], r["F_N"] / r["max_abs_e_m"])
        assert (r["max_abs_xi"] < 1) == (r["mode"] == "nominal")
    # Threshold refined to 0.1 N.
    b = out["threshold_bracket_N"]
    assert b[1] - b[0] <= 0.1 + 1e-12


def _batch(params, **paths):
    n = len(next(iter(paths.values())))
    return types.replace(types.broadcast(params, n), **paths)


@pytest.fixture(scope="module")
def short_batch(model):
    """4 rollouts of 0.3 s with different gains/forces, summary-only."""
    p = robots.get("arm3").params()
    p = types.replace(p, **{"impact.t_on": 0.1, "impact.t_off": 0.2})
    batch = _batch(
        p,
        **{
            "gains.k": np.array([0.3, 0.4, 0.25, 0.35]),
            "gains.k_s": np.array([5.0, 3.0, 8.0, 5.0]),
            "impact.amplitude": np.array([10.0, 40.0, 5.0, 20.0]),
        },
    )
    cfg = types.Config(n_steps=300, record="full")
    return p, batch, cfg


def test_vmap_equals_loop_of_single_calls(model, short_batch):
    _, batch, cfg = short_batch
    out = engine.rollout_batch(model, batch, cfg)
    for i in range(2):  # two single calls share one compile
        single = engine.rollout(model, jax.tree_util.tree_map(lambda x, i=i: x[i], batch), cfg)
        np.testing.assert_allclose(out.obs.p[i], single.obs.p, atol=VMAP_TOL, rtol=0)
        np.testing.assert_allclose(out.obs.u[i], single.obs.u, atol=VMAP_TOL * 1e3, rtol=0)
        assert float(out.summary.max_abs_xi[i]) == pytest.approx(
            float(single.summary.max_abs_xi), abs=VMAP_TOL
        )


def _compiles() -> int:
    """Executables compiled through the engine's one program cache (``engine.loop.program``):
    each program's jit cache, summed. A call that leaves it unchanged compiled nothing; a
    program keyed on a value (a new cache entry, or the value static in the jit) adds one."""
    return sum(getattr(f, "_cache_size", lambda: 0)() for _, f in engine.loop._COMPILED.values())


def test_changing_gains_does_not_recompile(model, short_batch):
    """Counted with the compile cache (``_compiles``), not by the absence of a log word."""
    _, batch, cfg = short_batch
    engine.rollout_batch(model, batch, cfg)
    before = engine.loop._compiled(model, cfg, batched=True)._cache_size()
    total = _compiles()
    other = types.replace(
        batch,
        **{
            "gains.k": np.array([0.5, 0.6, 0.7, 0.8]),
            "gains.rho_inf": np.full(4, 2e-3),
            "gains.rho0": np.full(4, 0.03),
            "gains.l": np.full(4, 10.0),
            "kv": np.full((4, 3), 20.0),
            "impact.amplitude": np.array([1.0, 2.0, 3.0, 4.0]),
            "impact.direction": np.tile([0.0, 1.0, 0.0], (4, 1)),
        },
    )
    engine.rollout_batch(model, other, cfg)
    assert engine.loop._compiled(model, cfg, batched=True)._cache_size() == before == 1
    assert _compiles() == total, "new gain / K_v / impact values compiled a program"


def test_summary_matches_trajectory_metrics(model, short_batch):

    _, batch, cfg = short_batch
    out = engine.rollout_batch(model, batch, cfg)
    for i in range(4):
        o = jax.tree_util.tree_map(lambda x, i=i: x[i], out.obs)
        n = np.asarray(batch.impact.direction[i])
        t_on = float(batch.impact.t_on[i])
        assert float(metrics.max_abs_on_axis(o.e, o.t, n, t_on)) == pytest.approx(
            float(out.summary.max_abs_e[i]), rel=1e-12
        )
        assert float(metrics.max_abs_on_axis(o.xi, o.t, n, t_on)) == pytest.approx(
            float(out.summary.max_abs_xi[i]), rel=1e-12
        )


def test_singular_and_diverged_runs_are_flagged_without_poisoning_batch(model):
    p = robots.get("arm3").params()
    # Rollout 0: the paper's case. Rollout 1: the desired path leaves the workspace
    # (|p_f| = 1.39 m > l2 + l3 = 1 m), so the arm stretches into a singular J.
    # Rollout 2: an absurd velocity gain that the explicit step cannot integrate.
    batch = types.broadcast(p, 3)
    pf = np.array([[0.249] * 3, [0.8] * 3, [0.249] * 3])
    kv = np.array([[15.0] * 3, [15.0] * 3, [1e6] * 3])
    batch = types.replace(batch, **{"task.pf": pf, "kv": kv})
    cfg = types.Config(n_steps=3000, record="summary")
    s = engine.rollout_batch(model, batch, cfg).summary
    assert not bool(s.singular[0]) and not bool(s.diverged[0])
    assert bool(s.singular[1])
    assert bool(s.diverged[2])
    # The good rollout is bit-for-bit what it is alone.
    alone = engine.rollout_batch(model, types.broadcast(p, 3), cfg).summary
    assert float(s.max_abs_e[0]) == float(alone.max_abs_e[0])
    for leaf in jax.tree_util.tree_leaves(s):
        assert np.all(np.isfinite(np.asarray(leaf, dtype=float))) or leaf.dtype == bool


def test_too_coarse_control_period_is_refused_with_a_working_dt(model):
    p = types.replace(robots.get("arm3").params(), **{"gains.rho_inf": 1e-4})
    with pytest.raises(ValueError, match=r"use dt <= ([0-9.e-]+) s") as exc:
        engine.rollout(model, p, types.Config(n_steps=10))
    import re

    dt_ok = float(re.search(r"use dt <= ([0-9.e-]+) s", str(exc.value)).group(1))
    theorem1.check_discretisation(0.3, 1e-4, dt_ok * 0.999)  # the suggested dt is accepted


@pytest.mark.parametrize(
    "paths, name",
    [
        ({"gains.k": -1.0}, "k"),
        ({"gains.rho_inf": 0.0}, "rho_inf"),
        ({"gains.rho0": 5e-4}, "rho0"),
        ({"gains.l": 0.0}, "l"),
        ({"kv": np.array([15.0, -1.0, 15.0])}, "kv"),
    ],
)
def test_bad_params_name_the_parameter(model, paths, name):
    p = types.replace(robots.get("arm3").params(), **paths)
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        engine.rollout(model, p, types.Config(n_steps=10))


def test_cli_bad_input_exits_2_with_one_line(capsys):
    for argv, words in (
        (["stiffness", "--k", "0"], ["k must be > 0", "k = 0.0"]),
        (["stiffness", "--forces", "9:3:1"], ["--forces is empty", "'9:3:1'"]),
        (["stiffness", "--axis", "w"], ["--axis must be one of x, y, z", "'w'"]),
        (["stiffness", "--forces", "a:b"], ["--forces must be start:stop:step", "'a:b'"]),
    ):
        rc = cli.main(argv)
        err = capsys.readouterr().err
        assert rc == 2, argv
        assert err.startswith("ppcr: error:") and err.count("\n") == 1, err
        for w in words:  # the line names the parameter and the value it refused
            assert w in err, (w, err)


def test_parse_range():
    assert np.allclose(checks.parse_range("5:61:1"), np.arange(5, 61))
    assert np.allclose(checks.parse_range("1,2.5,4"), [1, 2.5, 4])
    for bad in ("", "1:2", "3:1:1", "1:5:0", "x"):
        # the error names the flag it was given and the refused text
        with pytest.raises(ValueError, match=rf"^--forces\b.*'{re.escape(bad)}'$"):
            checks.parse_range(bad, "--forces")


# float32 is for throughput; its answers must track float64's. The paper's 40 N reaction
# error is 61 mm; float32's 24-bit mantissa over 3000 Euler steps keeps it within 1%.
FLOAT32_REL_TOL = 1e-2
# Two physics substeps per 1 ms control period change only the plant's integration error
# (O(h) of semi-implicit Euler); over the 3 s run the tip moves less than 0.1 mm.
SUBSTEP_POS_TOL_M = 1e-4


def test_float32_tracks_float64():
    p64 = types.replace(robots.get("arm3").params(), **{"impact.amplitude": 40.0})
    cfg = types.Config(n_steps=3000, record="summary")
    s64 = engine.rollout(
        engine.make_model(robots.get("arm3").load(), jnp.float64), p64, cfg
    ).summary
    p32 = types.replace(robots.get("arm3").params(jnp.float32), **{"impact.amplitude": 40.0})
    s32 = engine.rollout(
        engine.make_model(robots.get("arm3").load(), jnp.float32), p32, cfg
    ).summary
    assert s32.max_abs_e.dtype == jnp.float32
    assert float(s32.max_abs_e) == pytest.approx(float(s64.max_abs_e), rel=FLOAT32_REL_TOL)
    assert float(s32.max_abs_xi) == pytest.approx(float(s64.max_abs_xi), rel=FLOAT32_REL_TOL)


def test_physics_substeps_hold_the_control_over_the_period():
    p = types.replace(robots.get("arm3").params(), **{"impact.amplitude": 10.0})
    mj = robots.get("arm3").load()
    one = engine.rollout(
        engine.make_model(mj, jnp.float64, dt=1e-3), p, types.Config(n_steps=3000, record="full")
    )
    two = engine.rollout(
        engine.make_model(mj, jnp.float64, dt=1e-3, substeps=2),
        p,
        types.Config(n_steps=3000, substeps=2, record="full"),
    )
    assert float(np.asarray(two.obs.t)[-1]) == pytest.approx(2.999)
    np.testing.assert_allclose(two.obs.p, one.obs.p, atol=SUBSTEP_POS_TOL_M, rtol=0)
    assert not np.array_equal(np.asarray(two.obs.p), np.asarray(one.obs.p))
