"""Property-based tests of the scene loader: a malformed scene gets ONE `SceneError` naming the key.

Every test starts from a valid scene (a built-in, parsed from its TOML, or loaded and written out
in full with `Scene.as_dict`) and breaks it: wrong types, missing and unknown keys, out-of-range
and non-finite values, contradictory settings, rescaled lengths, whole random documents and random
files. The property is always the same: `scene_from_dict` returns a Scene or raises SceneError, and
a targeted mutation's error names the mutated key. Any other exception (TypeError, KeyError,
OverflowError, ZeroDivisionError, a bare ValueError, a numpy RuntimeWarning, ...) fails the test.

Only the loader runs here: no engine is built and nothing is simulated.
"""

import copy
import dataclasses
import datetime
import math
import re
import tomllib
import typing
from importlib import resources

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import jaxbed
from jaxbed.neighbors import candidate_skin
from jaxbed.scenes import Box, Gas, Particles, Physics, Run, Scene, SceneError, load_scene, scene_from_dict

pytestmark = [
    pytest.mark.filterwarnings("ignore:.*neighbour cells:UserWarning"),  # by design, not an error
    pytest.mark.filterwarnings("error::RuntimeWarning"),  # numpy overflow/NaN inside a check
]

# Fast and reproducible: a fixed seed per test, no example database written into the tree.
FAST = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

# --- the schema, read from the dataclasses the loader builds ---------------------------------

CLASSES = {"particles": Particles, "box": Box, "run": Run, "material": jaxbed.Material,
           "physics": Physics, "gas": Gas}
TOP_KEYS = ("name", "description", *CLASSES)
REQUIRED_TABLES = ("particles", "box", "run")


def _kind(hint):
    kinds = [k for k in typing.get_args(hint) or (hint,) if k is not type(None)]
    return float if kinds[0] is typing.Any else kinds[0]  # Material's fields are numbers


SCHEMA = {table: {name: _kind(hint) for name, hint in typing.get_type_hints(cls).items()}
          for table, cls in CLASSES.items()}
REQUIRED = {table: [f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
            for table, cls in CLASSES.items()}
KEYS = [(table, key) for table, fields in SCHEMA.items() for key in fields]
NUMERIC_KEYS = [(t, k) for t, k in KEYS if SCHEMA[t][k] in (int, float)]

BUILTINS = sorted(f.name[:-5] for f in resources.files("jaxbed.scenes").iterdir()
                  if f.name.endswith(".toml"))
PARSED = {name: tomllib.loads(resources.files("jaxbed.scenes").joinpath(f"{name}.toml").read_text())
          for name in BUILTINS}
GAS_BUILTINS = [name for name, data in PARSED.items() if data.get("physics", {}).get("gas")]
FULL = {name: scene_from_dict(data).as_dict() for name, data in PARSED.items()}  # every key explicit

# Keys that are lengths (m): scaling them all together keeps every cross-check of a scene.
LENGTHS = [("particles", k) for k in ("mean_diameter", "sd_diameter", "min_diameter", "max_diameter")] + [
    ("box", "lx"), ("box", "ly"), ("box", "lz"), ("run", "skin"), ("run", "list_skin"),
    ("gas", "cell_size"), ("gas", "jet_width")]

# Rules that tie keys together: breaking one side may be reported on the other (the message
# then quotes this side only by its bare name, or not at all for the packing rule).
COUPLED = {
    # box.lx >= 2 × (max_diameter + list skin), the periodic minimum image
    "run.skin": ("box.lx",), "run.list_skin": ("box.lx",),
    "particles.max_diameter": ("box.lx", "box.ly", "box.lz"),
}
PACKING = ("particles.mean_diameter", "particles.sd_diameter", "particles.min_diameter",
           "particles.max_diameter", "box.lx", "box.ly", "box.lz")  # count × volume <= 0.64 box
for _key in PACKING:
    COUPLED[_key] = (*COUPLED.get(_key, ()), "particles.count")


def base(name):
    """A fresh copy of a built-in scene's parsed TOML."""
    return copy.deepcopy(PARSED[name])


def full(name):
    """A fresh copy of a built-in scene with every key written out (`Scene.as_dict`)."""
    return copy.deepcopy(FULL[name])


def outcome(data, name=None):
    """The Scene, or the SceneError; any other exception propagates and fails the property."""
    try:
        return scene_from_dict(data, name=name)
    except SceneError as err:
        return err


def names(message: str, key: str) -> bool:
    """Does the error name `table.key`? Material's own checks say `[material] Material.key`, so
    compare case-insensitively. A cross-field rule reported on the other key of its table quotes
    this one by its bare name (`run.frame_interval = ...: must lie in (0, t_end = ...]`)."""
    table, _, leaf = key.partition(".")
    low = message.lower()
    if key.lower() in low or any(other in message for other in COUPLED.get(key, ())):
        return True
    same_table = re.search(rf"(^|[\s:\[]){table}([.:\]])", message) is not None
    return same_table and re.search(rf"(?<![\w.]){re.escape(leaf)}(?!\w)", message) is not None


def assert_names(result, key):
    assert isinstance(result, SceneError), f"accepted a scene with a broken {key}: {result}"
    assert names(str(result), key), f"the error does not name {key}: {result}"


def put(data, table, key, value):
    data.setdefault(table, {})[key] = value
    return data


# --- value strategies ------------------------------------------------------------------------

_text = st.text(max_size=12)
_dates = st.one_of(st.dates(), st.times(), st.datetimes(),
                   st.datetimes(timezones=st.just(datetime.timezone.utc)))
SCALARS = {
    bool: st.booleans(),
    int: st.one_of(st.integers(-(2**63), 2**63 - 1), st.sampled_from([2**63, -(2**63) - 1, 10**400])),
    float: st.floats(),  # nan and ±inf included: TOML has them
    str: _text,
    datetime.date: _dates,
}
TOML_VALUES = st.recursive(st.one_of(*SCALARS.values()),
                           lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(_text, inner, max_size=3),
                           max_leaves=6)


def wrong_type(kind):
    """A TOML value that is not of `kind` (ints are fine where floats go; 2.0 is no int)."""
    others = [s for k, s in SCALARS.items() if k is not kind and not (kind is float and k is int)]
    return st.one_of(*others, st.lists(TOML_VALUES, max_size=3),
                     st.dictionaries(_text, TOML_VALUES, max_size=3))


OUT_OF_RANGE = st.one_of(
    st.sampled_from([0, -1, 0.0, -0.0, -1.0, -1e-300, 5e-324, 1e-300, 1e-12, 0.5, 1.0, 1.5, 1e300,
                     1.7976931348623157e308, -1.7976931348623157e308, 2**63 - 1, -(2**63)]),
    st.floats(allow_nan=False, allow_infinity=False),
    st.integers(-(2**63), 2**63 - 1),
)
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
UNKNOWN_KEY = _text


def may_be_zero(key):
    return key in ("particles.sd_diameter", "run.seed", "material.friction", "material.work_of_adhesion",
                   "material.alpha", "gas.inlet_velocity", "gas.ramp_time", "gas.jet_velocity",
                   "gas.jet_width")


# --- targeted mutations of one key -----------------------------------------------------------

@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(KEYS).flatmap(
    lambda tk: st.tuples(st.just(tk), wrong_type(SCHEMA[tk[0]][tk[1]]))))
@example("demo", (("particles", "count"), 2.0))
@example("demo", (("run", "t_end"), "1"))
@example("demo", (("material", "youngs_modulus"), True))
@example("settle", (("physics", "gas"), 1))
def test_a_wrong_type_names_the_key(scene, mutation):
    (table, key), value = mutation
    assert_names(outcome(put(base(scene), table, key, value)), f"{table}.{key}")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(["name", "description"]),
       st.one_of(SCALARS[int], SCALARS[float], SCALARS[bool], SCALARS[datetime.date],
                 st.lists(TOML_VALUES, max_size=2), st.dictionaries(_text, TOML_VALUES, max_size=2)))
def test_a_wrong_type_of_name_or_description_names_it(scene, key, value):
    data = base(scene)
    data[key] = value
    result = outcome(data)
    assert isinstance(result, SceneError) and str(result).startswith(f"{key} = ")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(list(CLASSES)),
       st.one_of(*SCALARS.values(), st.lists(TOML_VALUES, max_size=3)))
@example("demo", "gas", [{"density": 1.0}])  # [[gas]]: an array of tables
def test_a_table_that_is_not_a_table_names_it(scene, table, value):
    data = base(scene)
    data[table] = value
    result = outcome(data)
    assert isinstance(result, SceneError) and f"[{table}]" in str(result), result


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(KEYS))
def test_a_missing_key_names_it_if_required(scene, table_key):
    table, key = table_key
    data = base(scene)
    data.get(table, {}).pop(key, None)
    result = outcome(data)
    if key in REQUIRED[table]:
        assert isinstance(result, SceneError) and f"missing key {table}.{key}" in str(result), result
    # an optional key takes its default: the scene loads, or a rule fails with a SceneError


@pytest.mark.parametrize("scene", BUILTINS)
def test_a_missing_table_or_name(scene):
    for table in CLASSES:
        data = base(scene)
        data.pop(table, None)
        result = outcome(data)
        if table in REQUIRED_TABLES:
            assert isinstance(result, SceneError) and f"[{table}]" in str(result)
    data = base(scene)
    del data["name"]
    assert isinstance(outcome(data), SceneError) and "'name'" in str(outcome(data))
    assert outcome(data, name=scene).name == scene  # load_scene passes the file's stem


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from([None, *CLASSES]), UNKNOWN_KEY, TOML_VALUES)
@example("demo", None, "boxes", {})
@example("demo", "gas", "cell", 1.0)
def test_an_unknown_key_names_it(scene, table, key, value):
    data = base(scene)
    if table is None:
        if key in TOP_KEYS:
            return
        data[key] = value
        expected = f"unknown key {key!r}"
    else:
        if key in SCHEMA[table]:
            return
        put(data, table, key, value)
        expected = f"unknown key {table}.{key}"
    result = outcome(data)
    assert isinstance(result, SceneError) and expected in str(result), result


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(NUMERIC_KEYS), OUT_OF_RANGE)
@example("demo", ("particles", "sd_diameter"), 1e-12)  # narrower than the mean-volume quadrature
@example("demo", ("particles", "count"), 2**63 - 1)
@example("demo", ("material", "restitution"), 1e-300)
@example("demo", ("gas", "cell_size"), 5e-324)
@example("demo", ("box", "lz"), 1.7976931348623157e308)  # more gas cells than a float counts
def test_an_out_of_range_value_is_accepted_or_named(scene, table_key, value):
    table, key = table_key
    if SCHEMA[table][key] is int and isinstance(value, float):
        value = int(value) if math.isfinite(value) else 0
    result = outcome(put(base(scene), table, key, value))
    if isinstance(result, Scene):
        assert value >= 0 or key == "poisson_ratio", f"accepted {table}.{key} = {value}"
        assert value != 0 or may_be_zero(f"{table}.{key}") or key == "poisson_ratio"
        return
    assert_names(result, f"{table}.{key}")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(NUMERIC_KEYS), NON_FINITE)
def test_a_non_finite_number_names_the_key(scene, table_key, value):
    table, key = table_key
    assert_names(outcome(put(base(scene), table, key, value)), f"{table}.{key}")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(NUMERIC_KEYS),
       st.sampled_from([2**63, -(2**63) - 1, 10**30, -(10**30), 10**400, 10**4000]))
def test_an_integer_beyond_64_bits_names_the_key(scene, table_key, value):
    """tomllib reads integers of any size (TOML allows 64 bits): 10**400 is no float either."""
    table, key = table_key
    result = outcome(put(base(scene), table, key, value))
    if abs(value) >= 2**63:
        assert_names(result, f"{table}.{key}")
    elif isinstance(result, SceneError):
        assert_names(result, f"{table}.{key}")


# --- contradictory settings ------------------------------------------------------------------

positive = st.floats(1e-9, 1e3)


@FAST
@given(st.sampled_from(BUILTINS), st.floats(1e-9, 1e-3), st.integers(1, 1000))
def test_dt_together_with_steps_per_period(scene, dt, steps):
    data = put(put(base(scene), "run", "dt", dt), "run", "steps_per_period", steps)
    result = outcome(data)
    assert isinstance(result, SceneError) and re.search(r"\bdt\b.*steps_per_period", str(result))


@FAST
@given(st.sampled_from(BUILTINS), st.floats(1.001, 1e6))
def test_frame_interval_beyond_t_end(scene, factor):
    data = base(scene)
    data["run"]["frame_interval"] = data["run"]["t_end"] * factor
    assert_names(outcome(data), "run.frame_interval")


@FAST
@given(st.sampled_from(BUILTINS), st.floats(1e-7, 1e-3), st.floats(0.0, 0.99))
def test_min_diameter_above_max_diameter(scene, low, fraction):
    data = put(put(base(scene), "particles", "min_diameter", low), "particles", "max_diameter",
               low * fraction)
    result = outcome(data)
    assert_names(result, "particles.max_diameter")
    assert_names(result, "particles.min_diameter")


@FAST
@given(st.sampled_from(GAS_BUILTINS), st.floats(1.001, 1e3), positive)
def test_a_jet_wider_than_the_box(scene, factor, velocity):
    data = base(scene)
    ly = data["box"]["ly"]
    put(put(data, "gas", "jet_width", ly * factor), "gas", "jet_velocity", velocity)
    assert_names(outcome(data), "gas.jet_width")


@FAST
@given(st.sampled_from(GAS_BUILTINS), st.sampled_from(["lx", "ly", "lz"]), st.floats(0.01, 0.99))
def test_a_box_of_a_fraction_of_a_gas_cell(scene, axis, fraction):
    data = base(scene)
    cell = data.get("gas", {}).get("cell_size", Gas.cell_size)
    data["box"][axis] = (round(data["box"][axis] / cell) + 3 + fraction) * cell
    result = outcome(data)
    assert_names(result, f"box.{axis}")
    assert "gas.cell_size" in str(result)


@FAST
@given(st.sampled_from(BUILTINS), st.floats(1.0, 1e6))
def test_more_particles_than_fit(scene, factor):
    s = scene_from_dict(base(scene))
    fit = 0.64 * s.box.lx * s.box.ly * s.box.lz / s.particles.mean_volume()  # random close packing
    data = put(base(scene), "particles", "count", int(fit * factor) + 1)
    assert_names(outcome(data), "particles.count")


@FAST
@given(st.sampled_from(BUILTINS), st.one_of(
    st.tuples(st.just("restitution"), st.one_of(st.floats(max_value=0.0), st.floats(1.0, exclude_min=True))),
    st.tuples(st.just("youngs_modulus"), st.floats(max_value=0.0)),
    st.tuples(st.just("density"), st.floats(max_value=0.0)),
    st.tuples(st.just("equilibrium_distance"), st.floats(max_value=0.0)),
    st.tuples(st.just("poisson_ratio"), st.one_of(st.floats(max_value=-1.0), st.floats(min_value=0.5))),
    st.tuples(st.just("friction"), st.floats(max_value=0.0, exclude_max=True)),
    st.tuples(st.just("alpha"), st.floats(max_value=0.0, exclude_max=True)),
))
def test_an_impossible_material_names_the_key(scene, mutation):
    key, value = mutation
    assert_names(outcome(put(base(scene), "material", key, value)), f"material.{key}")


@FAST
@given(st.sampled_from(BUILTINS), st.floats(0.0, 1.0), st.floats(5e-324, 1e-9))
@example("demo", 0.4, 1e-12)  # the mean between two quadrature points
def test_a_narrow_diameter_distribution_is_accepted_or_named(scene, where, sd):
    data = base(scene)
    p = {"min_diameter": Particles.min_diameter, "max_diameter": Particles.max_diameter,
         **data["particles"], "sd_diameter": sd}
    p["mean_diameter"] = p["min_diameter"] + where * (p["max_diameter"] - p["min_diameter"])
    data["particles"] = p
    result = outcome(data)
    if isinstance(result, SceneError):
        assert_names(result, "particles.sd_diameter")


# --- whole scenes: rescaled, or random -------------------------------------------------------

@FAST
@given(st.sampled_from(BUILTINS), st.integers(-320, 307), st.booleans())
@example("settle", -110, False)  # the box's volume underflows to 0
@example("settle", 110, False)  # the particles' volume overflows
@example("settle", 110, True)  # ... in the monodisperse branch too
def test_a_rescaled_scene_is_accepted_or_named(scene, exponent, monodisperse):
    """All lengths × 10**exponent: every ratio a rule compares stays, magnitudes become extreme.
    Grains of 1 nm to 1 m load; beyond, the error names the diameter."""
    data = full(scene)
    run = data["run"]
    run["list_skin"] = candidate_skin(run["skin"], run.get("list_skin"))  # its default is no ratio
    if monodisperse:
        data["particles"]["sd_diameter"] = 0.0
    for table, key in LENGTHS:
        data[table][key] *= 10.0**exponent
    result = outcome(data)
    p = data["particles"]
    if 1e-9 <= p["min_diameter"] and p["max_diameter"] <= 1.0:
        assert isinstance(result, Scene), result
    else:
        assert_names(result, "particles.min_diameter" if exponent < 0 else "particles.max_diameter")


def field_values(table, key):
    """Plausible and implausible values for one field, as a random scene would hold them."""
    kind = SCHEMA[table][key]
    seen = [d[table][key] for d in FULL.values() if d.get(table, {}).get(key) is not None]
    near = st.sampled_from(seen) if seen else SCALARS[kind]
    if kind in (int, float):
        scaled = st.tuples(near, st.sampled_from([-1, 0, 1e-300, 1e-3, 0.5, 0.99, 1, 1.01, 2, 1e3, 1e300]))
        near = st.one_of(near, scaled.map(lambda vf: kind(vf[0] * vf[1]) if kind is float
                                          else int(vf[0] * vf[1])))
    return st.one_of(near, near, SCALARS[kind], TOML_VALUES)


FIELD_VALUES = {(table, key): field_values(table, key) for table, key in KEYS}
SCENE_NAMES = st.one_of(st.sampled_from(BUILTINS), st.from_regex(r"[A-Za-z0-9][\w.-]{0,8}", fullmatch=True),
                        TOML_VALUES)


KEEP, CHANGE, DROP = "keep", "change", "drop"
FIELD_ACTION = st.sampled_from([KEEP] * 6 + [CHANGE] * 3 + [DROP])
TABLE_ACTION = st.sampled_from([KEEP] * 9 + [DROP])
RARELY = st.sampled_from([False] * 9 + [True])


@st.composite
def scene_documents(draw):
    """A built-in scene, every key written out, randomly edited: values kept, changed (to
    plausible or implausible values) or dropped, tables dropped, now and then an unknown key."""
    doc = full(draw(st.sampled_from(BUILTINS)))
    for key, values in (("name", SCENE_NAMES), ("description", st.one_of(_text, TOML_VALUES))):
        action = draw(FIELD_ACTION)
        if action == DROP:
            del doc[key]
        elif action == CHANGE:
            doc[key] = draw(values)
    for table, fields in SCHEMA.items():
        if draw(TABLE_ACTION) == DROP:
            doc.pop(table, None)
            continue
        entries = doc.setdefault(table, {})
        for key in fields:
            action = draw(FIELD_ACTION)
            if action == DROP:
                entries.pop(key, None)
            elif action == CHANGE:
                entries[key] = draw(FIELD_VALUES[table, key])
        if draw(RARELY):
            entries[draw(_text)] = draw(TOML_VALUES)
    if draw(RARELY):
        doc[draw(_text)] = draw(TOML_VALUES)
    return doc


# Edited scenes, and documents of any shape (mostly with the scene's own top-level keys).
DOCUMENTS = st.one_of(scene_documents(), scene_documents(), scene_documents(),
                      st.dictionaries(st.one_of(st.sampled_from(TOP_KEYS), _text), TOML_VALUES, max_size=8))


@settings(FAST, max_examples=200)
@given(DOCUMENTS)
def test_a_random_scene_document_is_a_scene_or_one_scene_error(doc):
    outcome(doc, name="random")


# --- files: random documents, text and bytes through load_scene --------------------------------

def _toml_str(s):
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, (datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(map(_toml_value, v)) + "]"
    return "{" + ", ".join(f"{_toml_str(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def to_toml(doc):
    """A TOML document of `doc`: top-level values, then one [table] per top-level dict."""
    lines = [f"{_toml_str(k)} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{_toml_str(k)}]")
            lines += [f"{_toml_str(kk)} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    return tmp_path_factory.mktemp("scenes") / "random_scene.toml"


def load(path):
    try:
        return load_scene(path)
    except SceneError as err:
        return err


@settings(FAST, max_examples=80)
@given(doc=DOCUMENTS)
def test_a_random_scene_file_is_a_scene_or_one_scene_error(scene_file, doc):
    text = to_toml(doc)
    assert to_toml(tomllib.loads(text)) == text  # the writer round-trips: the loader sees `doc`
    scene_file.write_text(text, encoding="utf-8")
    result = load(scene_file)
    if isinstance(result, SceneError):
        assert str(result).startswith(f"{scene_file}: ")


@settings(FAST, max_examples=200)
@given(data=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode),
                      st.sampled_from([b"\xff\xfe[run]", b"a = 1" + b"0" * 5000,
                                       b"a = " + b"[" * 5000 + b"]" * 5000,
                                       b"a = " + b"{b = " * 2000 + b"1" + b"}" * 2000,
                                       b"\xef\xbb\xbfname = 'x'", b"[particles]\x00"])))
def test_random_bytes_are_one_scene_error(scene_file, data):
    scene_file.write_bytes(data)
    result = load(scene_file)
    assert isinstance(result, SceneError), result  # no random file is a whole scene
    message = str(result)
    assert message.startswith(f"{scene_file}: ")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        assert "cannot read" in message
        return
    try:
        tomllib.loads(text.replace("\r\n", "\n").replace("\r", "\n"))  # read_text's newlines
    except (ValueError, RecursionError):
        assert "not valid TOML" in message


@FAST
@given(st.one_of(st.text(max_size=30), st.text(min_size=256, max_size=400), st.sampled_from(BUILTINS)))
@example("x" * 300)  # longer than a file name may be
def test_any_scene_name_is_a_builtin_or_one_scene_error(name):
    result = load(name)
    assert isinstance(result, SceneError) or name in BUILTINS, result
