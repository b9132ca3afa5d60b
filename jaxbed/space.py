"""The particles' space: the box, periodic along x, walled at y = 0, Ly and z = 0, Lz
(docs/model.md §1, §2). Displacements by the minimum image along x, positions wrapped into
[0, Lx), the wall planes and the distance test between pairs: the geometry that the
neighbour lists (`jaxbed.neighbors`) and the forces (`jaxbed.dem`, `jaxbed.assembly`) share.
"""

from __future__ import annotations

from typing import Callable

import jax.numpy as jnp
import numpy as np

N_WALLS = 4  # y = 0, y = Ly, z = 0, z = Lz


def _period(box):
    """P = (Lx, 0, 0) and its elementwise inverse (0 where not periodic)."""
    return np.array([box[0], 0.0, 0.0]), np.array([1.0 / box[0], 0.0, 0.0])


def periodic_x_displacement(box) -> Callable:
    """displacement(Ra, Rb) = Ra − Rb, minimum image along x only: dR − P·round(dR/P) (§1, §2)."""
    period, inverse = _period(box)

    def displacement(ra, rb, **unused):
        d = ra - rb
        return d - period * jnp.round(d * inverse)

    return displacement


def wrap_x(position, box, xp=jnp):
    """Bring x into [0, Lx); y and z are untouched (§1); `xp` = numpy wraps a host array."""
    period, inverse = _period(box)
    return position - period * xp.floor(position * inverse)


def wall_planes(box):
    """(points, inward normals) of the walls y = 0, y = Ly, z = 0, z = Lz, each (4, 3)."""
    _, ly, lz = box
    points = np.array([[0.0, 0.0, 0.0], [0.0, ly, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, lz]])
    normals = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    return points, normals


def closer_than(box, position, radius, i, j, gap):
    """Per pair (i, j) (index arrays): centres closer than r_i + r_j + `gap` (m, a scalar or one
    per pair), the minimum image along x."""
    d = periodic_x_displacement(box)(position[i], position[j])
    reach = radius[i] + radius[j] + gap
    return jnp.sum(d * d, -1) < reach * reach
