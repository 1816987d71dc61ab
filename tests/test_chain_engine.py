"""The structure-of-arrays engine (``engine.chain``) against MJX, the reference engine.

Its model terms are oracle-tested next to MJX's in ``test_oracles.py`` and
``test_oracles_urdf.py`` (MuJoCo C and Pinocchio at random states); its closed loop against
MuJoCo C in the same files (the default engine, "auto", is chain for every built-in arm).
Here: whole float64 rollouts of both engines agree step by step — every controller on arm3
(with two physics substeps per control period for the switched law), and the Panda, whose
joint damping takes the implicit-damping branch of the Euler step — and a model the chain
engine does not cover is refused with a clear error ("auto" falls back to MJX).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ppcr_jax import engine, robots
from ppcr_jax.core import types
from ppcr_jax.engine import backends, chain

# Both engines compute the same float64 rigid-body terms (they agree to ~1e-15, see the
# term oracles) and step the same semi-implicit Euler; over a 3 s closed loop round-off
# grows to ~1e-13 in q and ~1e-10 of max |u| (the high-gain reaction mode amplifies it).
# 1e-9 relative is the bar; a modelling difference (a wrong inertia, one step of
# delay) is > 1e-6.
ENGINE_RTOL = 1e-9
FORCES = (10.0, 40.0)  # [N]: nominal and reaction mode on every arm here
CASES = {
    # name: (robot, controller, substeps, n_steps)
    "arm3-proposed": ("arm3", "proposed", 1, 3000),
    "arm3-impedance": ("arm3", "impedance", 1, 1500),
    "arm3-switched-2sub": ("arm3", "switched", 2, 1500),
    "panda-proposed": ("panda", "proposed", 1, 1500),
}


def _rollouts(robot, controller, substeps, n_steps):
    r = robots.get(robot)
    m = engine.make_model(r.load(), jnp.float64, dt=0.001, substeps=substeps)
    p = types.broadcast(r.params(jnp.float64), len(FORCES))
    p = types.replace(p, **{"impact.amplitude": np.array(FORCES)})
    out = {}
    for eng in ("mjx", "chain"):
        cfg = types.Config(
            n_steps=n_steps, substeps=substeps, controller=controller, site=r.site, engine=eng
        )
        out[eng] = jax.tree_util.tree_map(np.asarray, engine.rollout_batch(m, p, cfg))
    return out


# The Panda case compiles both engines for a 7-DOF arm (~45 s): slow. The default run
# still checks the Panda's chain rollout against MuJoCo C (test_oracles_urdf.py).
SLOW_CASES = {"panda-proposed"}


@pytest.fixture(
    scope="module",
    params=[pytest.param(c, marks=pytest.mark.slow) if c in SLOW_CASES else c for c in CASES],
)
def pair(request):
    return request.param, _rollouts(*CASES[request.param])


@pytest.mark.parametrize("field", ["p", "q", "qd", "u", "xi"])
def test_chain_rollout_equals_mjx(pair, field):
    name, out = pair
    a, b = getattr(out["mjx"].obs, field), getattr(out["chain"].obs, field)
    err = np.max(np.abs(a - b)) / np.max(np.abs(a))
    print(f"{name} {field}: max |chain − mjx| / max |mjx| = {err:.2e}")
    assert err <= ENGINE_RTOL, f"{name} {field}: {err:.3g}"


def test_chain_rollouts_exercise_the_reaction_mode(pair):
    """The comparison covers both modes of the proposed law: at 10 N the arm stays in its
    funnel, at 40 N it leaves it (|ξ| ≥ 1); no rollout diverged."""
    name, out = pair
    assert not out["mjx"].summary.diverged.any()
    if CASES[name][1] == "proposed":
        xi = np.max(np.abs(out["mjx"].obs.xi), axis=(1, 2))
        assert xi[0] < 1.0 <= xi[1], xi


SLIDE_XML = """
<mujoco>
  <option integrator="Euler"><flag constraint="disable" contact="disable"/></option>
  <worldbody>
    <body name="cart">
      <joint name="x" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.1 0.1 0.1" mass="1"/>
      <site name="ee"/>
    </body>
  </worldbody>
  <actuator><motor joint="x"/></actuator>
</mujoco>
"""


def test_chain_refuses_what_it_does_not_cover():
    m = engine.make_model(mujoco.MjModel.from_xml_string(SLIDE_XML), jnp.float64)
    assert not chain.supports(m)
    with pytest.raises(ValueError, match=r"engine 'chain'.*slide|not a hinge.*engine='mjx'"):
        chain.spec(m)
    assert backends.resolve(m, "auto") == "mjx"
    with pytest.raises(ValueError, match="engine 'chain'"):
        backends.make(m, types.Config(n_steps=1, engine="chain"))


def test_engine_name_is_checked():
    with pytest.raises(ValueError, match=r"engine must be one of \('auto', 'mjx', 'chain'\)"):
        types.Config(n_steps=1, engine="fast")


def test_auto_picks_chain_for_every_builtin_arm():
    for name in ("arm3", "lwr4plus", "panda"):
        m = engine.make_model(robots.get(name).load(), jnp.float64)
        assert backends.resolve(m, "auto") == "chain", name
