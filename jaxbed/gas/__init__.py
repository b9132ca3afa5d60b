"""The gas phase (docs/model.md §8, §9): MAC grid and boundary conditions, particle–grid coupling,
drag laws, and the pressure-projection gas step.

    config = GasConfig()                                     # Table 1 box, 2×20×50 cells
    state = initial_state(config, positions, volumes)
    step = make_gas_step(config)
    state, info = step(state, positions, velocities, volumes, diameters)
    forces = particle_forces(config, state, positions, velocities, volumes, diameters)

Gravity, g along −z (m/s²), is an argument of `initial_state` and `make_gas_step`
(`gravity=`, default `jaxbed.materials.GRAVITY` = 9.81); a coupled model gives its gas the
particles' `DEMConfig.gravity`, so the two fall alike.

`GasConfig` and `Inlet` live with the scene's other records in `jaxbed.config`. The names below
are imported when first used, so that a scene's checks (the drag laws' terminal velocity) import
no JAX.
"""

import importlib as _importlib

_MODULES = ("coupling", "drag", "grid", "kernels", "solver")
_PUBLIC = {"GasConfig": "jaxbed.config", "Inlet": "jaxbed.config",
           "Faces": "jaxbed.gas.grid", "GasState": "jaxbed.gas.grid",
           "GasForces": "jaxbed.gas.coupling", "particle_forces": "jaxbed.gas.coupling",
           "GasInfo": "jaxbed.gas.solver", "initial_state": "jaxbed.gas.solver",
           "make_gas_step": "jaxbed.gas.solver"}
__all__ = sorted({*_PUBLIC, *_MODULES})


def __getattr__(name: str):
    if name in _MODULES:
        value = _importlib.import_module(f"jaxbed.gas.{name}")
    elif name in _PUBLIC:
        value = getattr(_importlib.import_module(_PUBLIC[name]), name)
    else:
        raise AttributeError(f"module 'jaxbed.gas' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return list(__all__)
