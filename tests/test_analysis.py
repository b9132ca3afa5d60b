"""Coordination-number and tangential-force-ratio measurements (PHYSICS.md §10) on hand-computed inputs."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed import Material, materials
from jaxbed.analysis import coordination_pdf, force_ratio_pdf, mean_coordination, tangential_force_ratio


def test_coordination_pdf_by_hand():
    k, p = coordination_pdf(np.array([0, 1, 1, 2, 2, 2, 5]))
    assert list(k) == [0, 1, 2, 3, 4, 5]
    assert np.allclose(p, np.array([1, 2, 3, 0, 0, 1]) / 7)
    assert float(mean_coordination([0, 1, 1, 2, 2, 2, 5])) == pytest.approx(13 / 7)


def test_coordination_frames_are_pooled_or_averaged_per_frame():
    counts = np.array([[0, 2, 4, 2], [1, 1, 1, 1]])
    k, p = coordination_pdf(counts)
    assert np.allclose(p, np.array([1, 4, 2, 0, 1]) / 8)  # k = 0: 1, 1: 4, 2: 2, 4: 1
    assert np.allclose(mean_coordination(counts, axis=-1), [2.0, 1.0])
    assert float(jax.jit(mean_coordination)(jnp.asarray(counts))) == pytest.approx(1.5)


def test_coordination_pdf_cut_at_max_count():
    k, p = coordination_pdf([0, 1, 9], max_count=2)
    assert list(k) == [0, 1, 2] and np.allclose(p, [1 / 3, 1 / 3, 0])  # the 9 still counts in N


@pytest.mark.parametrize("counts", [[1, -1], [1.0, 2.0], []])
def test_coordination_rejects_non_counts(counts):
    with pytest.raises(ValueError, match="counts"):
        coordination_pdf(np.asarray(counts))


def test_tangential_force_ratio_by_hand():
    """Two 60 µm Table 1 spheres: r* = 15 µm, F_pull-off = 2π r* Δγ = 4.712e-9 N, μ_f = 0.35."""
    mat = Material()
    c = materials.pair_constants(mat, jnp.array([30e-6, 30e-6]), jnp.array([30e-6, 20e-6]))
    f_pull = 2 * math.pi * np.array([15e-6, 12e-6]) * 5e-5
    f_t = np.array([0.35 * f_pull[0], 0.5 * 0.35 * f_pull[1]])
    assert np.allclose(tangential_force_ratio(f_t, c), [1.0, 0.5], rtol=1e-12)
    other = materials.pair_constants(mat.replace(friction=0.7), 30e-6, 30e-6)
    assert float(tangential_force_ratio(f_t[0], other)) == pytest.approx(0.5, rel=1e-12)


def test_force_ratio_pdf_by_hand():
    centres, pdf = force_ratio_pdf([0.1, 0.1, 0.3, 0.9], bins=2, value_range=(0.0, 1.0))
    assert np.allclose(centres, [0.25, 0.75]) and np.allclose(pdf, [1.5, 0.5])  # 3/4 and 1/4 per 0.5
    centres, pdf = force_ratio_pdf([0.1, 0.1, 0.3, 0.9], bins=2, value_range=(0.0, 1.0),
                                   touching=[False, False, True, True])
    assert np.allclose(pdf, [1.0, 1.0])
    x = np.random.default_rng(1).uniform(0, 2, 10_000)
    centres, pdf = force_ratio_pdf(x, bins=20)
    assert np.sum(pdf) * (centres[1] - centres[0]) == pytest.approx(1.0)


def test_force_ratio_pdf_rejects_empty_and_infinite():
    with pytest.raises(ValueError, match="no contacts"):
        force_ratio_pdf([0.5], touching=[False])
    with pytest.raises(ValueError, match="finite"):
        force_ratio_pdf([0.5, np.inf])
