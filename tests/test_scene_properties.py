"""Property-based tests of the scene loader: a malformed scene gets ONE `SceneError` naming the key.

Every test starts from a valid scene (a built-in, parsed from its TOML, or loaded and written out
in full with `Scene.as_dict`) and breaks it: wrong types, missing and unknown keys, out-of-range
and non-finite values, contradictory settings, rescaled lengths, whole random documents and random
files. The property is always the same: `scene_from_dict` returns a Scene or raises SceneError, and
a targeted mutation's error names the mutated key. Any other exception (TypeError, KeyError,
OverflowError, ZeroDivisionError, a bare ValueError, a numpy RuntimeWarning, ...) fails the test.
A scene that loads is rebuilt equal from its `as_dict`.

The tables fill the library's own configuration dataclasses ([dem] `DEMConfig`, [gas]
`GasConfig`, [gas.inlet] `Inlet`, [contact] `ContactModel`, ...), so the schema below is read
from those classes, less the fields the scene derives itself (the box and contact model of the
DEMConfig, the grid shape and inlet of the GasConfig).

Only the loader runs here: no engine is built and nothing is simulated.
"""

import copy
import dataclasses
import datetime
import itertools
import math
import os
import re
import tomllib
import typing
from importlib import resources

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import jaxbed
from jaxbed.contact import ContactModel
from jaxbed.dem import DEMConfig
from jaxbed.gas import GasConfig, Inlet
from jaxbed.config import candidate_skin
from jaxbed.scenes import Box, Particles, Run, Scene, SceneError, load_scene, scene_from_dict

pytestmark = [
    pytest.mark.filterwarnings("ignore:.*neighbour cells:UserWarning"),  # by design, not an error
    pytest.mark.filterwarnings("error::RuntimeWarning"),  # numpy overflow/NaN inside a check
]

# Fast and reproducible: a fixed seed per test, no example database written into the tree.
FAST = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

# --- the schema, read from the dataclasses the loader builds ---------------------------------

CLASSES = {"particles": Particles, "box": Box, "run": Run, "material": jaxbed.Material,
           "contact": ContactModel, "dem": DEMConfig, "gas": GasConfig, "gas.inlet": Inlet}
DERIVED = {"dem": ("box", "model"), "gas": ("shape", "inlet")}  # set by the scene
TABLES = [t for t in CLASSES if "." not in t]  # top-level tables; [gas.inlet] sits in [gas]
TOP_KEYS = ("name", "description", "initial", *TABLES)
REQUIRED_TABLES = ("particles", "box", "run")  # [particles] only without `initial`


FLAGS = "three booleans"  # the kind of DEMConfig.periodic: [x, y, z] as true or false


def _kind(hint):
    if typing.get_origin(hint) is tuple:  # an array of numbers (Inlet.ramp_times, ...)
        return tuple if Ellipsis in typing.get_args(hint) else FLAGS
    kinds = [k for k in typing.get_args(hint) or (hint,) if k is not type(None)]
    return float if kinds[0] is typing.Any else kinds[0]  # Material's fields are numbers


SCHEMA = {table: {name: _kind(hint) for name, hint in typing.get_type_hints(cls).items()
                  if name not in DERIVED.get(table, ())}
          for table, cls in CLASSES.items()}
REQUIRED = {table: [f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
            for table, cls in CLASSES.items()}
KEYS = [(table, key) for table, fields in SCHEMA.items() for key in fields]
NUMERIC_KEYS = [(t, k) for t, k in KEYS if SCHEMA[t][k] in (int, float)]
ARRAY_KEYS = [(t, k) for t, k in KEYS if SCHEMA[t][k] is tuple]
assert ARRAY_KEYS == [("gas.inlet", "ramp_times"), ("gas.inlet", "ramp_velocities")]

BUILTINS = sorted(f.name[:-5] for f in resources.files("jaxbed.scenes").iterdir()
                  if f.name.endswith(".toml"))
PARSED = {name: tomllib.loads(resources.files("jaxbed.scenes").joinpath(f"{name}.toml").read_text())
          for name in BUILTINS}
GAS_BUILTINS = [name for name, data in PARSED.items() if "gas" in data]  # [gas]: a gas phase
assert GAS_BUILTINS and len(GAS_BUILTINS) < len(BUILTINS)
FULL = {name: scene_from_dict(data).as_dict() for name, data in PARSED.items()}  # every key explicit

# Keys that are lengths (m): scaling them all together keeps every cross-check of a scene.
LENGTHS = [("particles", k) for k in ("mean_diameter", "sd_diameter", "min_diameter", "max_diameter")] + [
    ("box", "lx"), ("box", "ly"), ("box", "lz"), ("dem", "skin"), ("dem", "list_skin"),
    ("gas", "cell_size"), ("gas.inlet", "jet_width")]

# Rules that tie keys together: breaking one side may be reported on the other (the message
# then quotes this side only by its bare name, or not at all for the packing rule).
COUPLED = {
    # box.lx >= 2 × (max_diameter + list skin), the periodic minimum image
    "dem.skin": ("box.lx",), "dem.list_skin": ("box.lx",),
    "particles.max_diameter": ("box.lx", "box.ly", "box.lz"),
    # a jet (jet_velocity given) fits in the box: GasConfig's "Inlet.jet_width = ...: must not
    # exceed Ly"; the default jet_width of 0.9 mm is wider than a small scene's box
    "box.ly": ("Inlet.jet_width",), "gas.inlet.jet_velocity": ("Inlet.jet_width",),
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


def scene_for(name, table):
    """`name`, or for a key of [gas] or [gas.inlet] a built-in with a gas phase in its place:
    a [gas] table added to a gas-free scene whose box is no whole number of cells is an error
    of the box, whichever key of [gas] is broken besides."""
    if table.startswith("gas") and name not in GAS_BUILTINS:
        return GAS_BUILTINS[BUILTINS.index(name) % len(GAS_BUILTINS)]
    return name


def base_for(name, table):
    return base(scene_for(name, table))


def table_of(data, table):
    """The dict of `table` ("gas.inlet": data["gas"]["inlet"]), created where missing."""
    for part in table.split("."):
        data = data.setdefault(part, {})
    return data


def get_in(data, table):
    """The dict of `table` in `data`, or {} where it is absent (nothing is created)."""
    for part in table.split("."):
        data = data.get(part, {}) if isinstance(data, dict) else {}
    return data if isinstance(data, dict) else {}


def outcome(data, name=None, folder=None):
    """The Scene, or the SceneError; any other exception propagates and fails the property."""
    try:
        return scene_from_dict(data, name=name, folder=folder)
    except SceneError as err:
        return err


def names(message: str, key: str) -> bool:
    """Does the error name `table.key`? A dataclass's own checks say `[table] Class.key`
    (`[material] Material.restitution`, `[dem] DEMConfig.skin`, `[gas] GasConfig.dt`, and GasConfig
    reports its inlet's `[gas] Inlet.jet_width`); compare case-insensitively. A cross-field rule
    reported on the other key of its table quotes this one by its bare name
    (`run.frame_interval = ...: must lie in (0, t_end = ...]`, `DEMConfig.list_skin = ...: must be
    >= skin`)."""
    table, _, leaf = key.rpartition(".")
    low = message.lower()
    if key.lower() in low or any(other in message for other in COUPLED.get(key, ())):
        return True
    owner = CLASSES[table].__name__
    if f"[{table.split('.')[0]}" in message and re.search(
            rf"(?<![\w.]){owner}\.{re.escape(leaf)}(?!\w)", message):
        return True
    same_table = re.search(rf"(^|[\s:\[]){re.escape(table)}([.:\]])", message) is not None
    return same_table and re.search(rf"(?<![\w.]){re.escape(leaf)}(?!\w)", message) is not None


def assert_names(result, key):
    assert isinstance(result, SceneError), f"accepted a scene with a broken {key}: {result}"
    assert names(str(result), key), f"the error does not name {key}: {result}"


def put(data, table, key, value):
    table_of(data, table)[key] = value
    return data


def assert_round_trips(scene):
    """A loaded scene is rebuilt equal from its TOML layout."""
    again = scene_from_dict(scene.as_dict())
    assert again == scene, (scene, again)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """A folder holding one (dummy) checkpoint, bed.h5, for `initial`: the loader checks only
    that the file exists."""
    folder = tmp_path_factory.mktemp("checkpoints")
    (folder / "bed.h5").write_bytes(b"not read by the loader")
    return folder


# --- value strategies ------------------------------------------------------------------------

_text = st.text(max_size=12)
_dates = st.one_of(st.dates(), st.times(), st.datetimes(),
                   st.datetimes(timezones=st.just(datetime.UTC)))
_int64 = st.integers(-(2**63), 2**63 - 1)
SCALARS = {
    bool: st.booleans(),
    int: st.one_of(_int64, st.sampled_from([2**63, -(2**63) - 1, 10**400])),
    float: st.floats(),  # nan and ±inf included: TOML has them
    str: _text,
    datetime.date: _dates,
    tuple: st.lists(st.one_of(st.floats(), _int64), max_size=4),  # an array of numbers
    FLAGS: st.lists(st.booleans(), min_size=3, max_size=3),
}
TOML_VALUES = st.recursive(st.one_of(*SCALARS.values()),
                           lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(_text, inner, max_size=3),
                           max_leaves=6)


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def wrong_type(kind):
    """A TOML value that is not of `kind` (ints are fine where floats go; 2.0 is no int; an
    array is one of numbers)."""
    others = [s for k, s in SCALARS.items() if k is not kind and not (kind is float and k is int)]
    lists = st.lists(TOML_VALUES, max_size=3)
    if kind is tuple:
        lists = st.lists(TOML_VALUES, min_size=1, max_size=3).filter(
            lambda v: not all(_is_number(x) for x in v))
    if kind is FLAGS:
        lists = lists.filter(lambda v: not (len(v) == 3 and all(isinstance(x, bool) for x in v)))
    return st.one_of(*others, lists, st.dictionaries(_text, TOML_VALUES, max_size=3))


OUT_OF_RANGE = st.one_of(
    st.sampled_from([0, -1, 0.0, -0.0, -1.0, -1e-300, 5e-324, 1e-300, 1e-12, 0.5, 1.0, 1.5, 1e300,
                     1.7976931348623157e308, -1.7976931348623157e308, 2**63 - 1, -(2**63)]),
    st.floats(allow_nan=False, allow_infinity=False),
    _int64,
)
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
UNKNOWN_KEY = _text


def may_be_zero(key):
    return key in ("particles.sd_diameter", "run.seed", "material.friction", "material.work_of_adhesion",
                   "material.alpha", "dem.gravity", "dem.skin", "gas.inlet.velocity",
                   "gas.inlet.jet_velocity")


def may_be_negative(key):
    """A Poisson ratio lies in (-1, 0.5)."""
    return key == "material.poisson_ratio"


# --- targeted mutations of one key -----------------------------------------------------------

@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(KEYS).flatmap(
    lambda tk: st.tuples(st.just(tk), wrong_type(SCHEMA[tk[0]][tk[1]]))))
@example("demo", (("particles", "count"), 2.0))
@example("demo", (("run", "t_end"), "1"))
@example("demo", (("material", "youngs_modulus"), True))
@example("settle", (("contact", "friction"), 1))
@example("settle", (("dem", "gravity"), True))  # m/s² now, no longer a switch
@example("demo", (("dem", "steps_per_period"), 50.0))
@example("demo", (("gas.inlet", "ramp_times"), 0.5))
@example("demo", (("gas.inlet", "ramp_velocities"), [0.0, "fast"]))
@example("demo", (("gas.inlet", "ramp_times"), [[0.0], [1.0]]))
def test_a_wrong_type_names_the_key(scene, mutation):
    (table, key), value = mutation
    assert_names(outcome(put(base_for(scene, table), table, key, value)), f"{table}.{key}")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(["name", "description", "initial"]),
       st.one_of(SCALARS[int], SCALARS[float], SCALARS[bool], SCALARS[datetime.date],
                 st.lists(TOML_VALUES, max_size=2), st.dictionaries(_text, TOML_VALUES, max_size=2)))
def test_a_wrong_type_of_name_or_description_or_initial_names_it(scene, key, value):
    data = base(scene)
    data[key] = value
    result = outcome(data)
    assert isinstance(result, SceneError) and str(result).startswith(f"{key} = ")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(list(CLASSES)),
       st.one_of(*SCALARS.values(), st.lists(TOML_VALUES, max_size=3)))
@example("demo", "gas", [{"density": 1.0}])  # [[gas]]: an array of tables
@example("settle", "gas.inlet", [{"velocity": 1.0}])  # [[gas.inlet]]
def test_a_table_that_is_not_a_table_names_it(scene, table, value):
    data = base(scene)
    parent, _, leaf = table.rpartition(".")
    (table_of(data, parent) if parent else data)[leaf] = value
    result = outcome(data)
    assert isinstance(result, SceneError) and f"[{table}] must be a table" in str(result), result


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(KEYS))
def test_a_missing_key_names_it_if_required(scene, table_key):
    table, key = table_key
    data = base_for(scene, table)
    get_in(data, table).pop(key, None)
    result = outcome(data)
    if key in REQUIRED[table]:
        assert isinstance(result, SceneError) and f"missing key {table}.{key}" in str(result), result
    # an optional key takes its default: the scene loads, or a rule fails with a SceneError
    if isinstance(result, Scene):
        assert_round_trips(result)


@pytest.mark.parametrize("scene", BUILTINS)
def test_a_missing_table_or_name(scene):
    for table in CLASSES:
        data = base(scene)
        parent, _, leaf = table.rpartition(".")
        get_in(data, parent).pop(leaf, None) if parent else data.pop(table, None)
        result = outcome(data)
        if table in REQUIRED_TABLES:
            assert isinstance(result, SceneError) and f"[{table}]" in str(result)
        elif table == "material" and data.get("contact", {}).get("normal") == "linear":
            assert isinstance(result, SceneError) and "material.stiffness" in str(result)
        else:  # its defaults (no [gas]: no gas phase)
            assert isinstance(result, Scene), (table, result)
            assert (result.gas is None) == ("gas" not in data)
    data = base(scene)
    del data["name"]
    assert isinstance(outcome(data), SceneError) and "'name'" in str(outcome(data))
    assert outcome(data, name=scene).name == scene  # load_scene passes the file's stem


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from([None, *CLASSES]), UNKNOWN_KEY, TOML_VALUES)
@example("demo", None, "boxes", {})
@example("demo", None, "physics", {"gas": True})  # the old layout's table
@example("demo", "run", "skin", 2e-6)  # ... and keys that moved to [dem]
@example("demo", "run", "steps_per_period", 50)
@example("demo", "gas", "inlet_velocity", 0.02)  # ... and to [gas.inlet]
@example("demo", "gas", "shape", [2, 2, 12])  # derived from the box
@example("demo", "dem", "box", [1.0, 1.0, 1.0])
@example("demo", "gas", "cell", 1.0)
def test_an_unknown_key_names_it(scene, table, key, value):
    data = base_for(scene, table or "")
    if table is None:
        if key in TOP_KEYS:
            return
        data[key] = value
        expected = f"unknown key {key!r}"
    else:
        if key in SCHEMA[table] or f"{table}.{key}" in CLASSES:  # a field, or [gas.inlet]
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
@example("demo", ("dem", "capacity_factor"), 0.5)
@example("demo", ("gas", "eps_min"), 1.0)
@example("demo", ("gas.inlet", "jet_velocity"), -1.0)  # jet_width 0.9 mm > the demo's box.ly
@example("jet", ("gas.inlet", "jet_width"), 0.0)
def test_an_out_of_range_value_is_accepted_or_named(scene, table_key, value):
    table, key = table_key
    if SCHEMA[table][key] is int and isinstance(value, float):
        value = int(value) if math.isfinite(value) else 0
    result = outcome(put(base_for(scene, table), table, key, value))
    if isinstance(result, Scene):
        assert value >= 0 or may_be_negative(f"{table}.{key}"), f"accepted {table}.{key} = {value}"
        assert value != 0 or may_be_zero(f"{table}.{key}") or key == "poisson_ratio"
        assert_round_trips(result)
        return
    assert_names(result, f"{table}.{key}")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(NUMERIC_KEYS + ARRAY_KEYS), NON_FINITE)
def test_a_non_finite_number_names_the_key(scene, table_key, value):
    table, key = table_key
    if SCHEMA[table][key] is tuple:
        value = [0.0, value]
    assert_names(outcome(put(base_for(scene, table), table, key, value)), f"{table}.{key}")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(NUMERIC_KEYS + ARRAY_KEYS),
       st.sampled_from([2**63, -(2**63) - 1, 10**30, -(10**30), 10**400, 10**4000]))
def test_an_integer_beyond_64_bits_names_the_key(scene, table_key, value):
    """tomllib reads integers of any size (TOML allows 64 bits): 10**400 is no float either."""
    table, key = table_key
    if SCHEMA[table][key] is tuple:
        value = [value]
    result = outcome(put(base_for(scene, table), table, key, value))
    if abs(value[0] if isinstance(value, list) else value) >= 2**63:
        assert_names(result, f"{table}.{key}")
    elif isinstance(result, SceneError):
        assert_names(result, f"{table}.{key}")


# --- the library's own rules, applied to a table ---------------------------------------------

def finite(**bounds):
    return st.floats(allow_nan=False, allow_infinity=False, **bounds)


@FAST
@given(st.sampled_from(BUILTINS), st.one_of(
    st.tuples(st.just("gravity"), finite(max_value=0.0, exclude_max=True)),
    st.tuples(st.just("skin"), finite(max_value=0.0, exclude_max=True)),
    st.tuples(st.just("capacity_factor"), finite(max_value=1.0, exclude_max=True)),
    st.tuples(st.just("steps_per_period"), st.integers(-(2**63), 0)),
    st.tuples(st.just("impact_speed"), finite(max_value=0.0)),
    st.tuples(st.just("min_steps_per_period"), finite(max_value=0.0)),
    st.tuples(st.just("max_overlap_ratio"), finite(max_value=0.0)),
))
def test_an_impossible_dem_config_names_the_key(scene, mutation):
    key, value = mutation
    result = outcome(put(base(scene), "dem", key, value))
    assert_names(result, f"dem.{key}")
    assert str(result).startswith(f"[dem] DEMConfig.{key} = ")  # DEMConfig's own rule


@FAST
@given(st.sampled_from(BUILTINS), st.floats(0.0, 1e-3), st.floats(0.0, 1.0, exclude_max=True))
def test_the_list_skin_below_the_skin(scene, skin, fraction):
    data = put(put(base(scene), "dem", "skin", skin), "dem", "list_skin", skin * fraction)
    if skin * fraction >= skin:  # skin 0 or the product rounded up
        return
    result = outcome(data)
    assert_names(result, "dem.list_skin")
    assert_names(result, "dem.skin")


@FAST
@given(st.sampled_from(GAS_BUILTINS), st.one_of(
    st.tuples(st.sampled_from(["density", "viscosity", "dt", "pressure_tol", "momentum_rtol"]),
              st.floats(max_value=0.0)),
    st.tuples(st.just("eps_min"), st.one_of(st.floats(max_value=0.0), st.floats(min_value=1.0))),
    st.tuples(st.just("max_iterations"), st.integers(-(2**63), 0)),
    st.tuples(st.sampled_from(["drag", "kernel"]), _text),
))
@example("demo", ("drag", "stokes"))
@example("demo", ("kernel", "ngp"))
def test_an_impossible_gas_config_names_the_key(scene, mutation):
    key, value = mutation
    if key == "drag" and value in jaxbed.gas.drag.LAWS or key == "kernel" and value in (
            jaxbed.gas.kernels.KERNELS):
        return
    result = outcome(put(base(scene), "gas", key, value))
    assert_names(result, f"gas.{key}")


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from(["adhesion", "coulomb"]), _text)
@example("demo", "adhesion", "jkr2")
@example("demo", "coulomb", "Tsuji")
def test_an_unknown_contact_model_names_the_key(scene, key, value):
    choices = {"adhesion": ("constant", "dmt", "jkr", "jkr_pull_off", "none"),
               "coulomb": ("tsuji", "net", "offset")}
    result = outcome(put(base(scene), "contact", key, value))
    if value in choices[key]:
        assert isinstance(result, Scene) and getattr(result.dem.model, key) == value
    else:
        assert_names(result, f"contact.{key}")
        assert "choose one of" in str(result)


# --- contradictory settings ------------------------------------------------------------------

@FAST
@given(st.sampled_from(BUILTINS), st.floats(1e-6, 1.0), st.integers(1, 1000))
def test_dt_together_with_steps_per_period(scene, fraction, steps):
    data = base(scene)
    dt = data["run"]["frame_interval"] * fraction  # a valid dt: only the contradiction is wrong
    put(put(data, "run", "dt", dt), "dem", "steps_per_period", steps)
    result = outcome(data)
    assert isinstance(result, SceneError)
    assert re.search(r"\brun\.dt\b.*\bdem\.steps_per_period\b", str(result)), result


@FAST
@given(st.sampled_from(BUILTINS), st.floats(1e-6, 1.0))
def test_dt_alone_is_a_fixed_timestep(scene, fraction):
    data = base(scene)
    get_in(data, "dem").pop("steps_per_period", None)
    dt = data["run"]["frame_interval"] * fraction
    result = outcome(put(data, "run", "dt", dt))
    assert isinstance(result, Scene) and result.run.dt == dt, result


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
@given(st.sampled_from(BUILTINS), st.floats(1.001, 1e3), st.floats(0.0, 1e3))
def test_a_jet_wider_than_the_box(scene, factor, velocity):
    data = base_for(scene, "gas")
    ly = data["box"]["ly"]
    put(put(data, "gas.inlet", "jet_width", ly * factor), "gas.inlet", "jet_velocity", velocity)
    result = outcome(data)
    assert_names(result, "gas.inlet.jet_width")
    assert str(result).startswith("[gas] Inlet.jet_width = ") and "must not exceed Ly" in str(result)
    del data["gas"]["inlet"]["jet_velocity"]  # no jet: the width is unused
    assert isinstance(outcome(data), Scene)


@FAST
@given(st.sampled_from(GAS_BUILTINS), st.sampled_from(["lx", "ly", "lz"]), st.floats(0.01, 0.99))
def test_a_box_of_a_fraction_of_a_gas_cell(scene, axis, fraction):
    data = base(scene)
    cell = data["gas"].get("cell_size", GasConfig.cell_size)
    data["box"][axis] = (round(data["box"][axis] / cell) + 3 + fraction) * cell
    result = outcome(data)
    assert_names(result, f"box.{axis}")
    assert "gas.cell_size" in str(result)


@FAST
@given(st.sampled_from(BUILTINS), st.sampled_from([{}, {"cell_size": 0.09e-3}, {"cell_size": 0.12e-3},
                                                   {"inlet": {}}, {"periodic_x": True}]),
       st.booleans())
def test_a_gas_table_switches_the_gas_on(scene, gas, drop):
    """A scene has a gas phase exactly when it has [gas]; its cells tile the box or the error
    names the box's axis and the cell size."""
    data = base(scene)
    if drop:
        data.pop("gas", None)
        result = outcome(data)
        assert isinstance(result, Scene) and result.gas is None
        return
    data["gas"] = copy.deepcopy(gas)
    result = outcome(data)
    if isinstance(result, SceneError):
        assert re.match(r"box\.l[xyz] = .*: must be a whole number of gas cells \(gas.cell_size", str(result))
        return
    cell = gas.get("cell_size", GasConfig.cell_size)
    assert result.gas is not None and result.gas.cell_size == cell
    assert result.gas.lengths == pytest.approx(result.dem.box, rel=1e-9)
    assert result.gas.periodic_x == gas.get("periodic_x", False)  # free-slip x faces by default
    assert_round_trips(result)


@FAST
@given(st.sampled_from(BUILTINS), st.floats(1.0, 1e6))
def test_more_particles_than_fit(scene, factor):
    s = scene_from_dict(base(scene))
    lx, ly, lz = s.dem.box
    fit = 0.64 * lx * ly * lz / s.particles.mean_volume()  # random close packing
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


# --- the inlet's ramp: two arrays ------------------------------------------------------------

_times = st.floats(-1e6, 1e6)
_speeds = st.floats(0.0, 4.0)  # >= 0 (Inlet), and below 20 terminal velocities (Scene)


@FAST
@given(st.sampled_from(BUILTINS), st.lists(_times, unique=True, max_size=6).map(sorted),
       st.data())
def test_an_increasing_ramp_loads(scene, times, data):
    velocities = data.draw(st.lists(_speeds, min_size=len(times), max_size=len(times)))
    doc = base_for(scene, "gas")
    get_in(doc, "gas").pop("inlet", None)
    put(put(doc, "gas.inlet", "ramp_times", times), "gas.inlet", "ramp_velocities", velocities)
    result = outcome(doc)
    assert isinstance(result, Scene), result
    assert result.gas.inlet.ramp_times == tuple(times)
    assert result.gas.inlet.ramp_velocities == tuple(velocities)
    assert_round_trips(result)


@FAST
@given(st.sampled_from(BUILTINS), st.lists(_times, min_size=2, max_size=6).filter(
    lambda t: any(b <= a for a, b in itertools.pairwise(t))))
@example("demo", [0.0, 0.0])
@example("demo", [0.0, -0.0])
@example("demo", [1.0, 0.5, 2.0])
def test_ramp_times_that_do_not_increase_are_named(scene, times):
    doc = base_for(scene, "gas")
    put(put(doc, "gas.inlet", "ramp_times", times), "gas.inlet", "ramp_velocities", [0.01] * len(times))
    result = outcome(doc)
    assert_names(result, "gas.inlet.ramp_times")
    assert "must increase strictly" in str(result)


@FAST
@given(st.sampled_from(BUILTINS), st.integers(0, 6), st.integers(0, 6))
def test_ramp_arrays_of_unequal_lengths_are_named(scene, n_times, n_velocities):
    doc = base_for(scene, "gas")
    get_in(doc, "gas").pop("inlet", None)
    put(put(doc, "gas.inlet", "ramp_times", [float(k) for k in range(n_times)]), "gas.inlet",
        "ramp_velocities", [0.01] * n_velocities)
    result = outcome(doc)
    if n_times == n_velocities:
        assert isinstance(result, Scene), result
        return
    assert_names(result, "gas.inlet.ramp_velocities")
    assert "needs one velocity per ramp time" in str(result)


# --- a bed from a checkpoint: `initial` -------------------------------------------------------

def _is_file(path):
    try:
        return os.path.isfile(path)
    except (OSError, ValueError):
        return False


@FAST
@given(st.sampled_from(BUILTINS), st.one_of(
    st.just("bed.h5"), st.just("./bed.h5"), st.just(""), st.just("."), st.just("bed.h5/"),
    st.text(max_size=30),  # <= 120 bytes: within a file name's 255 (longer: a defect, test_scenes)
    st.text(max_size=20).map(lambda s: f"../{s}")), st.booleans())
def test_initial_is_a_file_beside_the_scene_or_named(checkpoints, scene, initial, particles):
    data = base(scene)
    data["initial"] = initial
    if not particles:
        del data["particles"]  # optional with `initial`
    result = outcome(data, folder=checkpoints)
    if _is_file(checkpoints / initial):
        assert isinstance(result, Scene), result
        assert result.initial == str(checkpoints / initial)
        assert (result.particles is None) == (not particles)
        assert_round_trips(result)
    else:
        assert isinstance(result, SceneError) and str(result).startswith("initial = "), result
        assert "no such checkpoint file" in str(result)


# --- whole scenes: rescaled, or random -------------------------------------------------------

@FAST
@given(st.sampled_from(BUILTINS), st.integers(-320, 307), st.booleans())
@example("settle", -110, False)  # the box's volume underflows to 0
@example("settle", 110, False)  # the particles' volume overflows
@example("settle", 110, True)  # ... in the monodisperse branch too
@example("jet", -4, False)  # the smallest grains: 4.76 nm, with a gas grid and a jet
def test_a_rescaled_scene_is_accepted_or_named(scene, exponent, monodisperse):
    """All lengths × 10**exponent: every ratio a rule compares stays, magnitudes become extreme.
    Grains of 1 nm to 1 m load; beyond, the error names the diameter."""
    data = full(scene)
    dem = data["dem"]
    dem["list_skin"] = candidate_skin(dem["skin"], dem.get("list_skin"))  # its default is no ratio
    if monodisperse:
        data["particles"]["sd_diameter"] = 0.0
    for table, key in LENGTHS:
        holder = get_in(data, table)
        if key in holder:  # a scene without [gas] has no cell size
            holder[key] *= 10.0**exponent
    inlet = data.get("gas", {}).get("inlet", {})
    for key in ("velocity", "jet_velocity"):  # below the terminal velocity, ∝ d² for grains
        if key in inlet:
            inlet[key] *= 10.0 ** (2 * min(exponent, 0))
    result = outcome(data)
    p = data["particles"]
    if 1e-9 <= p["min_diameter"] and p["max_diameter"] <= 1.0:
        assert isinstance(result, Scene), result
        assert (result.gas is None) == (scene not in GAS_BUILTINS)
        assert_round_trips(result)
    else:
        assert_names(result, "particles.min_diameter" if exponent < 0 else "particles.max_diameter")


def field_values(table, key):
    """Plausible and implausible values for one field, as a random scene would hold them."""
    kind = SCHEMA[table][key]
    seen = [get_in(d, table)[key] for d in FULL.values() if get_in(d, table).get(key) is not None]
    near = st.sampled_from(seen).map(copy.deepcopy) if seen else SCALARS[kind]
    if kind in (int, float):
        scaled = st.tuples(near, st.sampled_from([-1, 0, 1e-300, 1e-3, 0.5, 0.99, 1, 1.01, 2, 1e3, 1e300]))
        near = st.one_of(near, scaled.map(lambda vf: kind(vf[0] * vf[1]) if kind is float
                                          else int(vf[0] * vf[1])))
    return st.one_of(near, near, SCALARS[kind], TOML_VALUES)


FIELD_VALUES = {(table, key): field_values(table, key) for table, key in KEYS}
SCENE_NAMES = st.one_of(st.sampled_from(BUILTINS), st.from_regex(r"[A-Za-z0-9][\w.-]{0,8}", fullmatch=True),
                        TOML_VALUES)
INITIALS = st.one_of(st.just("bed.h5"), _text, TOML_VALUES)  # bed.h5: beside the scene


KEEP, CHANGE, DROP = "keep", "change", "drop"
FIELD_ACTION = st.sampled_from([KEEP] * 6 + [CHANGE] * 3 + [DROP])
TABLE_ACTION = st.sampled_from([KEEP] * 9 + [DROP])
RARELY = st.sampled_from([False] * 9 + [True])


@st.composite
def scene_documents(draw):
    """A built-in scene, every key written out, randomly edited: values kept, changed (to
    plausible or implausible values) or dropped, tables dropped or (now and then, [gas] among
    them) added, an `initial` given, now and then an unknown key."""
    doc = full(draw(st.sampled_from(BUILTINS)))
    for key, values in (("name", SCENE_NAMES), ("description", st.one_of(_text, TOML_VALUES))):
        action = draw(FIELD_ACTION)
        if action == DROP:
            del doc[key]
        elif action == CHANGE:
            doc[key] = draw(values)
    if draw(RARELY):
        doc["initial"] = draw(INITIALS)
    for table, fields in SCHEMA.items():
        parent, _, leaf = table.rpartition(".")
        holder = doc.get(parent) if parent else doc
        if not isinstance(holder, dict) or (leaf not in holder and not draw(RARELY)):
            continue  # an absent table mostly stays absent: [gas] switches the gas phase on
        if draw(TABLE_ACTION) == DROP:
            holder.pop(leaf, None)
            continue
        entries = holder.setdefault(leaf, {})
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
def test_a_random_scene_document_is_a_scene_or_one_scene_error(checkpoints, doc):
    result = outcome(doc, name="random", folder=checkpoints)
    if isinstance(result, Scene):
        assert_round_trips(result)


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
    folder = tmp_path_factory.mktemp("scenes")
    (folder / "bed.h5").write_bytes(b"not read by the loader")  # an `initial` beside the scene
    return folder / "random_scene.toml"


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
