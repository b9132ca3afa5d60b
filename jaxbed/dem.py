"""The particle phase: state, contact forces on the neighbour lists, one velocity-Verlet step
(docs/model.md §1–§7).

`make_dem_step(config, fns)` builds `step(state, material, wall_material=None, external=None)`
and `make_dem_steps(config, fns)` a loop of them; they are the only places that know its two
stages:
`refresh` (rebuild the lists where the coming step will evaluate forces, if some particle has moved
more than skin/2) and `advance` (one velocity-Verlet step on the lists as they are). The contact
forces of pairs and walls come from `jaxbed.assembly`, the assembly the two-body studies verify,
and the integrator is `jaxbed.integrate.make_velocity_verlet`. Everything that
is off in `DEMConfig` (friction, adhesion, walls, gravity) is never traced. Materials are dynamic
arguments (jit, vmap and grad act on their fields); the particle masses are the state's. An
`ExternalForce` (the gas's drag and pressure force, frozen over a gas step, §8) is an optional
dynamic argument; without it the term is never traced.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.ops import segment_sum

from jaxbed import assembly, materials, neighbors, space, timestep
from jaxbed.config import DEMConfig
from jaxbed.contact.law import ContactHistory
from jaxbed.contact.normal import NormalLaw, elastic_energy
from jaxbed.integrate import Bodies, half_kick, kinetic_energy, make_velocity_verlet, predicted
from jaxbed.materials import Material


class ParticleState(NamedTuple):
    """The particle phase (a pytree of arrays). `bodies.force/torque` are those at `position`."""

    bodies: Bodies  # position float64 (N, 3), x in [0, Lx)
    neighbors: neighbors.Neighbors
    pair_history: ContactHistory  # springs and last net normal forces of the pair slots, (P, ...)
    wall_history: ContactHistory  # ... of the wall slots, (W, ...)
    time: Any  # s
    dt: Any  # s, the step the driver uses next
    step: Any  # int64


class ExternalForce(NamedTuple):
    """A force on each particle held over many steps, linear in its velocity v:
    F = coefficient (velocity − v) + force — the gas's drag γ (u − v) and pressure force
    −V_p ∇P with the gas fields frozen (§8, §9)."""

    coefficient: Any  # γ (N,) (kg/s)
    velocity: Any  # u at the particles (N, 3) (m/s)
    force: Any  # (N, 3) (N)

    def at(self, velocity):
        """The force on particles moving at `velocity` (N, 3) (N)."""
        return self.coefficient[:, None] * (self.velocity - velocity) + self.force


class StepInfo(NamedTuple):
    """Cheap per-step reductions used by the driver's checks."""

    max_overlap_ratio: Any  # max δ/r* over contacts
    max_stiffness: Any  # max ω² = 0.8 K_n √δ / m* over contacts (1/s²), §7
    finite: Any  # all velocities and spins finite


def neighbor_spec(config: DEMConfig, radius, material: Material | None = None,
                  capacities: neighbors.Capacities = neighbors.Capacities()):
    """The list spec of a scene with these radii (host side; capacities are filled by
    `neighbors.allocate`). The contact distance is 2 r_max plus the adhesion range (§4)."""
    r_max = float(np.max(radius))
    reach = float(config.model.adhesion_model.release_gap(
        materials.pair_constants(material or Material(), r_max, r_max)))
    return neighbors.NeighborSpec(
        box=config.box, contact_distance=2.0 * r_max + reach, reach=reach,
        skin=float(config.skin), walls=config.walls, capacities=capacities,
        all_pairs=config.all_pairs, list_skin=config.list_skin, periodic=config.periodic)


def _wall_arrays(config: DEMConfig, b: Bodies, nb: neighbors.Neighbors):
    """The wall slots' particles, planes and validity (padding slots hold particle N)."""
    points, normals = space.wall_planes(config.box, config.periodic)
    p = nb.wall_particle
    return p, jnp.asarray(points)[nb.wall], jnp.asarray(normals)[nb.wall], p < b.position.shape[0]


def omega_squared(overlap, c: materials.PairConstants, law: NormalLaw):
    """ω² = k_eq/m* of the equivalent linear spring (§7: 0.8 K_n √δ / m* for Hertz, k_n/m* for
    the linear law); 0 out of contact."""
    touching = overlap > 0
    return jnp.where(touching, law.spring(jnp.where(touching, overlap, 1.0), c, jnp) / c.m_eff,
                     0.0)


def _max(x):
    return jnp.max(x, initial=0.0)


def outside(config: DEMConfig, position, xp=jnp):
    """Per particle: centre beyond a bounded face of the box, or not finite (§1); `xp` = numpy
    checks a host array without compiling."""
    return space.outside(config.box, config.periodic, position, xp)


# Pair slots per pass of the near-slot loop (`make_pair_sums`), and the fewest slots it runs on:
# a smaller list runs on all slots, its step being mostly the fixed cost of its operations, which
# the loop adds to (docs/facts.md 'Near slots').
NEAR_SLOT_BLOCK = 1024
NEAR_SLOTS_FROM = 4096


def near_pairs(config: DEMConfig, b: Bodies, nb: neighbors.Neighbors, material: Material, dt):
    """Per pair slot: whether the pair can feel a force in the coming force evaluation — centres
    closer than r_i + r_j + reach + Δt(|v̂_i| + |v̂_j|), v̂ the velocities predicted at the
    force time (§6). That distance is twice what the kick window sweeps (½|v̂_n|Δt, §6), so every
    slot outside it gets exactly zero from the contact law (§3–§5) and keeps no spring."""
    b = jax.lax.stop_gradient(b)
    velocity, _ = predicted(b, dt)
    travel = dt * jnp.sqrt(jnp.sum(velocity * velocity, -1))
    r_max = jnp.max(b.radius)
    reach = config.model.adhesion_model.release_gap(materials.pair_constants(
        jax.lax.stop_gradient(material), r_max, r_max))
    return (nb.j < b.position.shape[0]) & space.closer_than(
        config.box, config.periodic, b.position, b.radius, nb.i, nb.j,
        reach + travel[nb.i] + travel[nb.j])


def make_pair_sums(config: DEMConfig, near_only: bool = False):
    """pair_sums(bodies, nb, pair_history, material, dt) -> (force, arm, pair_history, max δ/r*,
    max ω²): each particle's sums of the pair slots' forces (f on i, −f on j, §6) and of their
    torque arms n̂ × f_t (None without friction), in the contact law's dtype.

    All slots: the law on every slot, summed through the partner table (`neighbors.particle_sums`).
    `near_only` (lists of NEAR_SLOTS_FROM slots or more): the law only on the `near_pairs`
    slots, NEAR_SLOT_BLOCK at a time in a loop that stops after the last of them, each pass
    scatter-adding its terms in slot order (as the partner table adds them); every other slot
    contributes the law's exact zero and an empty spring. A fluidized bed, where few slots
    touch, evaluates a fraction of its slots. The loop's trip count depends on the state, so
    this form is for forward runs (jvp and vmap work through it; grad does not: reverse-mode
    runs use all slots)."""
    pair_forces = assembly.make_pair_forces(config.model,
                                            space.minimum_image(config.box, config.periodic))
    friction = config.model.friction

    def limits(s: assembly.SlotForces):
        return (_max(s.geometry.overlap / s.constants.r_eff),
                _max(omega_squared(s.geometry.overlap, s.constants, config.model.normal_law)))

    def all_slots(b: Bodies, nb, history: ContactHistory, material, dt):
        s = pair_forces(b, nb.i, nb.j, nb.j < b.position.shape[0], history, material, dt)
        force = neighbors.particle_sums(s.forces.force, nb.partner_slots, antisymmetric=True)
        arm = (neighbors.particle_sums(s.torque_arm, nb.partner_slots, antisymmetric=False)
               if friction else None)
        return (force, arm, s.forces.history, *limits(s))

    def near_slots(b: Bodies, nb, history: ContactHistory, material, dt):
        n, p = b.position.shape[0], nb.i.shape[0]
        if p < NEAR_SLOTS_FROM:
            return all_slots(b, nb, history, material, dt)
        block = min(NEAR_SLOT_BLOCK, p)
        rank = jnp.cumsum(near_pairs(config, b, nb, material, dt).astype(jnp.int32))
        count = rank[-1]
        dtype = config.model.law_dtype or b.force.dtype

        def one_pass(k, carry):
            force, arm, memory, ratio, stiffness = carry
            wanted = k * block + jnp.arange(1, block + 1, dtype=jnp.int32)
            live = wanted <= count
            slot = jnp.minimum(jnp.searchsorted(rank, wanted), p - 1).astype(jnp.int32)
            i, j = jnp.where(live, nb.i[slot], n), jnp.where(live, nb.j[slot], n)
            s = pair_forces(b, i, j, live, jax.tree.map(lambda m: m[slot], history), material,
                            dt)
            f = s.forces.force
            force = (force.at[i].add(f, indices_are_sorted=True, mode="drop")
                     .at[j].add(-f, mode="drop"))
            if friction:
                a = s.torque_arm
                arm = (arm.at[i].add(a, indices_are_sorted=True, mode="drop")
                       .at[j].add(a, mode="drop"))
            at = jnp.where(live, slot, p)
            memory = jax.tree.map(lambda m, new: m.at[at].set(new, mode="drop"), memory,
                                  s.forces.history)
            r, w2 = limits(s)
            return (force, arm, memory, jnp.maximum(ratio, r.astype(ratio.dtype)),
                    jnp.maximum(stiffness, w2.astype(stiffness.dtype)))

        zero = jnp.zeros((n, 3), dtype)
        empty = jax.tree.map(jnp.zeros_like, history)
        carry = (zero, zero if friction else None, empty, jnp.zeros((), dtype),
                 jnp.zeros((), dtype))
        force, arm, memory, ratio, stiffness = jax.lax.fori_loop(
            0, (count + block - 1) // block, one_pass, carry)
        return force, arm, memory, ratio, stiffness

    return near_slots if near_only else all_slots


def make_forces(config: DEMConfig, near_only: bool = False):
    """forces(bodies, nb, pair_history, wall_history, material, wall_material, dt) ->
    (force, torque, pair_history, wall_history, (max δ/r*, max ω²)): contact forces (§3–§5) on
    the list slots (`make_pair_sums`, `near_only` there), walls (§6) and gravity at
    `bodies.position`."""
    pair_sums = make_pair_sums(config, near_only)
    wall_forces = assembly.make_wall_forces(config.model)
    friction = config.model.friction
    weight = jnp.array([0.0, 0.0, -config.gravity])

    def forces(b: Bodies, nb, pair_history, wall_history, material, wall_material, dt):
        n = b.position.shape[0]
        force, arm, pair_history, ratio, stiffness = pair_sums(b, nb, pair_history, material, dt)
        state_dtype = b.force.dtype  # the law's sums come back to it (`ContactModel.precision`)
        force = force.astype(state_dtype)
        torque = jnp.zeros_like(force)
        if friction:  # T = r n̂ × f_t on both particles (§5)
            torque = b.radius[:, None] * arm.astype(state_dtype)
        if config.walls:
            p, *planes = _wall_arrays(config, b, nb)
            w = wall_forces(b, p, *planes, wall_history, material, wall_material, dt)
            force = force + segment_sum(w.forces.force, p, n, indices_are_sorted=True)
            if friction:
                torque = torque + segment_sum(b.radius[p][:, None] * w.torque_arm, p, n,
                                              indices_are_sorted=True)
            ratio = jnp.maximum(ratio, _max(w.geometry.overlap / b.radius[p]))
            stiffness = jnp.maximum(stiffness, _max(omega_squared(
                w.geometry.overlap, w.constants, config.model.normal_law)))
            wall_history = w.forces.history
        if config.gravity:
            force = force + b.mass[:, None] * weight
        limits = (ratio.astype(state_dtype), stiffness.astype(state_dtype))
        return force, torque, pair_history, wall_history, limits

    return forces


def coming_step(config: DEMConfig, state: ParticleState):
    """(position, sweep) of the coming velocity-Verlet step (§6): where it will evaluate the
    forces (half kick, drift, wrap: the same arithmetic as the step), and a bound on the overlap
    w = ½|v̂_n|Δt a slot's kick window sweeps there, Δt max_k |v̂_k| (the predicted velocities;
    spins move no contact point along n̂; 0 for the point law)."""
    b = half_kick(state.bodies, state.dt)
    position = space.wrap(b.position + state.dt * b.velocity, config.box, config.periodic)
    if not config.model.swept:
        return position, 0.0
    velocity, _ = predicted(jax.lax.stop_gradient(b), state.dt)
    return position, state.dt * jnp.sqrt(jnp.max(jnp.sum(velocity * velocity, -1)))


def any_member(member_axis: str | None):
    """flag -> whether the flag is set for any member of the batch mapped over `member_axis`
    (`jax.vmap(..., axis_name=member_axis)`), the same for all; the flag itself for None. A
    branch on such a flag stays a branch under `vmap` instead of running both sides."""
    if member_axis is None:
        return lambda flag: flag
    return lambda flag: jax.lax.pmax(flag.astype(jnp.int32), member_axis) > 0


def make_refresh(config: DEMConfig, fns: neighbors.NeighborFns, member_axis: str | None = None):
    """refresh(state) -> state whose lists hold every pair that can touch at the coming step's
    force evaluation: rebuilt there (springs carried over, §5) when some particle will have moved
    more than (skin − sweep)/2 since the last rebuild (`coming_step`, `neighbors`).
    needs(state) -> bool says whether it would rebuild. With `member_axis` (a batch under
    `vmap`) every member rebuilds when any needs to."""
    across = any_member(member_axis)

    def needs(state: ParticleState):
        return across(fns.needs_rebuild(state.neighbors, *coming_step(config, state)))

    def refresh(state: ParticleState):
        position, sweep = coming_step(config, state)
        nb, pair_history, wall_history = fns.update(
            state.neighbors, position, state.bodies.radius, state.pair_history,
            state.wall_history, across, sweep)
        return state._replace(neighbors=nb, pair_history=pair_history, wall_history=wall_history)

    return refresh, needs


def make_advance(config: DEMConfig, near_only: bool = False):
    """advance(state, material, wall_material=None, external=None) -> (state, StepInfo): one
    velocity-Verlet step of length `state.dt` (§6) on the lists as they are, x wrapped into
    [0, Lx) (§1); an `ExternalForce` acts at the half-step velocities, as the contacts do.
    `near_only`: the pair forces of `make_pair_sums` (forward only)."""
    forces = make_forces(config, near_only)

    def advance(state: ParticleState, material: Material, wall_material: Material | None = None,
                external: ExternalForce | None = None):
        nb = state.neighbors

        def force_fn(b, histories, dt):
            b = b._replace(position=space.wrap(b.position, config.box, config.periodic))
            force, torque, *histories, extra = forces(b, nb, *histories, material,
                                                      wall_material, dt)
            if external is not None:
                force = force + external.at(b.velocity)
            return force, torque, tuple(histories), extra

        b, (pair_history, wall_history), (ratio, stiffness) = make_velocity_verlet(force_fn)(
            state.bodies, (state.pair_history, state.wall_history), state.dt)
        b = b._replace(position=space.wrap(b.position, config.box, config.periodic))
        finite = jnp.isfinite(jnp.sum(b.velocity) + jnp.sum(b.spin))
        state = ParticleState(b, nb, pair_history, wall_history, state.time + state.dt, state.dt,
                              state.step + 1)
        return state, StepInfo(ratio, stiffness, finite)

    return advance


def merge_info(a: StepInfo, b: StepInfo) -> StepInfo:
    """The reductions of two runs of steps together (maxima; all finite)."""
    return StepInfo(jnp.maximum(a.max_overlap_ratio, b.max_overlap_ratio),
                    jnp.maximum(a.max_stiffness, b.max_stiffness), a.finite & b.finite)


def no_steps_info() -> StepInfo:
    """The reductions over no steps (the start of a merge)."""
    return StepInfo(jnp.zeros(()), jnp.zeros(()), jnp.array(True))


def make_dem_step(config: DEMConfig, fns: neighbors.NeighborFns):
    """step(state, material, wall_material=None, external=None) -> (state, StepInfo): refresh
    the lists if needed, then one velocity-Verlet step of length `state.dt` (§6). Scan it (jit
    and grad work); `make_dem_steps` runs the same two stages with the rebuild test hoisted out
    of the step loop."""
    refresh, _ = make_refresh(config, fns)
    advance = make_advance(config)

    def step(state: ParticleState, material: Material, wall_material: Material | None = None,
             external: ExternalForce | None = None):
        return advance(refresh(state), material, wall_material, external)

    return step


def make_dem_steps(config: DEMConfig, fns: neighbors.NeighborFns, member_axis: str | None = None,
                   near_only: bool = False):
    """steps(state, material, wall_material, n, external=None) -> (state, StepInfo over the
    steps): `n` (traced) steps of `make_dem_step`, the same rebuilds at the same steps. The
    rebuild test is the condition of an inner `while_loop` whose body is the bare `advance`, and
    each inner loop starts from a `refresh`: a `lax.cond` in every step would copy the lists and
    springs each step (≈ 20 % of the step on XLA:CPU). The step is in the program once (the
    demo's chunk: 11.7k → 8.6k StableHLO lines, 4.3 → 3.3 s to compile at LLVM level 0, as
    the first step after a refresh is the inner loop's own). Forward only (reverse-mode AD needs the
    scan of `make_dem_step`). `member_axis`: for a batch under `vmap` (`make_refresh`).
    `near_only`: the contact law on the near slots only (`make_pair_sums`; the same forces to
    round-off), for fluidized beds, where few slots touch."""
    refresh, needs = make_refresh(config, fns, member_axis)
    advance = make_advance(config, near_only)

    def steps(state: ParticleState, material: Material, wall_material: Material | None, n,
              external: ExternalForce | None = None):
        def inner(carry):
            state, k, info, _ = carry
            state, step_info = advance(state, material, wall_material, external)
            return state, k + 1, merge_info(info, step_info), False

        def outer(carry):  # the first step after a refresh runs whatever `needs` says: progress
            state, k, info = carry  # even if it rebuilds at every step (skin < sweep)
            return jax.lax.while_loop(lambda c: (c[1] < n) & (c[3] | ~needs(c[0])), inner,
                                      (refresh(state), k, info, True))[:3]

        state, _, info = jax.lax.while_loop(lambda c: c[1] < n, outer,
                                            (state, jnp.zeros((), jnp.int32), no_steps_info()))
        return state, info

    return steps


def make_prime(config: DEMConfig):
    """prime(state, material, wall_material=None) -> state with the forces and torques at its
    positions (springs not advanced: Δt = 0), as velocity Verlet expects them (§6)."""
    forces = make_forces(config)

    def prime(state: ParticleState, material: Material, wall_material: Material | None = None):
        b = state.bodies
        force, torque, pair_history, wall_history, _ = forces(
            b, state.neighbors, state.pair_history, state.wall_history, material, wall_material,
            0.0 * state.dt)
        return state._replace(bodies=b._replace(force=force, torque=torque),
                              pair_history=pair_history, wall_history=wall_history)

    return prime


class Contacts(NamedTuple):
    """Overlaps and constants of every list slot at the state's positions (measurements)."""

    pair_overlap: Any  # (P,), < 0 out of contact or empty
    pair_constants: materials.PairConstants
    wall_overlap: Any  # (W,)
    wall_constants: materials.PairConstants


def contacts(config: DEMConfig, state: ParticleState, material: Material,
             wall_material: Material | None = None) -> Contacts:
    """Overlaps δ and pair constants on the lists (§2)."""
    b, nb = state.bodies, state.neighbors
    law = config.model.normal_law
    pair_slots = assembly.make_pair_slots(space.minimum_image(config.box, config.periodic), law=law)
    g, pc = pair_slots(b, nb.i, nb.j, nb.j < b.position.shape[0], material, 0.0)
    if config.walls:
        gw, cw = assembly.wall_slots(b, *_wall_arrays(config, b, nb), material, wall_material,
                                     0.0, law=law)
        return Contacts(g.overlap, pc, gw.overlap, cw)
    empty = jnp.zeros((0,))
    return Contacts(g.overlap, pc, empty,
                    materials.wall_constants(material, empty, wall_material, law=law))


def coordination(state: ParticleState, c: Contacts):
    """Particle–particle contacts (δ > 0) of each particle, (N,) int (§10)."""
    touching = (c.pair_overlap > 0).astype(jnp.int32)
    return neighbors.particle_sums(touching, state.neighbors.partner_slots, antisymmetric=False)


def contact_list(config: DEMConfig, state: ParticleState, material: Material,
                 wall_material: Material | None = None) -> dict:
    """Every list slot's contact at the state's positions, as a record frame's `contacts`
    (§3–§5, §10): i, j (a wall as j = −1 − its index: y = 0, y = Ly, z = 0, z = Lz), overlap δ
    (m), the Tsuji repulsion f_n, the adhesive force F_adh and the pull-off force (N), the
    tangential force f_t on i (N, 3-vector), and `touching` (δ > 0) to select the contacts. The
    forces are those of the coming step's start: springs as stored, rotated to the current
    normals, not advanced (Δt = 0)."""
    b, nb, model = state.bodies, state.neighbors, config.model
    n, zero_dt = b.position.shape[0], 0.0 * state.dt

    def columns(i, j, s: assembly.SlotForces):
        return dict(i=i, j=j, overlap=s.geometry.overlap, normal_force=s.forces.normal_force,
                    adhesive_force=s.forces.adhesion, tangential_force=s.forces.tangential,
                    pull_off_force=model.adhesion_model.pull_off_force(s.constants)
                    * jnp.ones_like(s.geometry.overlap), touching=s.forces.touching)

    pair_forces = assembly.make_pair_forces(model, space.minimum_image(config.box, config.periodic))
    parts = [columns(nb.i, nb.j, pair_forces(b, nb.i, nb.j, nb.j < n, state.pair_history,
                                             material, zero_dt))]
    if config.walls:
        p, *planes = _wall_arrays(config, b, nb)
        w = assembly.make_wall_forces(model)(b, p, *planes, state.wall_history, material,
                                            wall_material, zero_dt)
        parts.append(columns(p, -1 - nb.wall, w))
    return {k: jnp.concatenate([part[k] for part in parts]) for k in parts[0]}


def measurements(config: DEMConfig, state: ParticleState, material: Material,
                 wall_material: Material | None = None) -> dict:
    """The driver's series: kinetic energy (J), contacts, wall contacts, mean coordination
    (particle–particle contacts per particle, §10)."""
    c = contacts(config, state, material, wall_material)
    n_contacts = jnp.sum(c.pair_overlap > 0)
    return dict(kinetic_energy=kinetic_energy(state.bodies), contacts=n_contacts,
                wall_contacts=jnp.sum(c.wall_overlap > 0),
                mean_coordination=2.0 * n_contacts / state.bodies.position.shape[0])


def energy(config: DEMConfig, state: ParticleState, material: Material,
           wall_material: Material | None = None) -> dict:
    """Kinetic, elastic (the normal law's springs, pairs and walls) and gravitational energy
    (J); conserved without damping, friction and adhesion (§3, §6)."""
    c, law = contacts(config, state, material, wall_material), config.model.normal_law
    b = state.bodies
    return dict(kinetic=kinetic_energy(b),
                elastic=jnp.sum(elastic_energy(c.pair_overlap, c.pair_constants, law))
                + jnp.sum(elastic_energy(c.wall_overlap, c.wall_constants, law)),
                gravitational=config.gravity * jnp.sum(b.mass * b.position[:, 2]))


def stable_timestep(config: DEMConfig, state: ParticleState, material: Material,
                    wall_material: Material | None = None):
    """Δt of §7: T/N_c minimised over the current contacts (T of the equivalent linear spring at
    their overlap) and over a head-on impact of the smallest particles, with each other and with
    a wall, at max(impact_speed, 2 max|v|) (s)."""
    c = contacts(config, state, material, wall_material)
    b = state.bodies
    period = jnp.inf
    for overlap, k in ((c.pair_overlap, c.pair_constants), (c.wall_overlap, c.wall_constants)):
        touching = overlap > 0
        t = timestep.contact_period(jnp.where(touching, overlap, 1.0), k,
                                    law=config.model.normal_law)
        period = jnp.minimum(period, jnp.min(jnp.where(touching, t, jnp.inf), initial=jnp.inf))
    speed = jnp.maximum(config.impact_speed, 2.0 * jnp.sqrt(jnp.max(jnp.sum(b.velocity**2, -1))))
    impacts = timestep.impact_timestep(config, material, jnp.min(b.radius), speed, wall_material)
    return jnp.minimum(period / config.steps_per_period, impacts)
