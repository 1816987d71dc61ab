"""Plant specs (``core.plantspec``): parsing, validation, reproducible sampling, files."""

import json
import math
import re
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ppcr_jax.core import plant
from ppcr_jax.core.plantspec import PlantSpec, Range, load, parse, parse_file

# Hypothesis budget: enough examples to mix the keys, few enough to keep the file fast.
MAX_EXAMPLES = 30
SETTINGS = settings(max_examples=MAX_EXAMPLES, deadline=None)
FILE_SETTINGS = settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],  # one tmp_path, rewritten
)
# Relative slack of a drawn com radius (radius · unit vector loses a few ulps).
COM_RTOL = 1e-12
# Largest batch and joint count drawn by the property tests (small: host numpy only).
MAX_N = 5
MAX_NV = 7
# Upper end of the generated physical values (any finite value is allowed; kept readable).
MAX_VALUE = 10.0
# Largest generated delay [control periods] and encoder exponent (counts = 2**N).
MAX_DELAY = 5
MAX_COUNTS_EXP = 24
# Samples for the delay-coverage check: each of 3 values is missed with prob (2/3)**n.
DELAY_SAMPLES = 200
# Joints of the example robot in the example tests.
NV = 3

RANGED = ("payload", "payload_inertia", "armature", "viscous", "coulomb")
RANGED += ("q_noise", "qd_noise", "qd_filter_hz")
LIMITS = ("tau_max", "tau_rate", "speed_limit")
VECTORS = ("payload_com", "payload_inertia")

values = st.floats(0.0, MAX_VALUE, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-4, MAX_VALUE, allow_nan=False, allow_infinity=False)


def ranges(elements):
    """(lo, hi, text, file_value): a fixed value or a range, in the text and file forms."""

    def forms(pair):
        lo, hi = sorted(pair)
        if lo == hi:
            return st.just((lo, hi, repr(lo), lo))
        return st.sampled_from([[lo, hi], {"uniform": [lo, hi]}, f"{lo!r}:{hi!r}"]).map(
            lambda f: (lo, hi, f"{lo!r}:{hi!r}", f)
        )

    fixed = elements.map(lambda x: (x, x))
    return st.one_of(fixed, st.tuples(elements, elements)).flatmap(forms)


@st.composite
def specs(draw):
    """A valid spec: {key: (lo, hi, text, file_value)} with lo/hi the drawn quantity's
    range (the com radius, the link scale, ...) and None for words."""
    out = {}
    for key in RANGED:
        if draw(st.booleans()):
            out[key] = draw(ranges(values))
    if draw(st.booleans()):
        lo, hi, text, fv = draw(ranges(values))
        if lo == hi:  # a fixed radius r: the ball |c| <= r
            lo = 0.0
        out["payload_com"] = (lo, hi, text, fv)
    if draw(st.booleans()):
        f = draw(st.floats(0.0, 0.99))
        out["link_mass"] = (1 - f, 1 + f, repr(f), f)
    if draw(st.booleans()):
        out["friction_width"] = draw(ranges(positive))
    for key in LIMITS:
        if draw(st.booleans()):
            v = draw(st.one_of(positive, st.sampled_from(["robot", "none"])))
            out[key] = (None, None, v, v) if isinstance(v, str) else (v, v, repr(v), v)
    if draw(st.booleans()):
        lo, hi = sorted(draw(st.lists(st.integers(0, MAX_DELAY), min_size=2, max_size=2)))
        fv = lo if lo == hi else [lo, hi]
        out["delay"] = (lo, hi, str(lo) if lo == hi else f"{lo}:{hi}", fv)
    q = draw(st.sampled_from(["none", "q_counts", "power", "q_step"]))
    if q == "q_counts":
        c = draw(st.integers(1, 2**MAX_COUNTS_EXP))
        out["q_counts"] = (c, c, str(c), c)
    elif q == "power":
        e = draw(st.integers(0, MAX_COUNTS_EXP))
        out["q_counts"] = (2**e, 2**e, f"2**{e}", f"2**{e}")
    elif q == "q_step":
        out["q_step"] = draw(ranges(values))
    if draw(st.booleans()):
        k = draw(st.integers(0, 1))
        out["payload_known"] = (k, k, str(k), k)
    if draw(st.booleans()):
        s = draw(st.integers(0, 10**9))
        out["seed"] = (s, s, str(s), s)
    return out


def text_of(d) -> str:
    return ",".join(f"{k}={v[2]}" for k, v in d.items())


def toml_value(v) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return repr(v)


def assert_within(x, lo, hi, key):
    x = np.asarray(x)
    assert np.all((x >= lo) & (x <= hi)), (key, lo, hi, x)


def check_sample(d, p, n, nv, defaults=None):
    """The leaves of ``p`` (a batch of n) have the right shapes and lie in ``d``'s ranges."""
    for f in plant.Plant._fields:
        leaf = getattr(p, f)
        want = (n, nv) if f in plant.FIELDS_PER_JOINT else (n, 3) if f in VECTORS else (n,)
        assert leaf.shape == want, (f, leaf.shape, want)
    leaf = {
        "payload": p.payload_mass,
        "payload_inertia": p.payload_inertia,
        "armature": p.armature,
        "viscous": p.viscous,
        "coulomb": p.coulomb,
        "q_noise": p.q_noise,
        "qd_noise": p.qd_noise,
        "qd_filter_hz": p.qd_filter_hz,
        "friction_width": p.friction_width,
        "link_mass": p.link_scale,
        "delay": p.delay,
        "q_step": p.q_step,
        "payload_known": p.payload_known,
    }
    for key, (lo, hi, *_) in d.items():
        if key in leaf:
            assert_within(leaf[key], lo, hi, key)
    c = np.asarray(p.payload_com)
    r = np.hypot(np.hypot(c[:, 0], c[:, 1]), c[:, 2])  # no underflow for tiny radii
    lo, hi = d.get("payload_com", (0.0, 0.0))[:2]
    assert_within(r, lo * (1 - COM_RTOL), hi * (1 + COM_RTOL), "payload_com")
    I = np.asarray(p.payload_inertia)
    assert np.all(I == I[:, :1])
    np.testing.assert_array_equal(p.delay, np.round(p.delay))
    if "q_counts" in d:
        np.testing.assert_allclose(p.q_step, 2 * math.pi / d["q_counts"][0], rtol=0)
    defaults = defaults or {}
    for key in LIMITS:
        v = d.get(key, (None, None, "robot"))[2]
        if v == "none" or (v == "robot" and defaults.get(key) is None):
            want = np.inf
        elif v == "robot":
            want = np.asarray(defaults[key], float)
        else:
            want = float(v)
        np.testing.assert_array_equal(getattr(p, key), np.broadcast_to(want, (n, nv)))
    # Noise-stream seeds: whole numbers below plant.validate's 2**24.
    seeds = np.asarray(p.seed)
    assert np.all(seeds == np.round(seeds)) and np.all((seeds >= 0) & (seeds < 2**24))


# ------------------------------------------------------------------------ properties


@SETTINGS
@given(specs(), st.integers(0, MAX_N), st.integers(1, MAX_NV), st.integers(0, 2**32))
def test_any_valid_text_parses_and_samples_in_range(d, n, nv, seed):
    spec = parse(text_of(d))
    check_sample(d, spec.sample(n, nv=nv, seed=seed), n, nv)
    assert spec.max_delay == (d["delay"][1] if "delay" in d else 0)
    assert "\n" not in spec.describe()
    for key, (lo, hi) in spec.bounds().items():
        if d[key][0] is not None:
            assert (lo, hi) == pytest.approx(d[key][:2]), key


@SETTINGS
@given(specs(), st.integers(1, MAX_N), st.integers(1, MAX_NV), st.integers(0, 2**32))
def test_sampling_is_reproducible_and_sample_k_independent_of_n(d, n, nv, seed):
    spec = parse(text_of(d))
    a = spec.sample(n, nv=nv, seed=seed)
    b = spec.sample(n, nv=nv, seed=seed)
    more = spec.sample(n + 2, nv=nv, seed=seed)
    for x, y, z in zip(a, b, more, strict=True):
        np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(x, z[:n])


@SETTINGS
@given(specs())
def test_to_dict_round_trips(d):
    spec = parse(text_of(d))
    assert PlantSpec.from_dict(spec.to_dict()) == spec
    assert PlantSpec.from_dict(json.loads(json.dumps(spec.to_dict(), allow_nan=False))) == spec


@FILE_SETTINGS
@given(d=specs())
def test_json_and_toml_files_equal_the_text_form(tmp_path, d):
    spec = parse(text_of(d))
    file_form = {k: v[3] for k, v in d.items()}
    js = tmp_path / "plant.json"
    js.write_text(json.dumps(file_form))
    tm = tmp_path / "plant.toml"
    tm.write_text("".join(f"{k} = {toml_value(v)}\n" for k, v in file_form.items()))
    assert tomllib.loads(tm.read_text()) == file_form  # the test's own writer is right
    assert parse_file(js) == spec
    assert parse_file(tm) == spec
    assert load(str(js)) == spec
    assert load(str(tm)) == spec


# ------------------------------------------------------------------------ examples


def test_example_spec():
    spec = load(
        "payload=0:1.5, payload_com=0.1, link_mass=0.1, coulomb=0:0.5, delay=0:2, "
        "q_counts=2**19, tau_max=robot, tau_rate=none, speed_limit=2, seed=3"
    )
    assert spec.payload_mass == Range(0.0, 1.5)
    assert spec.q_counts == 2**19
    assert spec.max_delay == 2
    assert spec.describe().startswith(
        "payload 0–1.5 kg (com within 0.1 m), link mass ±10 %, coulomb 0–0.5 N·m"
    )
    assert "delay 0–2 periods" in spec.describe()
    b = spec.bounds()
    assert b["payload"] == (0.0, 1.5) and b["payload_com"] == (0.0, 0.1)
    assert b["link_mass"] == pytest.approx((0.9, 1.1)) and b["tau_rate"] == (math.inf,) * 2
    assert "tau_max" not in b  # the robot's own
    tau_max = np.array([10.0, 20.0, 30.0])
    p = spec.sample(4, nv=NV, seed=1, defaults={"tau_max": tau_max, "tau_rate": None})
    expected = {  # check_sample's (lo, hi, text) of each key
        "payload": (0.0, 1.5, ""),
        "payload_com": (0.0, 0.1, ""),
        "link_mass": (0.9, 1.1, ""),
        "coulomb": (0.0, 0.5, ""),
        "delay": (0, 2, ""),
        "q_counts": (2**19, 2**19, ""),
        "tau_max": (None, None, "robot"),
        "tau_rate": (None, None, "none"),
        "speed_limit": (2.0, 2.0, "2.0"),
        "seed": (3, 3, "3"),
    }
    check_sample(expected, p, 4, NV, defaults={"tau_max": tau_max})


def test_empty_spec_is_the_ideal_plant_with_robot_limits():
    tau_max = np.array([1.0, 2.0, 3.0])
    for spec in (parse(""), load(""), load("  "), PlantSpec()):
        assert spec == PlantSpec() and spec.max_delay == 0 and spec.to_dict() == {}
        p = spec.sample(2, nv=NV, defaults={"tau_max": tau_max})
        ref = plant.ideal(NV, tau_max=tau_max)
        for f in plant.Plant._fields[:-1]:  # all but the noise seed, k for sample k
            x, y = getattr(p, f), getattr(ref, f)
            np.testing.assert_array_equal(x, np.broadcast_to(y, x.shape))
        assert p.seed[0] != p.seed[1]  # one noise stream per sample
        nominal = spec.nominal(NV, {"tau_max": tau_max})
        for x, y in zip(nominal[:-1], ref[:-1], strict=True):
            np.testing.assert_array_equal(x, y)


def test_fresh_samples_get_fresh_noise_streams():
    spec = parse("q_noise=1e-5,seed=3")
    a, b = spec.sample(8, nv=NV, seed=0), spec.sample(8, nv=NV, seed=1)
    np.testing.assert_array_equal(a.seed, spec.sample(8, nv=NV, seed=0).seed)
    assert not set(np.asarray(a.seed).tolist()) & set(np.asarray(b.seed).tolist())
    assert not np.array_equal(a.seed, parse("q_noise=1e-5,seed=4").sample(8, nv=NV).seed)


def test_delay_range_covers_both_ends():
    p = parse("delay=0:2").sample(DELAY_SAMPLES, nv=1)
    assert set(np.asarray(p.delay).tolist()) == {0.0, 1.0, 2.0}


def test_fresh_seed_gives_fresh_plants():
    spec = parse("payload=0:1.5,coulomb=0:0.5")
    a, b = spec.sample(3, nv=NV, seed=0), spec.sample(3, nv=NV, seed=1)
    assert not np.any(np.asarray(a.payload_mass) == np.asarray(b.payload_mass))


def test_com_shell_and_fixed_vector(tmp_path):
    r = np.linalg.norm(
        np.asarray(parse("payload_com=0.05:0.1").sample(50, nv=1).payload_com), axis=1
    )
    assert np.all((r >= 0.05 * (1 - COM_RTOL)) & (r <= 0.1 * (1 + COM_RTOL)))
    f = tmp_path / "com.json"
    f.write_text(json.dumps({"payload_mass": 2, "payload_com": [0.0, 0.0, 0.05]}))
    spec = load(str(f))
    assert spec.payload_com == (0.0, 0.0, 0.05) and spec.payload_mass == Range(2.0, 2.0)
    np.testing.assert_array_equal(spec.sample(2, nv=1).payload_com, [[0, 0, 0.05]] * 2)
    np.testing.assert_array_equal(spec.nominal(1).payload_com, [0, 0, 0.05])
    assert PlantSpec.from_dict(spec.to_dict()) == spec


def test_nominal_is_the_centre():
    spec = parse("payload=1:2,payload_com=0.1,viscous=0:0.4,delay=0:1,link_mass=0.2")
    p = spec.nominal(NV)
    assert float(p.payload_mass) == 1.5 and float(p.delay) == 0.0
    np.testing.assert_array_equal(p.payload_com, np.zeros(3))
    np.testing.assert_array_equal(p.viscous, np.full(NV, 0.2))
    np.testing.assert_array_equal(p.link_scale, np.ones(NV))
    assert p.payload_mass.shape == () and p.viscous.shape == (NV,)


def test_dtype_float32():
    p = parse("payload=0:1").sample(2, nv=NV, dtype=np.float32)
    assert all(x.dtype == np.float32 for x in p)


# ------------------------------------------------------------------------ bad inputs

BAD = [
    ("payload=-1", "payload"),
    ("viscous=-0.1", "viscous"),
    ("coulomb=-1:0", "coulomb"),
    ("armature=-1", "armature"),
    ("q_noise=-1", "q_noise"),
    ("qd_noise=-0.5", "qd_noise"),
    ("qd_filter_hz=-1", "qd_filter_hz"),
    ("payload_com=-0.1", "payload_com"),
    ("payload_inertia=-1", "payload_inertia"),
    ("friction_width=0", "friction_width"),
    ("payload=abc", "payload"),
    ("coulomb=1:x", "coulomb"),
    ("viscous=1:2:3", "viscous"),
    ("payload=nan", "payload"),
    ("payload=robot", "payload"),
    ("link_mass=1", "link_mass"),
    ("link_mass=-0.1", "link_mass"),
    ("link_mass=0.1:0.2", "link_mass"),
    ("delay=1.5", "delay"),
    ("delay=0:2.5", "delay"),
    ("delay=-1", "delay"),
    ("q_counts=0", "q_counts"),
    ("q_counts=-8", "q_counts"),
    ("q_counts=1000.5", "q_counts"),
    ("q_counts=2**99999", "q_counts"),
    ("q_counts=1024,q_step=0.001", "q_counts"),
    ("payload_known=2", "payload_known"),
    ("payload_known=0.5", "payload_known"),
    ("tau_max=0", "tau_max"),
    ("tau_rate=-5", "tau_rate"),
    ("speed_limit=fast", "speed_limit"),
    ("tau_max=inf", "tau_max"),
    ("seed=-1", "seed"),
    ("seed=1.5", "seed"),
    ("bogus=1", "bogus"),
    ("payload=1,payload_mass=2", "payload_mass"),
    ("payload=1,payload=2", "payload"),
]


@pytest.mark.parametrize("text,key", BAD)
def test_bad_input_names_the_key(text, key):
    with pytest.raises(ValueError, match=re.escape(key)) as exc:
        parse(text)
    assert "\n" not in str(exc.value)


def test_reversed_range_message():
    with pytest.raises(ValueError, match=re.escape("payload: range 3:0 is reversed (a:b needs")):
        parse("payload=3:0")


def test_unknown_key_lists_the_allowed_ones():
    with pytest.raises(ValueError, match="bogus.*allowed:.*payload_com.*q_counts"):
        PlantSpec.from_dict({"bogus": 1})


@pytest.mark.parametrize(
    "content,key",
    [
        ({"payload": [3, 0]}, "payload"),
        ({"coulomb": {"uniform": [1]}}, "coulomb"),
        ({"coulomb": {"normal": [0, 1]}}, "coulomb"),
        ({"viscous": [1, 2, 3, 4]}, "viscous"),
        ({"payload": True}, "payload"),
        ({"armature": [0, 0, 1]}, "armature"),
    ],
)
def test_bad_file_values_name_the_key(tmp_path, content, key):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(content))
    with pytest.raises(ValueError, match=re.escape(key)):
        parse_file(f)


def test_bad_files(tmp_path):
    with pytest.raises(ValueError, match="json or .toml"):
        parse_file(tmp_path / "plant.yaml")
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        load(str(tmp_path / "missing.toml"))
    f = tmp_path / "broken.toml"
    f.write_text("payload = [0,")
    with pytest.raises(ValueError, match="not valid TOML"):
        parse_file(f)


def test_bad_defaults_and_arguments():
    spec = parse("")
    with pytest.raises(ValueError, match="tau_max"):
        spec.sample(1, nv=NV, defaults={"tau_max": np.ones(NV + 1)})
    with pytest.raises(ValueError, match="speed_limit"):
        spec.sample(1, nv=NV, defaults={"speed_limit": np.zeros(NV)})
    with pytest.raises(ValueError, match="defaults"):
        spec.sample(1, nv=NV, defaults={"tau": np.ones(NV)})
    with pytest.raises(ValueError, match="nv"):
        spec.sample(1, nv=0)
    with pytest.raises(ValueError, match="seed"):
        spec.sample(1, nv=NV, seed=-1)
