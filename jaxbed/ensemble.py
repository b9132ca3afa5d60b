"""Ensembles: B members of one model — other materials, other initial beds — advanced together
as one compiled, `vmap`-ped chunk, the member axis sharded over the available devices
(docs/ensembles.md). The loop is `jaxbed.run`'s (`driver.run_members`); `Members` is its member
axis for B > 1.

Decisions (docs/ensembles.md says why):
- One Δt for the batch, the smallest of the members' §7 steps (members stay in lockstep, the
  gas steps of all members coincide); a Δt retry applies to all.
- Every member rebuilds its lists when any member needs to (`dem.make_refresh` with the
  member axis): the rebuild test and the cell-list test stay branches, where per-member flags
  under `vmap` would run both sides of each in every member (the cell list at every rebuild)
  and copy the whole state at every step of the rebuild loop. A rebuild too early changes the
  order of the slots, not the physics: a member's results equal its run alone to round-off.
- One set of buffers for all, sized for the largest member's need and grown for all.
- A member that fails is dropped with its error located and named; the others go on, padded
  with copies of one of them to a multiple of the devices, so the member axis stays sharded.
- Each member can have observers of its own, as `driver.run`'s (a record, frames,
  checkpoints), called after every kept chunk with that member's state and `ChunkStats`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxbed import coupled
from jaxbed.driver import (ChunkStats, Counters, Kept, ProgressBar, chunk_stats, planned,
                           run_members)
from jaxbed.engine import MEMBER_AXIS, Engine
from jaxbed.state import Materials, State, check_inlet_velocity
from jaxbed.materials import Material
from jaxbed.model import Model

AXIS = MEMBER_AXIS


def stack(trees) -> Any:
    """One pytree with a leading member axis from a sequence of equal-shaped pytrees."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


def member(tree, b: int) -> Any:
    """Member `b` of a batched pytree."""
    return jax.tree.map(lambda leaf: leaf[b], tree)


def sweep(material: Material, **fields) -> Material:
    """`material` with a leading member axis: each named field takes its list of values (all
    lists of one length B), the others are repeated B times. E.g.
    `sweep(Material(), youngs_modulus=[3.16e6, 3.16e7])`."""
    sizes = {len(v) for v in fields.values()}
    if len(sizes) != 1:
        raise ValueError(f"sweep: give every field the same number of values (got {sorted(sizes)})")
    size = sizes.pop()
    members = [dataclasses.replace(material, **{k: v[b] for k, v in fields.items()})
               for b in range(size)]
    return stack(members)


def sweep_materials(materials: Materials, **fields) -> Materials:
    """`materials` with a leading member axis: `inlet_velocity` (m/s, the dynamic U of
    `Materials`) and any particle `Material` field take their lists of values (all of one
    length B), the rest are repeated B times. E.g.
    `sweep_materials(model.materials, inlet_velocity=[0.01, 0.02], friction=[0.1, 0.3])`."""
    inlet = fields.pop("inlet_velocity", None)
    size = len(inlet) if inlet is not None else None
    if fields:
        particle = sweep(materials.particle, **fields)
        if size is not None and size_of(Materials(particle)) != size:
            raise ValueError("sweep_materials: give every field the same number of values")
        size = size_of(Materials(particle))
    elif size is not None:
        particle = stack([materials.particle] * size)
    else:
        raise ValueError("sweep_materials: name at least one field to sweep")
    wall = None if materials.wall is None else stack([materials.wall] * size)
    if inlet is None and materials.inlet_velocity is not None:
        inlet = [materials.inlet_velocity] * size
    return Materials(particle, wall, None if inlet is None else jnp.asarray(inlet, dtype=float))


def size_of(materials: Materials) -> int:
    """The number of members B of batched materials (the leading axis of their fields)."""
    return int(jax.tree.leaves(materials.particle)[0].shape[0])


def mesh(devices=None) -> Mesh:
    """A one-axis mesh named `member` over `devices` (default: all of them)."""
    return Mesh(np.asarray(devices if devices is not None else jax.devices()), (AXIS,))


def shard(tree, over: Mesh) -> Any:
    """`tree` with its leading member axis split over `over` (B must divide evenly)."""
    return jax.device_put(tree, NamedSharding(over, PartitionSpec(AXIS)))


@functools.lru_cache(maxsize=None)
def _batched(engine: Engine) -> tuple:
    """The engine's §7 Δt and measurements over a member axis (compiled lazily)."""
    return jax.jit(jax.vmap(engine.timestep)), jax.jit(jax.vmap(engine.measure))


class EnsembleResult(NamedTuple):
    model: Model  # with the buffers the run ended with
    state: State  # the members still running, batched, in the order of `members`
    members: tuple[int, ...]  # their indices in the input
    series: dict  # name -> (chunks, B) array over all B members; NaN after a member failed
    failures: dict  # member index -> the SimulationError that stopped it


def run_ensemble(model: Model, state: State, materials: Materials, *, t_end: float | None = None,
                 n_steps: int | None = None, dt: float | None = None,
                 chunk_steps: int | None = None, devices=None, max_retries: int = 20,
                 progress: bool = False,
                 observers: Sequence[Sequence[Callable]] | None = None) -> EnsembleResult:
    """Advance B members to `t_end` (s) or by `n_steps` (gas steps with a gas) in compiled
    chunks of `chunk_steps`; t_end, dt and chunk_steps default to the model's plan, as in
    `driver.run` (`driver.planned`). `materials`: batched (`sweep`, or `stack` of Materials);
    `state`: one State, the start of every member, or a batched one (`stack`). The member
    axis is sharded over `devices` (default all); when the members still running do not
    divide evenly over them (from the start, or after a member failed) the batch is padded
    with copies of one of them, whose results are dropped (`Members`). `dt`: a fixed particle
    Δt; None takes the plan's: the smallest of the members' §7 steps, refreshed every chunk,
    unless the plan fixes one.
    `observers`: one sequence per member of `driver.run`'s observers (`observer(model, state,
    stats)`, e.g. `driver.Frames` on a recorder of the member's own, `driver.Checkpoints`),
    called after every kept chunk for the members still running, each with its own materials
    in `model`, its state and its `ChunkStats` (the chunk's wall time is the batch's); one that
    returns True stops the batch, every member, after that chunk (as in `driver.run`); they
    are closed at the end."""
    plan = planned(model, t_end, n_steps, dt=dt, chunk_steps=chunk_steps)
    size, batched = _members_of(model, state, materials, observers)
    members = Members(size, mesh(devices))
    batched, materials = members.kept(range(size), (batched, materials))
    rows = []
    bar = ProgressBar(_time_of(batched), plan.t_end, n_steps) if progress else None

    def observe(kept: Kept) -> bool:
        rows.append(_row(kept, members.slots, size))
        stop = False
        if observers is not None:
            for k, own in _each_member(kept, members.slots):
                for watch in observers[members.slots[k]]:
                    stop |= bool(watch(own.model, own.state, chunk_stats(own)))
        if bar is not None:
            bar(kept.model, None, _batch_stats(kept, members.slots, rows[-1]))
        return stop

    try:
        model, batched = run_members(members, model, batched, materials, Counters(), observe,
                                     plan=plan, n_steps=n_steps, max_retries=max_retries)
    finally:
        for watch in (w for own in observers or () for w in own):
            getattr(watch, "close", lambda: None)()
        if bar is not None:
            bar.close()
    series = {k: np.stack([r[k] for r in rows]) for k in rows[0]} if rows else {}
    live = _live(members.slots)
    if len(live) < members.size:  # the copies that padded the batch
        batched = jax.tree.map(lambda x: x[np.asarray(live, dtype=int)], batched)
    return EnsembleResult(model, batched, tuple(members.slots[k] for k in live), series,
                          members.failures)


def _members_of(model: Model, state: State, materials: Materials, observers):
    """(B, the batched start) of `run_ensemble`'s arguments, checked against each other."""
    size = size_of(materials)
    if observers is not None and len(observers) != size:
        raise ValueError(f"run_ensemble: {len(observers)} observer lists for {size} members")
    check_inlet_velocity(model.gas, materials.inlet_velocity)
    if materials.inlet_velocity is not None and np.shape(materials.inlet_velocity) != (size,):
        raise ValueError(f"run_ensemble: inlet_velocity has shape "
                         f"{np.shape(materials.inlet_velocity)}, not one value per member "
                         f"({size},) (`sweep_materials`)")
    batched = state if state.particles.bodies.position.ndim == 3 else stack([state] * size)
    if batched.particles.bodies.position.shape[0] != size:
        raise ValueError(f"run_ensemble: {batched.particles.bodies.position.shape[0]} states "
                         f"for {size} members")
    return size, batched


class Members:
    """The member axis of B members (`driver.run_members`, as `driver.OneMember` is B = 1's):
    the batch's slots, `vmap`-ped by `Engine.ensemble_chunk` and sharded over `over`, padded
    with copies of the first slot to a multiple of its devices so that the axis stays sharded
    evenly after a member failed (a copy runs, fails or is rerun exactly as its original and is
    never reported). A failed member's error goes to `failures` and its slot is dropped."""

    def __init__(self, size: int, over: Mesh):
        self.over, self.failures = over, {}
        self.slots: list = list(range(size))  # each slot's member index; None for a copy

    @property
    def size(self) -> int:
        return len(self.slots)

    @property
    def running(self) -> bool:
        return bool(_live(self.slots))

    member = staticmethod(member)

    def chunk(self, model: Model, state: State, materials: Materials, n: int):
        return model.engine.ensemble_chunk(shard(state, self.over), shard(materials, self.over),
                                           n)

    def timestep(self, model: Model, state: State, materials: Materials) -> float:
        """§7's Δt (s), the smallest of the members'."""
        return float(jnp.min(_batched(model.engine)[0](state.particles, materials)))

    def reallocate(self, model: Model, start: State, end: State) -> tuple[Model, State]:
        """Buffers for every member at the largest that any member needs (`Model.reallocate`,
        `Model.fitted`)."""
        starts = [member(start, b) for b in range(self.size)]
        # each member's grown buffers hold its own need, so their union holds every member's
        grown = [model.reallocate(s, member(end, b))[0].capacities for b, s in enumerate(starts)]
        model, placed = model.fitted(starts, grown)
        return model, stack(placed)

    def drop(self, failed: tuple, located: Callable, trees: tuple) -> tuple:
        """`trees` (batched) without the slots `failed`, each failed member's error
        `located(slot)` recorded (a copy's is not), padded again."""
        for b in failed:
            if self.slots[b] is not None:
                self.failures[self.slots[b]] = located(b)
        return self.kept([b for b in range(self.size) if b not in failed], trees)

    def kept(self, keep, trees: tuple) -> tuple:
        """`trees` (batched) of the slots `keep` only, padded with copies of the first of them
        to a multiple of the devices; the slots become theirs."""
        keep = list(keep)
        index = keep + keep[:1] * ((-len(keep)) % self.over.devices.size)
        unchanged = index == list(range(self.size))
        self.slots = [self.slots[b] for b in keep] + [None] * (len(index) - len(keep))
        if unchanged:
            return trees
        return tuple(jax.tree.map(lambda x: x[np.asarray(index, dtype=int)], t) for t in trees)


def _live(slots: list) -> list[int]:
    """The batch slots that run a member (`slots[k]`, its index); None marks a padding copy."""
    return [k for k, b in enumerate(slots) if b is not None]


def _each_member(kept: Kept, slots: list):
    """(slot, the slot's part of `kept`, its own materials in its model) of each live slot."""
    for k in _live(slots):
        materials = member(kept.materials, k)
        yield k, kept._replace(model=dataclasses.replace(kept.model, materials=materials),
                               state=member(kept.state, k), materials=materials,
                               report=member(kept.report, k))


def _batch_stats(kept: Kept, slots: list, row: dict) -> ChunkStats:
    """The batch's `ChunkStats` for the progress bar: its first live member's, with the contacts
    and the particle steps per second of all live members."""
    _, first = next(_each_member(kept, slots))
    return dataclasses.replace(chunk_stats(first), contacts=int(np.nansum(row["contacts"])),
                               particle_steps_per_second=float(
                                   row["particle_steps_per_second"][0]))


def _time_of(batched: State) -> float:
    return float(batched.particles.time[0])


def _row(kept: Kept, slots: list, size: int) -> dict:
    """The series values of a kept chunk for all `size` members (NaN for those not alive; the
    padding copies left out); with a gas, `ChunkStats.gas`' too."""
    p, gas, live = kept.state.particles, kept.report.gas, _live(slots)
    m = jax.device_get(_batched(kept.model.engine)[1](p, kept.materials))
    steps = kept.n * (coupled.sub_steps(kept.model.gas, float(p.dt[0]))
                      if kept.model.gas is not None else 1)
    if gas is not None:
        m.update(inlet_velocity=gas.inlet_velocity, pressure_drop=gas.pressure_drop,
                 gas_iterations=gas.iterations)
    values = {"time": np.asarray(p.time), "dt": np.asarray(p.dt),
              **{k: np.asarray(v, dtype=float) for k, v in m.items()}}
    members = [slots[k] for k in live]
    out = {}
    for name, v in values.items():
        full = np.full(size, np.nan)
        full[members] = v[live]
        out[name] = full
    out["wall_seconds"] = np.full(size, kept.wall)
    out["particle_steps_per_second"] = np.full(
        size, len(live) * p.bodies.radius.shape[1] * steps / max(kept.wall, 1e-12))
    return out


def save(path, result: EnsembleResult, meta: dict | None = None):
    """One HDF5 file of an ensemble run: the final states of the members still running (a
    checkpoint with a leading member axis, `io.load_checkpoint`), the series as (chunks, B)
    datasets of group `series`, and each failed member's error in the attribute `failures`."""
    import h5py

    from jaxbed import io

    path = io.save_checkpoint(path, result.state, {
        **(meta or {}), "members": list(result.members),
        "capacities": [int(c) for c in result.model.capacities],
        "failures": {str(b): f"{type(e).__name__}: {e}" for b, e in result.failures.items()}})
    with h5py.File(path, "a") as f:
        for name, values in result.series.items():
            f.create_dataset(f"series/{name}", data=values)
    return path
