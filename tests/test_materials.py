"""Materials, pair constants and the α(e) table (docs/model.md §1–§4), against hand formulas and
an independent solution of the dimensionless collision."""

import math

import jax
import numpy as np
import pytest
from scipy.optimize import brentq

from jaxbed import ContactModel, Material, damping, materials

TABLE1 = Material()


@pytest.mark.parametrize("field, value", [
    ("youngs_modulus", -1.0),
    ("youngs_modulus", 0.0),
    ("poisson_ratio", 0.5),
    ("poisson_ratio", -1.0),
    ("density", 0.0),
    ("restitution", 0.0),
    ("restitution", 1.2),
    ("restitution", 0.5 * damping.MIN_RESTITUTION),
    ("friction", -0.1),
    ("work_of_adhesion", -1e-5),
    ("equilibrium_distance", 0.0),
    ("alpha", -0.1),
    ("youngs_modulus", float("nan")),
    ("density", float("nan")),
    ("alpha", float("inf")),
])
def test_bad_material_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"Material.{field}"):
        Material(**{field: value})


def test_boundary_values_are_accepted():
    Material(restitution=1.0, friction=0.0, work_of_adhesion=0.0, alpha=0.0)
    Material(restitution=damping.MIN_RESTITUTION, poisson_ratio=0.0)


def test_traced_material_is_not_validated():
    """Inside jit the values are unknown; construction must not fail on tracers."""
    assert jax.jit(lambda e: Material(youngs_modulus=e).shear_modulus)(-1.0) < 0


@pytest.mark.parametrize("kwargs, field", [
    ({"adhesion": "jkr2"}, "adhesion"),
    ({"coulomb": "x"}, "coulomb"),
])
def test_bad_contact_model_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ContactModel(**kwargs)


def test_pair_and_wall_constants_match_hand_formulas():
    """§2 for unequal spheres of different materials, and for a sphere on a wall."""
    a = Material(youngs_modulus=3e7, poisson_ratio=0.3, density=2000.0)
    b = Material(youngs_modulus=9e7, poisson_ratio=0.2, density=2500.0)
    r1, r2 = 25e-6, 35e-6
    c = materials.pair_constants(a, r1, r2, b)
    m1, m2 = 2000.0 * 4 / 3 * math.pi * r1**3, 2500.0 * 4 / 3 * math.pi * r2**3
    e_star = 1 / ((1 - 0.09) / 3e7 + (1 - 0.04) / 9e7)
    g_star = 1 / (2 * 1.7 * 1.3 / 3e7 + 2 * 1.8 * 1.2 / 9e7)
    r_star = r1 * r2 / (r1 + r2)
    np.testing.assert_allclose(
        [c.r_eff, c.m_eff, c.e_eff, c.g_eff, c.k_n],
        [r_star, m1 * m2 / (m1 + m2), e_star, g_star, 4 / 3 * e_star * math.sqrt(r_star)],
        rtol=1e-14)
    w = materials.wall_constants(a, r1, b)
    np.testing.assert_allclose([w.r_eff, w.m_eff, w.e_eff], [r1, m1, e_star], rtol=1e-14)


def test_bond_number_of_table1_pair():
    """§1/§4: B = 2π r* Δγ/(m g) with r* = d/4, m = ρπd³/6, i.e. B = 3Δγ/(ρ d² g) ≈ 1.9."""
    d = 60e-6
    expected = 3 * 5e-5 / (2200.0 * d**2 * 9.81)
    assert float(materials.bond_number(TABLE1, d)) == pytest.approx(expected, rel=1e-13)
    assert 1.85 < expected < 1.95


def test_tabor_parameter_hand_formula():
    """μ_T = (r* Δγ²/(E*² ε₀³))^{1/3}, equal spheres: r* = d/4, E* = E/(2(1−ν²)) (§4)."""
    d = 60e-6
    e_star = 3.162e7 / (2 * (1 - 0.33**2))
    expected = (d / 4 * 5e-5**2 / (e_star**2 * 5e-10**3)) ** (1 / 3)
    assert float(materials.tabor_parameter(TABLE1, d)) == pytest.approx(expected, rel=1e-13)


# --- α(e): the dimensionless collision x'' + α x^{1/4} x' + x^{3/2} = 0 (§3) ---------------

@pytest.mark.parametrize("e", [0.05, 0.3, 0.6, 0.85, 0.99])
def test_table_alpha_reproduces_restitution(e):
    """The DOP853 solution at the tabulated α returns e. The table's interpolation error is
    < 1e-8 in α and |de/dα| < 1.5 on the whole table, the solver's ~1e-11: 1e-7 has margin."""
    alpha = float(damping.alpha_from_restitution(e))
    assert damping.restitution_reference(alpha) == pytest.approx(e, abs=1e-7)


def test_alpha_of_table1_by_root_finding():
    """α(0.85) found independently by Brent's method on the reference solution."""
    root = brentq(lambda a: damping.restitution_reference(a) - 0.85, 0.05, 0.2, xtol=1e-13)
    assert float(damping.alpha_from_restitution(0.85)) == pytest.approx(root, abs=1e-8)
    assert float(TABLE1.damping_constant()) == float(damping.alpha_from_restitution(0.85))


def test_alpha_and_restitution_are_inverse():
    """Both interpolate the same monotone table, so each undoes the other to rounding, and
    their derivatives are reciprocal."""
    e = np.random.default_rng(1).uniform(damping.MIN_RESTITUTION, 1.0, 200)
    alpha = np.asarray(damping.alpha_from_restitution(e))
    assert np.all(alpha >= 0)
    np.testing.assert_allclose(damping.restitution_from_alpha(alpha), e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(damping.alpha_from_restitution(damping.restitution_from_alpha(alpha)),
                               alpha, rtol=0, atol=1e-12)
    de = jax.vmap(jax.grad(damping.restitution_from_alpha))(alpha)
    da = jax.vmap(jax.grad(damping.alpha_from_restitution))(e)
    np.testing.assert_allclose(de * da, 1.0, rtol=1e-9)
    assert float(damping.alpha_from_restitution(1.0)) == 0.0
