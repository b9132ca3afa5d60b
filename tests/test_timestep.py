"""The particle timestep of docs/model.md §7: the equivalent linear spring's period and the
largest overlap of a head-on impact, against their closed forms."""

import math

import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import materials, timestep
from jaxbed.materials import Material

PAIR = materials.pair_constants(Material(), 30e-6, 25e-6)


def test_contact_period_is_that_of_the_spring_storing_the_hertz_energy():
    """k_eq δ²/2 = (2/5) K_n δ^{5/2} gives k_eq = (4/5) K_n √δ and T = 2π √(m*/k_eq)."""
    delta = 3e-8
    k_eq = 0.8 * float(PAIR.k_n) * math.sqrt(delta)
    assert 0.5 * k_eq * delta**2 == pytest.approx(0.4 * float(PAIR.k_n) * delta**2.5, rel=1e-14)
    assert float(timestep.contact_period(delta, PAIR)) == pytest.approx(
        2 * math.pi * math.sqrt(float(PAIR.m_eff) / k_eq), rel=1e-14)


def test_impact_overlap_without_adhesion_has_its_closed_form():
    for speed in (1e-3, 0.1, 10.0):
        e_eff, r_eff, m_eff = float(PAIR.e_eff), float(PAIR.r_eff), float(PAIR.m_eff)
        closed = (15 * m_eff * speed**2 / (16 * e_eff * math.sqrt(r_eff))) ** 0.4
        assert float(timestep.impact_overlap(speed, PAIR)) == pytest.approx(closed, rel=1e-12)


def test_impact_overlap_with_adhesion_balances_the_energy():
    """(2/5) K_n δ^{5/2} − F_a δ = ½ m* v², and adhesion deepens the impact."""
    f_a = float(materials.pull_off_force(PAIR))
    for speed in (1e-4, 1e-2, 1.0):
        delta = float(timestep.impact_overlap(speed, PAIR, f_a))
        work = 0.4 * float(PAIR.k_n) * delta**2.5 - f_a * delta
        assert work == pytest.approx(0.5 * float(PAIR.m_eff) * speed**2, rel=1e-9)
        assert delta > float(timestep.impact_overlap(speed, PAIR))


def test_collision_timestep_resolves_the_impact_with_n_c_steps():
    speed, n_c = 0.5, 80
    delta = timestep.impact_overlap(speed, PAIR)
    assert float(timestep.collision_timestep(speed, PAIR, steps_per_period=n_c)) == pytest.approx(
        float(timestep.contact_period(delta, PAIR)) / n_c, rel=1e-14)


@pytest.mark.parametrize("adhesion", ["constant", "jkr", "none"])
def test_the_hosts_timestep_is_the_engines(adhesion):
    """A run's plan (`jaxbed.cost`) takes §7's Δt on the host, in numpy, compiling nothing; it
    is the Δt the engine computes in JAX, to the last bit, for pairs and walls, with a wall
    material of its own, at every modulus."""
    import dataclasses

    import numpy as np

    from jaxbed import dem
    from jaxbed.contact import ContactModel

    config = dem.DEMConfig(model=ContactModel(adhesion=adhesion))
    wall = Material(youngs_modulus=1e9, restitution=0.6)
    for e in (3.162e6, 3.162e8):
        material = Material(youngs_modulus=e)
        for speed, other in ((0.01, None), (1.0, wall)):
            host = timestep.impact_timestep(config, material, 23.8e-6, speed, other, xp=np)
            engine = timestep.impact_timestep(config, material, 23.8e-6, speed, other)
            assert isinstance(host, np.floating)
            assert float(host) == float(engine)
    no_walls = dataclasses.replace(config, walls=False)
    assert float(timestep.impact_timestep(no_walls, Material(), 30e-6, 1.0, xp=np)) == float(
        timestep.impact_timestep(no_walls, Material(), 30e-6, 1.0))
