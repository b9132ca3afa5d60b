"""The gas-phase grid: a MAC (staggered) grid of box-shaped cells, its boundary conditions and
configuration, `jaxbed.config.GasConfig` (docs/model.md §1, §9).

Cells have sides (h_x, h_y, h_z) (`GasConfig.spacing`; cubes by default), `shape` =
(nx, ny, nz). Pressure and the gas fraction ε live at cell centres, shape (nx, ny, nz). Each
velocity component lives on the faces normal to it: u_x on x-faces (nx+1, ny, nz), u_y on
y-faces (nx, ny+1, nz), u_z on z-faces (nx, ny, nz+1); with periodic x, u_x has nx faces (face
nx is face 0). The velocity is the interstitial gas velocity u (the superficial velocity is
ε u).

Boundaries (§9): inlet z = 0 with u = (0, 0, U/ε) (uniform superficial velocity U, a central jet,
or U(t) ramped); outlet z = Lz with P = 0 and ∂u/∂z = 0; y walls no-slip; x faces free-slip
(u_x = 0, ∂u_y/∂x = ∂u_z/∂x = 0) or periodic. They are expressed as ghost values one cell
beyond the boundary: "even" (ghost = the value inside: free-slip, zero gradient, Neumann),
"odd" (ghost = −the value inside: zero on the boundary, no-slip, P = 0), "zero" or "wrap"
(periodic).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxbed.config import GasConfig


class Faces(NamedTuple):
    """A vector field on the MAC faces: component k on the faces normal to axis k."""

    x: Any
    y: Any
    z: Any


class GasState(NamedTuple):
    """The gas at one time (§9). `eps` is the gas fraction of the particles this state was
    solved with (the next step's ε at the old time)."""

    velocity: Faces  # interstitial gas velocity u on the faces (m/s)
    pressure: Any  # P at the cell centres (Pa), 0 on the outlet face
    eps: Any  # gas fraction ε at the cell centres
    time: Any  # t (s)


def face_shape(config: GasConfig, component: int) -> tuple[int, int, int]:
    """Array shape of velocity component `component` (0, 1, 2)."""
    shape = list(config.shape)
    if not (component == 0 and config.periodic_x):
        shape[component] += 1
    return tuple(shape)


def zeros_faces(config: GasConfig) -> Faces:
    return Faces(*(jnp.zeros(face_shape(config, k)) for k in range(3)))


def is_periodic(config: GasConfig, axis: int) -> bool:
    return axis == 0 and config.periodic_x


# --- ghost values -------------------------------------------------------------------------

def scalar_ghosts(config: GasConfig, axis: int) -> tuple[str, str]:
    """Ghost modes of a cell scalar with zero normal gradient at every boundary (ε, stresses)."""
    return ("wrap", "wrap") if is_periodic(config, axis) else ("even", "even")


def stress_ghosts(config: GasConfig, axis: int) -> tuple[str, str]:
    """Normal viscous stress beyond the boundaries normal to `axis`: zero above the outlet
    (∂u_z/∂z = 0 there), irrelevant elsewhere (those faces have set velocities)."""
    if axis == 2:
        return ("even", "zero")
    return scalar_ghosts(config, axis)


def pressure_ghosts(config: GasConfig, axis: int) -> tuple[str, str]:
    """Pressure (§9): Neumann at the inlet, walls and x faces, P = 0 on the outlet face."""
    if axis == 2:
        return ("even", "odd")
    return scalar_ghosts(config, axis)


def velocity_ghosts(config: GasConfig, component: int, axis: int) -> tuple[str, str]:
    """Ghost modes of velocity component `component` across the boundaries normal to `axis` (§9).

    Along its own axis a component sits on the boundary faces, whose values are set (walls,
    inlet) or free (outlet, copied outwards: ∂u/∂z = 0)."""
    if is_periodic(config, axis):
        return ("wrap", "wrap")
    if component == axis:
        return ("even", "even")
    if axis == 0:
        return ("even", "even")  # free-slip x faces
    if axis == 1:
        return ("odd", "odd")  # no-slip y walls
    return ("odd", "even")  # inlet: tangential u = 0; outlet: zero gradient


def fixed_faces(config: GasConfig) -> Faces:
    """Boolean masks of the faces whose normal velocity the boundary sets (walls, x faces, inlet)."""
    masks = []
    for k in range(3):
        m = np.zeros(face_shape(config, k), dtype=bool)
        if not is_periodic(config, k):
            index = [slice(None)] * 3
            index[k] = 0
            m[tuple(index)] = True
            if k != 2:  # the outlet face z = Lz is free
                index[k] = -1
                m[tuple(index)] = True
        masks.append(jnp.asarray(m))
    return Faces(*masks)


def _edge(a, axis: int, first: bool):
    n = a.shape[axis]
    return lax.slice_in_dim(a, 0 if first else n - 1, 1 if first else n, axis=axis)


def pad(a, axis: int, modes: tuple[str, str]):
    """`a` with one ghost layer on each side of `axis`, by the ghost modes (lo, hi)."""
    if modes[0] == "wrap":
        return jnp.concatenate([_edge(a, axis, False), a, _edge(a, axis, True)], axis=axis)
    ghosts = []
    for mode, edge in zip(modes, (_edge(a, axis, True), _edge(a, axis, False))):
        ghosts.append({"even": edge, "odd": -edge, "zero": jnp.zeros_like(edge)}[mode])
    return jnp.concatenate([ghosts[0], a, ghosts[1]], axis=axis)


def _diff(a, axis: int):
    n = a.shape[axis]
    return lax.slice_in_dim(a, 1, n, axis=axis) - lax.slice_in_dim(a, 0, n - 1, axis=axis)


def _mean(a, axis: int):
    n = a.shape[axis]
    return 0.5 * (lax.slice_in_dim(a, 1, n, axis=axis) + lax.slice_in_dim(a, 0, n - 1, axis=axis))


def _drop_duplicate_face(a, axis: int, modes):
    """With wrap ghosts the face list closes on itself; keep faces 0 … n−1."""
    if modes[0] != "wrap":
        return a
    return lax.slice_in_dim(a, 0, a.shape[axis] - 1, axis=axis)


def cells_to_faces_diff(a, axis: int, modes):
    """Difference a[i] − a[i−1] of values centred along `axis`, at the faces between them."""
    return _drop_duplicate_face(_diff(pad(a, axis, modes), axis), axis, modes)


def cells_to_faces_mean(a, axis: int, modes):
    """Mean of neighbouring values centred along `axis`, at the faces between them."""
    return _drop_duplicate_face(_mean(pad(a, axis, modes), axis), axis, modes)


def faces_to_cells_diff(f, axis: int, periodic: bool):
    """Difference f[i+1] − f[i] of face values along `axis`, at the cell centres."""
    if periodic:
        return jnp.roll(f, -1, axis=axis) - f
    return _diff(f, axis)


def faces_to_cells_mean(f, axis: int, periodic: bool):
    if periodic:
        return 0.5 * (jnp.roll(f, -1, axis=axis) + f)
    return _mean(f, axis)


def face_values(config: GasConfig, cell_field, axis: int):
    """A cell field (ε) averaged onto the faces normal to `axis`; boundary faces take the cell's."""
    return cells_to_faces_mean(cell_field, axis, scalar_ghosts(config, axis))


def relative_spacing(config: GasConfig) -> tuple[float, float, float]:
    """h_x / h_k per axis k. Sums over axes are written as terms scaled by these (or their
    squares) and divided once by h_x (h_x²), so that on cubic cells, where the factors are 1,
    they are the arithmetic of a single cell size exactly, bit for bit."""
    h = config.spacing
    return tuple(h[0] / hk for hk in h)


def divergence(config: GasConfig, flux: Faces):
    """∇·F at the cell centres of a face flux field (1/m × units of F)."""
    r = relative_spacing(config)
    return sum(faces_to_cells_diff(f, k, is_periodic(config, k)) * r[k]
               for k, f in enumerate(flux)) / config.spacing[0]


def gradient(config: GasConfig, pressure) -> Faces:
    """∇P on the faces with the pressure boundary conditions (§9): zero on the Neumann faces,
    −2 P/h_z on the outlet face (P = 0 there)."""
    return Faces(*(cells_to_faces_diff(pressure, k, pressure_ghosts(config, k)) / h
                   for k, h in enumerate(config.spacing)))


def cell_centres(config: GasConfig, axis: int):
    """Coordinates of the cell centres along `axis` (m)."""
    return (np.arange(config.shape[axis]) + 0.5) * config.spacing[axis]


def inlet_superficial_velocity(config: GasConfig, background):
    """Superficial inlet velocity entering each bottom cell, (nx, ny) (m/s) (§9), for the
    background superficial velocity `background` (m/s, `Inlet.background` at the step's time,
    or a dynamic value, `solver.make_gas_step`).

    With a jet, each cell gets the area-weighted mean of the jet and the background over its
    y extent, so the inlet flux is exact for any jet width."""
    inlet = config.inlet
    nx, ny, _ = config.shape
    if inlet.jet_velocity is None:
        return jnp.full((nx, ny), 1.0) * background
    h, ly = config.spacing[1], config.lengths[1]
    lo, hi = 0.5 * (ly - inlet.jet_width), 0.5 * (ly + inlet.jet_width)
    y0 = np.arange(ny) * h
    covered = np.clip(np.minimum(y0 + h, hi) - np.maximum(y0, lo), 0.0, h) / h
    column = covered * inlet.jet_velocity + (1.0 - covered) * background
    return jnp.broadcast_to(column, (nx, ny))


def boundary_velocity(config: GasConfig, eps, background) -> Faces:
    """The set normal velocities on the fixed faces (zero on walls, U/ε on the inlet, for the
    background superficial velocity `background`), zero elsewhere (§9)."""
    u = zeros_faces(config)
    inlet = inlet_superficial_velocity(config, background) / eps[:, :, 0]
    return u._replace(z=jnp.concatenate([inlet[:, :, None], u.z[:, :, 1:]], axis=2))
