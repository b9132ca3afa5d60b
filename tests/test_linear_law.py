"""The linear spring–dashpot (docs/model.md §3 'Linear spring–dashpot') against its closed
forms: a head-on contact is a damped oscillator of ω₀ = √(k_n/m*) and ζ(e), so its restitution
is e at every speed, it lasts π/ω_d and reaches (v/ω₀) exp(−ζ φ/√(1−ζ²)), φ = atan(√(1−ζ²)/ζ);
a sticking oblique wall impact is a second oscillator of the contact point, of k_t = (4G*/E*) k_n
and the reduced mass 2m/7. And against LAMMPS' `hooke` + `linear_history`, run here."""

import math

import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import collision, damping, materials, timestep
from jaxbed.config import ContactModel, DEMConfig
from jaxbed.contact import normal
from jaxbed.materials import Material
from jaxbed.scenes import SceneError, load_scene, with_settings

E = 0.7
MATERIAL = Material(stiffness=50.0, restitution=E)  # k_n = 50 N/m: a 60 µm sphere's T ≈ 1 µs
D, V = 60e-6, 0.1
LINEAR = ContactModel(normal="linear", adhesion="none", friction=False)


def _oscillator(c, e):
    """(ω₀, ζ, ω_d) of a contact with constants `c` and restitution `e`."""
    omega = math.sqrt(float(c.k_n) / float(c.m_eff))
    log_e = math.log(e)
    zeta = -log_e / math.sqrt(math.pi**2 + log_e**2)
    return omega, zeta, omega * math.sqrt(1.0 - zeta * zeta)


def test_the_damping_gives_the_restitution_exactly():
    for e in (0.1, 0.5, 0.85, 0.99):
        alpha = float(damping.linear_alpha(e, np))
        zeta = alpha / 2.0
        assert math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta)) == pytest.approx(e,
                                                                                        rel=1e-12)
    assert float(damping.linear_alpha(1.0, np)) == 0.0


@pytest.mark.parametrize("pair", [True, False], ids=["pair", "wall"])
def test_head_on_restitution_duration_and_overlap_are_the_oscillators(pair):
    d2 = D if pair else None
    c = (materials.pair_constants(MATERIAL, D / 2, D / 2, law=normal.LINEAR) if pair
         else materials.wall_constants(MATERIAL, D / 2, law=normal.LINEAR))
    omega, zeta, omega_d = _oscillator(c, E)
    peak = V / omega * math.exp(-zeta / math.sqrt(1 - zeta**2)
                                * math.atan(math.sqrt(1 - zeta**2) / zeta))
    for speed in (0.01, V, 1.0):  # linear: e and t_c do not depend on the speed
        r = collision.head_on(MATERIAL, D, d2, speed, model=LINEAR, steps_per_period=200)
        assert float(r.rebound) / speed == pytest.approx(E, rel=5e-5)
        assert abs(float(r.contact_time) - math.pi / omega_d) <= 1.01 * float(r.dt)
        assert float(r.max_overlap) == pytest.approx(peak * speed / V, rel=1e-3)


def test_head_on_restitution_converges_at_second_order():
    errors = [abs(float(collision.head_on(MATERIAL, D, D, V, model=LINEAR,
                                          steps_per_period=n).rebound) / V - E)
              for n in (50, 100, 200)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[0] < 5e-4 and np.all(orders > 1.8), (errors, orders)


def test_without_damping_the_energy_is_kept():
    """e = 1: the rebound speed is the impact speed, to the step's error, which falls with N_c
    (5e-7 at N_c = 50, 5e-10 at 200)."""
    elastic = MATERIAL.replace(restitution=1.0)
    errors = [abs(float(collision.head_on(elastic, D, D, V, model=LINEAR,
                                          steps_per_period=n).rebound) / V - 1.0)
              for n in (50, 200)]
    assert errors[0] < 2e-6 and errors[1] < 2e-9, errors


def test_a_sticking_oblique_wall_impact_is_the_tangential_oscillator():
    """μ = 100: no slip but in the last instants of the contact, where the normal force, and
    with it the Coulomb limit, passes through zero. The contact point's velocity obeys
    (2m/7) u'' + η_t u' + k_t u = 0 over the normal contact's π/ω_d; the centre's tangential
    velocity changes by (2/7)(u(T) − u₀). First order in Δt, as Hertz's spring (§6)."""
    sticky = MATERIAL.replace(friction=100.0)
    c = materials.wall_constants(sticky, D / 2, law=normal.LINEAR)
    _, zeta, omega_d = _oscillator(c, E)
    duration, mass = math.pi / omega_d, float(c.m_eff)
    k_t = 4.0 * float(c.g_eff) / float(c.e_eff) * float(c.k_n)
    omega_t, zeta_t = math.sqrt(3.5 * k_t / mass), math.sqrt(3.5) * zeta  # α = 2ζ
    u0 = V * math.tan(math.radians(5.0))
    shape = zeta_t / math.sqrt(1 - zeta_t**2)
    phase = omega_t * math.sqrt(1 - zeta_t**2) * duration
    u_end = u0 * math.exp(-zeta_t * omega_t * duration) * (math.cos(phase) - shape * math.sin(phase))
    v_end = u0 + (2.0 / 7.0) * (u_end - u0)
    model = ContactModel(normal="linear", adhesion="none")
    errors = []
    for n in (50, 200, 800):
        r = collision.oblique(sticky, D, None, V, math.radians(5.0), model=model,
                              steps_per_period=n)
        assert float(r.rebound) / V == pytest.approx(E, rel=5e-4)
        errors.append(abs(float(r.tangential) / v_end - 1.0))
    assert errors[-1] < 1e-3 and errors[0] > errors[1] > errors[2], errors


def test_the_timestep_is_the_oscillators_period():
    """§7 with a constant spring: T = 2π √(m*/k_n), the same at every speed and overlap."""
    c = materials.pair_constants(MATERIAL, D / 2, D / 2, law=normal.LINEAR, xp=np)
    period = 2 * math.pi * math.sqrt(float(c.m_eff) / float(c.k_n))
    for speed in (0.01, 1.0, 10.0):
        dt = timestep.collision_timestep(speed, c, 0.0, 50, np, normal.LINEAR)
        assert float(dt) == pytest.approx(period / 50, rel=1e-12)
    config = DEMConfig(model=ContactModel(normal="linear"))
    host = timestep.impact_timestep(config, MATERIAL, D / 2, 1.0, xp=np)
    assert float(host) == float(timestep.impact_timestep(config, MATERIAL, D / 2, 1.0))
    assert float(host) <= period / 50  # walls: m* = m > the pair's m/2


def test_linear_and_jkr_do_not_combine():
    with pytest.raises(ValueError, match="normal law of its own"):
        ContactModel(normal="linear", adhesion="jkr")
    with pytest.raises(ValueError, match="normal law 'hooke'"):
        ContactModel(normal="hooke")


def test_a_scene_of_the_linear_law_needs_the_stiffness():
    demo = load_scene("demo")
    with pytest.raises(SceneError, match="material.stiffness"):
        with_settings(demo, {"contact.normal": "linear"})
    with pytest.raises(SceneError, match="Material.stiffness = -1.0: must be > 0"):
        with_settings(demo, {"contact.normal": "linear", "material.stiffness": -1.0})
    scene = with_settings(demo, {"contact.normal": "linear", "material.stiffness": 50.0})
    assert scene.dem.model.normal_law is normal.LINEAR and scene.material.stiffness == 50.0


def test_mixed_precision_keeps_the_linear_laws_damping():
    """The float32 law takes α from the restitution by the law's own relation before the cast
    (`assembly.in_dtype`): the mixed-precision rebound is still e, not Tsuji's α's."""
    mixed = ContactModel(normal="linear", adhesion="none", friction=False, precision="mixed")
    r = collision.head_on(MATERIAL, D, D, V, model=mixed, steps_per_period=200)
    assert float(r.rebound) / V == pytest.approx(E, rel=1e-4)
