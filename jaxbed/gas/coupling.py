"""Particle–grid coupling: gas fraction, interpolation to particles, drag sources (docs/model.md §8, §9).

One separable kernel (trilinear cloud-in-cell, or the quadratic B-spline "tsc") spreads particle
quantities onto grid nodes and interpolates grid fields back; deposition is the exact transpose
of interpolation, so the momentum the gas receives is the negative of what the particles feel.
Each grid — cell centres and the three face sets of the MAC grid — has its own nodes. Nodes
centred in x wrap (particles are periodic in x), and so do the x-faces when the gas is
periodic; elsewhere nodes outside the grid are folded onto the boundary node, so the weights
of every particle sum to one and deposition conserves. Near a no-slip wall, folding makes
interpolation take the first interior value (not zero) within half a cell of the wall; the
deposit to a face whose velocity the boundary sets (walls, x faces, inlet) goes to that
boundary. Positions are in m, with 0 ≤ y ≤ Ly, 0 ≤ z ≤ Lz; x is taken modulo Lx.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxbed.contact.vector import safe_norm
from jaxbed.gas import drag as drag_laws
from jaxbed.gas import grid, kernels
from jaxbed.config import GasConfig
from jaxbed.gas.grid import Faces, GasState


class Stencil(NamedTuple):
    """Kernel nodes of a batch of particles on one grid: flat node indices and weights, (N, S³)."""

    index: Any
    weight: Any


class Stencils(NamedTuple):
    """The stencils of a batch of particles on the cell grid and the three face grids."""

    cells: Stencil
    faces: Faces  # of Stencil


def node_layout(config: GasConfig, component: int | None):
    """Per axis (offset of node 0 in cells, number of nodes, wraps?) of the cell grid
    (`component` None) or of the faces of velocity `component`."""
    layout = []
    for axis, n in enumerate(config.shape):
        on_faces = component == axis
        periodic = axis == 0 and (config.periodic_x or not on_faces)
        count = n if (periodic or not on_faces) else n + 1
        layout.append((0.0 if on_faces else 0.5, count, periodic))
    return tuple(layout)


def _axis_stencil(config: GasConfig, axis: int, coord, offset, count, wrap):
    kernel = kernels.get(config.kernel)
    s = coord / config.spacing[axis] - offset
    base = kernel.nearest(s)
    weight = kernel.weights(s - base)
    index = base.astype(jnp.int32)[:, None] + jnp.asarray(kernel.offsets)
    index = index % count if wrap else jnp.clip(index, 0, count - 1)
    return index, weight


def stencil(config: GasConfig, positions, component: int | None) -> Stencil:
    """The kernel stencil of `positions` (N, 3) on the cell grid or a face grid."""
    layout = node_layout(config, component)
    parts = [_axis_stencil(config, a, positions[:, a], *layout[a]) for a in range(3)]
    (ix, wx), (iy, wy), (iz, wz) = parts
    ny, nz = layout[1][1], layout[2][1]
    index = (ix[:, :, None, None] * ny + iy[:, None, :, None]) * nz + iz[:, None, None, :]
    weight = wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :]
    n = positions.shape[0]
    return Stencil(index.reshape(n, -1), weight.reshape(n, -1))


def stencils(config: GasConfig, positions) -> Stencils:
    positions = jnp.asarray(positions)
    positions = jnp.concatenate([jnp.mod(positions[:, :1], config.lengths[0]), positions[:, 1:]],
                                axis=1)
    return Stencils(stencil(config, positions, None),
                    Faces(*(stencil(config, positions, k) for k in range(3))))


def _grid_shape(config: GasConfig, component: int | None):
    return config.shape if component is None else grid.face_shape(config, component)


def deposit(config: GasConfig, st: Stencil, values, component: int | None):
    """Σ_k W(x_k) q_k onto the nodes of a grid: `values` (N,) or (N, C) → grid shape (+ (C,)).
    One segment_sum; the node sums add up to Σ_k q_k exactly (up to rounding)."""
    shape = _grid_shape(config, component)
    values = jnp.asarray(values)
    trailing = values.shape[1:]
    data = st.weight.reshape(st.weight.shape + (1,) * len(trailing)) * values[:, None]
    size = shape[0] * shape[1] * shape[2]
    out = jax.ops.segment_sum(data.reshape((-1,) + trailing), st.index.reshape(-1),
                              num_segments=size)
    return out.reshape(shape + trailing)


def interpolate(st: Stencil, field):
    """Σ_nodes W(x_k) f at each particle, (N,) — the transpose of `deposit`. (A gather of
    scalars: on XLA:CPU gathering stacked channels is several times slower than one gather
    per field.)"""
    return jnp.sum(field.reshape(-1)[st.index] * st.weight, axis=-1)


def interpolate_faces(st: Stencils, faces: Faces):
    """A face vector field (velocity, ∇P) at the particles, (N, 3), each component from its own
    face grid."""
    return jnp.stack([interpolate(s, f) for s, f in zip(st.faces, faces)], axis=1)


def solid_volume(config: GasConfig, st: Stencils, volumes):
    """Particle volume deposited in each cell (m³), (nx, ny, nz); sums to Σ V_p (§9)."""
    return deposit(config, st.cells, volumes, None)


def gas_fraction(config: GasConfig, st: Stencils, volumes):
    """ε = 1 − (particle volume in the cell)/V_cell, clipped to ≥ ε_min (§9)."""
    return jnp.maximum(1.0 - solid_volume(config, st, volumes) / config.cell_volume,
                       config.eps_min)


def pressure_gradient(config: GasConfig, pressure) -> Faces:
    """∇P on the faces for the particles (Pa/m): the solver's gradient, with the faces where
    the boundary sets the velocity (Neumann for P) taking their inner neighbour's value."""
    g = grid.gradient(config, pressure)
    fixed = grid.fixed_faces(config)
    out = []
    for k, (gk, mk) in enumerate(zip(g, fixed)):
        if grid.is_periodic(config, k):
            out.append(gk)
            continue
        n = gk.shape[k]
        inner = jnp.take(gk, jnp.clip(jnp.arange(n), 1, n - 2), axis=k)
        out.append(jnp.where(mk, inner, gk))
    return Faces(*out)


def drag_coefficients(config: GasConfig, st: Stencils, gas_velocity_at, eps, particle_velocities,
                      volumes, diameters):
    """Per-particle drag coefficient γ_k = β V_k/(1 − ε_k) (kg/s) (§8) for the gas velocity
    u(x_k) at the particles, with ε_k interpolated from the cell field `eps`."""
    eps_at = interpolate(st.cells, eps)
    slip = safe_norm(gas_velocity_at - particle_velocities)
    law = drag_laws.get(config.drag)
    return law(eps_at, slip, diameters, config.density, config.viscosity) * volumes


def drag_sources(config: GasConfig, st: Stencils, gamma, particle_velocities):
    """The particles' drag on the gas (§9), deposited on the faces: β̄ = Σ_k W γ_k/V_cell
    (kg m⁻³ s⁻¹) and S = Σ_k W γ_k v_k/V_cell (N/m³). The gas feels −β̄ u + S, which for any
    u sums over the nodes to −Σ_k γ_k (u(x_k) − v_k)/V_cell: the particles' drag, reversed."""
    data = jnp.stack([jnp.broadcast_to(gamma[:, None], particle_velocities.shape),
                      gamma[:, None] * particle_velocities], axis=-1)  # (N, 3, 2)
    out = [deposit(config, s, data[:, k], k) / config.cell_volume for k, s in enumerate(st.faces)]
    return Faces(*(o[..., 0] for o in out)), Faces(*(o[..., 1] for o in out))


class GasForces(NamedTuple):
    """The gas's forces on each particle (§8), N, with what they were made of: between gas
    steps F(v) = coefficient (gas_velocity − v) + pressure is the same force for another
    particle velocity v at the same place (the fields being frozen)."""

    drag: Any  # F_d = γ (u(x_p) − v_p), (N, 3)
    pressure: Any  # F_p = −V_p ∇P(x_p), (N, 3)
    coefficient: Any  # γ = β V_p/(1 − ε), (N,) (kg/s)
    gas_velocity: Any  # u(x_p), (N, 3) (m/s)

    @property
    def total(self):
        return self.drag + self.pressure


def particle_forces(config: GasConfig, state: GasState, positions, velocities, volumes,
                    diameters) -> GasForces:
    """Drag and pressure-gradient forces of the (frozen) gas `state` on particles at `positions`
    (N, 3) (m) moving at `velocities` (N, 3) (m/s), of `volumes` (N,) (m³) and `diameters` (N,)
    (m) (§8). ε, u and ∇P are interpolated with the deposition kernel."""
    st = stencils(config, positions)
    u_at = interpolate_faces(st, state.velocity)
    grad_p_at = interpolate_faces(st, pressure_gradient(config, state.pressure))
    gamma = drag_coefficients(config, st, u_at, state.eps, velocities, volumes, diameters)
    return GasForces(gamma[:, None] * (u_at - velocities), -volumes[:, None] * grad_p_at, gamma,
                     u_at)
