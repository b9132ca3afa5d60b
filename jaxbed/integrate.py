"""Velocity Verlet with rotation (docs/model.md §6): half kick, drift, force, half kick."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp


class Bodies(NamedTuple):
    """Spheres as the integrator sees them; `force`/`torque` are those at `position`."""

    position: Any  # (n, 3) m, float64
    velocity: Any  # (n, 3) m/s
    spin: Any  # (n, 3) rad/s
    radius: Any  # (n,) m
    mass: Any  # (n,) kg
    force: Any  # (n, 3) N
    torque: Any  # (n, 3) N m


def inertia(bodies: Bodies):
    """I = (2/5) m r² of solid spheres."""
    return 0.4 * bodies.mass * bodies.radius**2


def half_kick(b: Bodies, dt) -> Bodies:
    h = 0.5 * dt
    return b._replace(velocity=b.velocity + h * b.force / b.mass[:, None],
                      spin=b.spin + h * b.torque / inertia(b)[:, None])


def predicted(b: Bodies, dt):
    """(velocity, spin) at the force time of a step, predicted from the half-step ones and the
    last forces, v + ½Δt F/m (§6): what the dashpots see."""
    h = 0.5 * dt
    return (b.velocity + h * b.force / b.mass[:, None],
            b.spin + h * b.torque / inertia(b)[:, None])


def make_velocity_verlet(force_fn: Callable):
    """step(bodies, aux, dt) -> (bodies, aux, extra).

    `force_fn(bodies, aux, dt) -> (force, torque, aux, extra)` evaluates the forces at the
    drifted positions with the half-step velocities (as LAMMPS does); `aux` carries what the
    forces remember (contact springs).
    """

    def step(bodies: Bodies, aux, dt):
        b = half_kick(bodies, dt)
        b = b._replace(position=b.position + dt * b.velocity)
        force, torque, aux, extra = force_fn(b, aux, dt)
        b = half_kick(b._replace(force=force, torque=torque), dt)
        return b, aux, extra

    return step


def kinetic_energy(b: Bodies):
    """Translational + rotational kinetic energy (J)."""
    return 0.5 * jnp.sum(b.mass * jnp.sum(b.velocity**2, -1)) + 0.5 * jnp.sum(
        inertia(b) * jnp.sum(b.spin**2, -1))
