"""The force assembly around the contact law: gather → geometry → pair constants → contact law
(docs/model.md §2–§5). The bed (`jaxbed.dem`, on its list slots) and the two-body studies
(`jaxbed.collision`, on one slot) both call these, then sum the slot forces on their bodies
(§6: f on i, −f on j; torques r n̂ × f_t on both).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxbed import materials
from jaxbed.config import ContactModel
from jaxbed.contact.law import (ContactForces, ContactGeometry, ContactHistory, make_contact_force,
                                pair_geometry, plane_geometry)
from jaxbed.contact.normal import HERTZ, NormalLaw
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


def in_dtype(tree, dtype, law: NormalLaw = HERTZ):
    """`tree` (a Material, a ContactHistory, Δt) with its floating leaves cast to `dtype` (the
    contact law's, `ContactModel.law_dtype`); unchanged for None. A Material's α is taken from
    its restitution, by the normal `law`, before the cast."""
    if dtype is None:
        return tree
    if isinstance(tree, Material):
        tree = tree.replace(alpha=tree.damping_constant(law=law))

    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return jax.tree.map(cast, tree)


def _law_velocities(b: Bodies, dt, dtype):
    """(v, ω, v̂, ω̂) per body in the law's dtype: the half-step velocities and those predicted at
    the force time (§6), cast before they are gathered to the slots."""
    return in_dtype((b.velocity, b.spin, *predicted(b, dt)), dtype)


def make_pair_slots(displacement: Callable, dtype=None, law: NormalLaw = HERTZ):
    """pair_slots(bodies, i, j, valid, material, dt) -> (ContactGeometry, PairConstants) of the
    sphere pairs (i, j) (index arrays), with the velocities predicted at the force time of a
    step of `dt` (§6); `displacement(x_j, x_i)` is x_j − x_i (the minimum image in a periodic
    box); slots where `valid` is False never touch (§2). With a `dtype` (the law's) everything
    after n̂ and δ is in it; the constants are those of the normal `law` (§3)."""

    def pair_slots(b: Bodies, i, j, valid, material: Material, dt):
        separation = displacement(b.position[j], b.position[i])
        r_i, r_j = b.radius[i], b.radius[j]
        v, w, v_hat, w_hat = _law_velocities(b, dt, dtype)
        g = pair_geometry(separation, v[i], v[j], w[i], w[j], r_i, r_j, valid,
                          (v_hat[i], v_hat[j], w_hat[i], w_hat[j]), dtype)
        r_i, r_j = in_dtype((r_i, r_j), dtype)
        return g, materials.pair_constants(in_dtype(material, dtype, law), r_i, r_j, law=law)

    return pair_slots


def wall_slots(b: Bodies, p, point, inward_normal, valid, material: Material,
               wall_material: Material | None, dt, dtype=None, law: NormalLaw = HERTZ):
    """(ContactGeometry, PairConstants) of spheres p (index array) against the planes through
    `point` with `inward_normal` (per slot), velocities predicted, `dtype` and `law` as in
    `make_pair_slots`; slots where `valid` is False never touch (§2)."""
    r = b.radius[p]
    v, w, v_hat, w_hat = _law_velocities(b, dt, dtype)
    g = plane_geometry(b.position[p], v[p], w[p], r, point, inward_normal, (v_hat[p], w_hat[p]),
                       dtype)
    g = g._replace(overlap=jnp.where(valid, g.overlap, -1.0))
    return g, materials.wall_constants(in_dtype(material, dtype, law), in_dtype(r, dtype),
                                       in_dtype(wall_material, dtype, law), law=law)


def _in_state_dtype(history: ContactHistory, like: ContactHistory) -> ContactHistory:
    return ContactHistory(*(x.astype(y.dtype) for x, y in zip(history, like)))


def make_pair_forces(model: ContactModel, displacement: Callable):
    """pair_forces(bodies, i, j, valid, history, material, dt) -> SlotForces: the contact law
    (§3–§5) on `make_pair_slots`, in `model.law_dtype` (its springs returned in the state's)."""
    dtype = model.law_dtype
    pair_slots = make_pair_slots(displacement, dtype, model.normal_law)
    contact_force = make_contact_force(model)

    def pair_forces(b: Bodies, i, j, valid, history: ContactHistory, material: Material, dt):
        g, c = pair_slots(b, i, j, valid, material, dt)
        f = contact_force(c, g, in_dtype(history, dtype), in_dtype(dt, dtype))
        return SlotForces(f._replace(history=_in_state_dtype(f.history, history)), g, c)

    return pair_forces


def make_wall_forces(model: ContactModel):
    """wall_forces(bodies, p, point, inward_normal, valid, history, material, wall_material,
    dt) -> SlotForces: the contact law (§3–§5) on `wall_slots`, in `model.law_dtype`."""
    dtype = model.law_dtype
    contact_force = make_contact_force(model)

    def wall_forces(b: Bodies, p, point, inward_normal, valid, history: ContactHistory,
                    material: Material, wall_material: Material | None, dt):
        g, c = wall_slots(b, p, point, inward_normal, valid, material, wall_material, dt, dtype,
                          model.normal_law)
        f = contact_force(c, g, in_dtype(history, dtype), in_dtype(dt, dtype))
        return SlotForces(f._replace(history=_in_state_dtype(f.history, history)), g, c)

    return wall_forces
