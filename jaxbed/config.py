"""The static records a scene fills: its contact sub-models, its particle phase and its gas
(docs/model.md §1, §5, §7, §9; docs/scenes.md). Each is a frozen, hashable dataclass that checks
its values on construction and is closed over at build time, so a term a scene leaves out is
never compiled. The module imports no JAX (`jaxbed.lazy`): a scene is read, checked and planned
without it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from jaxbed.contact import adhesion, normal, tangential
from jaxbed.gas import drag as drag_laws
from jaxbed.gas.kernels import KERNELS
from jaxbed.lazy import jnp
from jaxbed.materials import GRAVITY
from jaxbed.space import PERIODIC_X

# The paper's size distribution (Table 1, §1): a Gaussian truncated to [47.6, 72.4] µm.
DIAMETER_MEAN = 60e-6  # m
DIAMETER_SD = 6e-6  # m
DIAMETER_RANGE = (47.6e-6, 72.4e-6)  # m
# the random start of a bed too deep for the loose lattice fills this fraction of its height:
# far from jamming (≈ 0.62), so the packing converges in seconds and few spheres touch
# (`jaxbed.particles.initial_packing`)
RANDOM_START_FILL = 0.5
DEFAULT_SKIN = 2e-6  # m, of the pair and wall slots (`jaxbed.neighbors`); scenes scale it
DEFAULT_LIST_SKIN = 10e-6  # m, of the cell-list candidates (at least the slots' skin)
PRECISIONS = ("float64", "mixed")
STICK_SLIP = ("step", "located")  # `ContactModel.stick_slip`
DEFAULT_STEPS_PER_PERIOD = 50  # N_c of the bed (§7, the paper); two-body studies use more


def size_aware_skins(mean_diameter: float) -> tuple[float, float | None]:
    """The skins a scene takes without `dem.skin` (m): the pair slots' DEFAULT_SKIN per 60 µm of
    mean diameter, 1/30 of it, and the candidates' five of those, or None (the library's
    max(skin, DEFAULT_LIST_SKIN)) where that is no more: 2 µm and None (10 µm) for Table 1's
    powder, 33 and 167 µm for 1 mm beads."""
    skin = DEFAULT_SKIN * (mean_diameter / DIAMETER_MEAN)
    list_skin = skin * (DEFAULT_LIST_SKIN / DEFAULT_SKIN)
    return skin, (list_skin if list_skin > DEFAULT_LIST_SKIN else None)


def candidate_skin(skin: float, list_skin: float | None = None) -> float:
    """The candidates' skin (m): `list_skin`, or max(skin, DEFAULT_LIST_SKIN) when None."""
    return float(max(skin, DEFAULT_LIST_SKIN) if list_skin is None else list_skin)


@dataclasses.dataclass(frozen=True)
class ContactModel:
    """Static choice of sub-models (hashable; closed over at build time)."""

    # "constant" | "dmt" | "jkr" | "jkr_pull_off" (JKR held only to the pull-off force) | "none"
    adhesion: str = "constant"  # (§4)
    friction: bool = True  # tangential spring, Coulomb slip and torques (§5)
    coulomb: str = "tsuji"  # normal force in the slip limit: "tsuji" | "net" | "offset" (§5)
    # contact events resolved inside a step: forces swept over the kick window, dashpots at the
    # force time (§6); False: the point law at the half-step velocities (LAMMPS' scheme)
    swept: bool = True
    # "float64": the whole step in float64; "mixed": positions and the contact geometry
    # (separation, distance, n̂, δ) in float64, the contact law after it in float32 (§6)
    precision: str = "float64"
    # "hertz" (Hertz–Tsuji, the paper's) | "linear" (spring–dashpot, k_n = Material.stiffness)
    normal: str = "hertz"  # (§3)
    # "step": the Coulomb test at the force time only (§5); "located": the stick/slip events
    # located inside the step, the spring following the limit while it slips (§6 item 3)
    stick_slip: str = "step"

    def __post_init__(self):
        adhesion.get(self.adhesion)  # raise for an unknown name
        normal.get(self.normal)
        if self.normal != "hertz" and self.adhesion_model.breaks_at is not None:
            raise ValueError(f"adhesion={self.adhesion!r} is a normal law of its own (JKR, §4): "
                             f"it cannot be combined with normal={self.normal!r}; use "
                             "normal='hertz', or adhesion 'constant', 'dmt' or 'none'")
        tangential.coulomb(self.coulomb)
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision={self.precision!r}: choose one of {PRECISIONS}")
        if self.stick_slip not in STICK_SLIP:
            raise ValueError(f"stick_slip={self.stick_slip!r}: choose one of {STICK_SLIP}")
        if self.stick_slip == "located" and self.adhesion_model.breaks_at is not None:
            raise ValueError(f"stick_slip='located' needs an elastic normal law: adhesion="
                             f"{self.adhesion!r} (JKR, §4) is not supported; use 'step'")

    @property
    def adhesion_model(self) -> adhesion.Adhesion:
        """The adhesion sub-model: its force, range and pull-off force (§4)."""
        return adhesion.get(self.adhesion)

    @property
    def normal_law(self) -> normal.NormalLaw:
        """The normal law: its k and α, forces, energy, §7 spring and tangential spring (§3)."""
        return normal.get(self.normal)

    @property
    def coulomb_model(self) -> tangential.Coulomb:
        """The Coulomb convention: the normal force the slip limit takes (§5)."""
        return tangential.coulomb(self.coulomb)

    @property
    def law_dtype(self):
        """The dtype the contact law runs in: float32 for "mixed", else None (the state's)."""
        return jnp.float32 if self.precision == "mixed" else None

    @property
    def keeps_springs(self) -> bool:
        """Whether contacts carry a tangential spring from step to step (§5)."""
        return self.friction


@dataclasses.dataclass(frozen=True)
class DEMConfig:
    """Static description of a particle scene (hashable; SI units; defaults: docs/model.md §1, §7).

    box: (Lx, Ly, Lz); periodic: per axis, periodic or bounded (default: periodic in x, the
    paper's); with `walls`, a wall on each face of every bounded axis.
    gravity: g along −z (m/s²), of the particles and of a coupled model's gas; 0 leaves the
    particles' term out.
    skin: that of the pair and wall slots the forces run over (m); list_skin: that of the
    cell-list candidates they are rebuilt from (m, >= skin; None: max(skin, 10 µm)); see
    `jaxbed.neighbors`. capacity_factor: list buffers hold occupancy × this (+ 2 √occupancy for
    counts: `neighbors.headroom`).
    steps_per_period: N_c of §7; impact_speed: the largest relative speed expected before
    contacts exist (m/s; the paper's Δt corresponds to ≈ 10 m/s between mean-sized particles).
    min_steps_per_period: a contact resolved by fewer steps per equivalent-spring period is
    unstable: an error with a fixed Δt; the adaptive rule reruns the chunk with a smaller Δt
    already below max(min_steps_per_period, N_c/2) (`jaxbed.run`).
    max_overlap_ratio: δ/r* beyond which the run stops (interpenetration).
    all_pairs: accept jax-md's all-pairs list when the box is too small for a cell list.
    """

    box: tuple = (0.36e-3, 3.6e-3, 9e-3)
    model: ContactModel = ContactModel()
    walls: bool = True
    gravity: float = GRAVITY
    skin: float = DEFAULT_SKIN
    list_skin: float | None = None
    capacity_factor: float = 1.1
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD
    impact_speed: float = 1.0
    min_steps_per_period: float = 10.0
    max_overlap_ratio: float = 0.75
    all_pairs: bool = False
    periodic: tuple[bool, bool, bool] = PERIODIC_X

    def __post_init__(self):
        periodic = tuple(self.periodic)
        if len(periodic) != 3 or not all(isinstance(p, bool) for p in periodic):
            raise ValueError(f"DEMConfig.periodic = {self.periodic!r}: three booleans (x, y, z)")
        object.__setattr__(self, "periodic", periodic)
        if self.walls and all(periodic):
            raise ValueError("DEMConfig.walls = True, but every axis is periodic: no face to put "
                             "a wall on; set walls = False")
        box = tuple(float(x) for x in self.box)
        if len(box) != 3 or not all(x > 0 and math.isfinite(x) for x in box):
            raise ValueError(f"DEMConfig.box = {self.box!r}: three lengths > 0 (m)")
        object.__setattr__(self, "box", box)
        rules = {"gravity": (self.gravity >= 0, "must be >= 0 m/s² (it points along −z)"),
                 "skin": (self.skin >= 0, "must be >= 0 m"),
                 "capacity_factor": (self.capacity_factor >= 1, "must be >= 1"),
                 "steps_per_period": (self.steps_per_period > 0, "must be > 0"),
                 "impact_speed": (self.impact_speed > 0, "must be > 0 m/s"),
                 "min_steps_per_period": (self.min_steps_per_period > 0, "must be > 0"),
                 "max_overlap_ratio": (self.max_overlap_ratio > 0, "must be > 0")}
        if self.list_skin is not None:
            rules["list_skin"] = (self.list_skin >= self.skin, "must be >= skin")
        for name, (ok, rule) in rules.items():
            if not ok:
                raise ValueError(f"DEMConfig.{name} = {getattr(self, name)!r}: {rule}")


def _require(ok: bool, name: str, rule: str, value: Any) -> None:
    if not ok:
        raise ValueError(f"{name} = {value!r}: {rule}")


@dataclasses.dataclass(frozen=True)
class Inlet:
    """Inlet at z = 0 (§9): superficial velocity `velocity` (m/s) everywhere, or U(t) given by
    `ramp_times` (s) and `ramp_velocities` (m/s), linear in between and held at the ends; with
    `jet_velocity` set, the middle `jet_width` (m) of y blows at that superficial speed and the
    rest at U (the background). Gas enters each inlet cell at u_z = U/ε."""

    velocity: float = 0.02
    jet_velocity: float | None = None
    jet_width: float = 0.9e-3
    ramp_times: tuple[float, ...] = ()
    ramp_velocities: tuple[float, ...] = ()

    def __post_init__(self):
        _require(math.isfinite(self.velocity) and self.velocity >= 0, "Inlet.velocity",
                 "must be finite and >= 0 (m/s; gas flows in)", self.velocity)
        _require(self.jet_velocity is None or (math.isfinite(self.jet_velocity)
                                               and self.jet_velocity >= 0),
                 "Inlet.jet_velocity", "must be finite and >= 0 (m/s), or None", self.jet_velocity)
        _require(self.jet_width > 0, "Inlet.jet_width", "must be > 0 m", self.jet_width)
        _require(len(self.ramp_times) == len(self.ramp_velocities), "Inlet.ramp_velocities",
                 "needs one velocity per ramp time", self.ramp_velocities)
        _require(all(b > a for a, b in zip(self.ramp_times, self.ramp_times[1:])),
                 "Inlet.ramp_times", "must increase strictly", self.ramp_times)
        _require(all(math.isfinite(v) and v >= 0 for v in self.ramp_velocities),
                 "Inlet.ramp_velocities", "must be finite and >= 0 (m/s)", self.ramp_velocities)

    def check_dynamic(self) -> None:
        """Refuse a dynamic U (`Materials.inlet_velocity`) for a ramped inlet: it replaces the
        constant `velocity`, and which of a ramp's points would one value move?"""
        if self.ramp_times:
            raise ValueError("a dynamic inlet velocity (Materials.inlet_velocity) replaces the "
                             f"constant Inlet.velocity; this inlet is ramped (ramp_times = "
                             f"{self.ramp_times}): give the ramp in the scene, or no ramp")

    def background(self, time):
        """U(t), the superficial velocity outside the jet (m/s)."""
        if not self.ramp_times:
            return jnp.full(jnp.shape(time), float(self.velocity))
        return jnp.interp(time, jnp.asarray(self.ramp_times), jnp.asarray(self.ramp_velocities))


@dataclasses.dataclass(frozen=True)
class GasConfig:
    """Static description of the gas phase (hashable). Defaults: the paper's Table 1 (§1).

    `drag`: "wen_yu" (§8 default) | "gidaspow" | "beetstra" | "syamlal_obrien". `kernel`: the
    particle–grid kernel, "cic" (trilinear cloud-in-cell) or "tsc" (quadratic B-spline over 3
    cells, smoother).
    `cell_size`: h, the side of cubic cells, or (h_x, h_y, h_z) for cells of three sides (m).
    `pressure_tol`: the continuity residual |∇·(εu) + ∂ε/∂t| the pressure solve reaches in every
    cell (1/s). `momentum_rtol`: relative residual of the implicit momentum predictor.
    Gravity is not a gas setting: the gas falls as the particles do, at `DEMConfig.gravity`
    (`jaxbed.gas.make_gas_step` and `initial_state` take it, 9.81 m/s² by default).
    """

    shape: tuple[int, int, int] = (2, 20, 50)
    cell_size: float | tuple[float, float, float] = 0.18e-3  # h (m)
    density: float = 0.7118  # ρ_f (kg/m³)
    viscosity: float = 25.04e-6  # μ_g (Pa s)
    dt: float = 2e-4  # Δt_f (s)
    inlet: Inlet = Inlet()
    periodic_x: bool = False
    eps_min: float = 0.25
    drag: str = "wen_yu"
    kernel: str = "cic"
    pressure_tol: float = 1e-6  # 1/s
    momentum_rtol: float = 1e-12
    max_iterations: int = 2000

    def __post_init__(self):
        _require(len(self.shape) == 3 and all(isinstance(n, int) and n >= 1 for n in self.shape),
                 "GasConfig.shape", "must be three positive integers (nx, ny, nz)", self.shape)
        _require(self.shape[2] >= 2, "GasConfig.shape", "needs nz >= 2", self.shape)
        if isinstance(self.cell_size, list):
            object.__setattr__(self, "cell_size", tuple(self.cell_size))
        sides = self.cell_size if isinstance(self.cell_size, tuple) else (self.cell_size,)
        _require(len(sides) in (1, 3) and all(isinstance(h, (int, float)) and math.isfinite(h)
                                              and h > 0 for h in sides),
                 "GasConfig.cell_size", "must be h > 0 or three sides (h_x, h_y, h_z) > 0 (m)",
                 self.cell_size)
        for name in ("density", "viscosity", "dt", "pressure_tol", "momentum_rtol"):
            value = getattr(self, name)
            _require(math.isfinite(value) and value > 0, f"GasConfig.{name}", "must be > 0", value)
        _require(0 < self.eps_min < 1, "GasConfig.eps_min", "must lie in (0, 1)", self.eps_min)
        _require(self.drag in drag_laws.LAWS, "GasConfig.drag", f"choose one of {drag_laws.LAWS}",
                 self.drag)
        _require(self.kernel in KERNELS, "GasConfig.kernel", f"choose one of {KERNELS}",
                 self.kernel)
        _require(self.max_iterations >= 1, "GasConfig.max_iterations", "must be >= 1",
                 self.max_iterations)
        if self.inlet.jet_velocity is not None:
            _require(self.inlet.jet_width <= self.lengths[1], "Inlet.jet_width",
                     f"must not exceed Ly = {self.lengths[1]} m", self.inlet.jet_width)

    @property
    def spacing(self) -> tuple[float, float, float]:
        """(h_x, h_y, h_z), the cells' sides (m)."""
        if isinstance(self.cell_size, tuple):
            return tuple(float(h) for h in self.cell_size)
        return (float(self.cell_size),) * 3

    @property
    def lengths(self) -> tuple[float, float, float]:
        """(Lx, Ly, Lz) in m."""
        return tuple(n * h for n, h in zip(self.shape, self.spacing))

    @property
    def cell_volume(self) -> float:
        if isinstance(self.cell_size, tuple):
            return math.prod(self.cell_size)
        return self.cell_size**3
