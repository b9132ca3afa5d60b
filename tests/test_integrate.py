"""Velocity Verlet with rotation (docs/model.md §6) against exact solutions: constant force and
torque (exact to rounding), the harmonic oscillator (second order, bounded energy error)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed.integrate import Bodies, inertia, kinetic_energy, make_velocity_verlet

MASS, RADIUS = 2.0, 0.5


def _bodies(position, velocity, spin, force=None, torque=None):
    zeros = jnp.zeros((1, 3))
    return Bodies(jnp.asarray([position], float), jnp.asarray([velocity], float),
                  jnp.asarray([spin], float), jnp.asarray([RADIUS]), jnp.asarray([MASS]),
                  zeros if force is None else jnp.asarray([force], float),
                  zeros if torque is None else jnp.asarray([torque], float))


def _run(step, b, dt, n):
    def body(b, _):
        return step(b, None, dt)[0], None

    return jax.lax.scan(body, b, None, length=n)[0]


def test_constant_force_and_torque_are_integrated_exactly():
    force, torque = jnp.array([[0.3, -1.0, 2.0]]), jnp.array([[0.0, 0.2, -0.1]])
    step = make_velocity_verlet(lambda b, aux, dt: (force, torque, aux, None))
    b0 = _bodies([1.0, 2.0, 3.0], [0.1, 0.0, -0.2], [1.0, 0.0, 0.0], force[0], torque[0])
    t, n = 0.37, 100
    b = _run(step, b0, t / n, n)
    a = np.asarray(force) / MASS
    np.testing.assert_allclose(b.position, b0.position + b0.velocity * t + 0.5 * a * t**2,
                               rtol=1e-13)
    np.testing.assert_allclose(b.velocity, b0.velocity + a * t, rtol=1e-13)
    np.testing.assert_allclose(b.spin, b0.spin + torque / inertia(b0)[:, None] * t, rtol=1e-13)


def test_harmonic_oscillator_is_second_order_with_bounded_energy_error():
    k = 3.0
    omega = math.sqrt(k / MASS)
    step = make_velocity_verlet(lambda b, aux, dt: (-k * b.position, jnp.zeros_like(b.position),
                                                    aux, None))

    def error(n):  # after a quarter period, where x = cos(ωt) = 0 moves with the phase error
        b0 = _bodies([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-k, 0.0, 0.0])
        b = _run(step, b0, 0.5 * math.pi / omega / n, n)
        energy = kinetic_energy(b) + 0.5 * k * jnp.sum(b.position**2)
        return abs(float(b.position[0, 0])), abs(float(energy) / (0.5 * k) - 1.0)

    (e1, energy1), (e2, energy2) = error(200), error(400)
    assert e1 / e2 == pytest.approx(4.0, rel=0.05)
    assert energy1 < 1e-4 and energy2 < energy1


def test_kinetic_energy_counts_spin():
    b = _bodies([0.0, 0.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 3.0])
    expected = 0.5 * MASS * 5.0 + 0.5 * 0.4 * MASS * RADIUS**2 * 9.0
    assert float(kinetic_energy(b)) == pytest.approx(expected, rel=1e-15)
