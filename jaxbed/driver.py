"""The driver: `run(model, state, t_end=...)` advances a bed in compiled chunks (docs/model.md §6,
§7, §9, §10).

`run_members` is the one loop, over the B members of a state: a run alone's (B = 1,
`OneMember`: the engine's unbatched chunk) or an ensemble's (`ensemble.Members`: the vmapped
chunk on a sharded member axis). Each chunk is one call of the compiled chunk (particle steps,
or gas steps with their particle sub-steps); `jaxbed.guard` judges each member's report and
`guard.combine` decides for the batch — keep the chunk, grow the list buffers of all and rerun
it, rerun it with a smaller Δt for all, or drop a failed member (a run alone raises its error,
located to the step and the particles) — and the kept chunk goes to the observers: for a run
alone its `ChunkStats` to the series, the progress bar, the recorder (HDF5 + XDMF frames) and
any of the caller's (return True to stop). The run's end, chunk length and Δt policy are the
model's `Plan` unless the caller gives them: Δt is fixed (`dt`) or refreshed every chunk
from the §7 rule; with a gas the particle Δt divides Δt_f exactly. Runs are
deterministic: a run restarted from a saved state continues bit-identically.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import sys
import threading
import time as _time
import warnings
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbed import coupled, guard, io
from jaxbed.state import Materials, State, check_inlet_velocity
from jaxbed.guard import (DomainError, GasSolverError, NonFiniteError, SimulationError,
                          StabilityError)
from jaxbed.model import Model, Plan, load_state, save_state


@dataclasses.dataclass
class Counters:
    """The driver's own state between chunks, all a bit-identical continuation needs beside
    the model and the state (`Checkpoints` saves it; `run(..., counters=...)` resumes)."""

    chunks: int = 0  # kept chunks
    taken: int = 0  # steps of the run's unit (gas steps with a gas)
    reallocations: int = 0
    retries: int = 0
    dt_limit: float = math.inf  # set by a Δt retry, relaxed by 10 % a chunk


@dataclasses.dataclass
class ChunkStats:
    """What the driver knows after a chunk (handed to the observers)."""

    time: float  # s
    step: int
    dt: float  # s
    steps: int  # particle steps in this chunk
    kinetic_energy: float  # J
    contacts: int  # particle–particle contacts, δ > 0
    wall_contacts: int
    mean_coordination: float  # contacts per particle (§10)
    rebuilds: int  # pair-slot rebuilds so far
    cell_list_builds: int  # of them, those that rebuilt the candidates from the cell list
    reallocations: int  # buffer re-allocations so far (each reran a chunk)
    retries: int  # chunks rerun with a smaller Δt so far
    wall_seconds: float  # host time of the chunk
    particle_steps_per_second: float
    # with a gas: inlet_velocity (m/s) and pressure_drop (Pa, §10), means over the chunk's gas
    # steps, and gas_iterations (most pressure CG iterations of a step)
    gas: dict = dataclasses.field(default_factory=dict)
    counters: Counters = dataclasses.field(default_factory=Counters)  # after this chunk

    def scalars(self) -> dict:
        """The series values of this chunk (the counters aside)."""
        out = dataclasses.asdict(self)
        gas = out.pop("gas")
        out.pop("counters")
        return {**out, **gas}


class RunResult(NamedTuple):
    model: Model  # with the buffers the run ended with
    state: State
    series: dict  # name -> np.ndarray, one entry per chunk (the ChunkStats scalars)
    counters: Counters


class Series:
    """Observer: the ChunkStats scalars of every chunk, as arrays (`arrays()`)."""

    def __init__(self):
        self.values: dict = {}

    def __call__(self, model, state, stats):
        for k, v in stats.scalars().items():
            self.values.setdefault(k, []).append(v)

    def arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self.values.items()}


class Frames:
    """Observer: the series to `recorder` after every chunk, and a frame of particle (and gas)
    fields every `every` chunks (`io.Recorder`); with `contacts`, each frame also holds every
    touching contact (`dem.contact_list`: i, j, overlap, f_n, F_adh, pull-off force, f_t)."""

    def __init__(self, recorder, every: int = 1, contacts: bool = False):
        self.recorder, self.every, self.contacts = recorder, every, contacts

    def __call__(self, model, state, stats):
        self.recorder.append_series(**stats.scalars())
        if stats.counters.chunks % self.every == 0:
            fields = jax.device_get(model.engine.frame(state, model.materials))
            grid = fields.pop("grid", None)
            fields = {k: np.asarray(v) for k, v in fields.items()}
            if grid is not None:
                fields["grid"] = grid
            if self.contacts:
                fields["contacts"] = _touching(jax.device_get(
                    model.engine.contact_list(state.particles, model.materials)))
            self.recorder.write_frame(stats.time, fields)


def _touching(slots: dict) -> dict:
    """The touching slots' columns, without the `touching` flag."""
    keep = np.asarray(slots.pop("touching"))
    return {k: np.asarray(v)[keep] for k, v in slots.items()}


class Checkpoints:
    """Observer: `folder/<name>.checkpoint-<chunks>.h5` (`model.save_state`, written
    atomically) after the first chunk it sees, then every `every_chunks` chunks or
    `every_seconds` of wall time, whichever comes first, keeping the newest `keep`. Each holds
    the state, the driver's `Counters`, with a `recorder` the record's length then, and `meta`
    (the caller's plan of the run, e.g. its t_end), so a run resumed from `latest` continues
    bit for bit; `save` writes one now (e.g. when a run is stopped)."""

    def __init__(self, folder, name: str, *, every_chunks: int | None = None,
                 every_seconds: float | None = 600.0, keep: int = 2, recorder=None,
                 meta: dict | None = None):
        if every_chunks is None and every_seconds is None:
            raise ValueError("Checkpoints: give every_chunks, every_seconds or both")
        self.folder, self.name, self.keep, self.recorder = Path(folder), name, keep, recorder
        self.meta = meta or {}
        self.every_chunks, self.every_seconds = every_chunks, every_seconds
        self.last, self.saved = _time.monotonic(), None  # chunks of the newest one written

    def __call__(self, model, state, stats):
        chunks = stats.counters.chunks
        due = (self.saved is None
               or (self.every_chunks is not None and chunks % self.every_chunks == 0)
               or (self.every_seconds is not None
                   and _time.monotonic() - self.last >= self.every_seconds))
        if due:
            self.save(model, state, stats.counters)

    def save(self, model, state, counters: Counters) -> Path:
        """Write the checkpoint of `state` after `counters.chunks` chunks (once per chunk)."""
        path = self.folder / f"{self.name}.checkpoint-{counters.chunks:08d}.h5"
        if self.saved == counters.chunks:
            return path
        record = None if self.recorder is None else dict(
            frames=self.recorder.frame_count, samples=self.recorder.sample_count)
        save_state(path, model, state, {"driver": dataclasses.asdict(counters),
                                        "record": record, "plan": self.meta})
        for old in self.paths(self.folder, self.name)[:-self.keep]:
            old.unlink()
        self.last, self.saved = _time.monotonic(), counters.chunks
        return path

    @staticmethod
    def paths(folder, name: str) -> list[Path]:
        """The checkpoints of run `name` in `folder`, oldest first."""
        return sorted(Path(folder).glob(f"{name}.checkpoint-*.h5"))

    @classmethod
    def latest(cls, folder, name: str):
        """(state, Counters, record length (frames, samples) or None, meta) of the newest
        intact checkpoint, or None without one. A damaged newer one (truncated, say) is passed
        over with a one-line `DamagedCheckpointWarning` naming it and the one used instead;
        ValueError, naming the newest, when none can be read."""
        paths, damaged = cls.paths(folder, name), []
        for path in reversed(paths):
            try:
                meta = io.read_metadata(path)
                state, counters = load_state(path), Counters(**meta["driver"])
            except (OSError, ValueError, KeyError, TypeError) as err:
                damaged.append(f"{path.name} ({type(err).__name__}: {err})".replace("\n", " "))
                continue
            if damaged:
                warnings.warn(f"{folder}: damaged checkpoint {'; '.join(damaged)}: resuming from "
                              f"{path.name} instead", DamagedCheckpointWarning, stacklevel=2)
            record = meta.get("record")
            return (state, counters,
                    None if record is None else (record["frames"], record["samples"]),
                    meta.get("plan", {}))
        if damaged:
            raise ValueError(f"{folder}: no intact checkpoint of {name!r}: {damaged[0]}")
        return None


class DamagedCheckpointWarning(UserWarning):
    """A newer checkpoint could not be read; an older one is used."""


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT or SIGTERM after its chunk under way, its checkpoint written."""


def abort_at_once(_signum=None, _frame=None):
    """End the process now (exit 130), not through the interpreter's teardown, which may wait on
    XLA computing; a signal handler. The command installs it once a run has stopped, so that a
    second Ctrl-C during the exit is as quiet as one during the chunk."""
    sys.stderr.write("\njaxbed: aborted at once; the run goes on from its last checkpoint\n")
    sys.stderr.flush()
    os._exit(130)


class StopRequest:
    """Observer and context manager: while entered (in the main thread), SIGINT (Ctrl-C) and
    SIGTERM ask the run to stop after the chunk under way — the observer then returns True —
    and a second signal ends the process at once (exit 130), without waiting for the chunk.
    `signal` is the first signal's number, None while none came."""

    def __init__(self):
        self.signal, self._previous = None, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for kind in (signal.SIGINT, signal.SIGTERM):
                self._previous[kind] = signal.signal(kind, self._handle)
        return self

    def __exit__(self, *_):
        for kind, handler in self._previous.items():
            signal.signal(kind, handler)
        self._previous = {}

    def _handle(self, signum, _frame):
        if self.signal is not None:
            abort_at_once(signum, _frame)
        self.signal = signum
        sys.stderr.write(f"\njaxbed: {signal.Signals(signum).name}: stopping after this chunk "
                         "and writing a checkpoint (again to abort at once)\n")
        sys.stderr.flush()

    def __call__(self, model, state, stats) -> bool:
        return self.signal is not None


class ProgressBar:
    """Observer: a tqdm bar in simulated seconds (to `t_end`) or in steps."""

    def __init__(self, start: float, t_end: float | None, n_steps: int | None):
        from tqdm.auto import tqdm

        self.start, self.timed = start, t_end is not None
        if self.timed:
            self.bar = tqdm(total=t_end - start, unit="s", dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s [{elapsed}<"
                                       "{remaining}{postfix}]")
        else:
            self.bar = tqdm(total=n_steps, unit="step", dynamic_ncols=True)

    def __call__(self, model, state, stats):
        if self.timed:  # the last chunk may end a rounding past t_end: the bar ends full
            self.bar.update(min(stats.time - self.start, self.bar.total) - self.bar.n)
        else:  # in the run's unit: gas steps with a gas
            per = coupled.sub_steps(model.gas, stats.dt) if model.gas is not None else 1
            self.bar.update(stats.steps // per)
        drop = stats.gas.get("pressure_drop")
        self.bar.set_postfix_str(f"{stats.particle_steps_per_second:.3g} p-steps/s, "
                                 f"dt={stats.dt:.3g}s, contacts={stats.contacts}"
                                 + (f", ΔP={drop:.3g}Pa" if drop is not None else ""))

    def close(self):
        self.bar.close()


def run(model: Model, state: State, *, t_end: float | None = None, n_steps: int | None = None,
        dt: float | None = None, chunk_steps: int | None = None,
        materials: Materials | None = None, observers: tuple = (), recorder: Any = None,
        frame_every: int = 1, record_contacts: bool | None = None, progress: bool = True,
        max_retries: int = 20, counters: Counters | None = None) -> RunResult:
    """Advance `state` to time `t_end` (s) or by `n_steps` steps, in chunks of `chunk_steps`.

    t_end, dt, chunk_steps and record_contacts default to the model's plan (`model.Plan`:
    `build` plans a scene's run, so `run(*build(scene))` runs it; a model of arrays runs in
    chunks of 1000 steps at §7's Δt); `n_steps` runs that many steps instead of to a t_end.
    With a gas, `n_steps` and `chunk_steps` count gas steps. dt: a fixed particle Δt (s); None
    takes the plan's, §7's adaptive rule unless the plan fixes one. materials: the dynamic
    parameters (default `model.materials`; the result's model carries them). After each chunk
    the `ChunkStats` go to the series, to `recorder` (the series, and a frame every
    `frame_every` chunks, with its contacts if `record_contacts`), to the progress bar and to
    each of `observers` (`observer(model, state, stats)`; True stops the run; `Checkpoints` is
    one). `counters`: those of a checkpoint, to continue its run (`n_steps` counts from the
    run's start). Raises NonFiniteError, StabilityError, DomainError or GasSolverError naming
    the step and particles.
    """
    plan = planned(model, t_end, n_steps, dt=dt, chunk_steps=chunk_steps,
                   record_contacts=record_contacts)
    _check_inputs(model, state, plan, frame_every)
    if materials is not None:  # the run's parameters, for the observers' frames too
        model = dataclasses.replace(model, materials=materials)
    check_inlet_velocity(model.gas, model.materials.inlet_velocity)
    series = Series()
    watchers = [series,
                *([Frames(recorder, frame_every, plan.record_contacts)]
                  if recorder is not None else []),
                *([ProgressBar(state.time, plan.t_end, n_steps)] if progress else []),
                *observers]
    count = dataclasses.replace(counters) if counters is not None else Counters()

    def observe(kept: Kept) -> bool:
        stats = chunk_stats(kept)
        return any([bool(watch(kept.model, kept.state, stats)) for watch in watchers])

    try:
        model, state = run_members(OneMember(), model, state, model.materials, count, observe,
                                   plan=plan, n_steps=n_steps, max_retries=max_retries)
    finally:
        for watch in watchers:
            getattr(watch, "close", lambda: None)()
    return RunResult(model, state, series.arrays(), dataclasses.replace(count))


def planned(model: Model, t_end: float | None, n_steps: int | None, **given) -> Plan:
    """The plan of a run of `model` (`run`, `ensemble.run_ensemble`): the model's, with the
    arguments `given` (and `t_end`) that are not None in their place; a run of `n_steps` has
    no t_end. Raises ValueError for both t_end and n_steps, or neither where the plan has no
    t_end."""
    if t_end is not None and n_steps is not None:
        raise ValueError("run: give exactly one of t_end (s) and n_steps")
    plan = model.plan.given(t_end=t_end, **given)
    if n_steps is not None:
        return dataclasses.replace(plan, t_end=None)
    if plan.t_end is None:
        raise ValueError("run: give exactly one of t_end (s) and n_steps (the model's plan has "
                         "no t_end)")
    return plan


class Kept(NamedTuple):
    """A chunk that `run_members` kept, as its `observe` sees it (batched for B > 1)."""

    model: Model  # with the buffers it ran on
    state: State  # its end
    materials: Materials
    report: Any  # its `engine.Report`, on the host
    n: int  # its steps of the run's unit (gas steps with a gas)
    wall: float  # s of host time
    counters: Counters  # the run's, after it


class OneMember:
    """The member axis of a run alone (B = 1, `run`): none. The state is the one member, the
    engine's unbatched chunk advances it and its failure is raised. `run_members` takes any
    object with these attributes; `ensemble.Members` is the one of B > 1."""

    size = 1  # slots on the axis
    running = True  # whether a member is left

    @staticmethod
    def member(tree, b: int):
        """Member `b` of a tree of this axis."""
        return tree

    @staticmethod
    def chunk(model: Model, state: State, materials: Materials, n: int):
        return model.engine.chunk(state, materials, n)

    @staticmethod
    def timestep(model: Model, state: State, materials: Materials) -> float:
        """§7's Δt (s), the smallest of the members'."""
        return float(model.engine.timestep(state.particles, materials))

    @staticmethod
    def reallocate(model: Model, start: State, end: State) -> tuple[Model, State]:
        """Buffers grown for the chunk from `start` to `end` (`Model.reallocate`)."""
        return model.reallocate(start, end)

    @staticmethod
    def drop(failed: tuple, located: Callable, trees: tuple) -> tuple:
        """`trees` without the members `failed`, `located(b)` being member b's error: here
        raised."""
        raise located(failed[0])


def run_members(members, model: Model, state: State, materials: Materials, counters: Counters,
                observe: Callable, *, plan: Plan, n_steps: int | None,
                max_retries: int) -> tuple[Model, State]:
    """The driver's loop over the B members of `state` on axis `members` (`OneMember()` for
    B = 1; `run` and `ensemble.run_ensemble` say the arguments): chunks of `plan.chunk_steps`
    until `plan.t_end` or `n_steps`, until `observe(kept)` returns True or no member is left,
    at a Δt fixed (`plan.dt`) or set before each chunk to the smallest of the members' §7
    steps and at most `counters.dt_limit`. Updates `counters`; returns the model and state it
    ended with."""
    t_end, dt, chunk_steps = plan.t_end, plan.dt, plan.chunk_steps
    if dt is not None:
        state = _with_dt(state, model.particle_dt(dt))
    while True:
        if dt is None:
            limit = min(members.timestep(model, state, materials), counters.dt_limit)
            state = _with_dt(state, model.particle_dt(limit))
        left = steps_left(model, members.member(state, 0), t_end, n_steps, counters.taken)
        if left <= 0:
            break
        kept = _kept_chunk(members, model, state, materials, min(chunk_steps, left),
                           dt is None, max_retries, counters)
        if kept is None:
            break
        model, state, materials = kept.model, kept.state, kept.materials
        if observe(kept):
            break
    return model, state


def _kept_chunk(members, model: Model, start: State, materials: Materials, n: int,
                adaptive: bool, max_retries: int, counters: Counters) -> Kept | None:
    """One kept chunk of `n` steps from `start`, rerun as `guard.combine` decides from each
    member's `guard.judge`: failed members dropped, buffers grown or Δt lowered for all (§7,
    §10); None when no member is left."""
    for _ in range(max_retries + 1):
        tic = _time.perf_counter()
        end, report = members.chunk(model, start, materials, n)
        report = jax.device_get(_ready(report))
        wall = _time.perf_counter() - tic
        verdicts = [guard.judge(model.engine, *(members.member(t, b) for t in (start, end, report)),
                                adaptive) for b in range(members.size)]
        failed, action = guard.combine(verdicts)
        if failed:
            start, end, report, materials = members.drop(failed, lambda b: _located(
                model.engine, members.member(start, b), members.member(materials, b), n,
                verdicts[b]), (start, end, report, materials))
            if not members.running:
                return None
        if isinstance(action, guard.Reallocate):
            model, start = members.reallocate(model, start, end)
            counters.reallocations += 1
        elif isinstance(action, guard.Retry):
            counters.dt_limit = action.dt_limit
            start = _with_dt(start, model.particle_dt(action.dt_limit))
            counters.retries += 1
        else:
            counters.dt_limit *= 1.1
            counters.chunks += 1
            counters.taken += n
            return Kept(model, end, materials, report, n, wall, counters)
    raise StabilityError(f"chunk at step {int(members.member(start, 0).particles.step)} still "
                         f"failing after {max_retries} re-allocations or Δt reductions")


def _located(engine, start: State, materials: Materials, n: int, verdict: guard.Fail):
    """The error of a member's failed chunk of `n` steps from `start`, located to its step and
    particles by a replay where the verdict asks for one."""
    located = guard.locate(engine, start, materials, n) if verdict.locate else None
    return located or verdict.error


def _ready(tree):
    """`tree` once its arrays are computed, waited for in short sleeps rather than one blocking
    call, so that a signal's Python handler (`StopRequest`) runs while a long chunk computes.
    Each sleep is at most a tenth of the wait so far (and 50 ms), so a chunk's result is
    picked up within about 10 % of its time, a short chunk's within a fraction of a ms."""
    start = _time.perf_counter()
    for leaf in jax.tree_util.tree_leaves(tree):
        while hasattr(leaf, "is_ready") and not leaf.is_ready():
            _time.sleep(min(max(0.1 * (_time.perf_counter() - start), 2e-4), 0.05))
    return tree


def chunk_stats(kept: Kept) -> ChunkStats:
    """The `ChunkStats` of a kept chunk of one member."""
    p, model, n, count = kept.state.particles, kept.model, kept.n, kept.counters
    dt = float(p.dt)
    steps = n * (coupled.sub_steps(model.gas, dt) if model.gas is not None else 1)
    m = jax.device_get(model.engine.measure(p, kept.materials))
    gas = {} if kept.report.gas is None else dict(
        inlet_velocity=float(kept.report.gas.inlet_velocity),
        pressure_drop=float(kept.report.gas.pressure_drop),
        gas_iterations=int(kept.report.gas.iterations))
    return ChunkStats(
        time=float(p.time), step=int(p.step), dt=dt, steps=steps,
        kinetic_energy=float(m["kinetic_energy"]), contacts=int(m["contacts"]),
        wall_contacts=int(m["wall_contacts"]), mean_coordination=float(m["mean_coordination"]),
        rebuilds=int(p.neighbors.rebuilds), cell_list_builds=int(p.neighbors.cell_list_builds),
        reallocations=count.reallocations, retries=count.retries, wall_seconds=kept.wall,
        particle_steps_per_second=(p.bodies.radius.shape[0] * steps / kept.wall
                                   if kept.wall > 0 else math.inf),
        gas=gas, counters=dataclasses.replace(count))


def _with_dt(state: State, dt: float) -> State:
    """`state` at the particle Δt `dt` (s), every member's on a member axis."""
    return state._replace(particles=state.particles._replace(
        dt=jnp.broadcast_to(jnp.asarray(dt, dtype=jnp.float64), jnp.shape(state.particles.dt))))


def steps_left(model: Model, state: State, t_end, n_steps, taken: int) -> int:
    """The steps of the run's unit (gas steps with a gas) from `state` to `t_end`, or of
    `n_steps` after `taken`."""
    if t_end is None:
        return n_steps - taken
    if model.gas is not None:  # whole gas steps
        return int(math.ceil((t_end - float(state.gas.time)) / model.gas.dt - 1e-9))
    return int(math.ceil((t_end - state.time) / float(state.particles.dt) - 1e-9))


def _check_inputs(model: Model, state: State, plan: Plan, frame_every: int):
    dt, chunk_steps = plan.dt, plan.chunk_steps
    if dt is not None and not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"run: dt = {dt!r} must be a finite time step > 0 s")
    if chunk_steps < 1 or frame_every < 1:
        raise ValueError("run: chunk_steps and frame_every must be >= 1")
    if (model.gas is None) != (state.gas is None):
        raise ValueError("run: the state has a gas exactly when its model has one "
                         f"(model.gas is {'not ' if model.gas is not None else ''}None)")
    if model.gas is not None and dt is not None and not math.isclose(
            coupled.sub_steps(model.gas, dt) * dt, model.gas.dt, rel_tol=1e-9):
        raise ValueError(f"run: dt = {dt!r} s must divide the gas step Δt_f = {model.gas.dt} s")
    b = state.particles.bodies
    bad = np.flatnonzero(~np.all(np.isfinite(np.concatenate(
        [np.asarray(b.position), np.asarray(b.velocity), np.asarray(b.spin)], 1)), 1))
    if len(bad):
        raise NonFiniteError(f"the initial state has non-finite positions, velocities or spins "
                             f"at particle {bad[0]} (of {len(bad)})")


def make_rollout(model: Model, n_steps: int) -> Callable:
    """rollout(particles, materials=model.materials) -> particles after `n_steps` steps at the
    fixed Δt of its state, in one `lax.scan` of `dem.make_dem_step`: jit- and grad-friendly,
    without host checks. Check `particles.neighbors.error` afterwards (an overflow drops
    contacts) and size the buffers generously."""
    step = model.engine.step

    def rollout(particles, materials: Materials = model.materials):
        def body(s, _):
            return step(s, materials.particle, materials.wall)[0], None

        return jax.lax.scan(body, particles, None, length=n_steps)[0]

    return rollout


__all__ = ["Checkpoints", "ChunkStats", "Counters", "DamagedCheckpointWarning", "DomainError",
           "Frames", "GasSolverError", "Interrupted", "Kept", "NonFiniteError", "OneMember",
           "ProgressBar", "RunResult", "Series", "SimulationError", "StabilityError",
           "StopRequest", "abort_at_once", "chunk_stats", "make_rollout", "planned", "run",
           "run_members", "steps_left"]
