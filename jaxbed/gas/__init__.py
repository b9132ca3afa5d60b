"""The gas phase (docs/model.md §8, §9): MAC grid and boundary conditions, particle–grid coupling,
drag laws, and the pressure-projection gas step.

    config = GasConfig()                                     # Table 1 box, 2×20×50 cells
    state = initial_state(config, positions, volumes)
    step = make_gas_step(config)
    state, info = step(state, positions, velocities, volumes, diameters)
    forces = particle_forces(config, state, positions, velocities, volumes, diameters)
"""

from jaxbed.gas import coupling, drag, grid, solver
from jaxbed.gas.coupling import GasForces, particle_forces
from jaxbed.gas.grid import Faces, GasConfig, GasState, Inlet
from jaxbed.gas.solver import GasInfo, initial_state, make_gas_step

__all__ = ["Faces", "GasConfig", "GasForces", "GasInfo", "GasState", "Inlet", "coupling", "drag",
           "grid", "initial_state", "make_gas_step", "particle_forces", "solver"]
