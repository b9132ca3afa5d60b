"""Contact candidates in the x-periodic box and the remap of contact memory across rebuilds
(docs/model.md §1, §2, §5; docs/facts.md 'jax-md neighbour lists', 'Tangential history layout').

Two tiers. The *candidates* are a jax-md cell-list neighbour list in the OrderedSparse format
(each pair once) with one scalar cutoff, 2 r_max + reach + list_skin. The *pair slots*, the list
the force loop runs over, are the candidates closer than their own r_i + r_j + reach + skin,
sorted by the key (i, j), i > j, in a flat half list: each pair is evaluated once, and each
particle sums the terms of its own slots, which a per-particle table names (`partner_table`,
`particle_sums`: gathers, which XLA:CPU runs on all cores, where a scatter-add runs on one; the
step at 35k particles is ≈ 10 % faster). On all slots (the particle chunk, reverse-mode
runs) every slot, full or empty, costs a full contact-force evaluation, so slots are what
matters (the coupled chunk evaluates only the slots near touching, `jaxbed.dem.make_pair_sums`): in a 4400-particle Table 1 bed one force
evaluation costs ≈ 1200–1450 ns per particle on jax-md's Dense rows (18 slots per particle, each
pair twice), ≈ 780 on its OrderedSparse list (6 slots) and ≈ 540 on a filtered half list (4.2
slots at a 10 µm skin) (benchmarks/dem_step.py; docs/facts.md measured OrderedSparse 9–28 % faster than
Dense for the normal force alone). Dense rows would only have made the history slots simpler;
sorted keys do that job. Particle–wall slots (walls y = 0, y = Ly, z = 0, z = Lz) form a second
flat list, keyed by (particle, wall), within the same skin.

A small skin makes few slots (a settled Table 1 bed: 3.4 pairs per particle within 2 µm against
4.5 within 10 µm, and a ≈ 30 % cheaper step) but needs frequent rebuilds; the two tiers make those
cheap (the `settle` scene runs 1.6× faster at skin 2 µm, list_skin 12 µm than at 12 µm, 12 µm:
benchmarks/list_skins.py).
The slots are rebuilt from the candidates when some particle has moved more than skin/2 since the
last slot rebuild (less half the overlap a kick window sweeps, docs/model.md §6: a pair that close
already feels the contact it starts inside the step) (a filter and a sort: about one step's cost); the candidates are rebuilt with the
cell list (≈ ten steps' cost) only at a slot rebuild where some particle has moved more than
(list_skin − skin)/2 since the last cell-list build. A pair missing from the candidates was
farther apart than 2 r_max + reach + list_skin then, so it is still farther than
r_i + r_j + reach + skin and no slot is lost: the slots are those a cell-list rebuild would give.
Contact memory (tangential springs) lives in slots aligned with the lists and is carried to the
new slots by matching keys: both lists are sorted, so a binary search finds every surviving
contact. Because each particle adds its partners' terms in key order and pairs out of contact
contribute exact zeros, the force sums do not depend on when the lists were rebuilt or how large
they are.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.util
import math
import sys
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbed import space
from jaxbed.config import candidate_skin


def _import_partition():
    """`jax_md.partition` without running `jax_md/__init__.py`, which imports the whole of
    jax-md — its energies, rigid bodies and neural networks with e3nn-jax, ≈ 6 s here — where
    jaxbed needs this one module (docs/facts.md 'Versions'). A later `import jax_md` gets the
    package with each submodule imported on first use."""
    if "jax_md" not in sys.modules:
        package = importlib.util.module_from_spec(importlib.util.find_spec("jax_md"))

        def submodule(name):
            if not name.startswith("__"):
                try:
                    return importlib.import_module(f"jax_md.{name}")
                except ModuleNotFoundError:
                    pass
            raise AttributeError(f"module 'jax_md' has no attribute {name!r}")

        package.__getattr__ = submodule
        sys.modules["jax_md"] = package
    return importlib.import_module("jax_md.partition")


partition = _import_partition()

# The narrowest partner table: with 15 columns or fewer XLA:CPU fuses the slot forces into
# `particle_sums` and evaluates them once per column (see there).
MIN_PARTNERS = 16


class Capacities(NamedTuple):
    """Static buffer sizes."""

    pairs: int = 0  # pair slots of the state (pairs within r_i + r_j + reach + skin)
    candidates: int = 0  # jax-md's list (pairs within the scalar cutoff, with list_skin)
    cells: int = 0  # jax-md's cell-list capacity
    walls: int = 0  # wall slots
    partners: int = 0  # pair slots of the busiest particle (the width of its row of sums)


# Which error bit reports which buffer: jax-md's own bits for its buffers, ours next to them.
OVERFLOW = Capacities(pairs=1 << 4,
                      candidates=int(partition.PartitionErrorCode.NEIGHBOR_LIST_OVERFLOW),
                      cells=int(partition.PartitionErrorCode.CELL_LIST_OVERFLOW), walls=1 << 5,
                      partners=1 << 6)
OVERFLOW_BITS = functools.reduce(int.__or__, OVERFLOW)


@dataclasses.dataclass(frozen=True)
class NeighborSpec:
    """Static description of the lists (hashable).

    `reach` is the largest gap at which two particles, or a particle and a wall, interact (0, or
    the DMT range, §4); `contact_distance` = 2 r_max + reach, the largest centre distance of an
    interacting pair. `skin` is that of the pair and wall slots, `list_skin` (>= skin; None:
    max(skin, DEFAULT_LIST_SKIN)) that of the candidates.
    """

    box: tuple
    contact_distance: float
    reach: float
    skin: float
    walls: bool
    capacities: Capacities = Capacities()
    all_pairs: bool = False
    list_skin: float | None = None
    periodic: tuple = space.PERIODIC_X  # per axis: periodic, or bounded (walled with `walls`)

    def __post_init__(self):
        if not 0 <= self.skin <= self.candidate_skin:
            raise ValueError(f"skin = {self.skin!r} m, list_skin = {self.list_skin!r} m: need "
                             f"0 <= skin <= list_skin")

    @property
    def candidate_skin(self) -> float:
        return candidate_skin(self.skin, self.list_skin)

    @property
    def cutoff(self) -> float:
        """The candidates' scalar cutoff, 2 r_max + reach + list_skin (m)."""
        return float(self.contact_distance + self.candidate_skin)


class Neighbors(NamedTuple):
    """The slots and their candidates (a pytree of arrays; padding holds the particle count N)."""

    i: Any  # (P,) int32, the larger index of each pair; sorted by (i, j)
    j: Any  # (P,) int32, the smaller index
    wall_particle: Any  # (W,) int32, sorted by (particle, wall)
    wall: Any  # (W,) int32 in 0..3 (y = 0, y = Ly, z = 0, z = Lz)
    partner_slots: Any  # (N, K) int32, each particle's pair slots (`partner_table`)
    reference_position: Any  # (N, 3) positions at the last slot rebuild
    candidate_i: Any  # (C,) int32, jax-md's list: the larger index of each candidate pair
    candidate_j: Any  # (C,) int32, the smaller index
    candidate_reference: Any  # (N, 3) positions at the last cell-list build
    error: Any  # uint8 OVERFLOW bits, sticky
    rebuilds: Any  # int32, slot rebuilds so far
    cell_list_builds: Any  # int32, candidate (cell-list) builds so far
    cell_capacity: Any  # int32, jax-md's cell-list capacity (kept so a restart rebuilds alike)

    @classmethod
    def empty(cls, n: int, capacities: Capacities, position=None) -> "Neighbors":
        """Lists of these buffers for `n` particles with no slot filled (padding: particle N,
        partner slot 2P), built at `position` (default the origin), as host arrays, which
        compile nothing: what `allocate_as` rebuilds, and the lists' layout in a state
        (`model.state_like`)."""
        def filled(size):
            return np.full((size,), n, np.int32)

        p, w, c = capacities.pairs, capacities.walls, capacities.candidates
        position = np.zeros((n, 3)) if position is None else position
        zero = np.zeros((), np.int32)
        return cls(filled(p), filled(p), filled(w), np.zeros((w,), np.int32),
                   np.full((n, capacities.partners), 2 * p, np.int32), position, filled(c),
                   filled(c), position, np.zeros((), np.uint8), zero, zero,
                   np.asarray(capacities.cells, np.int32))


def partner_table(i, j, n: int, width: int):
    """Each particle's pair slots as a row of a (N, width) table: slot s where the particle is
    i, then P + s where it is j, each in slot order; 2P pads (`particle_sums` reads it as zero).
    `(i, j)` are sorted by (i, j), padding i = j = n. Built by gathers from searchsorted starts
    and one argsort of the j's. Returns (table, whether some particle has more than `width`).

    The sums of a particle then take its partners in the same order whatever the empty slots
    around them, so they do not depend on the list's size or on when it was rebuilt."""
    p = i.shape[0]
    particles = jnp.arange(n + 1, dtype=i.dtype)
    start_i = jnp.searchsorted(i, particles).astype(jnp.int32)
    order_j = jnp.argsort(j, stable=True).astype(jnp.int32)
    start_j = jnp.searchsorted(j[order_j], particles).astype(jnp.int32)
    count_i = (start_i[1:] - start_i[:-1])[:, None]
    count = count_i + (start_j[1:] - start_j[:-1])[:, None]
    k = jnp.arange(width, dtype=jnp.int32)
    as_j = order_j[jnp.clip(start_j[:-1, None] + k - count_i, 0, p - 1)] + p
    table = jnp.where(k < count_i, start_i[:-1, None] + k, jnp.where(k < count, as_j, 2 * p))
    return table, jnp.max(count, initial=0) > width


def particle_sums(slot_terms, table, antisymmetric: bool):
    """Per particle, the sum of the rows of `slot_terms` (P, ...) at its slots in `table`
    (`partner_table`), added left to right; with `antisymmetric` a particle receives the negated
    term where it is j (a force), else the term itself. One fused loop of gathers, in place of two
    scatter-adds over the slots (XLA:CPU runs a scatter on one thread). With 15 columns or fewer
    XLA:CPU also fuses the expression of `slot_terms` into this loop and evaluates it once per
    column (its code-duplication limit is 15; an optimization_barrier does not prevent it), so
    tables are at least `MIN_PARTNERS` wide."""
    p = slot_terms.shape[0]
    total = jnp.zeros(table.shape[:1] + slot_terms.shape[1:], slot_terms.dtype)
    for k in range(table.shape[1]):
        entry = table[:, k]
        as_j = entry >= p
        term = slot_terms.at[jnp.where(as_j, entry - p, entry)].get(mode="fill", fill_value=0)
        if antisymmetric:
            term = jnp.where(as_j.reshape(as_j.shape + (1,) * (term.ndim - 1)), -term, term)
        total = total + term
    return total


def pair_keys(nb: Neighbors, n: int):
    """Sort keys i (N+1) + j of the pair slots (int64; padding sorts last)."""
    return nb.i.astype(jnp.int64) * (n + 1) + nb.j


def wall_keys(nb: Neighbors):
    return nb.wall_particle.astype(jnp.int64) * space.MAX_WALLS + nb.wall


def empty_keys(n: int):
    """(pair, wall) keys of padding slots."""
    return n * (n + 2), space.MAX_WALLS * n


def remap(old_keys, new_keys, memory, empty_key):
    """Carry per-slot `memory` (a pytree of (P_old, ...) arrays) to the slots of `new_keys`:
    a slot whose key was in the old sorted list gets its memory, others get zeros (§5)."""
    if old_keys.shape[0] == 0:
        return jax.tree_util.tree_map(
            lambda m: jnp.zeros(new_keys.shape + m.shape[1:], m.dtype), memory)
    at = jnp.minimum(jnp.searchsorted(old_keys, new_keys), old_keys.shape[0] - 1)
    found = (old_keys[at] == new_keys) & (new_keys < empty_key)

    def carry(m):
        mask = found.reshape(found.shape + (1,) * (m.ndim - 1))
        return jnp.where(mask, m[at], jnp.zeros((), m.dtype))

    return jax.tree_util.tree_map(carry, memory)


def remap_memories(old: Neighbors, new: Neighbors, pair_memory, wall_memory, n: int):
    """Both memories carried from the slots of `old` to those of `new`."""
    empty_pair, empty_wall = empty_keys(n)
    return (remap(pair_keys(old, n), pair_keys(new, n), pair_memory, empty_pair),
            remap(wall_keys(old), wall_keys(new), wall_memory, empty_wall))


def cells_per_axis(box, cutoff: float):
    """Cells of the jax-md cell list along each axis (it needs >= 3 on every axis)."""
    return tuple(int(math.floor(float(length) / cutoff)) for length in box)


def check_cell_list(box, cutoff: float) -> None:
    """Refuse geometries where jax-md silently falls back to an O(N²) all-pairs candidate list
    (it uses cells only when every axis holds >= 3 of them; docs/facts.md, jax-md issue 195)."""
    cells = cells_per_axis(box, cutoff)
    if min(cells) < 3:
        axis = "xyz"[int(np.argmin(cells))]
        raise ValueError(
            f"neighbour cutoff {cutoff:.4g} m (largest contact distance + list skin) leaves "
            f"{min(cells)} cell(s) along {axis} (box {tuple(box)} m); jax-md needs >= 3 cells on "
            f"every axis and would silently switch to an all-pairs list. Reduce the list skin, "
            f"enlarge the box, or set all_pairs=True to accept the O(N^2) list.")


@dataclasses.dataclass(frozen=True, eq=False)
class NeighborFns:
    """For one spec: rebuild(nb, position, radius) -> nb; needs_rebuild(nb, position, sweep=0)
    -> bool; update(nb, position, radius, pair_memory, wall_memory, any_member=None, sweep=0)
    -> (nb, pair_memory, wall_memory); `any_member` turns a flag into "any member's flag" in a batch (see
    `jaxbed.ensemble`), so that the rebuild stays a branch there."""

    spec: NeighborSpec
    rebuild: Callable
    needs_rebuild: Callable
    update: Callable


_FUNCTIONS: dict = {}


def neighbor_functions(spec: NeighborSpec, position, template=None) -> NeighborFns:
    """Build (or fetch) the list functions of `spec`. `position` (N, 3) only seeds jax-md's
    template list (or pass one allocated at it); the capacities are those of the spec. Cached per
    spec and particle count, so equal specs share compiled code."""
    n = int(position.shape[0])
    key = (spec, n)
    if key not in _FUNCTIONS:
        if template is None:
            lists = _jax_md_lists(spec.box, spec.periodic, spec.cutoff, spec.all_pairs)
            template = lists.allocate(jnp.asarray(space.wrap(position, spec.box, spec.periodic)))
        _FUNCTIONS[key] = _build_functions(spec, n, template)
    return _FUNCTIONS[key]


@functools.lru_cache(maxsize=None)
def _jax_md_lists(box: tuple, periodic: tuple, cutoff: float, all_pairs: bool):
    """jax-md's list functions (cached: their inner jits compile once per geometry)."""
    if not all_pairs:
        check_cell_list(box, cutoff)
    return partition.neighbor_list(
        space.minimum_image(box, periodic), np.asarray(box, dtype=float),
        r_cutoff=float(cutoff), dr_threshold=0.0,  # Python floats: docs/facts.md (jax-md bug)
        capacity_multiplier=1.0, disable_cell_list=all_pairs,
        format=partition.NeighborListFormat.OrderedSparse)


def _close_pairs(spec: NeighborSpec, position, radius, receiver, sender, margin=None):
    """Of jax-md's candidates, those closer than r_i + r_j + reach + margin (default: skin)."""
    margin = spec.skin if margin is None else margin
    return (receiver < position.shape[0]) & space.closer_than(
        spec.box, spec.periodic, position, radius, receiver, sender, spec.reach + margin)


_compiled_close_pairs = jax.jit(_close_pairs, static_argnums=0)  # host-side measurements


def _make_candidates(spec: NeighborSpec, template):
    """candidates(nb, position) -> nb with jax-md's list rebuilt at `position` (x wrapped)."""
    lists = _jax_md_lists(spec.box, spec.periodic, spec.cutoff, spec.all_pairs)
    if not spec.all_pairs and template.cell_list_fn is None:
        raise RuntimeError("jax-md fell back to an all-pairs neighbour list; see check_cell_list")
    template = dataclasses.replace(
        template, idx=None, max_occupancy=spec.capacities.candidates,
        cell_list_capacity=None if spec.all_pairs else spec.capacities.cells)

    def candidates(nb: Neighbors, position) -> Neighbors:
        current = dataclasses.replace(template, reference_position=nb.candidate_reference,
                                      error=partition.PartitionError(nb.error))
        fresh = lists.update(position, current)
        receiver, sender = fresh.idx  # receiver j < sender i
        return nb._replace(candidate_i=sender, candidate_j=receiver, candidate_reference=position,
                           error=fresh.error.code, cell_list_builds=nb.cell_list_builds + 1)

    return candidates


def _make_wall_slots(spec: NeighborSpec, n: int):
    """wall_slots(position, radius, margin) -> (particle, wall, overflow) of the spheres within
    `margin` (and the adhesion reach) of a wall, in particle order."""
    points, normals = space.wall_planes(spec.box, spec.periodic)
    walls = len(points)

    def wall_slots(position, radius, margin):
        if not spec.walls:
            return jnp.zeros((0,), jnp.int32), jnp.zeros((0,), jnp.int32), jnp.array(False)
        gap = (jnp.einsum("nk,wk->nw", position, normals) - jnp.sum(points * normals, -1)
               - radius[:, None])
        near = (gap < margin + spec.reach).reshape(-1)
        (flat,) = jnp.nonzero(near, size=spec.capacities.walls, fill_value=walls * n)
        flat = flat.astype(jnp.int32)  # padding: particle n, wall 0
        return flat // walls, flat % walls, jnp.sum(near) > spec.capacities.walls

    return wall_slots


def _make_slots(spec: NeighborSpec, n: int):
    """slots(nb, position, radius, margin=None) -> nb with the pair and wall slots at `position`
    from the candidates (gaps below reach + margin, default the skin), sorted by pair, overflow
    flags accumulated."""
    caps = spec.capacities
    empty_pair, _ = empty_keys(n)
    wall_slots = _make_wall_slots(spec, n)

    def slots(nb: Neighbors, position, radius, margin=None) -> Neighbors:
        margin = spec.skin if margin is None else margin
        keep = _close_pairs(spec, position, radius, nb.candidate_j, nb.candidate_i, margin)
        keys = jnp.sort(jnp.where(keep, nb.candidate_i.astype(jnp.int64) * (n + 1)
                                  + nb.candidate_j, empty_pair))
        if keys.shape[0] < caps.pairs:
            keys = jnp.pad(keys, (0, caps.pairs - keys.shape[0]), constant_values=empty_pair)
        keys = keys[:caps.pairs]
        i, j = (keys // (n + 1)).astype(jnp.int32), (keys % (n + 1)).astype(jnp.int32)
        table, partner_overflow = partner_table(i, j, n, caps.partners)
        wall_particle, wall, wall_overflow = wall_slots(position, radius, margin)
        error = (nb.error
                 | jnp.where(jnp.sum(keep) > caps.pairs, jnp.uint8(OVERFLOW.pairs), jnp.uint8(0))
                 | jnp.where(wall_overflow, jnp.uint8(OVERFLOW.walls), jnp.uint8(0))
                 | jnp.where(partner_overflow, jnp.uint8(OVERFLOW.partners), jnp.uint8(0)))
        return nb._replace(i=i, j=j, wall_particle=wall_particle, wall=wall,
                           partner_slots=table, reference_position=position, error=error,
                           rebuilds=nb.rebuilds + 1)

    return slots


def _build_functions(spec: NeighborSpec, n: int, template) -> NeighborFns:
    candidates, slots = _make_candidates(spec, template), _make_slots(spec, n)
    displacement = space.minimum_image(spec.box, spec.periodic)

    def rebuild(nb: Neighbors, position, radius) -> Neighbors:
        """Fresh candidates and slots at `position` (x already wrapped)."""
        return slots(candidates(nb, position), position, radius)

    def moved_sq(reference, position):
        return jnp.max(jnp.sum(displacement(position, reference) ** 2, -1))

    def moved_beyond(reference, position, distance):
        """Some particle moved more than `distance` (>= 0; always, if negative)."""
        return (distance < 0) | (moved_sq(reference, position) > distance * distance)

    def needs_rebuild(nb: Neighbors, position, sweep=0.0):
        """Some particle moved more than (skin − sweep)/2 since the last slot rebuild: then a
        pair outside the slots may be closer than `sweep`, the overlap a step's kick window
        sweeps (docs/model.md §6), at `position`."""
        return moved_beyond(nb.reference_position, position, 0.5 * (spec.skin - sweep))

    def update(nb: Neighbors, position, radius, pair_memory, wall_memory, any_member=None,
               sweep=0.0):
        """Rebuild the slots if `needs_rebuild`, within max(skin, sweep) of touching (and the
        candidates first if some particle has moved more than (list_skin − that)/2 since they
        were built), carrying the memories to the new slots. Returns (nb, pair_memory,
        wall_memory)."""
        across = any_member or (lambda flag: flag)
        # a sweep beyond the skins means a run gone unstable (the guard stops it at the chunk's
        # end): capped halfway to the candidates' skin, so the cell list is not rebuilt per step
        margin = jnp.maximum(spec.skin, jnp.minimum(sweep, 0.5 * (spec.skin + spec.candidate_skin)))

        def fresh(args):
            nb, pair_memory, wall_memory = args
            stale = across(moved_beyond(nb.candidate_reference, position,
                                        0.5 * (spec.candidate_skin - margin)))
            new = jax.lax.cond(stale, lambda nb: candidates(nb, position), lambda nb: nb, nb)
            new = slots(new, position, radius, margin)
            return (new, *remap_memories(nb, new, pair_memory, wall_memory, n))

        return jax.lax.cond(across(needs_rebuild(nb, position, sweep)), fresh, lambda args: args,
                            (nb, pair_memory, wall_memory))

    return NeighborFns(spec, rebuild, needs_rebuild, update)


def measure(spec: NeighborSpec, position, radius) -> Capacities:
    """Occupancies at `position`: close pairs, jax-md's candidates, the fullest cell, wall
    candidates (host side; the capacities of `spec` are ignored)."""
    return _measure(spec, position, radius)[0]


def _measure(spec: NeighborSpec, position, radius):
    lists = _jax_md_lists(spec.box, spec.periodic, spec.cutoff, spec.all_pairs)
    position = space.wrap(np.asarray(position, dtype=float), spec.box, spec.periodic, np)
    radius = np.asarray(radius, dtype=float)
    nl = lists.allocate(jnp.asarray(position))  # capacity multiplier 1: the occupancies themselves
    receiver, sender = (np.asarray(k) for k in nl.idx)
    n = position.shape[0]
    keep = np.asarray(_compiled_close_pairs(spec, position, radius, receiver, sender))
    close = int(np.sum(keep))
    degree = np.bincount(np.concatenate([receiver[keep], sender[keep]]), minlength=1)
    candidates = int(np.sum(receiver < n))
    cells = 0 if nl.cell_list_capacity is None else int(nl.cell_list_capacity)
    walls = 0
    if spec.walls:
        points, normals = space.wall_planes(spec.box, spec.periodic)
        gap = position @ normals.T - np.sum(points * normals, -1) - radius[:, None]
        walls = int(np.sum(gap < spec.skin + spec.reach))
    return Capacities(close, candidates, cells, walls, int(degree.max())), nl


def packed_capacities(spec: NeighborSpec, radius, packing_fraction: float = 0.64) -> Capacities:
    """Occupancies of a random close packing of these spheres (volume fraction 0.64), from the
    mean number density of centres between the smallest diameter and the reach of a pair:
    close pairs, candidates, particles per cell, wall candidates, the busiest particle's pairs.
    Reserving them lets a loose packing settle into a bed with few re-allocations. A cell holds
    a few particles on average and its fullest one more: the cell capacity is the mean + 2 √mean
    (a fluidized bed's clusters filled 6 where the mean was 4); the busiest particle has the mean
    + 3 √mean partners (settled Table 1 beds: 12–14 where the mean is 6.8).

    The mean density leaves out the contact peak of the pair distribution, so the close pairs
    are undercounted (4400-particle bed: 6 600 estimated, 14 954 within 2 µm) and a settling bed
    overflows once, then runs on doubled buffers. Counting six contacts per particle fixes the
    estimate (14 340), but a fluidized bed then carries twice the pair slots it uses while
    buffers never shrink: the demo bed of benchmarks/coupled_cost ran 1.5–2× slower."""
    n = int(radius.shape[0])
    radius = np.asarray(radius)
    density = packing_fraction / float(np.mean(4.0 / 3.0 * math.pi * radius**3))
    core = (2 * float(np.min(radius))) ** 3

    def pairs(distance):
        return int(math.ceil(0.5 * n * density * 4.0 / 3.0 * math.pi * (distance**3 - core)))

    cell = math.prod(length / max(1, math.floor(length / spec.cutoff)) for length in spec.box)
    layer = float(np.mean(radius)) + spec.skin  # centres this close to a wall are candidates
    faces = sum(2 * math.prod(spec.box) / length  # the walls' area
                for length, wrapped in zip(spec.box, spec.periodic) if not wrapped)
    walls = min(n, density * layer * faces) if spec.walls else 0
    close = 2 * float(np.mean(radius)) + spec.reach + spec.skin
    per_cell = density * cell
    partners = 2.0 * pairs(close) / max(n, 1)
    return Capacities(pairs(close), pairs(spec.cutoff),
                      int(math.ceil(per_cell + 2 * math.sqrt(per_cell))),
                      int(math.ceil(walls)), int(math.ceil(partners + 3 * math.sqrt(partners))))


def bucket(size: int) -> int:
    """`size` rounded up to 16…31 × 2^k (at most 6.25 % more), so that scenes of similar size
    share buffer shapes and compiled code (on all slots every padding slot costs a contact-law
    evaluation)."""
    if size <= 32:
        return max(0, int(size))
    k = 1 << (int(size).bit_length() - 5)
    return int(math.ceil(size / k)) * k


def headroom(occupancy: Capacities, factor: float) -> Capacities:
    """Buffer sizes for these occupancies. A count (pairs, candidates, walls) gets
    factor × n + 2 √n: a margin proportional to n for drifts of the whole bed, and two standard
    deviations of a Poisson count for its fluctuations, which dominate small lists. A maximum
    (a cell's particles, a particle's partners) gets factor × n; the partner width is at least
    `MIN_PARTNERS`."""
    if factor < 1.0:
        raise ValueError(f"capacity factor {factor}: must be >= 1")

    def count(n):
        return int(math.ceil(factor * n + 2.0 * math.sqrt(n)))

    def maximum(n):
        return int(math.ceil(factor * n))

    return Capacities(count(occupancy.pairs), count(occupancy.candidates),
                      maximum(occupancy.cells), count(occupancy.walls),
                      max(MIN_PARTNERS, maximum(occupancy.partners)))


def allocate(spec: NeighborSpec, position, radius, factor: float,
             minimum: Capacities | None = None) -> tuple[NeighborFns, Neighbors]:
    """Lists at `position` with capacities = max(`headroom`(occupancy, factor), minimum),
    bucketed, at least 1 slot. `spec.capacities` is replaced; returns the functions and the
    lists."""
    need, template = _measure(spec, position, radius)
    minimum = minimum or Capacities()
    caps = Capacities(*(bucket(max(1, a, b)) for a, b in zip(headroom(need, factor), minimum)))
    return allocate_as(spec, position, radius, caps, template)


def allocate_as(spec: NeighborSpec, position, radius, capacities: Capacities,
                template=None) -> tuple[NeighborFns, Neighbors]:
    """Lists at `position` with exactly `capacities` (those of lists saved before: a restart
    goes on with the buffers, hence the compiled step, of the run it continues);
    `spec.capacities` is replaced. Returns the functions and the lists."""
    caps = capacities if spec.walls else capacities._replace(walls=0)
    spec = dataclasses.replace(spec, capacities=caps)
    n = int(position.shape[0])
    fns = neighbor_functions(spec, position, template)

    position = space.wrap(np.asarray(position, dtype=float), spec.box, spec.periodic, np)
    empty = Neighbors.empty(n, caps, position)
    nb = jax.jit(fns.rebuild)(empty, position, np.asarray(radius, dtype=float))
    return fns, nb._replace(rebuilds=jnp.asarray(empty.rebuilds),
                            cell_list_builds=jnp.asarray(empty.cell_list_builds))


def restored_lists(fns: NeighborFns, nb: Neighbors, radius, pairs, walls, reference,
                   candidate_reference) -> Neighbors:
    """`nb` (lists of `fns`' capacities) made the lists saved by a restart (`jaxbed.restart`):
    the candidates built again where they were built (`candidate_reference`), the pair slots
    `pairs` = (i, j) and wall slots `walls` = (particle, wall) (their filled entries, in slot
    order) with their partner table, and `reference`, the positions of the slots' build. The
    run then rebuilds at the steps, and sums in the order, it would have."""
    caps, n = fns.spec.capacities, radius.shape[0]
    built = jax.jit(fns.rebuild)(nb, jnp.asarray(candidate_reference), jnp.asarray(radius))

    def padded(ids, size, fill):
        return jnp.full((size,), fill, jnp.int32).at[:len(ids)].set(jnp.asarray(ids, jnp.int32))

    i, j = padded(pairs[0], caps.pairs, n), padded(pairs[1], caps.pairs, n)
    table, _ = partner_table(i, j, n, caps.partners)
    return built._replace(i=i, j=j, wall_particle=padded(walls[0], caps.walls, n),
                          wall=padded(walls[1], caps.walls, 0), partner_slots=table,
                          reference_position=jnp.asarray(reference), error=nb.error)


def spec_of(spec: NeighborSpec, nb: Neighbors) -> NeighborSpec:
    """`spec` with the capacities that the arrays of `nb` were built with (for restarts)."""
    return dataclasses.replace(spec, capacities=capacities_of(nb))


def capacities_of(nb: Neighbors) -> Capacities:
    """The capacities that the arrays of `nb` were built with."""
    return Capacities(int(nb.i.shape[0]), int(nb.candidate_i.shape[0]), int(nb.cell_capacity),
                      int(nb.wall_particle.shape[0]), int(nb.partner_slots.shape[1]))


def overflow_message(error: int) -> str:
    """Which buffers overflowed, in words."""
    return ", ".join(name for name, bit in OVERFLOW._asdict().items() if error & bit)
