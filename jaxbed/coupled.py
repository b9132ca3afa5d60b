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
`make_coupled_steps` the forward loop of the driver's compiled chunks (`jaxbed.engine`); both
are built from the same stages.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxbed import dem
from jaxbed.config import DEMConfig, GasConfig
from jaxbed.gas import coupling, grid, solver
from jaxbed.gas.grid import GasState
from jaxbed.integrate import Bodies


def particle_volumes(radius):
    """Sphere volumes V_p = (4/3) π r³ (m³)."""
    return (4.0 / 3.0) * math.pi * radius**3


def external_force(gas: GasConfig, gas_state: GasState, bodies: Bodies) -> dem.ExternalForce:
    """The frozen gas force on `bodies` (§8): γ, u(x_p) and −V_p ∇P(x_p) of `gas_state`."""
    f = coupling.particle_forces(gas, gas_state, bodies.position, bodies.velocity,
                                 particle_volumes(bodies.radius), 2.0 * bodies.radius)
    return dem.ExternalForce(f.coefficient, f.gas_velocity, f.pressure)


def make_gas_update(gas: GasConfig, gravity: float):
    """update(gas_state, bodies, inlet_velocity=None) -> (gas_state, ExternalForce, GasInfo):
    stages 1–2 above, the gas under the particles' `gravity` (`DEMConfig.gravity`, m/s² along
    −z); `inlet_velocity`: a dynamic U (m/s) or None (`solver.make_gas_step`)."""
    gas_step = solver.make_gas_step(gas, gravity)

    def update(gas_state: GasState, bodies: Bodies, inlet_velocity=None):
        volumes = particle_volumes(bodies.radius)
        gas_state, info = gas_step(gas_state, bodies.position, bodies.velocity, volumes,
                                   2.0 * bodies.radius, inlet_velocity)
        return gas_state, external_force(gas, gas_state, bodies), info

    return update


def initial_gas_state(gas: GasConfig, state: dem.ParticleState, gravity: float) -> GasState:
    """Gas at rest, hydrostatic under the particles' `gravity` (`DEMConfig.gravity`, m/s²
    along −z), with ε of the particles of `state` (§9)."""
    b = state.bodies
    return solver.initial_state(gas, b.position, particle_volumes(b.radius), state.time,
                                gravity)


def sub_steps(gas: GasConfig, dt: float) -> int:
    """Particle steps per gas step for a particle Δt of at most `dt` (s)."""
    return max(1, math.ceil(gas.dt / dt - 1e-9))


def check_domain(config: DEMConfig, gas: GasConfig) -> None:
    """The gas grid must tile the particles' box exactly (§1, §9)."""
    if not all(math.isclose(a, b, rel_tol=1e-9) for a, b in zip(config.box, gas.lengths)):
        raise ValueError(f"the gas grid {gas.shape} × {gas.cell_size} m spans {gas.lengths} m, "
                         f"but the particles' box is {config.box} m: they must be the same")


class GasReport(NamedTuple):
    """What a run of coupled steps carried out of its gas steps."""

    converged: Any  # every gas step's solves reached their tolerances
    continuity: Any  # max |∇·(εu) + ∂ε/∂t| (1/s)
    courant: Any  # max |u| Δt_f / h
    iterations: Any  # most pressure CG iterations of a step
    pressure_drop: Any  # mean over the gas steps (Pa, §10)
    inlet_velocity: Any  # mean superficial inlet velocity over the gas steps (m/s)


def make_stages(config: DEMConfig, gas: GasConfig, particle_steps):
    """stages(state, gas_state, material, wall_material, n_sub, inlet_velocity) -> (state,
    gas_state, GasInfo, pressure drop, particle info): stages 1–3 above, the particles advanced
    by `particle_steps(state, material, wall_material, n_sub, external)`. The one place that
    orders a coupled step's stages: the steps below, and the failure path's replay
    (`Engine.coupled_probe`), are made from it."""
    check_domain(config, gas)
    update = make_gas_update(gas, config.gravity)

    def stages(state: dem.ParticleState, gas_state: GasState, material, wall_material, n_sub,
               inlet_velocity):
        gas_state, external, info = update(gas_state, state.bodies, inlet_velocity)
        drop = pressure_drop(gas, gas_state, state.bodies, external)
        state, particle_info = particle_steps(state, material, wall_material, n_sub, external)
        return state, gas_state, info, drop, particle_info

    return stages


def make_coupled_step(config: DEMConfig, gas: GasConfig, fns, n_sub: int,
                      block: int | None = None):
    """step(state, gas_state, material, wall_material=None, inlet_velocity=None) -> (state,
    gas_state, GasInfo): one gas step of Δt_f and `n_sub` DEM steps of `state.dt`
    (= Δt_f/n_sub; a `lax.scan`, so reverse-mode AD works). `inlet_velocity`: a dynamic U
    (m/s; AD differentiates through it) in place of the scene's constant one, or None.
    `block`: scan the sub-steps in blocks of `block`, each a `jax.checkpoint` (reverse mode
    then keeps the blocks' first states and one block's steps, not every sub-step)."""
    dem_step = dem.make_dem_step(config, fns)

    def scanned(state, material, wall_material, n, external):
        def steps(s, length):
            def body(s, _):
                return dem_step(s, material, wall_material, external)[0], None

            return jax.lax.scan(body, s, None, length=length)[0]

        if block is None or block >= n:
            return steps(state, n), None
        blocks, rest = divmod(n, block)
        one_block = jax.checkpoint(lambda s: steps(s, block))
        state = jax.lax.scan(lambda s, _: (one_block(s), None), state, None, length=blocks)[0]
        return (steps(state, rest) if rest else state), None

    stages = make_stages(config, gas, scanned)

    def step(state: dem.ParticleState, gas_state: GasState, material, wall_material=None,
             inlet_velocity=None):
        state, gas_state, info, _, _ = stages(state, gas_state, material, wall_material, n_sub,
                                              inlet_velocity)
        return state, gas_state, info

    return step


REMAT = ("none", "gas_step", "nested")


def make_coupled_rollout(config: DEMConfig, gas: GasConfig, fns, n_sub: int, n_gas: int,
                         remat: str = "nested"):
    """rollout(state, gas_state, material, wall_material=None, inlet_velocity=None) -> (state,
    gas_state, converged): `n_gas` gas steps of `make_coupled_step` (each with `n_sub` particle
    steps of Δt = Δt_f/n_sub, the state's Δt) in a `lax.scan`, for `jax.grad`. `remat` says
    what reverse mode keeps (docs/gradients.md 'Memory'):
    - "gas_step": each gas step is a `jax.checkpoint`; reverse mode keeps one state per gas
      step and recomputes one gas step's sub-steps at a time on the way back: memory grows as
      n_gas + n_sub instead of n_gas × n_sub;
    - "nested" (default): also the sub-steps in blocks of ≈ √n_sub, each a checkpoint:
      n_gas + 2√n_sub states, for one more forward recomputation (measured: 21× less memory
      than "gas_step" at 647 sub-steps, in the same time);
    - "none": every sub-step (fastest, but memory n_gas × n_sub).
    `converged`: (n_gas,) whether each pressure solve met its tolerance. No host checks run
    inside: size the list buffers generously and check `state.neighbors.error` after (an
    overflow drops contacts)."""
    if remat not in REMAT:
        raise ValueError(f"make_coupled_rollout: remat = {remat!r}; choose one of {REMAT}")
    block = max(1, round(math.sqrt(n_sub))) if remat == "nested" else None
    step = make_coupled_step(config, gas, fns, n_sub, block)
    if remat != "none":
        step = jax.checkpoint(step)

    def rollout(state: dem.ParticleState, gas_state: GasState, material, wall_material=None,
                inlet_velocity=None):
        def body(carry, _):
            state, gas_state, info = step(*carry, material, wall_material, inlet_velocity)
            return (state, gas_state), info.converged

        (state, gas_state), converged = jax.lax.scan(body, (state, gas_state), None,
                                                     length=n_gas)
        return state, gas_state, converged

    return rollout


def make_coupled_steps(config: DEMConfig, gas: GasConfig, fns, member_axis: str | None = None,
                       near_only: bool = True):
    """steps(state, gas_state, material, wall_material, n, inlet_velocity=None) -> (state,
    gas_state, StepInfo, GasReport): `n` (traced) coupled steps, each with its Δt_f/Δt
    particle steps of `dem.make_dem_steps` (forward only; `make_coupled_step` is the
    differentiable form); `member_axis`: for a batch under `vmap` (`dem.make_refresh`).
    `near_only` (default): the contact law on the near slots only — a bed the gas blows is
    fluidized, and few of its slots touch (docs/facts.md 'Near slots')."""
    stages = make_stages(config, gas, dem.make_dem_steps(config, fns, member_axis, near_only))

    def steps(state: dem.ParticleState, gas_state: GasState, material, wall_material, n,
              inlet_velocity=None):
        n_sub = jnp.round(gas.dt / state.dt).astype(jnp.int32)

        def body(_, carry):
            state, gas_state, p, g = carry
            state, gas_state, info, drop, particle_info = stages(state, gas_state, material,
                                                                 wall_material, n_sub,
                                                                 inlet_velocity)
            g = GasReport(g.converged & info.converged,
                          jnp.maximum(g.continuity, info.continuity),
                          jnp.maximum(g.courant, info.courant),
                          jnp.maximum(g.iterations, info.pressure.iterations),
                          g.pressure_drop + drop, g.inlet_velocity + info.inlet_velocity)
            return state, gas_state, dem.merge_info(p, particle_info), g

        zero = jnp.zeros(())
        start = GasReport(jnp.array(True), zero, zero, jnp.zeros((), jnp.int32), zero, zero)
        state, gas_state, p, g = jax.lax.fori_loop(0, n, body, (state, gas_state,
                                                                dem.no_steps_info(), start))
        g = g._replace(pressure_drop=g.pressure_drop / n, inlet_velocity=g.inlet_velocity / n)
        return state, gas_state, p, g

    return steps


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
