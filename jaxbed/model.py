"""A model and its state: `model, state = build(scene)` (docs/model.md §1, §7, §9).

`Model` is frozen and static: the particle configuration, the gas configuration (or None), the
neighbour-list functions whose spec holds the buffer capacities, the scene's materials as
the default dynamic parameters and its run's `Plan`; `model.engine` is its compiled functions
(cached, shared by equal models). `State` is the pytree that evolves.

A scene's model comes from `build` only: a new bed, a bed branched from a checkpoint
(`initial`), or a run resumed (`build(scene, resume=...)`, from a checkpoint's `Saved` state
or a compact restart). `make_state` makes the model of a bed given as arrays, for a Python
user without a scene. Buffer capacities are derived here only: a new bed's are sized for it,
a saved state's read off its arrays, `Model.reallocate` grows them after an overflow and
`Model.compact` fits them to a bed.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbed import coupled, dem, engine, io, materials, neighbors, particles, restart, space
from jaxbed.config import DEMConfig, GasConfig
from jaxbed.contact.law import ContactHistory
from jaxbed.dem import ParticleState
from jaxbed.state import Materials, State
from jaxbed.gas import grid
from jaxbed.gas.grid import GasState
from jaxbed.integrate import Bodies
from jaxbed.materials import Material
from jaxbed.scenes import Scene


# the springs carried from one set of lists to another, host side: one program, not ~50 eager ops
_remap_memories = jax.jit(neighbors.remap_memories, static_argnums=4)


@dataclasses.dataclass(frozen=True)
class Plan:
    """How a model runs (docs/model.md §7, §10): to `t_end` (s; None: the caller says), in
    chunks of `chunk_steps` steps of the run's unit (gas steps with a gas), at the fixed
    particle Δt `dt` (s) or, None, §7's rule refreshed every chunk, and with every recorded
    frame holding its contacts when `record_contacts`. `driver.run` and
    `ensemble.run_ensemble` take it from the model as the defaults of their arguments; `build`
    plans a scene's run, a model of arrays (`make_state`) has these defaults."""

    t_end: float | None = None
    chunk_steps: int = 1000
    dt: float | None = None
    record_contacts: bool = False

    def given(self, **values) -> Plan:
        """This plan with the `values` that are not None in their place."""
        return dataclasses.replace(self, **{k: v for k, v in values.items() if v is not None})

    def as_meta(self, scene: Scene) -> dict:
        """The plan as a run of `scene` keeps it in its checkpoints and restarts (JSON): the
        scene (`scenes.same_setup` resumes only the same set-up), t_end and chunk_steps; Δt
        and record_contacts are the scene's `run.dt` and `run.record_contacts`."""
        return {"scene": scene.as_recorded(), "t_end": self.t_end,
                "chunk_steps": self.chunk_steps}


class Saved(NamedTuple):
    """A state that a run saved and the plan it ran with, as its checkpoint holds them
    (`Plan.as_meta`; `driver.Checkpoints.latest`); `plan` None or {} for a state saved without
    one (`save_state`): it goes on with the plan of a new run of its scene."""

    state: State
    plan: dict | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class Model:
    """The static half of a simulation (see the module docstring)."""

    config: DEMConfig
    fns: neighbors.NeighborFns  # fns.spec.capacities: the list buffers
    gas: GasConfig | None = None
    materials: Materials = Materials(Material())
    plan: Plan = Plan()

    def __post_init__(self):
        if self.gas is not None:
            coupled.check_domain(self.config, self.gas)

    @property
    def engine(self) -> engine.Engine:
        return engine.engine(self.config, self.fns, self.gas)

    @property
    def capacities(self) -> neighbors.Capacities:
        return self.fns.spec.capacities

    def reallocate(self, start: State, end: State) -> tuple[Model, State]:
        """Larger buffers for the chunk from `start` whose end `end` overflowed: each overflowed
        buffer grows to at least twice its size and to a packed bed's occupancy, and every
        buffer holds the occupancy at both ends with `neighbors.headroom`."""
        spec, old = self.fns.spec, self.capacities
        error = int(end.particles.neighbors.error)
        if error & neighbors.OVERFLOW.candidates:  # the close pairs were counted among too few
            error |= neighbors.OVERFLOW.pairs
        seen = [neighbors.measure(spec, s.particles.bodies.position, s.particles.bodies.radius)
                for s in (start, end)]
        packed = neighbors.packed_capacities(spec, start.particles.bodies.radius)
        grown = [bool(error & bit) for bit in neighbors.OVERFLOW]
        need = neighbors.Capacities(*(max(a, b, p if g else 0)
                                      for a, b, p, g in zip(*seen, packed, grown)))
        minimum = neighbors.Capacities(*(
            max(room, 2 * size if g else size) for room, size, g in
            zip(neighbors.headroom(need, self.config.capacity_factor), old, grown)))
        return self.allocated(start, minimum)

    def fitted(self, states, needs=None) -> tuple[Model, list[State]]:
        """One set of buffers for a batch of `states`: buffer by buffer the largest of each
        state's own `needs` (default: its `allocated` fit at least this model's buffers), and
        every state in it (springs carried) — the buffers an ensemble's members share."""
        if needs is None:
            needs = [self.allocated(s, self.capacities)[0].capacities for s in states]
        union = neighbors.Capacities(*map(max, zip(*needs)))
        placed = [self.allocated(s, union) for s in states]
        return placed[0][0], [s for _, s in placed]

    def particle_dt(self, limit: float) -> float:
        """The particle Δt for a limit of `limit` (s): itself, or with a gas the largest
        Δt_f/n below it (§7, §9)."""
        return self.gas.dt / coupled.sub_steps(self.gas, limit) if self.gas is not None else limit

    def compact(self, state: State) -> tuple[Model, State]:
        """Buffers fitted to the occupancy of `state` × capacity_factor (springs carried), e.g.
        after settling: on all slots every empty pair slot costs as much per step as a full one
        (the coupled chunk's near slots cost less, docs/facts.md 'Near slots')."""
        return self.allocated(state, None)

    def allocated(self, state: State, minimum: neighbors.Capacities | None) -> tuple[Model, State]:
        """`state` in buffers of its occupancy × capacity_factor and at least `minimum`
        (springs carried), and the model of those buffers."""
        p = state.particles
        fns, nb = neighbors.allocate(self.fns.spec, p.bodies.position, p.bodies.radius,
                                     self.config.capacity_factor, minimum)
        n = p.bodies.position.shape[0]
        pair_history, wall_history = _remap_memories(
            p.neighbors, nb, p.pair_history, p.wall_history, n)
        nb = nb._replace(rebuilds=p.neighbors.rebuilds,
                         cell_list_builds=p.neighbors.cell_list_builds)
        p = p._replace(neighbors=nb, pair_history=pair_history, wall_history=wall_history)
        return dataclasses.replace(self, fns=fns), state._replace(particles=p)


def make_state(config: DEMConfig, material: Material, position, radius, velocity=None,
               spin=None, *, dt: float | None = None, wall_material: Material | None = None,
               expect_packed: bool = True, gas: GasConfig | None = None,
               capacities: neighbors.Capacities | None = None) -> tuple[Model, State]:
    """A bed at rest (or with the given velocities and spins, m/s and rad/s) with lists
    allocated, forces primed, Δt fixed or, when `dt` is None, from the §7 rule, and with `gas`
    its gas at rest under the particles' gravity (`coupled.initial_gas_state`). `expect_packed`
    reserves list buffers for a packed bed of these particles (`neighbors.packed_capacities` ×
    capacity_factor), so a loose packing settles without re-allocating; `capacities` gives the
    buffers exactly instead (a restart's, `jaxbed.restart`). Raises ValueError for spheres
    outside the box or interpenetrating (δ/r* > config.max_overlap_ratio)."""
    position, radius, velocity, spin = _checked_arrays(config, position, radius, velocity, spin)
    if dt is not None and not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt = {dt!r}: must be a finite time step > 0 s")
    spec = dem.neighbor_spec(config, radius, material)
    if capacities is not None:
        fns, nb = neighbors.allocate_as(spec, position, radius, capacities)
    else:
        minimum = None
        if expect_packed:
            minimum = neighbors.headroom(neighbors.packed_capacities(spec, radius),
                                         config.capacity_factor)
        fns, nb = neighbors.allocate(spec, position, radius, config.capacity_factor, minimum)
    p = _fresh_particles(nb, position, radius, velocity, spin, material, 1.0 if dt is None else dt)
    model = Model(config, fns, gas, Materials(material, wall_material))
    eng = model.engine
    _check_overlaps(eng, p, model.materials)
    if dt is None:
        p = p._replace(dt=eng.timestep(p, model.materials))
    p = eng.prime(p, model.materials)
    gas_state = None if gas is None else coupled.initial_gas_state(gas, p, config.gravity)
    return model, State(p, gas_state)


@jax.jit
def _fresh_particles(nb, position, radius, velocity, spin, material, dt) -> ParticleState:
    """A particle state on the lists `nb` with no springs and no forces yet, at t = 0."""
    zeros = jnp.zeros_like(position)
    bodies = Bodies(position, velocity, spin, radius, materials.sphere_mass(material, radius),
                    zeros, zeros)
    return ParticleState(bodies, nb, ContactHistory.zeros(nb.i.shape),
                         ContactHistory.zeros(nb.wall_particle.shape), jnp.zeros(()),
                         jnp.asarray(dt, dtype=jnp.float64), jnp.zeros((), jnp.int64))


def state_like(n: int, capacities: neighbors.Capacities) -> ParticleState:
    """The shapes and dtypes (jax.ShapeDtypeStruct leaves) of a particle state of `n` particles
    on lists of these buffers: the fresh state's layout (`jax.eval_shape`), e.g. the `like` of
    `jaxbed.io.load_checkpoint`; `neighbors.capacities_of(...)` gives a state's buffers."""
    def fresh():
        zeros = np.zeros((n, 3))
        return _fresh_particles(neighbors.Neighbors.empty(n, capacities), zeros, np.ones(n),
                                zeros, zeros, Material(), 1.0)

    return jax.eval_shape(fresh)


def state_to_arrays(state: ParticleState) -> dict:
    """The particle state as {'bodies/position': np.ndarray, ...}: all a bit-identical restart
    needs."""
    return {_name(path): np.asarray(leaf)
            for path, leaf in jax.tree_util.tree_flatten_with_path(state)[0]}


def state_from_arrays(arrays) -> ParticleState:
    """Inverse of `state_to_arrays` (any mapping of names to arrays), in the layout of
    `state_like` on the buffers the arrays have."""
    lists = neighbors.Neighbors(*(arrays[f"neighbors/{f}"] for f in neighbors.Neighbors._fields))
    like = state_like(len(arrays["bodies/radius"]), neighbors.capacities_of(lists))
    paths, treedef = jax.tree_util.tree_flatten_with_path(like)
    return jax.tree_util.tree_unflatten(
        treedef, [jnp.asarray(np.asarray(arrays[_name(path)])) for path, _ in paths])


def _name(path) -> str:
    return "/".join(key.name for key in path)


def _checked_arrays(config: DEMConfig, position, radius, velocity, spin):
    """The arrays as float64 numpy (x wrapped into the box), checked (host side: a new bed's
    checks compile nothing)."""
    position = np.asarray(position, dtype=np.float64)
    radius = np.asarray(radius, dtype=np.float64)
    n = radius.shape[0] if radius.ndim else 0
    if position.shape != (n, 3) or radius.ndim != 1:
        raise ValueError(f"position {position.shape} and radius {radius.shape}: need (N, 3), (N,)")
    if not (np.all(np.isfinite(position)) and np.all(radius > 0)):
        raise ValueError("position must be finite and radius > 0 (m)")
    zeros = np.zeros_like(position)
    velocity = zeros if velocity is None else np.asarray(velocity, dtype=np.float64)
    spin = zeros if spin is None else np.asarray(spin, dtype=np.float64)
    for name, v in (("velocity", velocity), ("spin", spin)):
        if v.shape != (n, 3) or not np.all(np.isfinite(v)):
            raise ValueError(f"{name}: need finite values of shape ({n}, 3)")
    outside = np.flatnonzero(dem.outside(config, position, np))
    if len(outside):
        raise ValueError(f"particles {outside[:10].tolist()} have centres outside the box "
                         f"{config.box} in y or z (first at {position[outside[0]]})")
    return space.wrap(position, config.box, config.periodic, np), radius, velocity, spin


def _check_overlaps(eng: engine.Engine, state: ParticleState, m: Materials):
    c = eng.contacts(state, m)
    nb = state.neighbors
    for overlap, k, ids, what in (
            (c.pair_overlap, c.pair_constants, (nb.i, nb.j), "particles {} and {}"),
            (c.wall_overlap, c.wall_constants, (nb.wall_particle, nb.wall),
             "particle {} and wall {}")):
        ratio = np.asarray(overlap) / np.asarray(k.r_eff)
        if ratio.size and ratio.max() > eng.config.max_overlap_ratio:
            s = int(np.argmax(ratio))
            raise ValueError(
                f"initial packing: {what.format(int(ids[0][s]), int(ids[1][s]))} overlap by "
                f"δ/r* = {ratio[s]:.3g} > max_overlap_ratio = {eng.config.max_overlap_ratio}")


# --- scenes --------------------------------------------------------------------------------------

def build(scene: Scene, t_end: float | None = None,
          resume: Saved | restart.Restart | None = None) -> tuple[Model, State]:
    """The model of `scene`, with the plan of its run (`Plan`: to `t_end`, default the scene's
    run.t_end, in chunks of about a frame interval, at its run.dt, recording contacts as its
    run says), and its state: a new bed (`_new_bed`), or the bed of the checkpoint
    `scene.initial` branched into it (`_branch`). `resume`, a run of `scene` saved — a
    checkpoint's `Saved` state and plan, or a compact restart (`jaxbed.restart.read`) —
    continues that run bit for bit: its buffers, state and plan as saved, its t_end replaced
    by `t_end` where given (the run extended, or ended sooner; a t_end the run has passed is
    refused). `scenes.same_setup` tells whether a saved run is one of `scene`."""
    if resume is None:
        model, state = _branch(scene, load_state(scene.initial).particles) if (
            scene.initial is not None) else _new_bed(scene)
        saved = {}
    elif isinstance(resume, restart.Restart):
        model, state = _restored(resume, scene)
        saved = resume.meta.get("plan") or {}
    else:
        model, state = _saved_model(scene, resume.state.particles), resume.state
        saved = resume.plan or {}
    plan = _new_plan(scene, model, state).given(t_end=saved.get("t_end"),
                                                chunk_steps=saved.get("chunk_steps"))
    if t_end is not None and t_end != plan.t_end and t_end <= state.time:
        raise ValueError(f"{scene.name}: t_end = {t_end:g} s, but the run to resume is at "
                         f"t = {state.time:.6g} s already")
    return dataclasses.replace(model, plan=plan.given(t_end=t_end)), state


def _new_plan(scene: Scene, model: Model, state: State) -> Plan:
    """The plan of a run of `scene` from `state`: to the scene's t_end, in chunks of a frame
    interval's steps (of the gas, or at the state's particle Δt)."""
    interval = model.gas.dt if model.gas is not None else float(state.particles.dt)
    return Plan(t_end=scene.run.t_end,
                chunk_steps=max(1, math.ceil(scene.run.frame_interval / interval - 1e-9)),
                dt=scene.run.dt, record_contacts=scene.run.record_contacts)


def _new_bed(scene: Scene) -> tuple[Model, State]:
    """A bed of `scene`'s particles: diameters from its truncated Gaussian, loosely packed
    from the floor (`particles.initial_packing`), at rest."""
    p = scene.particles
    size_key, pack_key = jax.random.split(jax.random.PRNGKey(scene.run.seed))
    diameter = particles.truncated_gaussian_diameters(
        size_key, p.count, p.mean_diameter, p.sd_diameter, (p.min_diameter, p.max_diameter))
    radius = 0.5 * diameter
    position = particles.initial_packing(pack_key, radius, scene.dem.box, scene.dem.periodic[0])
    return make_state(scene.dem, scene.material, position, radius, dt=scene.run.dt,
                      gas=scene.gas, wall_material=scene.wall_material)


def _restored(packed: restart.Restart, scene: Scene) -> tuple[Model, State]:
    """(Model, State) of the compact restart `packed` (`jaxbed.restart`) in `scene` (its set-up:
    the restart holds no configuration): the lists as saved (`neighbors.restored_lists`), the
    contact memory put back into their slots, forces, clock and gas as saved."""
    a = packed.arrays
    model, state = make_state(scene.dem, scene.material, a["position"], a["radius"],
                              a["velocity"], a["spin"], dt=float(a["dt"]), gas=scene.gas,
                              wall_material=scene.wall_material,
                              capacities=neighbors.Capacities(*map(int, a["capacities"])))
    p = state.particles
    n = a["radius"].shape[0]
    nb = neighbors.restored_lists(model.fns, p.neighbors, a["radius"],
                                  (a["list_pair_first"], a["list_pair_second"]),
                                  (a["list_wall_first"], a["list_wall_second"]),
                                  a["list_reference"], a["list_candidate_reference"])
    nb = nb._replace(rebuilds=jnp.asarray(a["rebuilds"], nb.rebuilds.dtype),
                     cell_list_builds=jnp.asarray(a["cell_list_builds"],
                                                  nb.cell_list_builds.dtype))
    saved = {kind: ContactHistory(*(jnp.asarray(a[f"{kind}_{k}"])
                                    for k in ("spring", "normal", "net_normal")))
             for kind in ("pair", "wall")}
    empty_pair, empty_wall = neighbors.empty_keys(n)
    pair_keys = (jnp.asarray(a["pair_first"], jnp.int64) * (n + 1)
                 + jnp.asarray(a["pair_second"], jnp.int64))
    wall_keys = (jnp.asarray(a["wall_first"], jnp.int64) * space.MAX_WALLS
                 + jnp.asarray(a["wall_second"], jnp.int64))
    pair_history = neighbors.remap(pair_keys, neighbors.pair_keys(nb, n), saved["pair"],
                                   empty_pair)
    wall_history = neighbors.remap(wall_keys, neighbors.wall_keys(nb), saved["wall"], empty_wall)
    bodies = p.bodies._replace(force=jnp.asarray(a["force"]), torque=jnp.asarray(a["torque"]))
    p = p._replace(bodies=bodies, neighbors=nb, pair_history=pair_history,
                   wall_history=wall_history, time=jnp.asarray(a["time"]),
                   dt=jnp.asarray(a["dt"]), step=jnp.asarray(a["step"]))
    gas = None
    if scene.gas is not None:
        if "gas_eps" not in a:
            raise restart.RestartError(f"scene {scene.name!r} has a gas, its restart none")
        gas = GasState(grid.Faces(*(jnp.asarray(a[f"gas_velocity_{k}"]) for k in range(3))),
                       jnp.asarray(a["gas_pressure"]), jnp.asarray(a["gas_eps"]),
                       jnp.asarray(a["gas_time"]))
    return model, state._replace(particles=p, gas=gas)


def _saved_model(scene: Scene, state: ParticleState) -> Model:
    """The model of `scene` whose buffers are those of `state`'s arrays (a checkpoint's)."""
    spec = neighbors.spec_of(dem.neighbor_spec(scene.dem, state.bodies.radius, scene.material),
                             state.neighbors)
    fns = neighbors.neighbor_functions(spec, state.bodies.position)
    return Model(scene.dem, fns, scene.gas, Materials(scene.material, scene.wall_material))


def _branch(scene: Scene, saved: ParticleState) -> tuple[Model, State]:
    """A bed branched from `saved` (a checkpoint's particles) into `scene`: positions,
    velocities, spins and contact springs kept (a new material's Coulomb limit applies from the
    first step on); the clock at 0; masses, lists (sized to the bed and at least a packed bed's,
    as a new bed's: a bed saved before it settled would otherwise overflow them in its first
    chunk), Δt and forces for the scene's material and configuration; the gas, if any, at
    rest. A bed settled with another E or Δγ starts out of its adhesive equilibrium and
    relaxes in its first contact periods (≈ 1e-5 s, far below a gas step) — run it a while
    before measuring."""
    b = saved.bodies
    if scene.particles is not None and scene.particles.count != b.radius.shape[0]:
        raise ValueError(f"scene {scene.name!r}: particles.count = {scene.particles.count}, but "
                         f"its initial bed {scene.initial} holds {b.radius.shape[0]} particles")
    model, state = make_state(scene.dem, scene.material, b.position, b.radius, b.velocity, b.spin,
                              dt=scene.run.dt, gas=scene.gas, wall_material=scene.wall_material)
    pair_history, wall_history = _remap_memories(
        saved.neighbors, state.particles.neighbors, saved.pair_history, saved.wall_history,
        b.radius.shape[0])
    p = state.particles._replace(pair_history=pair_history, wall_history=wall_history)
    primed = model.engine.prime(p, model.materials)  # forces of the carried springs; the springs
    # themselves move on at the first step, not here; the net normal forces are the primed ones
    p = p._replace(bodies=primed.bodies,
                   pair_history=_primed_net(p.pair_history, primed.pair_history),
                   wall_history=_primed_net(p.wall_history, primed.wall_history))
    return model, state._replace(particles=p)


def _primed_net(history: ContactHistory, primed: ContactHistory) -> ContactHistory:
    return history._replace(net_normal=primed.net_normal)


# --- checkpoints ---------------------------------------------------------------------------------

def save_state(path, model: Model, state: State, meta: dict | None = None) -> Path:
    """Checkpoint `state` (bit for bit; read it back with `load_state`)."""
    n = int(state.particles.bodies.radius.shape[0])
    gas = None if model.gas is None else {"shape": list(model.gas.shape),
                                          "periodic_x": model.gas.periodic_x}
    return io.save_checkpoint(path, state, {
        **(meta or {}), "particles": n, "capacities": [int(c) for c in model.capacities],
        "gas": gas})


def load_state(path) -> State:
    """The state saved by `save_state`: particles, and the gas state when it has one."""
    meta = io.read_metadata(path)
    if "particles" not in meta or "capacities" not in meta:
        raise ValueError(f"{path}: not a state checkpoint of jaxbed.model.save_state")
    like = state_like(meta["particles"], neighbors.Capacities(*meta["capacities"]))
    gas_like = None
    if meta.get("gas"):
        grid_of = GasConfig(shape=tuple(meta["gas"]["shape"]),
                            periodic_x=meta["gas"]["periodic_x"])
        cells = jnp.zeros(grid_of.shape)
        gas_like = GasState(grid.zeros_faces(grid_of), cells, cells, jnp.zeros(()))
    return io.load_checkpoint(path, State(like, gas_like))[0]
