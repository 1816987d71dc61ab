"""Identification from a log (``ppcr_jax.ident``): against hidden plants simulated by
MuJoCo C (``ident.record``: ``oracle.plant``'s merged-body payload, friction as a joint
force, the delayed actuator, encoder noise), and the payload regressor against MuJoCo C's
inverse dynamics of the merged-body model."""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pytest

from ppcr_jax import cli, robots
from ppcr_jax.core import plant as cp
from ppcr_jax.core import plantspec
from ppcr_jax.ident import fit, identify, record, write_csv
from ppcr_jax.oracle import plant as oplant

# Bounds a few times above what the fits achieve (measured 2026-12-24, float64; each fit
# test prints its errors): the floor is the encoder noise (1e-5 rad) differentiated
# through the fit's velocity/acceleration filter, not the algebra. A fit 1 % off in mass,
# or without the payload's CoM (0.088 m), fails them.
MASS_REL = 1e-4  # achieved 1.02e-5 (Panda), 1.05e-5 (LWR4+), 1.08e-5 (Panda, 8 s log)
COM_TOL_M = 5e-4  # achieved 1.03e-4 m, 7.6e-5 m, 1.20e-4 m
COULOMB_REL = 5e-3  # achieved 7.7e-4, 7.4e-4 (worst joint)
# The viscous term is the smallest torque (0.02-0.1 N·m·s/rad at the excitation's speeds),
# the one the noise moves most: achieved 4.0e-2, 3.5e-2 (worst joint); the bound.
VISCOUS_REL = 0.10
# The regressor is exact algebra on MuJoCo C's kinematics: two float64 evaluations of the
# same rigid-body dynamics (merged inertia vs Newton-Euler at the site) differ by round-off.
REGRESSOR_TOL = 1e-9

PAYLOAD = dict(payload_mass=1.7, payload_com=np.array([0.03, -0.02, 0.08]),
               payload_inertia=np.array([2e-3, 3e-3, 1e-3]))  # fmt: skip


def _hidden(name, seed=3, **kw):
    nv = robots.get(name).load().nv
    rng = np.random.default_rng(seed)
    friction = dict(viscous=rng.uniform(0.02, 0.1, nv), coulomb=rng.uniform(0.1, 0.5, nv))
    P = cp.ideal(nv, np.float64, delay=1.0, q_noise=1e-5, **friction, **PAYLOAD, **kw)
    return type(P)(*(np.asarray(x) for x in P))


@pytest.mark.parametrize("name", ["panda", "lwr4plus"])
def test_payload_regressor_equals_mujoco_c_merged_body(name):
    rb = robots.get(name)
    m = rb.load()
    P = _hidden(name)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, rb.site)
    _, pm = oplant.models(m, P, sid)
    dp = mujoco.MjData(pm)
    n = m.nv
    # the ten parameters of the payload about the site point, in the site frame
    mass, c = float(P.payload_mass), np.asarray(P.payload_com)
    Ic = np.diag(P.payload_inertia)
    Io = Ic + mass * (c @ c * np.eye(3) - np.outer(c, c))
    pi = np.r_[mass, mass * c, Io[0, 0], Io[1, 1], Io[2, 2], Io[0, 1], Io[0, 2], Io[1, 2]]
    rng = np.random.default_rng(0)
    q = rb.q0 + 0.3 * rng.standard_normal((5, n))
    dq, ddq = rng.standard_normal((2, 5, n))
    id0, A, names = fit.design(rb, m, q, dq, ddq, ("payload",))
    assert names[:4] == ["m", "mcx", "mcy", "mcz"]
    for k in range(5):
        dp.qpos[:], dp.qvel[:], dp.qacc[:] = q[k], dq[k], ddq[k]
        mujoco.mj_inverse(pm, dp)
        Y = A.reshape(5, n, -1)[k]
        np.testing.assert_allclose(id0[k] + Y @ pi, dp.qfrc_inverse, rtol=0, atol=REGRESSOR_TOL)


def _print_errors(name, P, res):
    """What the fit achieved, against the bounds above (shown with ``pytest -s``)."""
    print(
        f"{name}: mass {abs(res.payload_mass / 1.7 - 1):.2e} rel, CoM "
        f"{np.linalg.norm(res.payload_com - PAYLOAD['payload_com']):.2e} m, Coulomb "
        f"{np.max(np.abs(res.coulomb / P.coulomb - 1)):.2e}, viscous "
        f"{np.max(np.abs(res.viscous / P.viscous - 1)):.2e} rel (worst joint)"
    )


@pytest.fixture(scope="module")
def panda_fit():
    P = _hidden("panda")
    return P, identify("panda", record.record("panda", P, duration=20.0), max_delay=2)


def test_panda_payload_friction_delay_from_a_20s_log(panda_fit):
    P, res = panda_fit
    _print_errors("panda", P, res)
    assert res.delay == 1
    assert abs(res.payload_mass / 1.7 - 1) <= MASS_REL
    assert np.linalg.norm(res.payload_com - PAYLOAD["payload_com"]) <= COM_TOL_M
    np.testing.assert_allclose(res.coulomb, P.coulomb, rtol=COULOMB_REL)
    np.testing.assert_allclose(res.viscous, P.viscous, rtol=VISCOUS_REL)
    assert res.unidentified == []


# The LWR4+'s last link has M77 ~ 0.002 kg·m²: at the default smooth-Coulomb width
# (0.02 rad/s) its friction slope is stiff against it (h·c/(w·M77) ~ 12 > 2). The plant
# integrates that slope implicitly (``core.plant``), so the joint sticks as a real one does
# and the model describes it; with the friction explicit it chattered and joint 7's
# Coulomb came out −47 %, its viscous +617 % (measured before the change).
@pytest.fixture(scope="module")
def lwr4plus_log():
    P = _hidden("lwr4plus")
    return P, record.record("lwr4plus", P, duration=20.0)


def test_lwr4plus_payload_friction_delay_from_a_20s_log(lwr4plus_log):
    P, log = lwr4plus_log
    res = identify("lwr4plus", log, max_delay=2)
    _print_errors("lwr4plus", P, res)
    assert res.delay == 1
    assert abs(res.payload_mass / 1.7 - 1) <= MASS_REL
    assert np.linalg.norm(res.payload_com - PAYLOAD["payload_com"]) <= COM_TOL_M
    np.testing.assert_allclose(res.coulomb, P.coulomb, rtol=COULOMB_REL)
    np.testing.assert_allclose(res.viscous, P.viscous, rtol=VISCOUS_REL)
    assert res.unidentified == []


# A torque the model has no term for (a slow cable drag on joint 7: 0.5 Hz, 40 % of that
# joint's torque RMS), added to the log: four times ``fit.MISFIT_REL``.
CABLE_HZ, CABLE_REL = 0.5, 0.4


def test_a_joint_the_model_does_not_describe_is_named(lwr4plus_log):
    P, log = lwr4plus_log
    tau = log.tau.copy()
    rms = np.sqrt(np.mean(tau[:, 6] ** 2))
    tau[:, 6] += CABLE_REL * rms * np.sqrt(2) * np.sin(2 * np.pi * CABLE_HZ * log.t)
    res = identify("lwr4plus", dataclasses.replace(log, tau=tau), max_delay=2)
    named = [u for u in res.unidentified if "the equation error" in u]
    assert named and named[0].startswith("joint(s) 7:"), res.unidentified


def test_cli_identify_writes_a_plant_file_that_plant_accepts(tmp_path, capsys, panda_fit):
    P, _ = panda_fit
    log = record.record("panda", P, duration=8.0)
    path = write_csv(tmp_path / "log.csv", log.t, log.q, log.tau, log.dq)
    out = tmp_path / "plant.json"
    argv = ["identify", str(path), "--robot", "panda", "--out", str(out), "--json"]
    assert cli.main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["delay"] == 1 and abs(res["payload_mass"] / 1.7 - 1) <= MASS_REL
    assert np.linalg.norm(np.array(res["payload_com"]) - PAYLOAD["payload_com"]) <= COM_TOL_M
    spec = plantspec.load(str(out))
    assert spec.max_delay == 1


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda a: a.__setitem__((5, 2), np.nan), "not finite at row 5"),
        (lambda a: a.__setitem__((7, 0), a[6, 0]), "time does not increase at row 7"),
        ("columns", "7 q columns but the robot has 6 joints"),
        ("no-tau", "no tau1..taun columns"),
        ("short", "too short to fit"),
    ],
)
def test_bad_log_is_one_line(tmp_path, capsys, edit, words):
    n, S = 7, 1500
    t = np.arange(S) * 1e-3
    a = np.hstack([t[:, None], np.zeros((S, 2 * n))])
    cols = ["t"] + [f"q{k + 1}" for k in range(n)] + [f"tau{k + 1}" for k in range(n)]
    robot = "panda"
    if callable(edit):
        edit(a)
    elif edit == "columns":
        robot = "ur5"
    elif edit == "no-tau":
        a, cols = a[:, : n + 1], cols[: n + 1]
    elif edit == "short":
        a = a[:100]
    path = tmp_path / "log.csv"
    np.savetxt(path, a, delimiter=",", header=",".join(cols), comments="")
    assert cli.main(["identify", str(path), "--robot", robot]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err


def test_excite_stays_inside_the_ranges_and_speeds(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    assert cli.main(["excite", "--robot", "panda", "--duration", "10", "--out", str(out)]) == 0
    a = np.loadtxt(out, delimiter=",", skiprows=1)
    m = robots.get("panda").load()
    q, dq = a[:, 1:8], a[:, 8:15]
    assert np.all(q >= m.jnt_range[:, 0]) and np.all(q <= m.jnt_range[:, 1])
    speed = np.asarray(robots.limits(robots.get("panda")).speed_limit)
    assert np.all(np.abs(dq) <= 0.5 * speed + 1e-12)
    assert np.all(np.ptp(q, axis=0) > 0.05)  # every joint moves


def test_excitation_is_the_best_conditioned_candidate():
    """``optimised_trajectory`` returns the draw of its reported seed, and no other
    candidate's problem (rebuilt here, its condition from numpy's ``cond`` of the
    unit-column matrix) is better conditioned."""
    from ppcr_jax.ident import excite
    from ppcr_jax.ident.fit import design

    rb = robots.get("panda")
    m = rb.load()
    t = np.arange(5000) * 1e-3
    q, dq, ddq, info = excite.optimised_trajectory(rb, t, candidates=4, seed=3)
    np.testing.assert_array_equal(q, excite.fourier_trajectory(rb, t, seed=info["seed"])[0])
    pick = np.unique(np.linspace(0, t.size - 1, excite.CONDITION_SAMPLES).astype(int))
    conds = []
    for s in range(3, 7):
        qs, dqs, ddqs = excite.fourier_trajectory(rb, t, seed=s)
        _, A, _ = design(rb, m, qs[pick], dqs[pick], ddqs[pick], ("payload", "friction"))
        conds.append(np.linalg.cond(A / np.linalg.norm(A, axis=0)))
    assert info["seed"] == 3 + int(np.argmin(conds))
    np.testing.assert_allclose(info["conditions"], conds, rtol=1e-9)


def _write_bag(folder, log, names, topic="/joint_states", storage="sqlite3"):
    """The log as sensor_msgs/JointState on ``topic`` of a rosbag2 folder (``storage``
    "sqlite3" or "mcap"), written with rosbags (the joints in reverse order, to exercise
    the name matching)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    JS = ts.types["sensor_msgs/msg/JointState"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    rev = slice(None, None, -1)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(folder, version=8, storage_plugin=plugin) as w:
        c = w.add_connection(topic, JS.__msgtype__, typestore=ts)
        for i, t in enumerate(log.t):
            ns = int(round(t * 1e9))
            msg = JS(
                header=Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=""),
                name=list(names[rev]),
                position=log.q[i][rev].copy(),
                velocity=log.dq[i][rev].copy(),
                effort=log.tau[i][rev].copy(),
            )
            w.write(c, ns, ts.serialize_cdr(msg, JS.__msgtype__))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_identify_from_a_ros2_bag(tmp_path, capsys, panda_fit, storage):
    P, _ = panda_fit
    log = record.record("panda", P, duration=8.0)
    m = robots.get("panda").load()
    names = np.array([m.joint(j).name for j in range(m.njnt)])
    bag = tmp_path / "bag"
    _write_bag(bag, log, names, storage=storage)
    # an MCAP bag by its file, as a user names one; a sqlite3 bag by its folder
    src = next(bag.glob("*.mcap")) if storage == "mcap" else bag
    assert cli.main(["identify", str(src), "--robot", "panda", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["delay"] == 1 and abs(res["payload_mass"] / 1.7 - 1) <= MASS_REL
    assert np.linalg.norm(np.array(res["payload_com"]) - PAYLOAD["payload_com"]) <= COM_TOL_M
    if storage == "mcap":
        return
    # names that do not match the robot: one line naming them
    bad = tmp_path / "bad"
    _write_bag(bad, log, np.array([f"j{k}" for k in range(7)]))
    assert cli.main(["identify", str(bad), "--robot", "panda"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "do not match the robot's" in err[0], err
