"""Two-body collision studies (paper 'Individual contacts'; docs/model.md §2–§7, §10).

Each study integrates a sphere–sphere (or sphere–wall, `d2=None`) pair with the same contact
function and integrator the bed uses. The frame: the projectile (1) starts `lead` steps of
approach above its target (the phase inside a step at which the interaction starts), the
relative velocity of 1 against its target is `speed · (−ẑ + tan(angle) x̂)`; speeds are relative normal approach speeds (m/s), angles are
from the normal (rad). Unless `dt` is given, Δt follows §7 from the impact's largest overlap
with `steps_per_period` (N_c) steps per equivalent-spring period, and the run lasts
`periods` such periods. Scalar arguments are broadcast: array speeds, angles or diameters give
array results (a `vmap` inside); `jax.vmap` over any `Material` field works too.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxbed import assembly, materials, timestep
from jaxbed.config import ContactModel
from jaxbed.contact.law import ContactHistory
from jaxbed.integrate import Bodies, make_velocity_verlet
from jaxbed.materials import Material

DEFAULT_PERIODS = 3.0
# N_c of the two-body studies: the cheapest of benchmarks/collision_accuracy.py's grid that keeps
# v_c within 0.5 % of its converged value at every contact phase (second order, §6; it was 800
# while the constant adhesion's switch inside a step left a first-order error). The bed's too.
DEFAULT_STEPS_PER_PERIOD = 50
DEFAULT_LEAD = 0.5  # steps of free flight before the interaction starts: the contact begins mid-step


class Collision(NamedTuple):
    """Outcome of one impact. Velocities are of the projectile relative to its target."""

    rebound: Any  # normal separation speed after the impact, 0 if stuck (m/s)
    tangential: Any  # tangential velocity of the centres along x̂ after the impact (m/s)
    tangential_contact: Any  # ... of the contact point, spins included (m/s)
    stuck: Any  # still interacting when the run ends
    contact_time: Any  # duration of the first contact: δ > 0 (JKR: until it breaks) (s)
    max_overlap: Any  # (m)
    dt: Any  # timestep used (s)
    final: Bodies  # the bodies at the end (for conservation checks)
    history: Any  # per step (time, overlap, normal force f_n, tangential force) if asked, else None


def _setup(material, d1, d2, speed, angle, wall_material, model, steps_per_period, dt, lead):
    r1 = 0.5 * d1
    start = model.adhesion_model.interaction_start(materials.wall_constants(material, r1))
    rel = jnp.stack([speed * jnp.tan(angle), 0.0 * speed, -speed])
    law = model.normal_law
    if d2 is None:
        c = materials.wall_constants(material, r1, wall_material, law=law)
        radius = jnp.reshape(r1, (1,))
        mass = jnp.reshape(materials.sphere_mass(material, r1), (1,))
        velocity = rel[None]
        position = jnp.zeros((1, 3))
    else:
        r2 = 0.5 * d2
        c = materials.pair_constants(material, r1, r2, law=law)
        radius = jnp.stack([r1, r2])
        mass = materials.sphere_mass(material, radius)
        share = jnp.stack([mass[1], -mass[0]]) / (mass[0] + mass[1])
        velocity = share[:, None] * rel[None]
        gap = r1 + r2 - start
        position = jnp.stack([jnp.zeros(3), jnp.stack([0.0 * gap, 0.0 * gap, -gap])])
    if dt is None:
        f_adh = model.adhesion_model.pull_off_force(c)
        dt = timestep.collision_timestep(speed, c, f_adh, steps_per_period, law=law)
    position = position.at[0, 2].add(lead * speed * dt)  # the interaction starts `lead` steps in
    zeros = jnp.zeros_like(position)
    bodies = Bodies(position, velocity, zeros, radius, mass, zeros, zeros)
    return bodies, start, model.adhesion_model.release_gap(c), dt


def _make_forces(model: ContactModel, wall: bool, start):
    """The two-body forces through `jaxbed.assembly`, on one slot: the pair (0, 1), or sphere 0
    against the plane δ = 0 at `start` below it."""
    one, other = jnp.zeros((1,), jnp.int32), jnp.ones((1,), jnp.int32)
    pair_forces = assembly.make_pair_forces(model, lambda x_j, x_i: x_j - x_i)
    wall_forces = assembly.make_wall_forces(model)

    def forces(b: Bodies, history, material, wall_material, dt):
        if wall:
            point = jnp.stack([0.0, 0.0, -(b.radius[0] - start)])[None]
            s = wall_forces(b, one, point, jnp.array([[0.0, 0.0, 1.0]]), True, history,
                            material, wall_material, dt)
            force, torque = s.forces.force, b.radius[:1, None] * s.torque_arm
        else:
            s = pair_forces(b, one, other, True, history, material, dt)
            force = jnp.concatenate([s.forces.force, -s.forces.force])
            torque = b.radius[:, None] * jnp.concatenate([s.torque_arm, s.torque_arm])
        force, torque = force.astype(b.force.dtype), torque.astype(b.force.dtype)  # from the law's
        return force, torque, s.forces.history, (s.geometry.overlap[0], s.forces)

    return forces


@functools.partial(jax.jit, static_argnames=("model", "steps_per_period", "periods", "n_steps",
                                             "history"))
def _impact(material, d1, d2, speed, angle, wall_material, dt, lead, model, steps_per_period,
            periods, n_steps, history):
    wall = d2 is None
    bodies, start, release, dt = _setup(material, d1, d2, speed, angle, wall_material, model,
                                        steps_per_period, dt, lead)
    n_steps = n_steps or int(math.ceil(periods * steps_per_period))
    forces = _make_forces(model, wall, start)
    step = make_velocity_verlet(lambda b, hist, dt: forces(b, hist, material, wall_material, dt))

    def body(carry, _):
        b, hist, t_contact, left, max_overlap = carry
        b, hist, (overlap, f) = step(b, hist, dt)
        touching = f.touching[0]
        t_contact = t_contact + jnp.where(touching & ~left, dt, 0.0)
        left = left | (~touching & (t_contact > 0))
        out = (overlap, f.normal_force[0], f.tangential[0]) if history else None
        return (b, hist, t_contact, left, jnp.maximum(max_overlap, overlap)), out

    init = (bodies, ContactHistory.zeros((1,)), 0.0 * dt, jnp.array(False), -jnp.inf * dt)
    (b, _, t_contact, _, max_overlap), out = jax.lax.scan(body, init, None, length=n_steps)

    if wall:
        v_rel, spin_lever = b.velocity[0], b.radius[0] * b.spin[0]
        final_gap = b.position[0, 2] + (b.radius[0] - start) - b.radius[0]
    else:
        v_rel = b.velocity[0] - b.velocity[1]
        spin_lever = b.radius[0] * b.spin[0] + b.radius[1] * b.spin[1]
        final_gap = b.position[0, 2] - b.position[1, 2] - b.radius[0] - b.radius[1]
    n = jnp.array([0.0, 0.0, -1.0])
    contact_v = v_rel + jnp.cross(spin_lever, n)
    stuck = final_gap < release
    rebound = jnp.where(stuck, 0.0, v_rel[2])
    if history:
        overlap, f_n, f_t = out
        out = (dt * jnp.arange(1, n_steps + 1), overlap, f_n, f_t)
    return Collision(rebound, v_rel[0], contact_v[0], stuck, t_contact, max_overlap, dt, b, out)


def _broadcast_call(fn, *args):
    """Call the scalar `fn` on broadcast array arguments (vmapped over the flattened batch)."""
    arrays = jnp.broadcast_arrays(*[jnp.asarray(a, dtype=float) for a in args])
    shape = arrays[0].shape
    if not shape:
        return fn(*arrays)
    flat = [a.reshape(-1) for a in arrays]
    out = jax.vmap(fn)(*flat)
    return jax.tree_util.tree_map(lambda x: x.reshape(shape + x.shape[1:]), out)


def oblique(material: Material, d1, d2, speed, angle, *, model: ContactModel = ContactModel(),
            wall_material: Material | None = None,
            steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
            periods: float = DEFAULT_PERIODS, dt=None, n_steps: int | None = None,
            history: bool = False, lead=DEFAULT_LEAD) -> Collision:
    """Impact at normal approach `speed` (m/s) and `angle` from the normal (rad); d2=None: a wall.
    The interaction starts `lead` steps after t = 0 (its phase inside a step; array: broadcast)."""
    if d2 is None:
        fn = lambda a, v, th, k: _impact(material, a, None, v, th, wall_material, dt, k, model,
                                         steps_per_period, periods, n_steps, history)
        return _broadcast_call(fn, d1, speed, angle, lead)
    fn = lambda a, b, v, th, k: _impact(material, a, b, v, th, wall_material, dt, k, model,
                                        steps_per_period, periods, n_steps, history)
    return _broadcast_call(fn, d1, d2, speed, angle, lead)


def head_on(material: Material, d1, d2, speed, **options) -> Collision:
    """Head-on impact at relative `speed` (m/s): rebound, stuck flag, contact time, largest
    overlap and, with history=True, the overlap history (paper Figs. 3, 5)."""
    return oblique(material, d1, d2, speed, 0.0, **options)


class CriticalVelocity(NamedTuple):
    velocity: Any  # estimate of v_c: geometric mean of the bracket (m/s); 0 without adhesion
    lower: Any  # largest speed found to stick
    upper: Any  # smallest speed found to separate
    bracketed: Any  # the initial bracket stuck at its bottom and separated at its top


def velocity_scale(material: Material, d1, d2):
    """√(K_n/m*) (F_a/K_n)^{5/6}: the speed that makes the adhesive head-on collision
    dimensionless, v_c = V_c(α) · this scale ∝ E*^{-1/3} Δγ^{5/6} r*^{2/3} m*^{-1/2}."""
    c = (materials.wall_constants(material, 0.5 * d1) if d2 is None
         else materials.pair_constants(material, 0.5 * d1, 0.5 * d2))
    return jnp.sqrt(c.k_n / c.m_eff) * (materials.pull_off_force(c) / c.k_n) ** (5.0 / 6.0)


def critical_velocity(material: Material, d1, d2, *, model: ContactModel = ContactModel(),
                      bracket=(1e-2, 1e2), points: int = 15, rounds: int = 6,
                      **options) -> CriticalVelocity:
    """Smallest head-on speed at which the pair separates (paper Fig. 4), by a batched
    bisection: each round evaluates `points` speeds spaced geometrically inside the bracket at
    once and keeps the sub-interval where sticking turns into separating. `bracket` is in units
    of `velocity_scale`; the relative width after `rounds` is bracket ratio^(1/(points+1)^rounds).
    """
    if not model.adhesion_model.adhesive:
        zero = jnp.zeros_like(jnp.asarray(d1, dtype=float))
        return CriticalVelocity(zero, zero, zero, jnp.ones_like(zero, dtype=bool))
    scale = velocity_scale(material, d1, d2)
    log_lo = jnp.log(bracket[0] * scale)
    log_hi = jnp.log(bracket[1] * scale)
    fractions = jnp.linspace(0.0, 1.0, points + 2)

    def sticks(log_v):
        return head_on(material, d1, d2, jnp.exp(log_v), model=model, **options).stuck

    ends = sticks(jnp.stack([log_lo, log_hi]))
    bracketed = ends[0] & ~ends[1]

    def round_(carry, _):
        lo, hi = carry
        grid = lo + (hi - lo) * fractions
        stuck = sticks(grid[1:-1])
        flags = jnp.concatenate([jnp.array([True]), stuck, jnp.array([False])])
        k = jnp.argmax(~flags) - 1  # last sticking point before the first separating one
        return (grid[k], grid[k + 1]), None

    (lo, hi), _ = jax.lax.scan(round_, (log_lo, log_hi), None, length=rounds)
    return CriticalVelocity(jnp.exp(0.5 * (lo + hi)), jnp.exp(lo), jnp.exp(hi), bracketed)
