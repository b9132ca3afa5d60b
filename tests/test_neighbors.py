"""Neighbour lists of the x-periodic box against brute force; history remap; overflow; the
all-pairs fallback (docs/model.md §1, §2, §5; docs/facts.md 'jax-md neighbour lists')."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import neighbors, space

BOX = (0.36e-3, 0.5e-3, 0.6e-3)
SKIN = 10e-6


def _cloud(n=120, seed=0):
    """A dense random cloud (overlaps allowed: only geometry is tested here)."""
    rng = np.random.default_rng(seed)
    position = rng.uniform([0, 40e-6, 40e-6], [BOX[0], BOX[1] - 40e-6, BOX[2] - 40e-6], (n, 3))
    radius = rng.uniform(24e-6, 36e-6, n)
    return jnp.asarray(position), jnp.asarray(radius)


def _spec(radius, walls=True, skin=SKIN, all_pairs=False):
    return neighbors.NeighborSpec(BOX, float(2 * np.max(radius)), 0.0, skin, walls,
                                  all_pairs=all_pairs)


@pytest.fixture(scope="module")
def lists():
    position, radius = _cloud()
    fns, nb = neighbors.allocate(_spec(radius), position, radius, 1.5)
    return position, radius, fns, nb


def _brute_pairs(position, radius, skin=SKIN):
    """Pairs closer than r_i + r_j + skin, and all distances (minimum image along x)."""
    p, r = np.asarray(position), np.asarray(radius)
    d = p[:, None, :] - p[None, :, :]
    d[..., 0] -= BOX[0] * np.round(d[..., 0] / BOX[0])
    dist = np.linalg.norm(d, axis=-1)
    i, j = np.nonzero(np.tril(dist < r[:, None] + r[None, :] + skin, k=-1))
    return set(zip(i.tolist(), j.tolist())), dist


def test_minimum_image_and_wrap():
    disp = space.minimum_image(BOX)
    a = jnp.array([0.01e-3, 0.2e-3, 0.3e-3])
    b = jnp.array([0.35e-3, 0.1e-3, 0.1e-3])
    np.testing.assert_allclose(disp(a, b), [0.02e-3, 0.1e-3, 0.2e-3], rtol=1e-12)
    np.testing.assert_allclose(disp(b, a), -np.asarray(disp(a, b)), rtol=0, atol=0)
    w = space.wrap(jnp.array([[-0.01e-3, -1.0, 2.0], [0.37e-3, 0.5, 0.5]]), BOX)
    np.testing.assert_allclose(w, [[0.35e-3, -1.0, 2.0], [0.01e-3, 0.5, 0.5]], rtol=1e-12)


def test_pairs_match_brute_force_across_the_periodic_face(lists):
    position, radius, fns, nb = lists
    n = len(radius)
    expected, dist = _brute_pairs(position, radius)
    i, j = np.asarray(nb.i), np.asarray(nb.j)
    valid = j < n
    found = set(zip(i[valid].tolist(), j[valid].tolist()))
    assert found == expected
    assert len(found) == valid.sum()  # no duplicates
    keys = np.asarray(neighbors.pair_keys(nb, n))
    assert np.all(np.diff(keys) >= 0) and np.all(i[valid] > j[valid])
    p = np.asarray(position)
    crossing = [(a, b) for a, b in expected if abs(p[a, 0] - p[b, 0]) > 0.5 * BOX[0]]
    assert crossing, "the cloud should have pairs across x = 0 / x = Lx"
    touching = {(a, b) for a, b in expected if dist[a, b] < radius[a] + radius[b]}
    assert touching <= found


def test_wall_candidates_match_brute_force(lists):
    position, radius, fns, nb = lists
    p, r = np.asarray(position), np.asarray(radius)
    gap = np.stack([p[:, 1] - r, BOX[1] - p[:, 1] - r, p[:, 2] - r, BOX[2] - p[:, 2] - r], -1)
    expected = set(zip(*np.nonzero(gap < SKIN)))
    n = len(r)
    valid = np.asarray(nb.wall_particle) < n
    found = set(zip(np.asarray(nb.wall_particle)[valid].tolist(),
                    np.asarray(nb.wall)[valid].tolist()))
    assert found == {(int(a), int(b)) for a, b in expected} and len(found) > 0


def test_remap_keeps_memory_of_surviving_keys_and_drops_the_rest():
    old = jnp.array([3, 5, 9, 12, 99, 99])
    new = jnp.array([1, 5, 9, 10, 12, 99])
    memory = jnp.arange(6.0)[:, None] * jnp.ones((1, 3)) + 1.0
    out = neighbors.remap(old, new, memory, empty_key=99)
    np.testing.assert_array_equal(out[:, 0], [0.0, 2.0, 3.0, 0.0, 4.0, 0.0])


def test_update_rebuilds_only_beyond_half_the_skin_and_carries_memory(lists):
    position, radius, fns, nb = lists
    n = len(radius)
    valid = np.asarray(nb.j) < n
    memory = jnp.where(jnp.asarray(valid)[:, None], jnp.asarray(np.asarray(nb.i))[:, None]
                       * 1000.0 + jnp.asarray(np.asarray(nb.j))[:, None], 0.0) * jnp.ones((1, 3))
    wall_memory = jnp.zeros(nb.wall_particle.shape + (3,))
    update = jax.jit(fns.update)
    small = position.at[0, 2].add(0.49 * SKIN / 2)
    same, m1, _ = update(nb, small, radius, memory, wall_memory)
    assert int(same.rebuilds) == int(nb.rebuilds)
    rng = np.random.default_rng(3)
    moved = space.wrap(position + jnp.asarray(rng.normal(0, 3e-6, position.shape)), BOX)
    moved = moved.at[0, 2].add(0.6 * SKIN)
    new, m2, _ = update(nb, moved, radius, memory, wall_memory)
    assert int(new.rebuilds) == int(nb.rebuilds) + 1
    i, j, m2 = np.asarray(new.i), np.asarray(new.j), np.asarray(m2)[:, 0]
    old_pairs = set(zip(np.asarray(nb.i)[valid].tolist(), np.asarray(nb.j)[valid].tolist()))
    for a, b, m in zip(i, j, m2):
        if b < n:
            assert m == (a * 1000.0 + b if (a, b) in old_pairs else 0.0)
    assert sum(1 for a, b in zip(i, j) if b < n and (a, b) in old_pairs) > 0.8 * len(old_pairs)


def test_slots_are_rebuilt_from_the_candidates_until_those_are_stale():
    """Two tiers: a move beyond skin/2 rebuilds the slots from the candidates, which are rebuilt
    only beyond (list_skin − skin)/2; either way the slots are the brute-force pairs."""
    position, radius = _cloud()
    spec = dataclasses.replace(_spec(radius, skin=2e-6), list_skin=SKIN)
    fns, nb = neighbors.allocate(spec, position, radius, 1.5)
    n = len(radius)
    update = jax.jit(fns.update)
    memory = (jnp.zeros(nb.i.shape + (3,)), jnp.zeros(nb.wall_particle.shape + (3,)))
    rng = np.random.default_rng(4)
    for shift, cell_list_builds in ((1.5e-6, 0), (4.5e-6, 1)):
        jiggle = jnp.asarray(rng.uniform(-0.2e-6, 0.2e-6, position.shape))
        moved = space.wrap(position + jiggle, BOX).at[0, 2].add(shift)
        new, *_ = update(nb, moved, radius, *memory)
        assert int(new.rebuilds) == int(nb.rebuilds) + 1
        assert int(new.cell_list_builds) == int(nb.cell_list_builds) + cell_list_builds
        expected, _ = _brute_pairs(moved, radius, skin=2e-6)
        valid = np.asarray(new.j) < n
        assert set(zip(np.asarray(new.i)[valid].tolist(),
                       np.asarray(new.j)[valid].tolist())) == expected
    with pytest.raises(ValueError, match="need 0 <= skin <= list_skin"):
        dataclasses.replace(spec, list_skin=1e-6)


def test_overflow_is_flagged_not_silent(lists):
    position, radius, _, _ = lists
    fns, nb = neighbors.allocate(_spec(radius), position, radius, 1.0)
    assert int(nb.error) == 0
    squeezed = position.at[:, 2].multiply(0.5)  # denser: more pairs than the buffers hold
    new = jax.jit(fns.rebuild)(nb, squeezed, radius)
    assert int(new.error) & neighbors.OVERFLOW.candidates
    assert "candidates" in neighbors.overflow_message(int(new.error))
    few = dataclasses.replace(fns.spec, capacities=fns.spec.capacities._replace(pairs=8))
    new = jax.jit(neighbors.neighbor_functions(few, position).rebuild)(nb._replace(
        i=nb.i[:8], j=nb.j[:8]), position, radius)
    assert int(new.error) == neighbors.OVERFLOW.pairs  # only the pair slots were short
    narrow = dataclasses.replace(fns.spec, capacities=fns.spec.capacities._replace(partners=2))
    new = jax.jit(neighbors.neighbor_functions(narrow, position).rebuild)(nb._replace(
        partner_slots=nb.partner_slots[:, :2]), position, radius)
    assert int(new.error) == neighbors.OVERFLOW.partners
    assert "partners" in neighbors.overflow_message(int(new.error))


def test_each_particle_sums_the_terms_of_its_own_slots(lists):
    """The partner table names every slot of a particle once: its sums equal scatter-adds over
    the slots (a force: + where it is i, − where it is j; a torque arm: + on both)."""
    position, radius, _, nb = lists
    n, p = len(radius), nb.i.shape[0]
    terms = jax.random.normal(jax.random.PRNGKey(3), (p, 3))
    terms = jnp.where((nb.j < n)[:, None], terms, 0.0)  # empty slots contribute zeros
    i_side = jax.ops.segment_sum(terms, nb.i, n)
    j_side = jax.ops.segment_sum(terms, nb.j, n)
    np.testing.assert_allclose(neighbors.particle_sums(terms, nb.partner_slots, True),
                               i_side - j_side, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(neighbors.particle_sums(terms, nb.partner_slots, False),
                               i_side + j_side, rtol=1e-13, atol=1e-13)
    table = np.asarray(nb.partner_slots)
    named = np.sort(table[table < 2 * p])
    np.testing.assert_array_equal(named, np.sort(np.concatenate(
        [np.flatnonzero(np.asarray(nb.j) < n), p + np.flatnonzero(np.asarray(nb.j) < n)])))


@pytest.mark.filterwarnings("ignore:scatter inputs have incompatible types")  # inside jax-md
def test_all_pairs_fallback_is_refused_with_a_clear_error():
    position, radius = _cloud(20)
    spec = dataclasses.replace(_spec(radius), skin=60e-6)  # cutoff > Lx/3
    with pytest.raises(ValueError, match="all-pairs"):
        neighbors.allocate(spec, position, radius, 1.5)
    fns, nb = neighbors.allocate(dataclasses.replace(spec, all_pairs=True), position, radius, 1.5)
    expected, _ = _brute_pairs(position, radius, skin=60e-6)
    assert int(jnp.sum(nb.j < len(radius))) == len(expected)


def test_jax_md_stays_usable_after_the_light_import():
    """jaxbed imports only jax_md.partition; the package still hands out its other modules."""
    import jax_md

    assert jax_md.partition is neighbors.partition
    assert jax_md.space.periodic is not None  # a submodule jaxbed never imported itself
    assert not hasattr(jax_md, "no_such_module")


def test_each_axis_is_periodic_or_bounded():
    """The minimum image acts on the periodic axes only, positions wrap along them only, and
    every bounded axis has a wall on each face (x = 0, Lx, y = 0, Ly, z = 0, Lz in that order)."""
    a = jnp.array([0.01e-3, 0.05e-3, 0.3e-3])
    b = jnp.array([0.35e-3, 0.70e-3, 0.1e-3])
    lx, ly, _ = BOX
    np.testing.assert_allclose(space.minimum_image(BOX, (False, True, False))(a, b),
                               [0.01e-3 - 0.35e-3, 0.05e-3 - 0.70e-3 + ly, 0.2e-3], rtol=1e-12)
    np.testing.assert_allclose(space.minimum_image(BOX, (True, True, True))(a, b),
                               [0.01e-3 - 0.35e-3 + lx, 0.05e-3 - 0.70e-3 + ly, 0.2e-3],
                               rtol=1e-12)
    outside = jnp.array([[-0.01e-3, -1e-6, 0.1e-3]])
    np.testing.assert_allclose(space.wrap(outside, BOX, (False, True, False)),
                               [[-0.01e-3, ly - 1e-6, 0.1e-3]], rtol=1e-12)
    assert np.asarray(space.outside(BOX, (False, True, False), outside)).tolist() == [True]
    assert np.asarray(space.outside(BOX, (True, True, False), outside)).tolist() == [False]
    for periodic, count in (((True, False, False), 4), ((False, False, False), 6),
                            ((True, True, False), 2), ((True, True, True), 0)):
        points, normals = space.wall_planes(BOX, periodic)
        assert len(points) == len(normals) == count == space.wall_count(periodic)
        # each inward normal points into the box from its face
        inside = np.asarray(BOX) / 2
        assert np.all(np.sum((inside - points) * normals, -1) > 0)
    points, normals = space.wall_planes(BOX, (False, False, False))
    np.testing.assert_array_equal(normals[:2], [[1, 0, 0], [-1, 0, 0]])
    assert points[1, 0] == lx
