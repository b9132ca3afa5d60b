"""The force assembly around the contact law: gather → geometry → pair constants → contact law
(docs/model.md §2–§5). The bed (`jaxbed.dem`, on its list slots) and the two-body studies
(`jaxbed.collision`, on one slot) both call these, then sum the slot forces on their bodies
(§6: f on i, −f on j; torques r n̂ × f_t on both).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp

from jaxbed import materials
from jaxbed.contact import (ContactForces, ContactGeometry, ContactHistory, ContactModel,
                            make_contact_force, pair_geometry, plane_geometry)
from jaxbed.contact.vector import cross
from jaxbed.integrate import Bodies, predicted
from jaxbed.materials import Material, PairConstants


class SlotForces(NamedTuple):
    """The contact law's result on a batch of slots, with what it was evaluated on."""

    forces: ContactForces  # force on the first body (i, or the sphere against a wall)
    geometry: ContactGeometry
    constants: PairConstants

    @property
    def torque_arm(self):
        """n̂ × f_t per slot: the torque on a body is its radius times this (§5)."""
        return cross(self.geometry.normal, self.forces.tangential)


def make_pair_slots(displacement: Callable):
    """pair_slots(bodies, i, j, valid, material, dt) -> (ContactGeometry, PairConstants) of the
    sphere pairs (i, j) (index arrays), with the velocities predicted at the force time of a
    step of `dt` (§6); `displacement(x_j, x_i)` is x_j − x_i (the minimum image in a periodic
    box); slots where `valid` is False never touch (§2)."""

    def pair_slots(b: Bodies, i, j, valid, material: Material, dt):
        separation = displacement(b.position[j], b.position[i])
        r_i, r_j = b.radius[i], b.radius[j]
        v, w = predicted(b, dt)
        g = pair_geometry(separation, b.velocity[i], b.velocity[j], b.spin[i], b.spin[j], r_i,
                          r_j, valid, (v[i], v[j], w[i], w[j]))
        return g, materials.pair_constants(material, r_i, r_j)

    return pair_slots


def wall_slots(b: Bodies, p, point, inward_normal, valid, material: Material,
               wall_material: Material | None, dt):
    """(ContactGeometry, PairConstants) of spheres p (index array) against the planes through
    `point` with `inward_normal` (per slot), velocities predicted as in `make_pair_slots`;
    slots where `valid` is False never touch (§2)."""
    r = b.radius[p]
    v, w = predicted(b, dt)
    g = plane_geometry(b.position[p], b.velocity[p], b.spin[p], r, point, inward_normal,
                       (v[p], w[p]))
    g = g._replace(overlap=jnp.where(valid, g.overlap, -1.0))
    return g, materials.wall_constants(material, r, wall_material)


def make_pair_forces(model: ContactModel, displacement: Callable):
    """pair_forces(bodies, i, j, valid, history, material, dt) -> SlotForces: the contact law
    (§3–§5) on `make_pair_slots`."""
    pair_slots, contact_force = make_pair_slots(displacement), make_contact_force(model)

    def pair_forces(b: Bodies, i, j, valid, history: ContactHistory, material: Material, dt):
        g, c = pair_slots(b, i, j, valid, material, dt)
        return SlotForces(contact_force(c, g, history, dt), g, c)

    return pair_forces


def make_wall_forces(model: ContactModel):
    """wall_forces(bodies, p, point, inward_normal, valid, history, material, wall_material,
    dt) -> SlotForces: the contact law (§3–§5) on `wall_slots`."""
    contact_force = make_contact_force(model)

    def wall_forces(b: Bodies, p, point, inward_normal, valid, history: ContactHistory,
                    material: Material, wall_material: Material | None, dt):
        g, c = wall_slots(b, p, point, inward_normal, valid, material, wall_material, dt)
        return SlotForces(contact_force(c, g, history, dt), g, c)

    return wall_forces
