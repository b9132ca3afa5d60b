"""The particles' space: a box of lengths (Lx, Ly, Lz), each axis periodic or bounded by two
faces (docs/model.md §1, §2). The paper's box is periodic along x and bounded in y and z
(`PERIODIC_X`). Displacements by the minimum image along the periodic axes, positions wrapped
into [0, L) along them, the walls on the bounded faces and the distance test between pairs:
the geometry that the neighbour lists (`jaxbed.neighbors`) and the forces (`jaxbed.dem`,
`jaxbed.assembly`) share.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from jaxbed.lazy import jnp

PERIODIC_X = (True, False, False)  # the paper's box: periodic in x, bounded in y and z
# A wall slot is keyed by particle × MAX_WALLS + its wall's index among the box's walls.
MAX_WALLS = 6


def _period(box, periodic):
    """P (L_k along the periodic axes, 0 elsewhere) and its elementwise inverse (0 likewise)."""
    lengths = np.asarray(box, dtype=float)
    on = np.asarray(periodic, dtype=bool)
    return np.where(on, lengths, 0.0), np.where(on, 1.0 / lengths, 0.0)


def minimum_image(box, periodic=PERIODIC_X) -> Callable:
    """displacement(Ra, Rb) = Ra − Rb, the minimum image along the periodic axes:
    dR − P·round(dR/P) (§1, §2)."""
    period, inverse = _period(box, periodic)

    def displacement(ra, rb, **unused):
        d = ra - rb
        return d - period * jnp.round(d * inverse)

    return displacement


def wrap(position, box, periodic=PERIODIC_X, xp=jnp):
    """Bring the periodic coordinates into [0, L); the others are untouched (§1); `xp` = numpy
    wraps a host array."""
    period, inverse = _period(box, periodic)
    return position - period * xp.floor(position * inverse)


def wall_planes(box, periodic=PERIODIC_X):
    """(points, inward normals) of the walls, the two faces of each bounded axis in the order
    x = 0, Lx, y = 0, Ly, z = 0, Lz; each (number of walls, 3)."""
    points, normals = [], []
    for axis, (length, wrapped) in enumerate(zip(box, periodic)):
        if wrapped:
            continue
        for at, inward in ((0.0, 1.0), (float(length), -1.0)):
            points.append(np.eye(3)[axis] * at)
            normals.append(np.eye(3)[axis] * inward)
    return np.reshape(points, (-1, 3)), np.reshape(normals, (-1, 3))


def wall_count(periodic=PERIODIC_X) -> int:
    """The number of walls: two per bounded axis."""
    return 2 * sum(not p for p in periodic)


def outside(box, periodic, position, xp=jnp):
    """Per particle: centre beyond a bounded face of the box, or not finite (§1)."""
    lengths = np.asarray(box, dtype=float)
    bounded = ~np.asarray(periodic, dtype=bool)
    beyond = (position < 0) | (position > lengths)
    return xp.any(beyond & bounded, -1) | ~xp.all(xp.isfinite(position), -1)


def closer_than(box, periodic, position, radius, i, j, gap):
    """Per pair (i, j) (index arrays): centres closer than r_i + r_j + `gap` (m, a scalar or one
    per pair), the minimum image along the periodic axes."""
    d = minimum_image(box, periodic)(position[i], position[j])
    reach = radius[i] + radius[j] + gap
    return jnp.sum(d * d, -1) < reach * reach
