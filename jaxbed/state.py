"""The pytrees every compiled function takes: `State`, everything that evolves (particles and
gas), and `Materials`, the dynamic parameters (particle and wall material, the inlet velocity)
that jit, vmap and grad act on (docs/model.md §1, §9)."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from jaxbed.dem import ParticleState
from jaxbed.config import GasConfig
from jaxbed.gas.grid import GasState
from jaxbed.materials import Material


class Materials(NamedTuple):
    """The dynamic parameters of a bed: jit, vmap and grad act on their fields."""

    particle: Material
    wall: Material | None = None  # None: the walls are of the particles' material
    inlet_velocity: Any = None  # superficial inlet velocity U (m/s) in place of the scene's
    # constant `Inlet.velocity` (a jet keeps its own speed); None: the scene's inlet (§9)


def check_inlet_velocity(gas: GasConfig | None, u) -> None:
    """Refuse a dynamic inlet velocity `u` (`Materials.inlet_velocity`: a value, one per member,
    or None) the scene cannot take: without a gas, with a ramped inlet (§9), or not finite and
    >= 0 in every member."""
    if u is None:
        return
    if gas is None:
        raise ValueError("Materials.inlet_velocity is set, but the scene has no gas")
    gas.inlet.check_dynamic()
    values = np.asarray(u, dtype=float)
    if not np.all(np.isfinite(values) & (values >= 0)):
        raise ValueError(f"Materials.inlet_velocity = {u!r}: must be finite and >= 0 (m/s; gas "
                         "flows in)")


class State(NamedTuple):
    """Everything that evolves: the particles and, in a scene with gas, the gas."""

    particles: ParticleState
    gas: GasState | None = None

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.particles.time)
