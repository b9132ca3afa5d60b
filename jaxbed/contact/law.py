"""The composed contact force: normal + adhesion + tangential for a batch of contacts.

`make_contact_force(model)` builds the one function that both the two-body studies
(`jaxbed.collision`) and the bed (`jaxbed.dem`) call, so what the collision tests verify is what
the bed runs. The model (`jaxbed.config.ContactModel`) is static: a scene without friction or
adhesion never compiles them. Every compiled path runs through this module, so importing it
makes `Material` a JAX pytree (`jaxbed.materials.register_pytree`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from jaxbed import materials
from jaxbed.config import ContactModel
from jaxbed.contact import jkr, normal, tangential, window
from jaxbed.contact.vector import cross, dot, safe_divide, safe_norm
from jaxbed.contact.constants import PairConstants

materials.register_pytree()


class ContactGeometry(NamedTuple):
    """Where and how fast a batch of contacts (i against j) touch (§2)."""

    normal: Any  # n̂, (..., 3), from i to j
    overlap: Any  # δ, (...), > 0 in contact
    velocity: Any  # v_ij at the contact point over the drift (half-step velocities), (..., 3)
    spin_sum: Any  # ω_i + ω_j over the drift, (..., 3)
    predicted: Any = None  # v_ij predicted at the force time (§6); None: `velocity`

    @property
    def kick_velocity(self):
        """v_ij at the force time: what the dashpots see (§6)."""
        return self.velocity if self.predicted is None else self.predicted


class ContactHistory(NamedTuple):
    """Per-contact memory: the tangential spring ξ and the contact's normal n̂, which the spring
    is rotated from (§5) and which is zero where no contact exists (a JKR contact is held while
    it is not, §4), and the net normal force of the last evaluation, which the dashpot's solve
    takes out of the velocity predicted from it (§6)."""

    spring: Any  # (..., 3)
    normal: Any  # (..., 3), zero outside a contact
    net_normal: Any  # f_n − F_adh at the slot's last force evaluation (N), (...)

    @classmethod
    def zeros(cls, shape=()):
        z = jnp.zeros(tuple(shape) + (3,))
        return cls(z, z, jnp.zeros(tuple(shape)))


class ContactForces(NamedTuple):
    force: Any  # total force on i, (..., 3); j receives its negative
    tangential: Any  # f_t on i, (..., 3)
    normal_force: Any  # Tsuji repulsion f_n (JKR: 4E*a³/(3r*) and its dashpot), (...)
    adhesion: Any  # adhesive magnitude F_adh, (...)
    touching: Any  # the contact exists: δ > 0 (JKR: made, or held until δ = −δ_c)
    slipping: Any  # Coulomb limit reached
    history: ContactHistory


def _pair_velocity(n, velocity_i, velocity_j, spin_i, spin_j, radius_i, radius_j):
    lever = radius_i[..., None] * spin_i + radius_j[..., None] * spin_j
    return velocity_i - velocity_j + cross(lever, n)


def pair_geometry(separation, velocity_i, velocity_j, spin_i, spin_j, radius_i, radius_j,
                  valid=True, predicted=None, dtype=None):
    """Geometry of spheres i, j with `separation` = x_j − x_i (minimum image). Invalid slots
    (padding) get a negative overlap, so they never touch. `predicted`: the (velocity_i,
    velocity_j, spin_i, spin_j) predicted at the force time (§6), if the dashpots should see
    them. n̂ and δ are formed in the dtype of `separation` and the radii, then cast to `dtype`
    (the law's, `ContactModel.law_dtype`) if given."""
    distance = safe_norm(separation)
    n = separation * safe_divide(1.0, distance)[..., None]
    overlap = jnp.where(valid, radius_i + radius_j - distance, -1.0)
    if dtype is not None:
        n, overlap, radius_i, radius_j = (x.astype(dtype) for x in (n, overlap, radius_i,
                                                                    radius_j))
    v = _pair_velocity(n, velocity_i, velocity_j, spin_i, spin_j, radius_i, radius_j)
    kick = None if predicted is None else _pair_velocity(n, *predicted, radius_i, radius_j)
    return ContactGeometry(n, overlap, v, spin_i + spin_j, kick)


def plane_geometry(position, velocity, spin, radius, point, inward_normal, predicted=None,
                   dtype=None):
    """Geometry of spheres against the plane through `point` with `inward_normal` (§2, §6):
    the wall is a body at rest of infinite mass; n̂ points from the sphere into the wall.
    `predicted`: the (velocity, spin) predicted at the force time, and `dtype`, as in
    `pair_geometry`."""
    n = -jnp.broadcast_to(inward_normal, position.shape)
    overlap = radius - dot(position - point, inward_normal)
    if dtype is not None:
        n, overlap, radius = (x.astype(dtype) for x in (n, overlap, radius))
    v = velocity + cross(radius[..., None] * spin, n)
    kick = None if predicted is None else predicted[0] + cross(radius[..., None] * predicted[1], n)
    return ContactGeometry(n, overlap, v, spin, kick)


def torques(forces: ContactForces, geometry: ContactGeometry, radius_i, radius_j=None):
    """Contact torques T_i = r_i n̂ × f_t and T_j = r_j n̂ × f_t (§5)."""
    arm = cross(geometry.normal, forces.tangential)
    t_i = radius_i[..., None] * arm
    return t_i if radius_j is None else (t_i, radius_j[..., None] * arm)


def _normal_law(model: ContactModel):
    """normal(constants, geometry, history, dt) -> (f_n, F_adh, tangential.Stiffness) of the
    model's normal law (§3, §4, §6)."""
    breaks_at = model.adhesion_model.breaks_at
    if breaks_at is not None:
        def held_law(c: PairConstants, g: ContactGeometry, history: ContactHistory, dt):
            held = jnp.any(history.normal != 0, axis=-1)
            kick, law_dt = (g.kick_velocity, dt) if model.swept else (g.velocity, 0.0 * dt)
            f = jkr.at_force_time(g.overlap, dot(kick, g.normal), held, history.net_normal, c,
                                  law_dt, breaks_at)
            travel = (dt * window.drift_fraction(g.overlap, dot(g.velocity, g.normal), dt,
                                                 f.start) if model.swept else dt)
            return f.repulsion, f.adhesion, tangential.radius_stiffness(f.held, f.radius,
                                                                        f.covered, c, travel)
        return held_law

    adhesion_force, law = model.adhesion_model.force, model.normal_law

    def elastic_law(c: PairConstants, g: ContactGeometry, history: ContactHistory, dt):
        if model.swept:
            f_n, f_adh, powers = normal.at_force_time(g.overlap, dot(g.kick_velocity, g.normal),
                                                      history.net_normal, c, dt, adhesion_force,
                                                      law)
        else:
            powers = None
            f_n = normal.point_force(g.overlap, dot(g.velocity, g.normal), c, law)
            f_adh = adhesion_force(g.overlap, c, 0.0)
        travel = (dt * window.drift_fraction(g.overlap, dot(g.velocity, g.normal), dt)
                  if model.swept else None)
        return f_n, f_adh, law.tangential(g.overlap, c, dt, powers, travel)

    return elastic_law


def _located_force(model: ContactModel, c: PairConstants, g: ContactGeometry,
                   history: ContactHistory, spring, drift, kick, f_n, f_adh, limit, stiffness,
                   dt):
    """(f_t, ξ, slipping) with the step's stick/slip events located (§6 item 3) where the
    contact lasted through the step (`tangential.located_spring`; the force the kick window's
    mean, `tangential.window_force`). The step's start is rebuilt from the history: the
    overlap drifted back, δ − v_n Δt, its k_t, η_t and adhesion, and the slot's last net
    normal force. Elsewhere (a contact starting) the step law's, `tangential.spring_force`;
    `drift`, `kick`: v_t over the drift and at the force time; `limit`: F_N at the force time
    (`Coulomb.normal`)."""
    lasted = jnp.any(history.normal != 0, axis=-1) & stiffness.touching
    overlap = g.overlap - dot(g.velocity, g.normal) * dt
    width = window.half_width(dot(g.kick_velocity, g.normal), dt) if model.swept else 0.0
    before = model.normal_law.tangential(overlap, c, dt)
    adhesion_before = model.adhesion_model.force(overlap, c, width)
    signed = model.coulomb_model.signed
    speed = safe_norm(g.kick_velocity if model.swept else g.velocity)
    step = tangential.located_spring(spring, drift, kick, speed, stiffness, before,
                                     signed(history.net_normal + adhesion_before,
                                            adhesion_before), signed(f_n, f_adh), c.friction)
    grown = spring + drift * jnp.expand_dims(stiffness.travel, -1)
    f_t, spring, slipping = tangential.capped_force(
        jnp.where(lasted[..., None], step.spring, grown), kick, stiffness, limit, c)
    return (jnp.where(lasted[..., None], tangential.window_force(f_t, step), f_t), spring,
            slipping)


def make_contact_force(model: ContactModel):
    """Build contact_force(constants, geometry, history, dt) -> ContactForces (§3–§5)."""
    normal_law = _normal_law(model)

    def contact_force(c: PairConstants, g: ContactGeometry, history: ContactHistory, dt):
        f_n, f_adh, stiffness = normal_law(c, g, history, dt)
        net = f_n - f_adh
        force = -net[..., None] * g.normal
        touching = stiffness.touching
        normal_memory = jnp.where(touching[..., None], g.normal, 0.0)
        if not model.friction:
            zero = jnp.zeros_like(force)
            return ContactForces(force, zero, f_n, f_adh, touching, jnp.zeros_like(touching),
                                 ContactHistory(history.spring, normal_memory, net))
        kick = g.kick_velocity if model.swept else g.velocity
        tangent = lambda v: v - dot(v, g.normal)[..., None] * g.normal
        spring = tangential.rotate_spring(history.spring, history.normal, g.normal, g.spin_sum, dt)
        limit = model.coulomb_model.normal(f_n, f_adh)
        if model.stick_slip == "located":
            f_t, spring, slipping = _located_force(model, c, g, history, spring,
                                                   tangent(g.velocity), tangent(kick), f_n,
                                                   f_adh, limit, stiffness, dt)
        else:
            f_t, spring, slipping = tangential.spring_force(spring, tangent(g.velocity),
                                                            tangent(kick), stiffness, limit, c)
        history = ContactHistory(spring, normal_memory, net)
        return ContactForces(force + f_t, f_t, f_n, f_adh, touching, slipping, history)

    return contact_force
