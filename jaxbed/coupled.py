"""Gas and particles, two-way coupled (docs/model.md §8, §9): one gas step per Δt_f, with the DEM
sub-steps of that interval inside it and the gas fields frozen during them.

A coupled step, in order:
1. the gas step sees the particles where they are: ε from their volumes, the drag coefficients
   and the particles' momentum sources from their velocities (`jaxbed.gas`, §9);
2. the new gas state's force on each particle, F = γ (u(x_p) − v) + F_p with γ = β V_p/(1 − ε),
   F_p = −V_p ∇P(x_p) (§8), is frozen at the particles' positions as a `dem.ExternalForce`: γ, u
   and F_p are held over the Δt_f/Δt sub-steps, v is the particle's own velocity at each
   sub-step (so the drag relaxes as the particle responds). Particles move a few µm in Δt_f
   against a cell of 180 µm, which is what freezing the fields (§9 'Coupling') neglects;
3. the particles take n_sub = Δt_f/Δt DEM steps.

`make_coupled_step` is the pure, scan-able form (jit, vmap and grad act on it);
`jaxbed.run.run(..., gas=...)` drives the same update in compiled chunks with the host checks.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from jaxbed import dem
from jaxbed.gas import GasConfig, GasState, coupling, grid, solver
from jaxbed.integrate import Bodies


def particle_volumes(radius):
    """Sphere volumes V_p = (4/3) π r³ (m³)."""
    return (4.0 / 3.0) * math.pi * radius**3


def external_force(gas: GasConfig, gas_state: GasState, bodies: Bodies) -> dem.ExternalForce:
    """The frozen gas force on `bodies` (§8): γ, u(x_p) and −V_p ∇P(x_p) of `gas_state`."""
    f = coupling.particle_forces(gas, gas_state, bodies.position, bodies.velocity,
                                 particle_volumes(bodies.radius), 2.0 * bodies.radius)
    return dem.ExternalForce(f.coefficient, f.gas_velocity, f.pressure)


def make_gas_update(gas: GasConfig):
    """update(gas_state, bodies) -> (gas_state, ExternalForce, GasInfo): stages 1–2 above."""
    gas_step = solver.make_gas_step(gas)

    def update(gas_state: GasState, bodies: Bodies):
        volumes = particle_volumes(bodies.radius)
        gas_state, info = gas_step(gas_state, bodies.position, bodies.velocity, volumes,
                                   2.0 * bodies.radius)
        return gas_state, external_force(gas, gas_state, bodies), info

    return update


def initial_gas_state(gas: GasConfig, state: dem.ParticleState) -> GasState:
    """Gas at rest, hydrostatic, with ε of the particles of `state` (§9)."""
    b = state.bodies
    return solver.initial_state(gas, b.position, particle_volumes(b.radius), state.time)


def sub_steps(gas: GasConfig, dt: float) -> int:
    """Particle steps per gas step for a particle Δt of at most `dt` (s)."""
    return max(1, math.ceil(gas.dt / dt - 1e-9))


def check_domain(config: dem.DEMConfig, gas: GasConfig) -> None:
    """The gas grid must tile the particles' box exactly (§1, §9)."""
    if not all(math.isclose(a, b, rel_tol=1e-9) for a, b in zip(config.box, gas.lengths)):
        raise ValueError(f"the gas grid {gas.shape} × {gas.cell_size} m spans {gas.lengths} m, "
                         f"but the particles' box is {config.box} m: they must be the same")


def make_coupled_step(config: dem.DEMConfig, gas: GasConfig, fns, n_sub: int):
    """step(state, gas_state, material, wall_material=None) -> (state, gas_state, GasInfo): one
    gas step of Δt_f and `n_sub` DEM steps of `state.dt` (= Δt_f/n_sub; a `lax.scan`)."""
    check_domain(config, gas)
    update = make_gas_update(gas)
    dem_step = dem.make_dem_step(config, fns)

    def step(state: dem.ParticleState, gas_state: GasState, material, wall_material=None):
        gas_state, external, info = update(gas_state, state.bodies)

        def body(s, _):
            return dem_step(s, material, wall_material, external)[0], None

        state = jax.lax.scan(body, state, None, length=n_sub)[0]
        return state, gas_state, info

    return step


def pressure_drop(gas: GasConfig, gas_state: GasState, bodies: Bodies,
                  external: dem.ExternalForce):
    """P at the inlet minus P at the outlet (Pa, §10), means over the faces; the outlet holds
    P = 0 (§9). The inlet faces' velocity is set, so the gas between them and the lowest cell
    centres has no momentum equation of its own: the gas forces on the particles there, which
    the deposition hands to those faces (`coupling`), are carried by the inlet. Its pressure is
    therefore the lowest cells' P plus that load per unit area — the half-cell momentum
    balance, which makes the pressure drop of a fluidized bed its weight over the
    cross-section (the test)."""
    st = coupling.stencils(gas, bodies.position)
    load = coupling.deposit(gas, st.faces.z, external.at(bodies.velocity)[:, 2], 2)[:, :, 0]
    area = gas.lengths[0] * gas.lengths[1]
    return jnp.mean(gas_state.pressure[:, :, 0]) + jnp.sum(load) / area


def cell_velocity(gas: GasConfig, velocity) -> jnp.ndarray:
    """The face velocities averaged to the cell centres, (nx, ny, nz, 3) (m/s)."""
    return jnp.stack([grid.faces_to_cells_mean(v, k, grid.is_periodic(gas, k))
                      for k, v in enumerate(velocity)], axis=-1)


def grid_fields(gas: GasConfig, gas_state: GasState) -> dict:
    """The gas fields of a record frame (`io.Recorder.write_frame`'s `grid`)."""
    return dict(origin=(0.0, 0.0, 0.0), spacing=gas.cell_size, gas_fraction=gas_state.eps,
                pressure=gas_state.pressure,
                gas_velocity=cell_velocity(gas, gas_state.velocity))
