"""Particle sizes and loose packings (docs/model.md §1).

    radius = 0.5 * truncated_gaussian_diameters(key, n)
    position = initial_packing(key, radius, config.box)
    model, state = jaxbed.model.make_state(config, material, position, radius)
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbed.config import DIAMETER_MEAN, DIAMETER_RANGE, DIAMETER_SD, RANDOM_START_FILL



def truncated_gaussian_diameters(key, n: int, mean: float = DIAMETER_MEAN,
                                 sd: float = DIAMETER_SD,
                                 bounds: tuple = DIAMETER_RANGE):
    """`n` diameters (m) from a Gaussian of `mean`, `sd` truncated to `bounds` (§1); with
    sd = 0 (or equal bounds) all of them `mean`: a monodisperse bed."""
    low, high = bounds
    if n < 1:
        raise ValueError(f"n = {n}: need at least one particle")
    if not (sd >= 0 and 0 < low <= high and low <= mean <= high):
        raise ValueError(f"sd = {sd}, bounds = {bounds}, mean = {mean}: need sd >= 0 and "
                         "0 < low <= mean <= high (m)")
    if sd == 0 or low == high:
        return jnp.full((n,), float(mean), dtype=jnp.float64)
    return _truncated_gaussian(key, n, mean, sd, low, high)


@functools.partial(jax.jit, static_argnums=1)
def _truncated_gaussian(key, n, mean, sd, low, high):
    z = jax.random.truncated_normal(key, (low - mean) / sd, (high - mean) / sd, (n,),
                                    dtype=jnp.float64)
    return jnp.clip(mean + sd * z, low, high)


def spatial_order(position, cell: float):
    """The permutation that lists particles cell by cell of a grid of spacing `cell` (m): by z,
    then y, then x. Neighbours then sit close in memory, so the force loop's gathers
    hit the cache (`benchmarks/dem_throughput.py` orders its beds so)."""
    index = np.floor(np.asarray(position) / cell).astype(np.int64)
    return np.lexsort((index[:, 0], index[:, 1], index[:, 2]))


class _Lattice(NamedTuple):
    """`lattice_packing`'s sites: nx × ny × layers at spacing a (ax along x), the first row at
    y0, z0, each jittered by up to `jitter`; `top` is the highest sphere top it can reach (m)."""
    nx: int
    ny: int
    layers: int
    a: float
    ax: float
    y0: float
    z0: float
    jitter: float
    top: float

    def fits(self, lz: float) -> bool:
        """Whether the sites hold a row between the walls and stay below the lid at `lz`."""
        return self.ny >= 1 and self.top <= lz


def _lattice(n: int, d_max: float, box, gap: float, bottom: float) -> _Lattice:
    lx, ly, lz = (float(v) for v in box)
    if gap <= 0:
        raise ValueError(f"gap = {gap}: must be > 0 (a fraction of the largest diameter)")
    a = (1.0 + gap) * d_max
    nx = int(lx // a)
    if nx < 1:
        raise ValueError(f"box x length {lx} m is below the lattice spacing {a:.3g} m")
    jitter = 0.5 * (a - d_max)
    span = ly - d_max - 2 * jitter  # room for the site rows between the walls
    ny = int(span // a) + 1 if span >= 0 else 0
    layers = int(math.ceil(n / (nx * max(ny, 1))))
    inner = 0.5 * d_max + jitter  # nearest site to a wall or the floor
    return _Lattice(nx, ny, layers, a, lx / nx, inner + 0.5 * (span - (ny - 1) * a),
                    bottom + inner, jitter, bottom + d_max + 2 * jitter + (layers - 1) * a)


def lattice_packing(key, radius, box, *, gap: float = 0.1, bottom: float = 0.0):
    """A loose random packing without overlaps: sites of a cubic lattice of spacing
    a = (1 + gap)·d_max, each jittered uniformly by up to (a − d_max)/2 per axis, filled layer by
    layer from z = `bottom` (random sites in the top layer). Along x the spacing is stretched to
    divide Lx (periodic, §1); in y and z every sphere stays inside the walls (m)."""
    n = np.shape(radius)[0]
    g = _lattice(n, 2.0 * float(np.max(radius)), box, gap, bottom)
    if not g.fits(float(box[2])):
        raise ValueError(
            f"{n} particles need {g.layers} lattice layers of {g.nx}×{g.ny} sites, spacing "
            f"{g.a:.3g} m: up to z = {g.top:.4g} m, but Lz = {box[2]} m (reduce n or gap, or "
            "enlarge the box)")
    return _jittered_sites(key, (n, g.nx, g.ny, g.layers), g.ax, g.a, g.y0, g.z0, g.jitter)


def initial_packing(key, radius, box, periodic_x: bool = True):
    """A scene's bed before it settles (§1): `lattice_packing` where its layers fit in the box,
    else, for a deep bed (the paper's 34 952 particles need 15.5 mm of lattice in its 9 mm box:
    the lattice fills ≈ 0.23 of its volume), a `random_packing` filling RANDOM_START_FILL of
    its height, seeded from `key`; both without overlaps (the random one to 10 nm) and at rest.
    Equal spheres always start from the random packing: a lattice of them settles into a
    crystal, not a powder's random pack. The lattice keeps every sphere inside x faces too; the
    random packing does with `periodic_x` False (a box walled in x)."""
    n = np.shape(radius)[0]
    equal = float(np.min(radius)) == float(np.max(radius))
    if not equal and _lattice(n, 2.0 * float(np.max(radius)), box, 0.1, 0.0).fits(float(box[2])):
        return lattice_packing(key, radius, box)
    seed = int(jax.random.randint(key, (), 0, np.iinfo(np.int32).max))
    return jnp.asarray(random_packing(np.asarray(radius), box, RANDOM_START_FILL, seed=seed,
                                      periodic_x=periodic_x))


@functools.partial(jax.jit, static_argnums=1)
def _jittered_sites(key, counts, ax, a, y0, z0, jitter):
    """`lattice_packing`'s n sites of the (nx, ny, layers) lattice, jittered."""
    n, nx, ny, layers = counts
    ix, iy, iz = jnp.meshgrid(jnp.arange(nx), jnp.arange(ny), jnp.arange(layers), indexing="ij")
    ix, iy, iz = ix.reshape(-1), iy.reshape(-1), iz.reshape(-1)
    k_pick, k_jitter = jax.random.split(key)
    order = jnp.argsort(iz + jax.random.uniform(k_pick, iz.shape))  # layer by layer, random within
    site = order[:n]
    centres = jnp.stack([(ix[site] + 0.5) * ax, y0 + iy[site] * a, z0 + iz[site] * a], -1)
    return centres + jax.random.uniform(k_jitter, (n, 3), minval=-jitter, maxval=jitter)


def random_packing(radius, box, fill_fraction: float, seed: int = 0, tolerance: float = 1e-8,
                   max_iterations: int = 6000, periodic_x: bool = True):
    """A random dense packing in the x-periodic box, or between x walls with `periodic_x`
    False (§1, host side, numpy): centres uniform in the cross-section and
    in z up to the height H where the spheres fill `fill_fraction` of [0, H] (at least two
    layers of the largest), then every
    overlapping pair pushed apart by its overlap (half to each; heavy-ball momentum 0.9 for speed)
    between the walls, the floor and a lid at H, until no overlap exceeds `tolerance` (m).
    Returns positions (N, 3), m, x in [0, Lx). Raises RuntimeError if it does not converge
    (fill_fraction at or above jamming). Near jamming most particles end touching (δ in
    (0, tolerance)): ≈ 5 contacts per particle at a bulk φ ≈ 0.625."""
    from scipy.spatial import cKDTree

    radius = np.asarray(radius, dtype=float)
    lx, ly, lz = box
    n = radius.size
    # H, or two layers of the largest spheres for a bed thinner than that (it starts looser)
    height = max(np.sum(4 / 3 * np.pi * radius**3) / (lx * ly * fill_fraction),
                 4.0 * radius.max())
    if height > lz:
        raise ValueError(f"{n} particles at fill fraction {fill_fraction} need H = {height:.4g} m "
                         f"> Lz = {lz} m")
    rng = np.random.default_rng(seed)
    x_low, x_high = (0.0, lx) if periodic_x else (radius, lx - radius)
    pos = np.column_stack([rng.uniform(x_low, x_high, n), rng.uniform(radius, ly - radius),
                           rng.uniform(radius, height - radius)])
    lo = np.column_stack([np.full(n, -np.inf) if periodic_x else radius, radius, radius])
    hi = np.column_stack([np.full(n, np.inf) if periodic_x else lx - radius, ly - radius,
                          height - radius])
    skin = 0.4 * radius.max()
    period = lx if periodic_x else 0.0
    size = np.array([lx if periodic_x else 4 * lx, 4 * ly, 4 * lz])  # the tree wraps x only
    velocity = np.zeros_like(pos)
    reference = None
    for _ in range(max_iterations):
        if reference is None or np.max(np.sum((pos - reference) ** 2, 1)) > (0.45 * skin) ** 2:
            reference = pos.copy()
            wrapped = pos.copy()
            if periodic_x:
                wrapped[:, 0] %= lx
            i, j = cKDTree(wrapped, boxsize=size).query_pairs(
                2 * radius.max() + skin, output_type="ndarray").T
            contact = radius[i] + radius[j]
        sep = pos[j] - pos[i]
        sep[:, 0] -= period * np.round(sep[:, 0] / lx)
        dist = np.sqrt(np.einsum("pk,pk->p", sep, sep))
        excess = contact - dist
        if excess.max(initial=0.0) < tolerance:
            if periodic_x:
                pos[:, 0] %= lx
            return pos
        push = (np.where(excess > 0, 0.5 * excess / dist, 0.0)[:, None] * sep)
        step = np.stack([np.bincount(j, push[:, k], n) - np.bincount(i, push[:, k], n)
                         for k in range(3)], -1)
        new = np.clip(pos + 0.9 * velocity + step, lo, hi)
        velocity, pos = new - pos, new
    raise RuntimeError(f"random_packing: overlaps above {tolerance} m after {max_iterations} "
                       f"iterations (fill_fraction {fill_fraction} too high?)")
