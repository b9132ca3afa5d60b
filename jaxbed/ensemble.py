"""Ensembles: B members of one model — other materials, other initial beds — advanced together
as one compiled, `vmap`-ped chunk, the member axis sharded over the available devices
(docs/ensembles.md).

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
import math
import time as _time
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxbed import coupled, guard
from jaxbed.driver import ChunkStats, Counters, ProgressBar, chunk_stats, steps_left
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
    """The engine's chunk, §7 Δt and measurements over a member axis (compiled lazily)."""
    chunk = engine.ensemble_chunk
    timestep = jax.jit(jax.vmap(engine.timestep))
    measure = jax.jit(jax.vmap(engine.measure))
    return chunk, timestep, measure


class EnsembleResult(NamedTuple):
    model: Model  # with the buffers the run ended with
    state: State  # the members still running, batched, in the order of `members`
    members: tuple[int, ...]  # their indices in the input
    series: dict  # name -> (chunks, B) array over all B members; NaN after a member failed
    failures: dict  # member index -> the SimulationError that stopped it


def run_ensemble(model: Model, state: State, materials: Materials, *, t_end: float | None = None,
                 n_steps: int | None = None, dt: float | None = None, chunk_steps: int = 1000,
                 devices=None, max_retries: int = 20, progress: bool = False,
                 observers: Sequence[Sequence[Callable]] | None = None) -> EnsembleResult:
    """Advance B members to `t_end` (s) or by `n_steps` (gas steps with a gas) in compiled
    chunks of `chunk_steps`. `materials`: batched (`sweep`, or `stack` of Materials); `state`:
    one State, the start of every member, or a batched one (`stack`). The member axis is
    sharded over `devices` (default all); when the members still running do not divide evenly
    over them (from the start, or after a member failed) the batch is padded with copies of
    one of them, whose results are dropped (`_padded`). `dt`: a fixed
    particle Δt, or None for the smallest of the members' §7 steps, refreshed every chunk.
    `observers`: one sequence per member of `driver.run`'s observers (`observer(model, state,
    stats)`, e.g. `driver.Frames` on a recorder of the member's own, `driver.Checkpoints`),
    called after every kept chunk for the members still running, each with its own materials
    in `model`, its state and its `ChunkStats` (the chunk's wall time is the batch's); their
    return values are ignored, and they are closed at the end."""
    size, batched = _members_of(model, state, materials, observers)
    over = mesh(devices)
    if dt is not None:
        batched = _with_dt_all(batched, model.particle_dt(dt))
    alive, failures, rows = list(range(size)), {}, []
    dt_limit, taken = math.inf, 0
    counts = [Counters() for _ in range(size)]
    bar = ProgressBar(_time_of(batched), t_end, n_steps) if progress else None
    try:
        while _live(alive):
            batched, materials, alive = _padded(batched, materials, alive, over.devices.size)
            chunk, timestep, measure = _batched(model.engine)
            if dt is None:
                limit = min(float(jnp.min(timestep(batched.particles, materials))), dt_limit)
                batched = _with_dt_all(batched, model.particle_dt(limit))
            left = steps_left(model, member(batched, 0), t_end, n_steps, taken)
            if left <= 0:
                break
            n = min(chunk_steps, left)
            model, batched, materials, alive, dt_limit, wall, report, reruns = _chunk(
                model, shard(batched, over), shard(materials, over), n, dt is None, max_retries,
                alive, failures, dt_limit)
            taken += n
            rows.append(_row(model, batched, materials, measure, alive, size, n, wall))
            if observers is not None:
                _observe(model, batched, materials, report, alive, n, wall, dt_limit, reruns,
                         counts, observers)
            if bar is not None and _live(alive):
                bar(model, None, _batch_stats(model, batched, materials, report, alive, n, wall,
                                              rows[-1]))
    finally:
        for watch in (w for own in observers or () for w in own):
            getattr(watch, "close", lambda: None)()
    if bar is not None:
        bar.close()
    series = {k: np.stack([r[k] for r in rows]) for k in rows[0]} if rows else {}
    live = _live(alive)
    if len(live) < len(alive):  # the copies that padded the batch
        batched = jax.tree.map(lambda x: x[np.asarray(live)], batched)
    return EnsembleResult(model, batched, tuple(alive[k] for k in live), series, failures)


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


def _live(alive: list) -> list[int]:
    """The batch slots that run a member (`alive[k]`, its index); None marks a padding copy."""
    return [k for k, b in enumerate(alive) if b is not None]


def _padded(batched: State, materials: Materials, alive: list, multiple: int) -> tuple:
    """The batch, its materials and slots padded to a multiple of `multiple` (the devices)
    with copies of its first slot, so that the member axis stays sharded evenly after a member
    failed; a copy runs, fails or is rerun exactly as its original and is never reported."""
    pad = (-len(alive)) % multiple
    if pad == 0:
        return batched, materials, alive
    index = np.concatenate([np.arange(len(alive)), np.zeros(pad, dtype=int)])
    batched, materials = (jax.tree.map(lambda x: x[index], t) for t in (batched, materials))
    return batched, materials, list(alive) + [None] * pad


def _observe(model, batched, materials, report, alive, n, wall, dt_limit, reruns, counts,
             observers) -> None:
    """Each live member's observers, with its own materials, state, counters and ChunkStats."""
    reallocations, retries = reruns
    for k in _live(alive):
        b = alive[k]
        count = counts[b]
        count.chunks += 1
        count.taken += n
        count.reallocations += reallocations
        count.retries += retries
        count.dt_limit = dt_limit
        own = dataclasses.replace(model, materials=member(materials, k))
        state = member(batched, k)
        stats = chunk_stats(own, state, own.materials, member(report, k), n, wall, count)
        for watch in observers[b]:
            watch(own, state, stats)


def _batch_stats(model, batched, materials, report, alive, n, wall, row) -> ChunkStats:
    """The batch's `ChunkStats` for the progress bar: its first live member's, with the contacts
    and the particle steps per second of all live members."""
    k = _live(alive)[0]
    stats = chunk_stats(dataclasses.replace(model, materials=member(materials, k)),
                        member(batched, k), member(materials, k), member(report, k), n, wall,
                        Counters())
    return dataclasses.replace(stats, contacts=int(np.nansum(row["contacts"])),
                               particle_steps_per_second=float(
                                   row["particle_steps_per_second"][0]))


def _time_of(batched: State) -> float:
    return float(batched.particles.time[0])


def _with_dt_all(batched: State, dt: float) -> State:
    size = batched.particles.bodies.position.shape[0]
    return batched._replace(particles=batched.particles._replace(
        dt=jnp.full((size,), dt, dtype=jnp.float64)))


def _chunk(model, start, materials, n, adaptive, max_retries, alive, failures, dt_limit):
    """One kept chunk of the live members: failing members dropped, buffers grown for all or
    Δt lowered for all and the chunk rerun, as `guard.judge` says of each member. Returns the
    model, the end state, materials and indices of the live members, the Δt limit, the wall
    time, the kept chunk's report and its (re-allocations, Δt retries)."""
    reallocations = retries = 0
    for _ in range(max_retries + 1):
        chunk = _batched(model.engine)[0]
        tic = _time.perf_counter()
        end, report = chunk(start, materials, n)
        report = jax.device_get(report)
        wall = _time.perf_counter() - tic
        verdicts = [guard.judge(model.engine, member(start, b), member(end, b), member(report, b),
                                adaptive) for b in range(len(alive))]
        failed, action = guard.combine(verdicts)
        for b in (b for b in failed if alive[b] is not None):
            v = verdicts[b]
            located = guard.locate(model.engine, member(start, b), member(materials, b), n) \
                if v.locate else None
            failures[alive[b]] = located or v.error
        if failed:
            keep = np.array([b for b in range(len(alive)) if b not in failed], dtype=int)
            alive = [alive[b] for b in keep]
            if not _live(alive):
                return model, start, materials, alive, dt_limit, wall, None, (0, 0)
            start, end, report, materials = (jax.tree.map(lambda x: x[keep], t)
                                             for t in (start, end, report, materials))
        if isinstance(action, guard.Reallocate):
            model, start = _reallocate(model, start, end)
            reallocations += 1
        elif isinstance(action, guard.Retry):
            dt_limit = action.dt_limit
            start = _with_dt_all(start, model.particle_dt(dt_limit))
            retries += 1
        else:
            return (model, end, materials, alive, dt_limit * 1.1, wall, report,
                    (reallocations, retries))
    raise guard.StabilityError(f"ensemble chunk at step {int(start.particles.step[0])} still "
                               f"failing after {max_retries} re-allocations or Δt reductions")


def _reallocate(model: Model, start: State, end: State) -> tuple[Model, State]:
    """Buffers for every member at the largest that any member needs (`Model.reallocate`)."""
    size = start.particles.bodies.position.shape[0]
    starts = [member(start, b) for b in range(size)]
    # each member's grown buffers hold its own need, so their union holds every member's
    grown = [model.reallocate(s, member(end, b))[0].capacities for b, s in enumerate(starts)]
    model, placed = model.fitted(starts, grown)
    return model, stack(placed)


def _row(model, batched, materials, measure, alive, size, n, wall) -> dict:
    """The series values of a chunk for all `size` members (NaN for those not alive; the
    padding copies left out)."""
    out, live = {}, _live(alive)
    if live:
        m = jax.device_get(measure(batched.particles, materials))
        steps = n * (coupled.sub_steps(model.gas, float(batched.particles.dt[0]))
                     if model.gas is not None else 1)
        values = {"time": np.asarray(batched.particles.time), "dt": np.asarray(batched.particles.dt),
                  **{k: np.asarray(v, dtype=float) for k, v in m.items()}}
        members = [alive[k] for k in live]
        for name, v in values.items():
            full = np.full(size, np.nan)
            full[members] = v[live]
            out[name] = full
        out["wall_seconds"] = np.full(size, wall)
        out["particle_steps_per_second"] = np.full(
            size, len(live) * batched.particles.bodies.radius.shape[1] * steps / max(wall, 1e-12))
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
