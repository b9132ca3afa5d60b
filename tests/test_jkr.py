"""JKR adhesion (docs/model.md §4 'JKR'): the contact radius against its defining relation, the
closed-form forces and overlaps, window means against quadrature, and collisions against the
energy balance of the held contact (an independent root-and-quadrature reference), Thornton &
Ning's sticking velocity, the Hertz–Tsuji limit and finite differences."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from jaxbed import ContactModel, Material, collision, materials
from jaxbed.contact import ContactHistory, adhesion, jkr, make_contact_force, pair_geometry

SOFT = Material(youngs_modulus=3.16e6)  # the study's softest modulus: JKR's regime
ELASTIC = SOFT.replace(restitution=1.0)
D = 60e-6
PAIR = materials.pair_constants(SOFT, 0.5 * D, 0.5 * D)
LEADS = 0.5 + np.linspace(0.0, 1.0, 8, endpoint=False)  # contact phases inside a step


def _radius_by_root(overlap, c):
    """a(δ) on the stable branch by bracketing the root of δ = a²/r* − √(2πΔγa/E*) (host)."""
    a_c = (math.pi * c.work_of_adhesion * c.r_eff**2 / (8 * c.e_eff)) ** (1 / 3)
    g = lambda a: a * a / c.r_eff - math.sqrt(2 * math.pi * c.work_of_adhesion * a / c.e_eff) - overlap
    if g(a_c) >= 0:  # δ = −δ_c, to round-off: the branch's end
        return a_c
    return brentq(g, a_c, 10 * (a_c + math.sqrt(c.r_eff * max(overlap, 0.0))), xtol=1e-30,
                  rtol=1e-15)


def _force_by_root(overlap, c):
    a = _radius_by_root(overlap, c)
    return (4 * c.e_eff * a**3 / (3 * c.r_eff)
            - math.sqrt(8 * math.pi * c.work_of_adhesion * c.e_eff * a**3))


C = materials.PairConstants(*map(float, PAIR))


def test_contact_radius_solves_the_jkr_relation():
    overlaps = np.concatenate([np.linspace(-1.0, 0.0, 9), np.geomspace(1e-3, 1e8, 12)])
    a = np.asarray(jkr.reduced_radius(jnp.asarray(overlaps)))
    np.testing.assert_allclose((a**2 - 4 * np.sqrt(a)) / 3, overlaps, rtol=1e-13, atol=1e-14)
    assert np.all(a >= 1.0) and np.all(np.diff(a) > 0)
    assert a[0] == pytest.approx(1.0, abs=1e-12) and a[8] == pytest.approx(2 ** (4 / 3), rel=1e-14)
    for delta in (-0.9 * float(jkr.critical_overlap(C)), 0.0, 3e-9, 2e-7):
        assert float(jkr.contact_radius(delta, C)) == pytest.approx(_radius_by_root(delta, C),
                                                                   rel=1e-12)


def _static_force(overlap, held):
    """The net normal force f_n − F_adh (N, repulsive positive) of the point law at rest."""
    law = make_contact_force(ContactModel(adhesion="jkr", swept=False))
    n = jnp.array([1.0, 0.0, 0.0])
    g = pair_geometry(jnp.array([2 * 0.5 * D - overlap, 0.0, 0.0]), *(jnp.zeros(3),) * 4,
                      jnp.asarray(0.5 * D), jnp.asarray(0.5 * D))
    history = ContactHistory(jnp.zeros(3), n if held else jnp.zeros(3), jnp.zeros(()))
    f = law(PAIR, g, history, 0.0)
    return float(f.normal_force - f.adhesion), bool(f.touching)


def test_closed_form_forces_and_overlaps():
    """The force where a contact is made, −(4/3)πΔγr*; where it breaks, −(5/6)πΔγr*; the least
    force on the branch (the pull-off force) 1.5πΔγr* at −0.4807 δ_c; zero at the zero-load
    radius (9πΔγr*²/(2E*))^{1/3}; and the hysteresis: no force before contact, held after."""
    unit, delta_c = math.pi * C.work_of_adhesion * C.r_eff, float(jkr.critical_overlap(C))
    assert delta_c == pytest.approx(0.75 * (math.pi**2 * C.work_of_adhesion**2 * C.r_eff
                                            / C.e_eff**2) ** (1 / 3), rel=1e-14)
    assert _static_force(1e-18, held=False)[0] == pytest.approx(-4 / 3 * unit, rel=1e-9)
    assert _static_force(-0.999999 * delta_c, held=True)[0] == pytest.approx(-5 / 6 * unit,
                                                                             rel=2e-3)
    assert _static_force(-0.5 * delta_c, held=False) == (0.0, False)
    assert _static_force(-1.000001 * delta_c, held=True) == (0.0, False)
    assert _static_force(-0.5 * delta_c, held=True)[1]
    branch = np.linspace(-delta_c, 0.0, 4001)
    forces = np.array([_force_by_root(x, C) for x in branch])
    assert forces.min() == pytest.approx(-1.5 * unit, rel=1e-6)
    assert branch[forces.argmin()] / delta_c == pytest.approx(jkr.LOAD_CONTROLLED, abs=1e-3)
    assert float(adhesion.get("jkr").pull_off_force(C)) == pytest.approx(1.5 * unit, rel=1e-15)
    a0 = (9 * math.pi * C.work_of_adhesion * C.r_eff**2 / (2 * C.e_eff)) ** (1 / 3)
    zero_load = a0**2 / C.r_eff - math.sqrt(2 * math.pi * C.work_of_adhesion * a0 / C.e_eff)
    assert abs(_static_force(zero_load, held=True)[0]) < 1e-10 * unit
    for overlap in (0.3 * delta_c, 5e-9, 1e-7):
        assert _static_force(overlap, held=True)[0] == pytest.approx(_force_by_root(overlap, C),
                                                                     rel=1e-12)


@pytest.mark.parametrize("low, high", [(-1.0, -0.5), (-1.0, -0.9999), (-0.3, -0.3 + 1e-7),
                                       (0.0, 2.0), (5.0, 5.01), (5.0, 5.0001), (1e3, 1e3 + 0.1)])
def test_window_means_are_the_mean_force(low, high):
    """Both branches of the window mean (antiderivatives, midpoint series) against quadrature."""
    repulsion, adhesive = (float(x) for x in jkr._window_means(jnp.asarray(low), jnp.asarray(high)))
    a = lambda x: float(jkr.reduced_radius(x))
    for got, f in ((repulsion, lambda x: a(x) ** 3 / 6), (adhesive, lambda x: a(x) ** 1.5)):
        want = quad(f, low, high, epsabs=0, epsrel=1e-13, limit=200)[0] / (high - low)
        assert got == pytest.approx(want, rel=1e-10)


def _hysteresis_by_quadrature(c, breaks_at):
    delta_c = float(jkr.critical_overlap(c))
    return -quad(lambda x: _force_by_root(x, c), breaks_at * delta_c, 0.0, epsabs=0,
                 epsrel=1e-12, limit=200)[0]


@pytest.mark.parametrize("breaks_at", [jkr.DISPLACEMENT_CONTROLLED, jkr.LOAD_CONTROLLED])
def test_hysteresis_energy(breaks_at):
    want = _hysteresis_by_quadrature(C, breaks_at)
    assert float(jkr.hysteresis_energy(C, breaks_at)) == pytest.approx(want, rel=1e-9)
    if breaks_at == jkr.DISPLACEMENT_CONTROLLED:  # ΔW ≈ 7.09 (Δγ⁵ r*⁴/E*²)^{1/3}
        scale = (C.work_of_adhesion**5 * C.r_eff**4 / C.e_eff**2) ** (1 / 3)
        assert want / scale == pytest.approx(7.0922, rel=1e-4)


@pytest.mark.parametrize("name", ["jkr", "jkr_pull_off"])
def test_undamped_rebound_is_the_energy_balance_at_second_order(name):
    """½m*v_out² = ½m*v_in² − ΔW at every contact phase, the error falling as Δt² (§6)."""
    breaks_at = adhesion.get(name).breaks_at
    loss = _hysteresis_by_quadrature(C, breaks_at)
    speed = 3.0 * math.sqrt(2 * loss / C.m_eff)
    want = math.sqrt(speed**2 - 2 * loss / C.m_eff)
    errors = [np.abs(np.asarray(collision.head_on(ELASTIC, D, D, speed,
                                                  model=ContactModel(adhesion=name),
                                                  steps_per_period=n, lead=LEADS).rebound)
                     / want - 1).max() for n in (50, 200)]
    assert errors[1] < 3e-5
    assert errors[0] / errors[1] > 10  # second order: 16 (24 and 16 measured)


def test_critical_velocity_is_the_energy_balance_and_thornton_ning():
    """Undamped, v_c = √(2ΔW/m*). Thornton & Ning (1998) give 1.84 (F_c⁵/(E*² r* m*³))^{1/6},
    F_c = 1.5πΔγr*, from a surface energy per surface where Δγ is meant: 2^{5/6} too high."""
    v_c = float(collision.critical_velocity(ELASTIC, D, D, model=ContactModel(adhesion="jkr"),
                                            steps_per_period=200).velocity)
    assert v_c == pytest.approx(math.sqrt(2 * _hysteresis_by_quadrature(C, -1.0) / C.m_eff),
                                rel=3e-4)
    f_c = 1.5 * math.pi * C.work_of_adhesion * C.r_eff
    thornton_ning = 1.84 * (f_c**5 / (C.e_eff**2 * C.r_eff * C.m_eff**3)) ** (1 / 6)
    assert v_c * 2 ** (5 / 6) == pytest.approx(thornton_ning, rel=3e-3)


def test_tsuji_damping_carries_over_as_adhesion_vanishes():
    """Δγ → 0: a → √(r*δ) and the JKR law is §3's Hertz–Tsuji law, whose rebound ratio is e."""
    faint = SOFT.replace(work_of_adhesion=1e-14)
    rebound = collision.head_on(faint, D, D, 0.05, model=ContactModel(adhesion="jkr"),
                                steps_per_period=200).rebound
    assert float(rebound) / 0.05 == pytest.approx(float(SOFT.restitution), rel=2e-4)


def test_softer_particles_stick_more_and_v_c_scales():
    """Damped JKR v_c follows the universal scaling v_c ∝ Δγ^{5/6} E*^{-1/3} (§4 'Softer
    particles'): the same V_c(α) in units of `collision.velocity_scale` at two moduli."""
    model = ContactModel(adhesion="jkr")
    reduced = [float(collision.critical_velocity(SOFT.replace(youngs_modulus=e), D, D, model=model,
                                                 steps_per_period=100).velocity
                     / collision.velocity_scale(SOFT.replace(youngs_modulus=e), D, D))
               for e in (3.16e6, 3.16e8)]
    assert reduced[0] == pytest.approx(reduced[1], rel=2e-3)


def test_gradient_matches_finite_differences():
    """d(rebound)/d(ln Δγ) of a damped adhesive impact at a fixed Δt: AD against central
    differences of the same discrete map."""
    dt = float(collision.head_on(SOFT, D, D, 2e-3, model=ContactModel(adhesion="jkr")).dt)

    def rebound(log_gamma):
        m = SOFT.replace(work_of_adhesion=jnp.exp(log_gamma))
        return collision.head_on(m, D, D, 2e-3, model=ContactModel(adhesion="jkr"), dt=dt,
                                 n_steps=400).rebound

    x, h = math.log(5e-5), 1e-5
    grad = float(jax.grad(rebound)(x))
    fd = (float(rebound(x + h)) - float(rebound(x - h))) / (2 * h)
    assert np.isfinite(grad) and grad < 0  # more adhesion, a slower rebound
    assert grad == pytest.approx(fd, rel=1e-4)
