"""Particle sizes, loose packings, initial states and their arrays (docs/model.md §1, §6, §7).

    radius = 0.5 * truncated_gaussian_diameters(key, n)
    position = lattice_packing(key, radius, config.box)
    state = make_state(config, material, position, radius)
    state = settle(config, material, state, duration=0.02)      # a packed bed under gravity
    arrays = state_to_arrays(state)                               # checkpoint: numpy, by name
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxbed import dem, materials, neighbors, run
from jaxbed.contact import ContactHistory
from jaxbed.dem import DEMConfig, ParticleState
from jaxbed.integrate import Bodies
from jaxbed.materials import Material

DIAMETER_MEAN = 60e-6  # m, §1
DIAMETER_SD = 6e-6
DIAMETER_RANGE = (47.6e-6, 72.4e-6)


def truncated_gaussian_diameters(key, n: int, mean: float = DIAMETER_MEAN,
                                 sd: float = DIAMETER_SD,
                                 bounds: tuple = DIAMETER_RANGE):
    """`n` diameters (m) from a Gaussian of `mean`, `sd` truncated to `bounds` (§1)."""
    low, high = bounds
    if n < 1:
        raise ValueError(f"n = {n}: need at least one particle")
    if not (sd > 0 and 0 < low < high):
        raise ValueError(f"sd = {sd}, bounds = {bounds}: need sd > 0 and 0 < low < high (m)")
    z = jax.random.truncated_normal(key, (low - mean) / sd, (high - mean) / sd, (n,),
                                    dtype=jnp.float64)
    return jnp.clip(mean + sd * z, low, high)


def spatial_order(position, cell: float):
    """The permutation that lists particles cell by cell of a grid of spacing `cell` (m): by z,
    then y, then x. Neighbours then sit close in memory, so the force loop's gathers
    hit the cache (`benchmarks/dem_throughput.py` orders its beds so)."""
    index = np.floor(np.asarray(position) / cell).astype(np.int64)
    return np.lexsort((index[:, 0], index[:, 1], index[:, 2]))


def lattice_packing(key, radius, box, *, gap: float = 0.1, bottom: float = 0.0):
    """A loose random packing without overlaps: sites of a cubic lattice of spacing
    a = (1 + gap)·d_max, each jittered uniformly by up to (a − d_max)/2 per axis, filled layer by
    layer from z = `bottom` (random sites in the top layer). Along x the spacing is stretched to
    divide Lx (periodic, §1); in y and z every sphere stays inside the walls (m)."""
    radius = jnp.asarray(radius)
    n = radius.shape[0]
    lx, ly, lz = (float(v) for v in box)
    if gap <= 0:
        raise ValueError(f"gap = {gap}: must be > 0 (a fraction of the largest diameter)")
    d_max = 2.0 * float(jnp.max(radius))
    a = (1.0 + gap) * d_max
    nx = int(lx // a)
    if nx < 1:
        raise ValueError(f"box x length {lx} m is below the lattice spacing {a:.3g} m")
    ax = lx / nx
    jitter = 0.5 * (a - d_max)
    span = ly - d_max - 2 * jitter  # room for the site rows between the walls
    ny = int(span // a) + 1 if span >= 0 else 0
    layers = int(math.ceil(n / (nx * max(ny, 1))))
    top = bottom + d_max + 2 * jitter + (layers - 1) * a
    if ny < 1 or top > lz:
        raise ValueError(
            f"{n} particles need {layers} lattice layers of {nx}×{ny} sites, spacing {a:.3g} m: "
            f"up to z = {top:.4g} m, but Lz = {lz} m (reduce n or gap, or enlarge the box)")
    ix, iy, iz = jnp.meshgrid(jnp.arange(nx), jnp.arange(ny), jnp.arange(layers), indexing="ij")
    ix, iy, iz = ix.reshape(-1), iy.reshape(-1), iz.reshape(-1)
    k_pick, k_jitter = jax.random.split(key)
    order = jnp.argsort(iz + jax.random.uniform(k_pick, iz.shape))  # layer by layer, random within
    site = order[:n]
    inner = 0.5 * d_max + jitter  # nearest site to a wall or the floor
    y0 = inner + 0.5 * (span - (ny - 1) * a)  # rows centred between the walls
    centres = jnp.stack([(ix[site] + 0.5) * ax, y0 + iy[site] * a, bottom + inner + iz[site] * a],
                        -1)
    return centres + jax.random.uniform(k_jitter, (n, 3), minval=-jitter, maxval=jitter)


def make_state(config: DEMConfig, material: Material, position, radius, velocity=None, spin=None,
               *, dt: float | None = None, wall_material: Material | None = None,
               expect_packed: bool = True) -> ParticleState:
    """A state at rest (or with the given velocities and spins, m/s and rad/s) with lists
    allocated, forces primed, and Δt fixed or, when `dt` is None, from the §7 rule.
    `expect_packed` reserves list buffers for a packed bed of these particles
    (`neighbors.packed_capacities` × capacity_factor), so a loose packing settles without
    re-allocating. Raises ValueError for spheres outside the box or interpenetrating
    (δ/r* > config.max_overlap_ratio)."""
    position = jnp.asarray(position, dtype=jnp.float64)
    radius = jnp.asarray(radius, dtype=jnp.float64)
    n = radius.shape[0]
    if position.shape != (n, 3) or radius.ndim != 1:
        raise ValueError(f"position {position.shape} and radius {radius.shape}: need (N, 3), (N,)")
    if not (bool(jnp.all(jnp.isfinite(position))) and bool(jnp.all(radius > 0))):
        raise ValueError("position must be finite and radius > 0 (m)")
    zeros = jnp.zeros_like(position)
    velocity = zeros if velocity is None else jnp.asarray(velocity, dtype=jnp.float64)
    spin = zeros if spin is None else jnp.asarray(spin, dtype=jnp.float64)
    for name, v in (("velocity", velocity), ("spin", spin)):
        if v.shape != (n, 3) or not bool(jnp.all(jnp.isfinite(v))):
            raise ValueError(f"{name}: need finite values of shape ({n}, 3)")
    outside = np.flatnonzero(np.asarray(dem.outside(config, position)))
    if len(outside):
        raise ValueError(f"particles {outside[:10].tolist()} have centres outside the box "
                         f"{config.box} in y or z (first at {np.asarray(position[outside[0]])})")
    position = neighbors.wrap_x(position, config.box)
    spec = dem.neighbor_spec(config, radius, material)
    minimum = None
    if expect_packed:
        packed = neighbors.packed_capacities(spec, radius)
        minimum = neighbors.headroom(packed, config.capacity_factor)
    fns, nb = neighbors.allocate(spec, position, radius, config.capacity_factor, minimum)
    bodies = Bodies(position, velocity, spin, radius, materials.sphere_mass(material, radius),
                    zeros, zeros)
    state = ParticleState(bodies, nb, ContactHistory.zeros(nb.i.shape),
                          ContactHistory.zeros(nb.wall_particle.shape), jnp.zeros(()),
                          jnp.asarray(1.0 if dt is None else dt, dtype=jnp.float64),
                          jnp.zeros((), jnp.int64))
    eng = run.engine(config, fns)
    _check_overlaps(eng, state, material, wall_material)
    if dt is None:
        state = state._replace(dt=eng.timestep(state, material, wall_material))
    elif not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt = {dt!r}: must be a finite time step > 0 s")
    return eng.prime(state, material, wall_material)


def _check_overlaps(eng, state, material, wall_material):
    config = eng.config
    c = eng.contacts(state, material, wall_material)
    nb = state.neighbors
    for overlap, k, ids, what in (
            (c.pair_overlap, c.pair_constants, (nb.i, nb.j), "particles {} and {}"),
            (c.wall_overlap, c.wall_constants, (nb.wall_particle, nb.wall),
             "particle {} and wall {}")):
        ratio = np.asarray(overlap / k.r_eff)
        if ratio.size and ratio.max() > config.max_overlap_ratio:
            s = int(np.argmax(ratio))
            raise ValueError(
                f"initial packing: {what.format(int(ids[0][s]), int(ids[1][s]))} overlap by "
                f"δ/r* = {ratio[s]:.3g} > max_overlap_ratio = {config.max_overlap_ratio}")


def settle(config: DEMConfig, material: Material, state: ParticleState, *, duration: float,
           kinetic_energy_per_particle: float = 0.0, **run_options) -> ParticleState:
    """Let the particles fall and come to rest under gravity for up to `duration` (s), stopping
    early once they touch (contacts + wall contacts >= N) and the mean kinetic energy per
    particle is below `kinetic_energy_per_particle` (J). The bed's buffers are then compacted
    to its occupancy (`run.compact`)."""
    if config.gravity <= 0:
        raise ValueError("settle: config.gravity must be > 0")
    n = state.bodies.position.shape[0]

    def stop(_, stats):
        return (stats.kinetic_energy < kinetic_energy_per_particle * n
                and stats.contacts + stats.wall_contacts >= n)

    state = run.run(config, state, material, t_end=float(state.time) + duration, on_chunk=stop,
                    **run_options).state
    return run.compact(config, state, material)


def state_like(n: int, capacities: neighbors.Capacities) -> ParticleState:
    """The shapes and dtypes (jax.ShapeDtypeStruct leaves) of a state of `n` particles with these
    buffers, e.g. the `like` of `jaxbed.io.load_checkpoint`; `neighbors.spec_of(...).capacities`
    gives a state's buffers."""
    def zeros():
        f64 = lambda *shape: jnp.zeros(shape)  # noqa: E731
        i32 = lambda *shape: jnp.zeros(shape, jnp.int32)  # noqa: E731
        v, p, w, c = f64(n, 3), capacities.pairs, capacities.walls, capacities.candidates
        nb = neighbors.Neighbors(i32(p), i32(p), i32(w), i32(w), i32(n, capacities.partners), v,
                                 i32(c), i32(c), v,
                                 jnp.zeros((), jnp.uint8), i32(), i32(), i32())
        return ParticleState(Bodies(v, v, v, f64(n), f64(n), v, v), nb,
                             ContactHistory(f64(p, 3), f64(p, 3)),
                             ContactHistory(f64(w, 3), f64(w, 3)), f64(), f64(),
                             jnp.zeros((), jnp.int64))

    return jax.eval_shape(zeros)


def _fields(tree, prefix=""):
    for name, value in zip(tree._fields, tree):
        if hasattr(value, "_fields"):
            yield from _fields(value, f"{prefix}{name}/")
        else:
            yield f"{prefix}{name}", value


def state_to_arrays(state: ParticleState) -> dict:
    """The state as {'bodies/position': np.ndarray, ...}: all a bit-identical restart needs."""
    return {k: np.asarray(v) for k, v in _fields(state)}


def state_from_arrays(arrays) -> ParticleState:
    """Inverse of `state_to_arrays` (any mapping of names to arrays)."""
    def build(cls, prefix):
        values = []
        for name, ann in zip(cls._fields, _FIELD_TYPES[cls]):
            values.append(build(ann, f"{prefix}{name}/") if ann is not None
                          else jnp.asarray(np.asarray(arrays[f"{prefix}{name}"])))
        return cls(*values)

    return build(ParticleState, "")


_FIELD_TYPES = {
    ParticleState: (Bodies, neighbors.Neighbors, ContactHistory, ContactHistory, None, None, None),
    Bodies: (None,) * len(Bodies._fields),
    neighbors.Neighbors: (None,) * len(neighbors.Neighbors._fields),
    ContactHistory: (None, None),
}
