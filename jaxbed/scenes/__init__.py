"""Scenes: a whole simulation set-up (material, particles, box, switches, run, gas), from TOML.

A scene file has the top-level keys `name`, `description` and the tables [material],
[particles], [box], [physics], [run], [gas]; SI units throughout. Built-in scenes are the
*.toml files beside this module; `load_scene` also reads any TOML path. Every value is checked
on load: an unknown key, a wrong type or an out-of-range value raises `SceneError` (a ValueError)
naming the key and the rule. The material is a `jaxbed.Material`, so its own validation applies.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import typing
import warnings
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from jaxbed.contact import ContactModel, adhesion, tangential
from jaxbed.materials import Material
from jaxbed.neighbors import DEFAULT_SKIN, candidate_skin
from jaxbed.timestep import DEFAULT_STEPS_PER_PERIOD

RANDOM_CLOSE_PACKING = 0.64  # the densest random packing of spheres; a box needs more room
MIN_CELLS = 3  # jax-md uses its cell list only with >= 3 cells per axis (docs/facts.md)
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
    mean_diameter: float = 60e-6
    sd_diameter: float = 6e-6
    min_diameter: float = 47.6e-6
    max_diameter: float = 72.4e-6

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
    """Domain lengths (§1), m: x thin and periodic, y between the side walls, z up."""

    lx: float
    ly: float
    lz: float

    def __post_init__(self):
        for axis in ("lx", "ly", "lz"):
            _check(f"box.{axis}", getattr(self, axis), getattr(self, axis) > 0, "must be > 0 m")


@dataclasses.dataclass(frozen=True)
class Physics:
    """Model switches: adhesion model (§4), friction (§5), walls, gravity (§1), gas phase (§8–§9)."""

    adhesion: str = "constant"
    friction: bool = True
    coulomb: str = "tsuji"
    walls: bool = True
    gravity: bool = True
    gas: bool = False

    def __post_init__(self):
        _check("physics.adhesion", self.adhesion, self.adhesion in adhesion.MODELS,
               f"choose one of {', '.join(adhesion.MODELS)}")
        _check("physics.coulomb", self.coulomb, self.coulomb in tangential.COULOMB_CONVENTIONS,
               f"choose one of {', '.join(tangential.COULOMB_CONVENTIONS)}")

    def contact_model(self) -> ContactModel:
        """The static contact model these switches select."""
        return ContactModel(adhesion=self.adhesion, friction=self.friction, coulomb=self.coulomb)


@dataclasses.dataclass(frozen=True)
class Run:
    """How long and how finely to run (s): the timestep is T/N_c of §7 unless `dt` is fixed."""

    t_end: float
    frame_interval: float
    steps_per_period: int | None = None  # N_c (§7); DEFAULT_STEPS_PER_PERIOD unless `dt` is given
    dt: float | None = None  # a fixed particle timestep instead of §7's
    skin: float = DEFAULT_SKIN  # pair and wall slots' skin, m (`jaxbed.neighbors`)
    list_skin: float | None = None  # cell-list candidates' skin, m; None: max(skin, 10 µm)
    seed: int = 0

    def __post_init__(self):
        _check("run.t_end", self.t_end, self.t_end > 0, "must be > 0 s")
        _check("run.frame_interval", self.frame_interval, 0 < self.frame_interval <= self.t_end,
               f"must lie in (0, t_end = {self.t_end}] s")
        if self.dt is not None and self.steps_per_period is not None:
            raise SceneError("run: give either dt (a fixed timestep) or steps_per_period "
                             "(the §7 adaptive one), not both")
        if self.dt is None and self.steps_per_period is None:
            object.__setattr__(self, "steps_per_period", DEFAULT_STEPS_PER_PERIOD)
        if self.dt is not None:
            _check("run.dt", self.dt, 0 < self.dt <= self.frame_interval,
                   f"must lie in (0, frame_interval = {self.frame_interval}] s")
        else:
            _check("run.steps_per_period", self.steps_per_period, self.steps_per_period >= 1,
                   "must be >= 1")
        _check("run.skin", self.skin, self.skin > 0, "must be > 0 m")
        if self.list_skin is not None:
            _check("run.list_skin", self.list_skin, self.list_skin >= self.skin,
                   f"must be >= run.skin = {self.skin} m")
        _check("run.seed", self.seed, self.seed >= 0, "must be >= 0")


@dataclasses.dataclass(frozen=True)
class Gas:
    """Gas properties and inlet (§1, §9), SI units. Used when `physics.gas` is on.

    The inlet superficial velocity rises linearly from 0 to `inlet_velocity` over `ramp_time`
    (0: constant); with `jet_width` > 0 the central `jet_width` of y blows at `jet_velocity` and
    the rest at `inlet_velocity`. `periodic_x`: the gas is periodic in x like the particles
    (default), or has free-slip x faces.
    """

    density: float = 0.7118  # ρ_f, kg/m³
    viscosity: float = 25.04e-6  # μ_g, Pa s
    cell_size: float = 0.18e-3  # h, m
    dt: float = 2e-4  # Δt_f, s
    inlet_velocity: float = 0.02  # U, m/s
    ramp_time: float = 0.0  # s
    jet_velocity: float = 0.0  # m/s
    jet_width: float = 0.0  # m
    periodic_x: bool = True

    def __post_init__(self):
        for key in ("density", "viscosity", "cell_size", "dt"):
            _check(f"gas.{key}", getattr(self, key), getattr(self, key) > 0, "must be > 0")
        for key in ("inlet_velocity", "ramp_time", "jet_velocity", "jet_width"):
            _check(f"gas.{key}", getattr(self, key), getattr(self, key) >= 0, "must be >= 0")
        _check("gas.jet_width", self.jet_width, self.jet_velocity == 0 or self.jet_width > 0,
               "must be > 0 when jet_velocity is given")


@dataclasses.dataclass(frozen=True)
class Scene:
    """A complete, validated simulation set-up; hashable, so a builder can close over it."""

    name: str
    description: str
    particles: Particles
    box: Box
    run: Run
    material: Material = Material()
    physics: Physics = Physics()
    gas: Gas = Gas()

    def __post_init__(self):
        _check("name", self.name, isinstance(self.name, str) and bool(_NAME.match(self.name)),
               "must be a file-name-safe word (letters, digits, '_', '-', '.')")
        p, b = self.particles, self.box
        cutoff = self.cutoff
        _check("box.lx", b.lx, b.lx >= 2 * cutoff,
               f"must be >= 2 × (max_diameter + list skin) = {2 * cutoff:.4g} m for the periodic "
               "minimum image")
        for axis in ("ly", "lz"):
            length = getattr(b, axis)
            _check(f"box.{axis}", length, length >= 2 * p.max_diameter,
                   f"must be >= 2 × max_diameter = {2 * p.max_diameter:.4g} m")
        fill = p.count * p.mean_volume() / (b.lx * b.ly * b.lz)
        _check("particles.count", p.count, fill <= RANDOM_CLOSE_PACKING,
               f"the particles would fill {fill:.2f} of the box, more than random close packing "
               f"({RANDOM_CLOSE_PACKING}): enlarge the box or lower the count")
        if self.physics.gas:
            self._check_gas()
        if min(b.lx, b.ly, b.lz) < MIN_CELLS * cutoff:
            warnings.warn(f"scene {self.name!r}: the box has fewer than {MIN_CELLS} neighbour cells "
                          f"of max_diameter + list skin = {cutoff:.4g} m along an axis, so jax-md "
                          "falls back to an all-pairs candidate list (docs/facts.md); reduce "
                          "run.list_skin",
                          stacklevel=2)

    def _check_gas(self):
        g, b = self.gas, self.box
        for axis in ("lx", "ly", "lz"):
            cells = getattr(b, axis) / g.cell_size
            whole = math.isfinite(cells) and abs(cells - round(cells)) < 1e-6 * cells
            _check(f"box.{axis}", getattr(b, axis), whole,
                   f"must be a whole number of gas cells (gas.cell_size = {g.cell_size} m)")
        _check("gas.jet_width", g.jet_width, g.jet_width <= b.ly, f"must be <= box.ly = {b.ly} m")

    @property
    def cutoff(self) -> float:
        """The cell list's cutoff: the largest contact distance plus the list skin (m)."""
        return self.particles.max_diameter + candidate_skin(self.run.skin, self.run.list_skin)

    def contact_model(self) -> ContactModel:
        return self.physics.contact_model()

    def as_dict(self) -> dict:
        """Nested plain dict in the TOML layout (for metadata; `scene_from_dict` inverts it)."""
        out = dataclasses.asdict(self)
        out["material"] = {k: v for k, v in out["material"].items() if v is not None}
        out["run"] = {k: v for k, v in out["run"].items() if v is not None}
        return out


_TABLES = {"particles": Particles, "box": Box, "run": Run, "material": Material,
           "physics": Physics, "gas": Gas}
_TOP_KEYS = ("name", "description", *_TABLES)


_KIND_WORDS = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}


def _convert(key: str, value: Any, hint: Any) -> Any:
    """Check one TOML value against a field's type hint; ints are accepted for floats."""
    kinds = [k for k in typing.get_args(hint) or (hint,) if k is not type(None)]
    kind = float if kinds[0] is Any else kinds[0]  # Material's fields (`Any`) are numbers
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


def _build_table(table: str, data: Any):
    cls = _TABLES[table]
    if not isinstance(data, dict):
        raise SceneError(f"[{table}] must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise SceneError(f"unknown key {table}.{unknown[0]}; [{table}] allows: {', '.join(fields)}")
    missing = [n for n, f in fields.items() if n not in data
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise SceneError(f"missing key {table}.{missing[0]} (required)")
    values = {k: _convert(f"{table}.{k}", v, hints[k]) for k, v in data.items()}
    try:
        return cls(**values)
    except SceneError:
        raise
    except ValueError as err:  # Material's own validation
        raise SceneError(f"[{table}] {err}") from None


def scene_from_dict(data: dict, name: str | None = None) -> Scene:
    """Build and validate a Scene from the TOML layout (`name` is used if data has none)."""
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise SceneError(f"unknown key {unknown[0]!r}; a scene allows: {', '.join(_TOP_KEYS)}")
    for table in ("particles", "box", "run"):
        if table not in data:
            raise SceneError(f"missing table [{table}] (required)")
    name = data.get("name", name)
    if name is None:
        raise SceneError("missing key 'name'")
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise SceneError(f"{key} = {value!r}: must be a string")
    tables = {t: _build_table(t, data[t]) for t in _TABLES if t in data}
    return Scene(name=name, description=description, **tables)


def _builtin_files() -> dict[str, Any]:
    folder = resources.files(__name__)
    return {f.name[:-5]: f for f in folder.iterdir() if f.name.endswith(".toml")}


def _parse(text: str, source: str, name: str) -> Scene:
    try:
        data = tomllib.loads(text)
    except (ValueError, RecursionError) as err:  # TOMLDecodeError, a huge integer, deep nesting
        raise SceneError(f"{source}: not valid TOML: {err}") from None
    try:
        return scene_from_dict(data, name=name)
    except SceneError as err:
        raise SceneError(f"{source}: {err}") from None


def load_scene(name_or_path: str | Path) -> Scene:
    """A built-in scene by name, or a scene TOML file by path (its name defaults to the stem)."""
    path = Path(name_or_path)
    try:
        is_file = path.is_file()
    except OSError:  # e.g. a name longer than the file system allows: no such file
        is_file = False
    if is_file:
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise SceneError(f"{path}: cannot read: {err}") from None
        return _parse(text, str(path), path.stem)
    builtins = _builtin_files()
    if isinstance(name_or_path, str) and name_or_path in builtins:
        return _parse(builtins[name_or_path].read_text(encoding="utf-8"), f"built-in scene {name_or_path!r}",
                      name_or_path)
    raise SceneError(f"unknown scene {str(name_or_path)!r}: no such file, and not a built-in "
                     f"({', '.join(sorted(builtins))})")


def list_scenes() -> dict[str, str]:
    """Built-in scene names and their descriptions."""
    return {name: load_scene(name).description for name in sorted(_builtin_files())}


__all__ = ["Box", "Gas", "Particles", "Physics", "Run", "Scene", "SceneError", "list_scenes",
           "load_scene", "scene_from_dict"]
