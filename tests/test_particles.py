"""Sizes and packings (docs/model.md §1): the truncated Gaussian, the loose lattice and the dense
random packing, all without overlaps and inside the walls; the spatial order."""

import jax
import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import particles


def _radii(n, seed):
    return np.asarray(0.5 * particles.truncated_gaussian_diameters(jax.random.PRNGKey(seed), n))


def _gaps(p, r, lx):
    """Surface gaps of every pair (minimum image in x), inf on the diagonal."""
    d = p[:, None] - p[None]
    d[..., 0] -= lx * np.round(d[..., 0] / lx)
    gap = np.linalg.norm(d, axis=-1) - (r[:, None] + r[None])
    np.fill_diagonal(gap, np.inf)
    return gap


def test_truncated_gaussian_diameters():
    d = np.asarray(particles.truncated_gaussian_diameters(jax.random.PRNGKey(0), 20000))
    assert d.min() >= 47.6e-6 and d.max() <= 72.4e-6
    assert np.mean(d) == pytest.approx(60e-6, rel=2e-3)
    assert np.std(d) == pytest.approx(6e-6 * 0.8929, rel=2e-2)  # sd of a ±2.07σ truncation
    with pytest.raises(ValueError, match="at least one"):
        particles.truncated_gaussian_diameters(jax.random.PRNGKey(0), 0)


def test_lattice_packing_is_loose_random_and_inside_the_walls():
    r = _radii(400, 5)
    box = (0.36e-3, 0.72e-3, 2e-3)
    p = np.asarray(particles.lattice_packing(jax.random.PRNGKey(4), r, box, gap=0.05))
    gap = _gaps(p, r, box[0])
    assert gap.min() > 0
    assert np.all(p[:, 1] > r) and np.all(p[:, 1] < box[1] - r) and np.all(p[:, 2] > r)
    assert np.all((p[:, 0] >= 0) & (p[:, 0] < box[0]))
    assert gap.min(1).mean() < 0.3 * 2 * r.max()  # loose but not sparse
    with pytest.raises(ValueError, match="lattice layers"):
        particles.lattice_packing(jax.random.PRNGKey(4), _radii(4000, 5), box)


def test_random_packing_is_dense_without_overlaps_and_inside_the_walls():
    """Pushed apart until no overlap exceeds the tolerance: near jamming at a fill of 0.6,
    most particles touch their neighbours (gaps below 1 % of a diameter)."""
    r = _radii(600, 3)
    box = (0.36e-3, 0.72e-3, 2e-3)
    p = particles.random_packing(r, box, 0.6, seed=1, tolerance=1e-8)
    gap = _gaps(p, r, box[0])
    assert gap.min() > -1e-8
    assert np.all(p[:, 1] >= r) and np.all(p[:, 1] <= box[1] - r) and np.all(p[:, 2] >= r)
    assert np.all((p[:, 0] >= 0) & (p[:, 0] < box[0]))
    height = np.sum(4 / 3 * np.pi * r**3) / (box[0] * box[1] * 0.6)
    assert p[:, 2].max() <= height
    assert np.mean(gap.min(1) < 0.01 * 2 * r.mean()) > 0.9
    with pytest.raises(ValueError, match="> Lz"):
        particles.random_packing(r, (0.36e-3, 0.72e-3, 0.2e-3), 0.6)


def test_a_bed_too_deep_for_the_lattice_starts_from_a_loose_random_packing():
    """1000 particles in the demo column need 63 lattice layers (5 mm) in its 2.16 mm: the start
    is a random packing filling half its height, without overlaps and inside the walls,
    reproducible from its key. Where the lattice fits, the start is the lattice."""
    r, box = _radii(1000, 7), (0.36e-3, 0.36e-3, 2.16e-3)
    with pytest.raises(ValueError, match="lattice layers"):
        particles.lattice_packing(jax.random.PRNGKey(1), r, box)
    p = np.asarray(particles.initial_packing(jax.random.PRNGKey(1), r, box))
    assert _gaps(p, r, box[0]).min() > -1e-8
    assert np.all(p[:, 1] >= r) and np.all(p[:, 1] <= box[1] - r) and np.all(p[:, 2] >= r)
    height = np.sum(4 / 3 * np.pi * r**3) / (box[0] * box[1] * particles.RANDOM_START_FILL)
    assert p[:, 2].max() <= height < box[2]
    assert np.array_equal(p, particles.initial_packing(jax.random.PRNGKey(1), r, box))
    assert not np.array_equal(p, particles.initial_packing(jax.random.PRNGKey(2), r, box))
    shallow = _radii(300, 7)
    assert np.array_equal(particles.initial_packing(jax.random.PRNGKey(1), shallow, box),
                          particles.lattice_packing(jax.random.PRNGKey(1), shallow, box))


def test_equal_spheres_start_from_the_random_packing():
    """sd = 0 (or equal bounds) gives one diameter, and equal spheres start from the random
    packing even where the lattice fits (a lattice of equal spheres settles into a crystal)."""
    key, box = jax.random.PRNGKey(3), (0.36e-3, 0.36e-3, 2.16e-3)
    for sd, bounds in ((0.0, (47.6e-6, 72.4e-6)), (6e-6, (60e-6, 60e-6))):
        d = np.asarray(particles.truncated_gaussian_diameters(key, 300, 60e-6, sd, bounds))
        assert np.all(d == 60e-6)
    with pytest.raises(ValueError, match="0 < low <= mean <= high"):
        particles.truncated_gaussian_diameters(key, 3, 80e-6, 0.0, (47.6e-6, 72.4e-6))
    r = np.full(300, 30e-6)
    p = np.asarray(particles.initial_packing(jax.random.PRNGKey(1), r, box))
    seed = int(jax.random.randint(jax.random.PRNGKey(1), (), 0, np.iinfo(np.int32).max))
    np.testing.assert_array_equal(p, particles.random_packing(r, box, particles.RANDOM_START_FILL,
                                                              seed=seed))
    assert _gaps(p, r, box[0]).min() > -1e-8


def test_spatial_order_numbers_particles_cell_by_cell():
    rng = np.random.default_rng(2)
    position = rng.uniform(0, [0.36e-3, 0.72e-3, 2e-3], (500, 3))
    order = particles.spatial_order(position, 72e-6)
    assert sorted(order.tolist()) == list(range(500))
    cell = np.floor(position[order] / 72e-6).astype(int)
    key = (cell[:, 2] * 100 + cell[:, 1]) * 100 + cell[:, 0]
    assert np.all(np.diff(key) >= 0) and len(np.unique(key)) > 50
