"""Scenes: a whole simulation set-up, from TOML (docs/model.md §1; SI units throughout).

A scene file has the top-level keys `name`, `description` and, to start from a saved bed,
`initial` (a checkpoint, `jaxbed.model.save_state`; a path relative to the scene file), and
these tables, each filling the library's own configuration, so its defaults and rules are the
library's:
    [material]    `jaxbed.Material` (default: the paper's Table 1)
    [wall_material]  `jaxbed.Material` of the sphere–wall contacts (E and ν of the walls; e, μ,
                  Δγ, ε₀ of those contacts); each key not given takes [material]'s value
    [particles]   `Particles`: count and truncated-Gaussian diameters (optional with `initial`)
    [box]         lx, ly, lz: x thin, y the width, z up
    [contact]     `jaxbed.config.ContactModel`: adhesion, friction, coulomb, swept, precision,
                  normal, stick_slip
    [dem]         `jaxbed.config.DEMConfig`: walls, gravity (m/s² along −z, the particles'
                  and the gas's; 0: none), skin, list_skin (default: sized to the particles,
                  `config.size_aware_skins`),
                  steps_per_period, capacity_factor, impact_speed, periodic, ...
    [run]         `Run`: t_end, frame_interval, dt (a fixed particle Δt), seed, record_contacts
    [gas]         `jaxbed.config.GasConfig`: cell_size (h or [h_x, h_y, h_z]) or cells
                  ([nx, ny, nz]), density, viscosity, dt, periodic_x, drag, ...; a scene has a
                  gas phase exactly when it has this table; its cells tile the box
    [gas.inlet]   `jaxbed.config.Inlet`: velocity, jet_velocity, jet_width, ramp_times,
                  ramp_velocities
Built-in scenes are the *.toml files beside this module; `load_scene` also reads any TOML path.
Every value is checked on load: an unknown key, a wrong type, an out-of-range value or a
contradiction raises one `SceneError` (a ValueError) naming the key and the rule.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
import tomllib
import types
import typing
import warnings
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from jaxbed import config
from jaxbed.config import ContactModel, DEMConfig, GasConfig, Inlet, candidate_skin
from jaxbed.gas.drag import terminal_velocity
from jaxbed.materials import Material

RANDOM_CLOSE_PACKING = 0.64  # the densest random packing of spheres; a box needs more room
MIN_CELLS = 3  # jax-md uses its cell list only with >= 3 cells per axis (docs/facts.md)
# The fastest inlet a scene may ask for: this many terminal velocities of its largest particle
# (a bed blown far beyond it leaves the box within the first frames), and never beyond a
# tenth of the speed of sound in air at 20 °C (the gas is incompressible, §9).
MAX_INLET_OVER_TERMINAL = 20.0
MAX_GAS_SPEED = 34.0  # m/s
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class SceneError(ValueError):
    """A scene that cannot be loaded: unknown name, unreadable file, or an invalid value."""


def _check(key: str, value: Any, ok: bool, rule: str) -> None:
    if not ok:
        raise SceneError(f"{key} = {value!r}: {rule}")


@dataclasses.dataclass(frozen=True)
class Particles:
    """Particle count and the truncated-Gaussian diameter distribution (§1), diameters in m."""

    count: int
    mean_diameter: float = config.DIAMETER_MEAN
    sd_diameter: float = config.DIAMETER_SD
    min_diameter: float = config.DIAMETER_RANGE[0]
    max_diameter: float = config.DIAMETER_RANGE[1]

    def __post_init__(self):
        _check("particles.count", self.count, self.count >= 1, "must be >= 1")
        _check("particles.min_diameter", self.min_diameter, self.min_diameter > 0, "must be > 0 m")
        _check("particles.sd_diameter", self.sd_diameter, self.sd_diameter >= 0, "must be >= 0 m")
        _check("particles.max_diameter", self.max_diameter, self.max_diameter >= self.min_diameter,
               f"must be >= min_diameter = {self.min_diameter} m")
        _check("particles.mean_diameter", self.mean_diameter,
               self.min_diameter <= self.mean_diameter <= self.max_diameter,
               f"must lie in [min_diameter, max_diameter] = [{self.min_diameter}, {self.max_diameter}]")
        # Grains of a powder, with room to spare: far outside, the volumes (the particles' and
        # the box's) over- or underflow a float.
        _check("particles.min_diameter", self.min_diameter, self.min_diameter >= 1e-9,
               "must be >= 1e-9 m")
        _check("particles.max_diameter", self.max_diameter, self.max_diameter <= 1.0, "must be <= 1 m")
        # `mean_volume`'s 2001-point quadrature resolves a Gaussian this wide; a narrower one's
        # weights all underflow (0/0).
        narrowest = (self.max_diameter - self.min_diameter) / 1e5
        _check("particles.sd_diameter", self.sd_diameter,
               self.sd_diameter == 0 or self.sd_diameter >= narrowest,
               f"must be 0 (one diameter) or >= (max_diameter - min_diameter) / 1e5 = {narrowest:.3g} m")

    def mean_volume(self) -> float:
        """Mean sphere volume of the truncated Gaussian (m³), by quadrature."""
        if self.sd_diameter == 0 or self.min_diameter == self.max_diameter:
            return math.pi / 6.0 * self.mean_diameter**3
        d = np.linspace(self.min_diameter, self.max_diameter, 2001)
        w = np.exp(-0.5 * ((d - self.mean_diameter) / self.sd_diameter) ** 2)
        return float(math.pi / 6.0 * np.trapezoid(w * d**3, d) / np.trapezoid(w, d))


@dataclasses.dataclass(frozen=True)
class Box:
    """Domain lengths (§1), m: x thin, y the width, z up (each periodic or walled: dem.periodic)."""

    lx: float
    ly: float
    lz: float

    def __post_init__(self):
        for axis in ("lx", "ly", "lz"):
            _check(f"box.{axis}", getattr(self, axis), getattr(self, axis) > 0, "must be > 0 m")


@dataclasses.dataclass(frozen=True)
class Run:
    """How long to run and what to record (s); the particle Δt is §7's unless `dt` is fixed."""

    t_end: float
    frame_interval: float
    dt: float | None = None  # a fixed particle timestep instead of §7's
    seed: int = 0  # of the diameters and the packing
    record_contacts: bool = False  # every frame holds its contacts (`dem.contact_list`)

    def __post_init__(self):
        _check("run.t_end", self.t_end, self.t_end > 0, "must be > 0 s")
        _check("run.frame_interval", self.frame_interval, 0 < self.frame_interval <= self.t_end,
               f"must lie in (0, t_end = {self.t_end}] s")
        if self.dt is not None:
            _check("run.dt", self.dt, 0 < self.dt <= self.frame_interval,
                   f"must lie in (0, frame_interval = {self.frame_interval}] s")
        _check("run.seed", self.seed, self.seed >= 0, "must be >= 0")


@dataclasses.dataclass(frozen=True)
class Scene:
    """A complete, validated simulation set-up; hashable, so a builder can close over it.
    `dem` holds the box and the contact model; `gas` is None without a gas phase; `particles`
    is None only when the bed comes from the checkpoint `initial`."""

    name: str
    description: str
    run: Run
    dem: DEMConfig
    particles: Particles | None = None
    material: Material = Material()
    gas: GasConfig | None = None
    initial: str | None = None
    wall_material: Material | None = None  # None: the walls are of the particles' material
    # keys the loader derived, not given (e.g. "dem.skin" from the particle size): a change of
    # what they derive from derives them again (`with_settings`)
    derived: tuple = dataclasses.field(default=(), compare=False)

    def __post_init__(self):
        _check("name", self.name, isinstance(self.name, str) and bool(_NAME.match(self.name)),
               "must be a file-name-safe word (letters, digits, '_', '-', '.')")
        if self.particles is None and self.initial is None:
            raise SceneError("missing table [particles] (required without `initial`)")
        if self.wall_material is not None and not self.dem.walls:
            raise SceneError("[wall_material] is given, but dem.walls = false: a scene without "
                             "walls has no sphere–wall contacts")
        if self.dem.model.normal == "linear":
            for table, material in (("material", self.material),
                                    ("wall_material", self.wall_material)):
                _check(f"{table}.stiffness", None, material is None or
                       material.stiffness is not None,
                       "the linear normal law (contact.normal = 'linear') needs k_n (N/m)")
        lx, ly, lz = self.dem.box
        d_max = self.particles.max_diameter if self.particles else config.DIAMETER_RANGE[1]
        cutoff = d_max + candidate_skin(self.dem.skin, self.dem.list_skin)
        for axis, length, wrapped in zip(("lx", "ly", "lz"), self.dem.box, self.dem.periodic):
            if wrapped:
                _check(f"box.{axis}", length, length >= 2 * cutoff, "must be >= 2 × (max_diameter "
                       f"+ list skin) = {2 * cutoff:.4g} m for the periodic minimum image")
            else:
                _check(f"box.{axis}", length, length >= 2 * d_max,
                       f"must be >= 2 × max_diameter = {2 * d_max:.4g} m")
        if self.gas is not None:
            _check("dem.periodic", list(self.dem.periodic), not self.dem.periodic[2],
                   "z must be bounded with a gas: it enters at z = 0 and leaves at z = Lz")
            self._check_inlet(d_max)
        if self.particles is not None:
            fill = self.particles.count * self.particles.mean_volume() / (lx * ly * lz)
            limit, what = ((RANDOM_CLOSE_PACKING, "random close packing") if self.initial else
                           (config.RANDOM_START_FILL, "a new bed starts from "
                            "(`particles.initial_packing`)"))
            _check("particles.count", self.particles.count, fill <= limit,
                   f"the particles would fill {fill:.2f} of the box, more than {what} "
                   f"({limit}): enlarge the box or lower the count")
        if min(lx, ly, lz) < MIN_CELLS * cutoff:
            warnings.warn(f"scene {self.name!r}: the box has fewer than {MIN_CELLS} neighbour cells "
                          f"of max_diameter + list skin = {cutoff:.4g} m along an axis, so jax-md "
                          "falls back to an all-pairs candidate list (docs/facts.md); reduce "
                          "dem.list_skin", stacklevel=2)

    def _check_inlet(self, d_max: float) -> None:
        """Refuse inlet speeds that blow the bed out of the box or break the incompressible gas
        (`MAX_INLET_OVER_TERMINAL`, `MAX_GAS_SPEED`)."""
        bound, why = MAX_GAS_SPEED, "the gas is incompressible (below Ma = 0.1 in air)"
        if self.dem.gravity > 0 and self.material.density > self.gas.density:  # they settle
            v_t = terminal_velocity(d_max, self.material.density, self.gas.density,
                                    self.gas.viscosity, self.dem.gravity)
            if MAX_INLET_OVER_TERMINAL * v_t < bound:
                bound = MAX_INLET_OVER_TERMINAL * v_t
                why = (f"{MAX_INLET_OVER_TERMINAL:g} × the terminal velocity of the largest "
                       f"particle, v_t = {v_t:.3g} m/s (its max_diameter = {d_max:.3g} m, "
                       f"material.density = {self.material.density:.4g} kg/m³, gas.density, "
                       f"gas.viscosity, dem.gravity): a bed blown harder leaves the box")
        inlet = self.gas.inlet
        for key, speed in (("velocity", inlet.velocity), ("jet_velocity", inlet.jet_velocity),
                           ("ramp_velocities", max(inlet.ramp_velocities, default=None))):
            _check(f"gas.inlet.{key}", speed, speed is None or speed <= bound,
                   f"must be <= {bound:.3g} m/s, {why}")

    def record_path(self, out_dir) -> Path:
        """Where a run of this scene records into `out_dir` (`jaxbed.simulate.run_scene`)."""
        return Path(out_dir) / f"{self.name}.h5"

    def as_dict(self) -> dict:
        """Nested plain dict in the TOML layout (metadata; `scene_from_dict` inverts it)."""
        lx, ly, lz = self.dem.box
        out = {"name": self.name, "description": self.description, "initial": self.initial,
               "material": _fields(self.material), "particles": _fields(self.particles),
               "box": {"lx": lx, "ly": ly, "lz": lz}, "contact": _fields(self.dem.model),
               "dem": _fields(self.dem, _DERIVED["dem"] + (
                   ("steps_per_period",) if self.run.dt is not None else ())),
               "run": _fields(self.run), "wall_material": _fields(self.wall_material)}
        if self.gas is not None:
            out["gas"] = {**_fields(self.gas, _DERIVED["gas"]), "inlet": _fields(self.gas.inlet)}
        return {k: v for k, v in out.items() if v is not None}

    def as_recorded(self) -> dict:
        """`as_dict` as a checkpoint's or a restart's JSON metadata hold it (and read it back)."""
        return json.loads(json.dumps(self.as_dict()))


def _fields(obj, skip=()) -> dict | None:
    """A dataclass's fields as TOML values (no None; tuples as lists)."""
    if obj is None:
        return None
    values = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name not in skip}
    return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items() if v is not None}


# Fields of a table's dataclass that the scene sets itself, not the table.
_DERIVED = {"dem": ("box", "model"), "gas": ("shape", "inlet")}
_TABLES = {"material": Material, "wall_material": Material, "particles": Particles, "box": Box, "contact": ContactModel,
           "dem": DEMConfig, "run": Run, "gas": GasConfig, "gas.inlet": Inlet}
_TOP_KEYS = ("name", "description", "initial", "material", "wall_material", "particles", "box",
             "contact", "dem", "run", "gas")
_KIND_WORDS = {float: "a number", int: "an integer", bool: "true or false", str: "a string",
               tuple: "an array of numbers"}


def _convert(key: str, value: Any, hint: Any) -> Any:
    """Check one TOML value against a field's type hint; ints are accepted for floats."""
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)  # X | None
    kinds = [k for k in (typing.get_args(hint) if union else (hint,)) if k is not type(None)]
    kind = float if kinds[0] is Any else typing.get_origin(kinds[0]) or kinds[0]
    if kind is tuple:  # an array: of numbers (Inlet.ramp_times) or of 3 (DEMConfig.periodic)
        args = typing.get_args(kinds[0]) or (float, ...)
        fixed = Ellipsis not in args
        if not isinstance(value, list) or (fixed and len(value) != len(args)):
            words = (f"an array of {len(args)} × {_KIND_WORDS[args[0]]}" if fixed
                     else _KIND_WORDS[tuple])
            raise SceneError(f"{key} = {value!r}: must be {words}")
        kinds = args if fixed else (args[0],) * len(value)
        return tuple(_convert(f"{key}[{k}]", v, t) for k, (v, t) in enumerate(zip(value, kinds)))
    is_number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if is_number and isinstance(value, int) and not -2**63 <= value < 2**63:  # tomllib reads any size
        raise SceneError(f"{key} = <an integer of {value.bit_length()} bits>: must fit in 64 bits, "
                         "as TOML integers do")
    if kind is float and is_number:
        _check(key, value, math.isfinite(value), "must be finite")
        return float(value)
    if (kind is int and is_number and isinstance(value, int)) or (
            kind in (bool, str) and isinstance(value, kind)):
        return value
    raise SceneError(f"{key} = {value!r}: must be {_KIND_WORDS[kind]}")


@functools.cache
def _type_hints(cls) -> dict:
    """The field types of a table's dataclass (evaluated once: they are strings until then)."""
    return typing.get_type_hints(cls)


def _build_table(table: str, data: Any, taken: tuple = (), **derived):
    """The dataclass of `table` from its TOML values and the `derived` fields the scene sets;
    `taken`: the table's keys the caller has read already (named among those it allows)."""
    cls = _TABLES[table]
    if not isinstance(data, dict):
        raise SceneError(f"[{table}] must be a table, got {data!r}")
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in derived}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        allowed = ", ".join((*taken, *fields))
        raise SceneError(f"unknown key {table}.{unknown[0]}; [{table}] allows: {allowed}")
    missing = [n for n, f in fields.items() if n not in data
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise SceneError(f"missing key {table}.{missing[0]} (required)")
    values = {k: _convert(f"{table}.{k}", v, hints[k]) for k, v in data.items()}
    try:
        return cls(**values, **derived)
    except SceneError:
        raise
    except (ValueError, TypeError) as err:  # the dataclass's own validation
        raise SceneError(f"[{table}] {err}") from None


def _gas(data: Any, box: Box) -> GasConfig:
    """[gas] and [gas.inlet]: the cells tile the box."""
    if not isinstance(data, dict):
        raise SceneError(f"[gas] must be a table, got {data!r}")
    data = dict(data)
    inlet = _build_table("gas.inlet", data.pop("inlet", {}))
    shape, cell_size = _gas_cells(data, (box.lx, box.ly, box.lz))
    return _build_table("gas", data, ("cell_size", "cells"), shape=shape, cell_size=cell_size,
                        inlet=inlet)


def _gas_cells(data: dict, lengths) -> tuple[tuple[int, int, int], Any]:
    """The gas grid's shape and `GasConfig.cell_size`, taking `cells` or `cell_size` out of the
    [gas] keys `data`: `cells` = [nx, ny, nz] gives sides L/n, any box; `cell_size` = h (cubes)
    or [h_x, h_y, h_z] must tile the box with a whole number along each axis."""
    least = (1, 1, 2)
    if "cells" in data:
        if "cell_size" in data:
            raise SceneError("gas.cells and gas.cell_size: give the number of cells along each "
                             "axis or their size, not both")
        counts = _convert("gas.cells", data.pop("cells"), tuple[int, int, int])
        _check("gas.cells", list(counts), all(n >= m for n, m in zip(counts, least)),
               "must be at least [1, 1, 2]")
        return counts, tuple(length / n for length, n in zip(lengths, counts))
    given = data.pop("cell_size", GasConfig.cell_size)
    if isinstance(given, list):
        cell_size = _convert("gas.cell_size", given, tuple[float, float, float])
        sides, shown = cell_size, list(cell_size)
    else:
        cell_size = _convert("gas.cell_size", given, float)
        sides, shown = (cell_size,) * 3, cell_size
    _check("gas.cell_size", shown, all(h > 0 for h in sides), "must be > 0 m")
    shape = []
    for axis, length, h, fewest in zip(("lx", "ly", "lz"), lengths, sides, least):
        cells = length / h
        whole = math.isfinite(cells) and abs(cells - round(cells)) < 1e-6 * cells
        _check(f"box.{axis}", length, whole and round(cells) >= fewest,
               f"must be a whole number of gas cells (gas.cell_size = {shown} m), at least "
               f"{fewest}; or give gas.cells = [nx, ny, nz]")
        shape.append(int(round(cells)))
    return tuple(shape), cell_size


def _wall_material(data: Any, material: Material) -> Material:
    """[wall_material]: the keys it gives, the rest [material]'s."""
    if not isinstance(data, dict):
        raise SceneError(f"[wall_material] must be a table, got {data!r}")
    return _build_table("wall_material", {**_fields(material), **data})


def _required(data: dict, table: str) -> Any:
    if table not in data:
        raise SceneError(f"missing table [{table}] (required)")
    return data[table]


def _dem(data: dict, mean_diameter: float):
    """[box], [contact] and [dem] as (Box, DEMConfig, the [dem] keys derived); a fixed run.dt
    excludes an N_c; without a `skin`, the size-aware skins of particles of `mean_diameter`
    (`config.size_aware_skins`; the list skin only where it is not given)."""
    box = _build_table("box", _required(data, "box"))
    contact = _build_table("contact", data.get("contact", {}))
    dem = data.get("dem", {})
    if isinstance(dem, dict) and "steps_per_period" in dem and isinstance(
            data.get("run"), dict) and "dt" in data["run"]:
        raise SceneError("run.dt and dem.steps_per_period: give either a fixed timestep (run.dt) "
                         "or the §7 adaptive one's N_c (dem.steps_per_period), not both")
    derived = {}
    if isinstance(dem, dict) and "skin" not in dem:
        skin, list_skin = config.size_aware_skins(mean_diameter)
        derived = {"skin": skin, **({} if "list_skin" in dem or list_skin is None
                                    else {"list_skin": list_skin})}
    dem = _build_table("dem", {**dem, **derived} if derived else dem,
                       box=(box.lx, box.ly, box.lz), model=contact)
    return box, dem, tuple(f"dem.{key}" for key in derived)


def scene_from_dict(data: dict, name: str | None = None, folder: Path | None = None) -> Scene:
    """Build and validate a Scene from the TOML layout (`name` is used if data has none;
    `initial` is relative to `folder`, default the working directory)."""
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise SceneError(f"unknown key {unknown[0]!r}; a scene allows: {', '.join(_TOP_KEYS)}")
    name = data.get("name", name)
    if name is None:
        raise SceneError("missing key 'name'")
    description, initial = data.get("description", ""), data.get("initial")
    for key, value in (("name", name), ("description", description), ("initial", initial)):
        if value is not None and not isinstance(value, str):
            raise SceneError(f"{key} = {value!r}: must be a string")
    run = _build_table("run", _required(data, "run"))
    if initial is not None:
        initial = str((folder or Path.cwd()) / initial)
        _check("initial", initial, _is_file(Path(initial)), "no such checkpoint file")
    elif "particles" not in data:
        raise SceneError("missing table [particles] (required without `initial`)")
    particles = _build_table("particles", data["particles"]) if "particles" in data else None
    box, dem, derived = _dem(data, _mean_diameter(particles, initial))
    material = _build_table("material", data.get("material", {}))
    return Scene(
        name=name, description=description, run=run, dem=dem, initial=initial,
        particles=particles, material=material,
        wall_material=(_wall_material(data["wall_material"], material)
                       if "wall_material" in data else None),
        gas=_gas(data["gas"], box) if "gas" in data else None, derived=derived)


def _mean_diameter(particles: Particles | None, initial: str | None) -> float:
    """The particles' mean diameter, which sizes the skins: the table's, or that of the saved
    bed `initial`. A file that cannot be read as a checkpoint gives Table 1's (the skins only
    set how often lists are rebuilt; building the scene names the file's fault)."""
    if particles is not None:
        return particles.mean_diameter
    from jaxbed import io  # h5py only

    try:
        return 2.0 * float(np.mean(io.read_leaf(initial, ".particles.bodies.radius")))
    except (OSError, ValueError, KeyError):
        return config.DIAMETER_MEAN


def with_settings(scene: Scene, settings: dict, source: str = "set") -> Scene:
    """`scene` with values changed, each named by its dotted key (e.g. `material.friction`,
    `gas.inlet.velocity`, `initial`) as `jaxbed run --set` names them; validated as a file is."""
    if not settings:
        return scene
    data = scene.as_dict()
    for key in set(scene.derived) - set(settings):  # derived again from the new values
        table, _, leaf = key.rpartition(".")
        data.get(table, {}).pop(leaf, None)
    if "gas.cells" in settings:  # the number of cells replaces the scene's cell size
        data.get("gas", {}).pop("cell_size", None)
    for key, value in settings.items():
        path = key.split(".")
        table = data
        for part in path[:-1]:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise SceneError(f"{source}: {key}: {part} is not a table")
        table[path[-1]] = value
    try:
        return scene_from_dict(data)
    except SceneError as err:
        raise SceneError(f"{source}: {err}") from None


def _builtin_files() -> dict[str, Any]:
    folder = resources.files(__name__)
    return {f.name[:-5]: f for f in folder.iterdir() if f.name.endswith(".toml")}


def _parse(text: str, source: str, name: str, folder: Path | None = None) -> Scene:
    try:
        data = tomllib.loads(text)
    except (ValueError, RecursionError) as err:  # TOMLDecodeError, a huge integer, deep nesting
        raise SceneError(f"{source}: not valid TOML: {err}") from None
    try:
        return scene_from_dict(data, name=name, folder=folder)
    except SceneError as err:
        raise SceneError(f"{source}: {err}") from None


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except OSError:  # e.g. a name longer than the file system allows: no such file
        return False


def load_scene(name_or_path: str | Path) -> Scene:
    """A built-in scene by name, or a scene TOML file by path (its name defaults to the stem)."""
    path = Path(name_or_path)
    if _is_file(path):
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise SceneError(f"{path}: cannot read: {err}") from None
        return _parse(text, str(path), path.stem, path.parent)
    builtins = _builtin_files()
    if isinstance(name_or_path, str) and name_or_path in builtins:
        return _parse(builtins[name_or_path].read_text(encoding="utf-8"),
                      f"built-in scene {name_or_path!r}", name_or_path)
    raise SceneError(f"unknown scene {str(name_or_path)!r}: no such file, and not a built-in "
                     f"({', '.join(sorted(builtins))})")


# Scene keys added after runs were first recorded, each with the value the code ran as before
# it existed: a scene recorded without one ran with that value (docs/studies.md).
ADDED_LATER = {("contact", "swept"): False, ("contact", "precision"): "float64",
               ("contact", "normal"): "hertz", ("contact", "stick_slip"): "step",
               ("dem", "periodic"): [True, False, False]}


def upgraded(recorded: dict) -> dict:
    """`recorded`, a scene's `as_dict` as a file holds it, with the keys of `ADDED_LATER` it
    lacks at the values its run had."""
    data = json.loads(json.dumps(recorded))
    for (table, key), value in ADDED_LATER.items():
        if table in data:
            data[table].setdefault(key, value)
    return data


def same_setup(recorded: dict, scene: Scene, bed: bool = True) -> bool:
    """Whether `recorded`, a scene's `as_dict` as a checkpoint or a restart holds it, is the
    set-up of `scene`: the same values, `upgraded`, and the same bed (`initial`) unless `bed`
    is False."""
    here, then = scene.as_recorded(), upgraded(recorded)
    if not bed:
        here.pop("initial", None), then.pop("initial", None)
    return here == then


def list_scenes() -> dict[str, str]:
    """Built-in scene names and their descriptions."""
    return {name: load_scene(name).description for name in sorted(_builtin_files())}


__all__ = ["Box", "Particles", "Run", "Scene", "SceneError", "list_scenes", "load_scene",
           "same_setup", "scene_from_dict", "upgraded",
           "with_settings"]
