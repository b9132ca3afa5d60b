"""Measurements (docs/model.md §10) on hand-computed, analytic and synthetic inputs: coordination
numbers, tangential force ratios, fluidization (Fig. 9), bed height, ε(z)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed import Material, materials
from jaxbed.analysis import (bed_expansion, bed_height, bed_weight_per_area, coordination_pdf,
                             bubbling_onset, ergun_pressure_gradient, force_ratio_pdf,
                             gas_fraction_profile, mean_coordination, minimum_fluidization,
                             tangential_force_ratio)
from jaxbed.gas import drag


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


# --- fluidization (§10, Fig. 9) ----------------------------------------------------------------

RHO_F, MU = 0.7118, 25.04e-6  # Table 1 gas (§1)
D, EPS_BED, RHO_P = 60e-6, 0.45, 2200.0


def test_bed_weight_per_area_by_hand():
    box = (1e-3, 2e-3, 5e-3)  # A = 2e-6 m²
    assert bed_weight_per_area(np.full(4, 1e-9), box) == pytest.approx(4e-9 * 9.81 / 2e-6)
    buoyant = bed_weight_per_area(np.full(4, 1e-9), box, gas_density=1.0, volumes=np.full(4, 1e-12))
    assert buoyant == pytest.approx((4e-9 - 4e-12) * 9.81 / 2e-6)
    with pytest.raises(ValueError, match="volumes"):
        bed_weight_per_area(np.full(4, 1e-9), box, gas_density=1.0)
    with pytest.raises(ValueError, match="box"):
        bed_weight_per_area(np.full(4, 1e-9), (1e-3, 2e-3))


def test_ergun_by_hand_and_as_the_gidaspow_momentum_balance():
    """U = 1 cm/s through ε = 0.45 of 60 µm spheres, Table 1 gas: 150 μ(1−ε)²U/(ε³d²) =
    34 634.5 Pa/m plus 1.75 ρ_f (1−ε)U²/(ε³d) = 12.53 Pa/m. The §9 balance −ε∇P = β U/ε with
    Gidaspow's dense β (jaxbed.gas.drag) gives the same gradient at any U."""
    by_hand = 34634.5 + 12.53
    assert float(ergun_pressure_gradient(0.01, 0.45, D, RHO_F, MU)) == pytest.approx(by_hand, rel=1e-4)
    U = np.array([1e-3, 0.02, 0.5, 3.0])
    beta = jax.jit(lambda u: drag.beta("gidaspow", 0.45, u / 0.45, D, RHO_F, MU))(U)  # jit: fast
    assert np.allclose(ergun_pressure_gradient(U, 0.45, D, RHO_F, MU), beta * U / 0.45**2,
                       rtol=1e-12)
    assert np.allclose(ergun_pressure_gradient(-U, 0.45, D, RHO_F, MU),
                       -ergun_pressure_gradient(U, 0.45, D, RHO_F, MU))
    slope = jax.jit(jax.grad(ergun_pressure_gradient))(0.0, 0.45, D, RHO_F, MU)  # viscous term
    assert float(slope) == pytest.approx(34634.5 / 0.01, rel=1e-5)


def _ergun_bed():
    """A 19 244-particle bed (Fig. 9's size) of 60 µm spheres in the Table 1 cross-section at
    ε = 0.45: its weight per area W, height L (W = ρ_p (1−ε) g L) and Ergun's u_mf, the root of
    L × Ergun(U) = W (a quadratic a U² + b U = W)."""
    mass = RHO_P * math.pi / 6 * D**3
    weight = bed_weight_per_area(np.full(19244, mass), (0.36e-3, 3.6e-3, 9e-3))
    height = weight / (RHO_P * (1 - EPS_BED) * 9.81)
    a = height * 1.75 * RHO_F * (1 - EPS_BED) / (EPS_BED**3 * D)
    b = height * 150 * MU * (1 - EPS_BED) ** 2 / (EPS_BED**3 * D**2)
    return weight, height, 2 * weight / (b + math.sqrt(b * b + 4 * a * weight))


def _ramp(u, weight, height, u_bubbling, plateau=None, noise=0.003, bubbling=0.06, seed=0):
    """ΔP under a ramp: Ergun up to the plateau (default the weight), Gaussian measurement noise
    (`noise` × W) everywhere and, beyond `u_bubbling`, fluctuations of `bubbling` × W."""
    rng = np.random.default_rng(seed)
    level = weight if plateau is None else plateau
    dp = np.minimum(height * np.asarray(ergun_pressure_gradient(u, EPS_BED, D, RHO_F, MU)), level)
    dp = dp + rng.normal(0.0, noise * weight, u.size)
    return dp + np.where(u > u_bubbling, rng.normal(0.0, bubbling * weight, u.size), 0.0)


def test_minimum_fluidization_recovers_ergun_u_mf_and_bubbling_onset_from_a_shuffled_ramp():
    """u_mf within 2 % of Ergun's; plateau within 2 % of W; bubbling onset (set at 2 u_mf) within
    one window (9 samples of U)."""
    weight, height, u_mf = _ergun_bed()
    assert 2e-3 < u_mf < 6e-3  # m/s: a few mm/s, as in Fig. 9
    u = np.linspace(0.0, 4 * u_mf, 241)
    dp = _ramp(u, weight, height, u_bubbling=2 * u_mf)
    shuffled = np.random.default_rng(3).permutation(u.size)
    fit = minimum_fluidization(u[shuffled], dp[shuffled], weight)
    assert fit.fluidized
    assert fit.u_mf == pytest.approx(u_mf, rel=0.02)
    assert fit.plateau == pytest.approx(weight, rel=0.02)
    assert fit.slope == pytest.approx(height * 150 * MU * (1 - EPS_BED) ** 2 / (EPS_BED**3 * D**2),
                                      rel=0.01)
    assert abs(fit.u_bubbling - 2 * u_mf) <= 9 * (u[1] - u[0])
    assert fit == minimum_fluidization(u, dp, weight)  # the order of the points does not matter


def test_minimum_fluidization_keeps_a_measured_plateau_and_sees_no_bubbles_in_plain_noise():
    """A plateau at 0.9 W (the walls carry part of the bed) gives u_mf = 0.9 W/slope, not W/slope;
    without fluctuations beyond the measurement noise there is no bubbling onset."""
    weight, height, u_mf = _ergun_bed()
    u = np.linspace(0.0, 3 * u_mf, 181)
    fit = minimum_fluidization(u, _ramp(u, weight, height, np.inf, plateau=0.9 * weight), weight)
    assert fit.fluidized and fit.plateau == pytest.approx(0.9 * weight, rel=0.01)
    assert fit.u_mf == pytest.approx(0.9 * u_mf, rel=0.02)
    assert np.isnan(fit.u_bubbling) and fit.noise == pytest.approx(0.003 * weight, rel=0.3)


def test_a_ramp_started_from_gas_at_rest_keeps_its_fixed_bed_noise():
    """A coarse ramp (nine fixed-bed points, as a study's 2 ms chunks give) whose first chunk
    lies 0.1 W off the line (the gas starting from rest): the fixed-bed scatter stays the
    measurement noise, so fluctuations of 0.04 W from 5 u_mf on are found (an RMS scatter
    would be 0.035 W and set the threshold above them)."""
    weight, height, u_mf = _ergun_bed()
    u = np.linspace(0.0, 8 * u_mf, 125)
    dp = _ramp(u, weight, height, 5 * u_mf, noise=0.002, bubbling=0.04)
    dp[1] += 0.1 * weight
    fit = minimum_fluidization(u, dp, weight)
    assert np.count_nonzero(dp < 0.6 * weight) <= 10
    assert fit.noise == pytest.approx(0.002 * weight, rel=0.5)
    assert abs(fit.u_bubbling - 5 * u_mf) <= 9 * (u[1] - u[0])


def test_an_overshoot_past_u_mf_is_not_taken_for_bubbling():
    """A cohesive bed holds the fixed-bed line to 1.2 W before it breaks loose and relaxes to the
    plateau (notebook 02): no bubbling onset on that hump, and a later one still found."""
    weight, height, u_mf = _ergun_bed()
    u = np.linspace(0.0, 4 * u_mf, 241)
    hump = np.interp(u, [0.0, 1.2 * u_mf, 1.6 * u_mf, 4 * u_mf],
                     [0.0, 1.2 * weight, weight, weight])
    fixed = np.minimum(height * np.asarray(ergun_pressure_gradient(u, EPS_BED, D, RHO_F, MU)),
                       1.2 * weight)
    dp = np.where(u < 1.2 * u_mf, fixed, hump) + _ramp(u, weight, height, np.inf) - np.minimum(
        height * np.asarray(ergun_pressure_gradient(u, EPS_BED, D, RHO_F, MU)), weight)
    fit = minimum_fluidization(u, dp, weight)
    assert fit.fluidized and fit.plateau == pytest.approx(weight, rel=0.02)
    assert np.isnan(fit.u_bubbling)
    late = _ramp(u, weight, height, 3 * u_mf) - _ramp(u, weight, height, np.inf)
    fit = minimum_fluidization(u, dp + late, weight)
    assert abs(fit.u_bubbling - 3 * u_mf) <= 9 * (u[1] - u[0])


def test_minimum_fluidization_of_a_ramp_that_never_fluidizes():
    weight, height, u_mf = _ergun_bed()
    u = np.linspace(0.0, 0.9 * u_mf, 60)
    fit = minimum_fluidization(u, _ramp(u, weight, height, np.inf), weight)
    assert not fit.fluidized
    assert np.isnan(fit.u_mf) and np.isnan(fit.plateau) and np.isnan(fit.u_bubbling)
    assert fit.slope == pytest.approx(weight / u_mf, rel=0.02)  # the fixed-bed branch still fits


def test_minimum_fluidization_rejects_bad_ramps():
    weight, height, u_mf = _ergun_bed()
    u = np.linspace(2 * u_mf, 4 * u_mf, 50)  # starts on the plateau: no fixed bed
    with pytest.raises(ValueError, match="fixed-bed"):
        minimum_fluidization(u, _ramp(u, weight, height, np.inf), weight)
    with pytest.raises(ValueError, match="one ΔP per velocity"):
        minimum_fluidization(u, u[:-1], weight)
    with pytest.raises(ValueError, match=">= 0"):
        minimum_fluidization(-u, u, weight)
    with pytest.raises(ValueError, match="finite"):
        minimum_fluidization(u, np.full(u.size, np.nan), weight)


def test_bubbling_onset_is_the_first_run_of_frames_that_all_hold_a_bubble():
    """Single sightings (a slow wave, a void at a wall) do not count; the first `frames`
    consecutive frames with bubbles do."""
    u = np.linspace(0.0, 0.02, 21)
    counts = [0, 0, 1, 0, 0, 0, 1, 1, 1, 1, 0, 1, 1, 1, 1, 1, 2, 3, 0, 1, 1]
    assert bubbling_onset(u, counts) == u[11]
    assert bubbling_onset(u, counts, frames=4) == u[6]
    assert bubbling_onset(u, counts, frames=1) == u[2]
    assert np.isnan(bubbling_onset(u, np.zeros(21)))
    assert np.isnan(bubbling_onset(u[:3], [1, 1, 1]))  # fewer frames than a run
    with pytest.raises(ValueError, match="one count per frame"):
        bubbling_onset(u, counts[:-1])
    with pytest.raises(ValueError, match="frames"):
        bubbling_onset(u, counts, frames=0)


# --- bed height, expansion, ε(z) -------------------------------------------------------------

def test_bed_height_of_one_sphere_is_its_cap():
    """The cap of height r/2 of a sphere holds 5/32 of its volume (π h²(3r − h)/3)."""
    r = 30e-6
    sphere = [[0.0, 0.0, 1e-3]]
    assert bed_height(sphere, [r], fraction=5 / 32) == pytest.approx(1e-3 - r / 2, abs=1e-8)
    assert bed_height(sphere, [r], fraction=0.5) == pytest.approx(1e-3, abs=1e-8)


def test_bed_height_of_layered_and_random_packings():
    """50 equal layers of 60 µm spheres fill 0 < z < H = 3 mm: 99 % of the volume lies below the
    top layer's mid-plane, H − r, exactly. Spheres at random heights filling 0 < z < H: within a
    diameter of H."""
    r, layers, height = 30e-6, 50, 3e-3
    z = (2 * np.arange(layers) + 1) * r
    xy = np.stack(np.meshgrid(np.arange(6), np.arange(60)), -1).reshape(-1, 2) * 2 * r
    lattice = np.array([[x, y, zz] for zz in z for x, y in xy])
    assert bed_height(lattice, np.full(len(lattice), r)) == pytest.approx(height - r, abs=1e-8)
    rng = np.random.default_rng(0)
    random = rng.uniform([0.0, 0.0, r], [0.36e-3, 3.6e-3, height - r], (20000, 3))
    assert abs(bed_height(random, np.full(len(random), r)) - height) < 2 * r
    assert bed_height(random, np.full(len(random), r), fraction=1.0) == pytest.approx(
        random[:, 2].max() + r, abs=1e-8)
    with pytest.raises(ValueError, match="fraction"):
        bed_height(random, np.full(len(random), r), fraction=0.0)


def test_bed_expansion_and_gas_fraction_profile():
    assert float(bed_expansion(3.6e-3, 3e-3)) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="h0"):
        bed_expansion(1e-3, 0.0)
    z_profile = np.linspace(0.4, 1.0, 50)
    y_wave = 0.05 * np.sin(2 * np.pi * (np.arange(20) + 0.5) / 20)  # averages to 0 over y
    eps = z_profile[None, None, :] + y_wave[None, :, None] + np.zeros((2, 1, 1))
    assert np.allclose(gas_fraction_profile(eps), z_profile)
    frames = np.stack([eps, eps - 0.1])
    assert np.allclose(gas_fraction_profile(frames), [z_profile, z_profile - 0.1])
    with pytest.raises(ValueError, match="nx, ny, nz"):
        gas_fraction_profile(z_profile)


def test_width_profiles_average_the_layer_holding_each_height():
    """Two frames of a 2 × 3 × 4 grid of 1 mm cells: ε of the layer holding the height,
    averaged over x and frames; v_z of the particles whose centres lie in that layer, averaged
    column by column (NaN in a column without one)."""
    from jaxbed.analysis.fluidization import width_profiles

    eps = np.zeros((2, 2, 3, 4))
    eps[..., 1] = np.array([0.4, 0.5, 0.6])  # layer k = 1: 1 ≤ z < 2 mm
    eps[1, ..., 1] += 0.1  # the second frame: 0.1 more
    positions = np.array([[[0.5e-3, 0.5e-3, 1.5e-3], [0.5e-3, 2.5e-3, 1.2e-3],
                           [0.5e-3, 2.9e-3, 0.5e-3]]] * 2)  # the last one below the layer
    velocities = np.zeros_like(positions)
    velocities[0, :, 2], velocities[1, :, 2] = [1.0, 2.0, 9.0], [3.0, 4.0, 9.0]
    (profile,) = width_profiles([1.7e-3], eps, positions, velocities, 1e-3)
    assert profile.height == pytest.approx(1.5e-3)
    np.testing.assert_allclose(profile.y, [0.5e-3, 1.5e-3, 2.5e-3])
    np.testing.assert_allclose(profile.gas_fraction, [0.45, 0.55, 0.65])
    np.testing.assert_allclose(profile.particle_velocity, [2.0, np.nan, 3.0])
    np.testing.assert_array_equal(profile.samples, [2, 0, 2])
    with pytest.raises(ValueError, match="outside the gas grid"):
        width_profiles([5e-3], eps, positions, velocities, 1e-3)
    # the same particles on cells 1 mm wide in y and 2 mm tall: the height 1.7 mm is in layer 0
    (low,) = width_profiles([1.7e-3], eps, positions, velocities, (1e-3, 1e-3, 2e-3))
    assert low.height == pytest.approx(1e-3)
    np.testing.assert_allclose(low.y, [0.5e-3, 1.5e-3, 2.5e-3])
    np.testing.assert_array_equal(low.samples, [2, 0, 4])
    np.testing.assert_allclose(low.particle_velocity, [2.0, np.nan, 6.0])
