"""The chunked driver: compiled loops over DEM steps, host checks and callbacks between chunks
(docs/model.md §6, §7, §10).

Between chunks the host checks what the chunk reported (non-finite values, list overflow,
under-resolved or interpenetrating contacts, particles outside the box), refreshes Δt (§7) when it
is adaptive, and hands the state to the callbacks. A list overflow re-allocates larger buffers
and reruns the chunk from its start, so no contact is ever dropped; a chunk whose stiffest contact
was resolved too coarsely is rerun with a smaller Δt (adaptive: fewer than
max(min_steps_per_period, N_c/2) steps per period) or stops the run (fixed Δt: fewer than
min_steps_per_period). Runs are deterministic: a run restarted from a saved state continues
bit-identically.

Inside a chunk the neighbour-rebuild test is the condition of an inner `while_loop` whose body is
the bare Verlet step (`dem.make_advance`), and the rebuild (`dem.make_refresh`) runs between inner
loops: a `lax.cond` around every step would copy the lists and springs each step (≈ 20 % of the
step on XLA:CPU). `make_rollout` scans `dem.make_dem_step` instead (reverse-mode AD needs a scan);
both make the same rebuilds at the same steps.

With a gas (`run(..., gas=GasConfig)`, §8–§9) a chunk is a whole number of gas steps, each one
gas step followed by its Δt_f/Δt particle steps under the frozen gas force
(`jaxbed.coupled`); the particle Δt divides Δt_f exactly, and a failing chunk is located gas
step by gas step, then particle step by particle step.
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbed import coupled, dem, neighbors
from jaxbed.dem import DEMConfig, ExternalForce, ParticleState
from jaxbed.gas import GasConfig, GasState
from jaxbed.materials import Material

# XLA:CPU compiles the engine's loops with its legacy loop emitters: on the per-slot contact
# loops they run 10-20 % faster than its new fusion emitters (benchmarks/dem_throughput.py).
# Results differ from a default compilation by rounding only (≈ 1e-12 relative in the velocities
# after 300 steps of a 4400-particle bed).
CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


def jit(fn, **kwargs):
    """`jax.jit` with `CPU_COMPILER_OPTIONS` when the default backend is the CPU (the engine's
    compiled functions use it; so can loops built on `make_rollout` or the step makers)."""
    options = CPU_COMPILER_OPTIONS if jax.default_backend() == "cpu" else None
    return jax.jit(fn, compiler_options=options, **kwargs)


class SimulationError(RuntimeError):
    """The run cannot continue; the message names the step and the particles."""


class NonFiniteError(SimulationError):
    pass


class StabilityError(SimulationError):
    pass


class DomainError(SimulationError):
    pass


class GasSolverError(SimulationError):
    pass


class ChunkReport(NamedTuple):
    """What a chunk carried out of its loop: maxima over its steps."""

    max_overlap_ratio: Any
    max_stiffness: Any
    finite: Any


class GasReport(NamedTuple):
    """What a coupled chunk carried out of its gas steps."""

    converged: Any  # every gas step's solves reached their tolerances
    continuity: Any  # max |∇·(εu) + ∂ε/∂t| (1/s)
    courant: Any  # max |u| Δt_f / h
    iterations: Any  # most pressure CG iterations of a step
    pressure_drop: Any  # mean over the gas steps (Pa, §10)
    inlet_velocity: Any  # mean superficial inlet velocity over the gas steps (m/s)


@dataclasses.dataclass(frozen=True, eq=False)
class Engine:
    """The compiled functions of one scene and buffer size (built by `engine`)."""

    config: DEMConfig
    fns: neighbors.NeighborFns
    step: Callable  # dem step (not jitted), for user scans
    prime: Callable  # jitted
    chunk: Callable  # jitted (state, material, wall_material, n_active) -> (state, ChunkReport)
    probe: Callable  # jitted (state, material, wall_material, n_active, length) -> per step
    timestep: Callable  # jitted dem.stable_timestep
    measure: Callable  # jitted dem.measurements
    contacts: Callable  # jitted dem.contacts
    frame: Callable  # jitted (state, material, wall_material) -> dict of per-particle fields
    gas: GasConfig | None = None
    # with a gas: jitted (state, gas_state, material, wall_material, n_active) ->
    # (state, gas_state, ChunkReport, GasReport), n_active gas steps
    coupled_chunk: Callable | None = None
    gas_update: Callable | None = None  # jitted coupled.make_gas_update(gas)
    gas_frame: Callable | None = None  # jitted coupled.grid_fields


_ENGINES: dict = {}


def _merge(r: ChunkReport, info) -> ChunkReport:
    return ChunkReport(jnp.maximum(r.max_overlap_ratio, info.max_overlap_ratio),
                       jnp.maximum(r.max_stiffness, info.max_stiffness), r.finite & info.finite)


def engine(config: DEMConfig, fns: neighbors.NeighborFns, gas: GasConfig | None = None) -> Engine:
    """The compiled functions of a scene with the lists `fns` and, optionally, a gas (cached:
    equal scenes and buffer sizes share compilations; Material arguments are dynamic)."""
    key = (config, fns, gas)
    if key in _ENGINES:
        return _ENGINES[key]
    step = dem.make_dem_step(config, fns)
    refresh, needs = dem.make_refresh(config, fns)
    advance = dem.make_advance(config)

    def particle_steps(state, material, wall_material, n_active, external=None):
        """`n_active` steps. The rebuild test is the inner loop's condition, so the loop body
        is the bare Verlet step; the (rare) rebuilds happen between inner loops."""
        def inner(carry):
            state, k, r = carry
            state, info = advance(state, material, wall_material, external)
            return state, k + 1, _merge(r, info)

        def outer(carry):
            state, k, r = carry
            return jax.lax.while_loop(lambda c: (c[1] < n_active) & ~needs(c[0]), inner,
                                      (refresh(state), k, r))

        start = ChunkReport(jnp.zeros(()), jnp.zeros(()), jnp.array(True))
        state, _, report = jax.lax.while_loop(lambda c: c[1] < n_active, outer,
                                              (state, jnp.zeros((), jnp.int32), start))
        return state, report

    def probe(state, material, wall_material, n_active, length, external=None):
        """Rerun a chunk recording, per step, the worst contact, non-finite and escaped
        particles (the failure path only)."""
        def body(state, k):
            state = jax.lax.cond(k < n_active,
                                 lambda s: step(s, material, wall_material, external)[0],
                                 lambda s: s, state)
            c = dem.contacts(config, state, material, wall_material)
            nb, b = state.neighbors, state.bodies
            ratio = c.pair_overlap / c.pair_constants.r_eff
            stiff = dem.omega_squared(c.pair_overlap, c.pair_constants)
            pair_ids = jnp.stack([nb.i, nb.j], -1)
            if config.walls:  # walls appear as particle −1 − wall index
                ratio = jnp.concatenate([ratio, c.wall_overlap / c.wall_constants.r_eff])
                stiff = jnp.concatenate(
                    [stiff, dem.omega_squared(c.wall_overlap, c.wall_constants)])
                pair_ids = jnp.concatenate(
                    [pair_ids, jnp.stack([nb.wall_particle, -1 - nb.wall], -1)])
            bad = ~(jnp.all(jnp.isfinite(b.velocity), -1) & jnp.all(jnp.isfinite(b.spin), -1))
            out = dem.outside(config, b.position)
            worst, stiffest = jnp.argmax(ratio), jnp.argmax(stiff)
            return state, dict(step=state.step, time=state.time,
                               nonfinite=jnp.any(bad), nonfinite_particle=jnp.argmax(bad),
                               ratio=ratio[worst], ratio_pair=pair_ids[worst],
                               stiffness=stiff[stiffest], stiffness_pair=pair_ids[stiffest],
                               outside=jnp.any(out), outside_particle=jnp.argmax(out),
                               outside_position=b.position[jnp.argmax(out)])

        _, trace = jax.lax.scan(body, state, jnp.arange(length))
        return trace

    def frame(state, material, wall_material):
        b = state.bodies
        c = dem.contacts(config, state, material, wall_material)
        return dict(position=b.position, velocity=b.velocity, spin=b.spin, radius=b.radius,
                    force=b.force, coordination=dem.coordination(state, c))

    gas_fns = {}
    if gas is not None:
        coupled.check_domain(config, gas)
        update = coupled.make_gas_update(gas)

        def coupled_chunk(state, gas_state, material, wall_material, n_active):
            """`n_active` gas steps, each with its Δt_f/Δt particle steps (module docstring)."""
            n_sub = jnp.round(gas.dt / state.dt).astype(jnp.int32)

            def body(_, carry):
                state, gas_state, r, g = carry
                gas_state, external, info = update(gas_state, state.bodies)
                drop = coupled.pressure_drop(gas, gas_state, state.bodies, external)
                state, report = particle_steps(state, material, wall_material, n_sub, external)
                g = GasReport(g.converged & info.converged,
                              jnp.maximum(g.continuity, info.continuity),
                              jnp.maximum(g.courant, info.courant),
                              jnp.maximum(g.iterations, info.pressure.iterations),
                              g.pressure_drop + drop,
                              g.inlet_velocity + info.inlet_velocity)
                return state, gas_state, _merge(r, report), g

            zero = jnp.zeros(())
            start = (ChunkReport(zero, zero, jnp.array(True)),
                     GasReport(jnp.array(True), zero, zero, jnp.zeros((), jnp.int32), zero, zero))
            state, gas_state, report, g = jax.lax.fori_loop(0, n_active, body,
                                                            (state, gas_state, *start))
            g = g._replace(pressure_drop=g.pressure_drop / n_active,
                           inlet_velocity=g.inlet_velocity / n_active)
            return state, gas_state, report, g

        gas_fns = dict(gas=gas, coupled_chunk=jit(coupled_chunk),
                       gas_update=jax.jit(update),
                       gas_frame=jax.jit(lambda g: coupled.grid_fields(gas, g)))

    eng = Engine(config, fns, step, jit(dem.make_prime(config)),
                 jit(particle_steps), jit(probe, static_argnames="length"),
                 jax.jit(lambda s, m, w: dem.stable_timestep(config, s, m, w)),
                 jax.jit(lambda s, m, w: dem.measurements(config, s, m, w)),
                 jax.jit(lambda s, m, w: dem.contacts(config, s, m, w)), jax.jit(frame),
                 **gas_fns)
    _ENGINES[key] = eng
    return eng


def engine_for(config: DEMConfig, state: ParticleState, material: Material,
               gas: GasConfig | None = None) -> Engine:
    """The engine matching the buffers of `state` (e.g. one restored from a checkpoint)."""
    spec = dem.neighbor_spec(config, state.bodies.radius, material)
    spec = neighbors.spec_of(spec, state.neighbors)
    return engine(config, neighbors.neighbor_functions(spec, state.bodies.position), gas)


def make_rollout(config: DEMConfig, state: ParticleState, material: Material, n_steps: int):
    """rollout(state, material, wall_material=None) -> state after `n_steps` steps at the
    fixed Δt of its state, in one `lax.scan`: jit- and grad-friendly, without host checks.
    Built on the host for states shaped like `state`; check `state.neighbors.error` afterwards
    (an overflow drops contacts) and size the buffers generously."""
    step = engine_for(config, state, material).step

    def rollout(state: ParticleState, material: Material, wall_material: Material | None = None):
        def body(s, _):
            return step(s, material, wall_material)[0], None

        return jax.lax.scan(body, state, None, length=n_steps)[0]

    return rollout


@dataclasses.dataclass
class ChunkStats:
    """What the driver knows after a chunk (passed to `on_chunk`)."""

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

    def scalars(self) -> dict:
        out = dataclasses.asdict(self)
        gas = out.pop("gas")
        return {**out, **gas}


class RunResult(NamedTuple):
    state: ParticleState
    series: dict  # name -> np.ndarray, one entry per chunk (the ChunkStats scalars)
    engine: Engine
    gas_state: GasState | None = None


def _locate(eng: Engine, start: ParticleState, material, wall_material, n_active,
            external: ExternalForce | None = None):
    """Rerun the chunk from `start`; return the error for its first failing step (non-finite
    values, interpenetration, an under-resolved contact, an escaped particle), or None."""
    trace = jax.device_get(eng.probe(start, material, wall_material, n_active, length=n_active,
                                     external=external))
    config = eng.config
    dt = float(start.dt)
    active = np.arange(len(trace["step"])) < n_active
    stiff_limit = (2 * math.pi / (config.min_steps_per_period * dt)) ** 2
    failures = {
        "overlap": trace["ratio"] > config.max_overlap_ratio,
        "stiffness": trace["stiffness"] > stiff_limit,
        "nonfinite": trace["nonfinite"] | ~np.isfinite(trace["ratio"]),
        "outside": trace["outside"],
    }
    first = {k: np.flatnonzero(v & active) for k, v in failures.items()}
    first = {k: v[0] for k, v in first.items() if len(v)}
    if not first:
        return None
    what = min(first, key=lambda k: (first[k], list(failures).index(k)))
    k = first[what]
    at = f"step {trace['step'][k]} (t = {trace['time'][k]:.6g} s)"

    def pair(key):
        a, b = trace[f"{key}_pair"][k]
        return f"particles {a} and {b}" if b >= 0 else f"particle {a} and wall {-1 - b}"

    if what == "nonfinite":
        return NonFiniteError(f"non-finite velocity or spin at {at}, first at particle "
                              f"{trace['nonfinite_particle'][k]}")
    if what == "outside":
        p = trace["outside_particle"][k]
        return DomainError(f"particle {p} left the box {config.box} at {at}, position "
                           f"{trace['outside_position'][k]}")
    if what == "overlap":
        return StabilityError(
            f"overlap δ/r* = {trace['ratio'][k]:.3g} > max_overlap_ratio = "
            f"{config.max_overlap_ratio} at {at}, {pair('ratio')}: the particles interpenetrate "
            f"(Δt too large for the impact speeds, or an overlapping initial packing)")
    per_period = 2 * math.pi / (math.sqrt(trace["stiffness"][k]) * dt)
    return StabilityError(
        f"Δt = {dt:.4g} s resolves the contact period of {pair('stiffness')} with "
        f"{per_period:.3g} steps (< min_steps_per_period = {config.min_steps_per_period}) at "
        f"{at}: the timestep is above the stability limit (§7 asks for "
        f"T/Δt = N_c = {config.steps_per_period})")


def _locate_coupled(eng: Engine, start: ParticleState, gas_start: GasState, material,
                    wall_material, n_active):
    """`_locate` for a coupled chunk: its gas steps replayed one by one, the particle steps of
    each probed under that step's frozen gas force."""
    state, gas_state = start, gas_start
    n_sub = coupled.sub_steps(eng.gas, float(start.dt))
    for _ in range(n_active):
        _, external, _ = eng.gas_update(gas_state, state.bodies)
        error = _locate(eng, state, material, wall_material, n_sub, external)
        if error is not None:
            return error
        state, gas_state, *_ = eng.coupled_chunk(state, gas_state, material, wall_material, 1)
    return None


def _fail(eng, start, gas_start, material, wall_material, n_active, fallback: SimulationError):
    if eng.gas is None:
        error = _locate(eng, start, material, wall_material, n_active)
    else:
        error = _locate_coupled(eng, start, gas_start, material, wall_material, n_active)
    raise error or fallback


def _reallocate(config, state: ParticleState, end: ParticleState, material, gas=None):
    """Larger buffers for the chunk that starts at `state`, whose end `end` overflowed: each
    overflowed buffer grows to at least twice its size and to a packed bed's occupancy, and
    every buffer holds the occupancy at both ends with `neighbors.headroom`."""
    spec = dem.neighbor_spec(config, state.bodies.radius, material)
    old = neighbors.spec_of(spec, state.neighbors).capacities
    error = int(end.neighbors.error)
    if error & neighbors.OVERFLOW.candidates:  # the close pairs were counted among too few
        error |= neighbors.OVERFLOW.pairs
    seen = [neighbors.measure(spec, s.bodies.position, s.bodies.radius) for s in (state, end)]
    packed = neighbors.packed_capacities(spec, state.bodies.radius)
    factor = config.capacity_factor
    grown = [bool(error & bit) for bit in neighbors.OVERFLOW]
    need = neighbors.Capacities(*(max(a, b, p if g else 0)
                                  for a, b, p, g in zip(*seen, packed, grown)))
    minimum = neighbors.Capacities(*(max(room, 2 * size if g else size) for room, size, g in
                                     zip(neighbors.headroom(need, factor), old, grown)))
    return _allocate_like(config, state, material, minimum, factor, gas)


def _allocate_like(config, state: ParticleState, material, minimum, factor, gas=None):
    """`state` with lists re-allocated at its positions (springs carried), and its engine."""
    spec = dem.neighbor_spec(config, state.bodies.radius, material)
    fns, nb = neighbors.allocate(spec, state.bodies.position, state.bodies.radius, factor,
                                 minimum)
    n = state.bodies.position.shape[0]
    pair_history, wall_history = neighbors.remap_memories(
        state.neighbors, nb, state.pair_history, state.wall_history, n)
    nb = nb._replace(rebuilds=state.neighbors.rebuilds,
                     cell_list_builds=state.neighbors.cell_list_builds)
    state = state._replace(neighbors=nb, pair_history=pair_history, wall_history=wall_history)
    return engine(config, fns, gas), state


def compact(config: DEMConfig, state: ParticleState, material: Material) -> ParticleState:
    """`state` with buffers sized to its current occupancy × capacity_factor (springs carried),
    e.g. after settling: every empty pair slot costs as much per step as a full one."""
    return _allocate_like(config, state, material, None, config.capacity_factor)[1]


def _check_inputs(state: ParticleState, t_end, n_steps, dt, chunk_steps, frame_every):
    if (t_end is None) == (n_steps is None):
        raise ValueError("run: give exactly one of t_end (s) and n_steps")
    if dt is not None and not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"run: dt = {dt!r} must be a finite time step > 0 s")
    if chunk_steps < 1 or frame_every < 1:
        raise ValueError("run: chunk_steps and frame_every must be >= 1")
    b = state.bodies
    bad = np.flatnonzero(~np.all(np.isfinite(np.concatenate(
        [np.asarray(b.position), np.asarray(b.velocity), np.asarray(b.spin)], 1)), 1))
    if len(bad):
        raise NonFiniteError(f"the initial state has non-finite positions, velocities or spins "
                             f"at particle {bad[0]} (of {len(bad)})")


def run(config: DEMConfig, state: ParticleState, material: Material, *, t_end: float | None = None,
        n_steps: int | None = None, dt: float | None = None, chunk_steps: int = 1000,
        wall_material: Material | None = None, on_chunk: Callable | None = None,
        recorder: Any = None, frame_every: int = 1, progress: bool = True,
        max_retries: int = 20, gas: GasConfig | None = None,
        gas_state: GasState | None = None) -> RunResult:
    """Advance `state` to time `t_end` (s) or by `n_steps` steps, in chunks of `chunk_steps`.

    dt: a fixed Δt (s; differentiable-run mode), or None for the adaptive rule of §7, refreshed
    every chunk (`dem.stable_timestep`). After each chunk: `on_chunk(state, stats)` (return True
    to stop), `recorder.append_series(**stats.scalars())` and, every `frame_every` chunks,
    `recorder.write_frame(time, fields)` with fields position, velocity, spin, radius, force,
    coordination (numpy). Raises NonFiniteError, StabilityError or DomainError naming the step
    and particles.

    gas: a `GasConfig` couples the particles to a gas (§8, §9), starting from `gas_state`
    (default: `coupled.initial_gas_state`). Then `n_steps` and `chunk_steps` count gas steps,
    Δt (fixed or adaptive) is Δt_f over a whole number of particle steps, the series gain
    `inlet_velocity`, `pressure_drop` and `gas_iterations` (`ChunkStats.gas`), frames gain the
    cell fields gas_fraction, pressure and gas_velocity, and a gas solve that misses its
    tolerance raises GasSolverError.
    """
    _check_inputs(state, t_end, n_steps, dt, chunk_steps, frame_every)
    with_gas = gas is not None
    if with_gas:
        coupled.check_domain(config, gas)
        if gas_state is None:
            gas_state = coupled.initial_gas_state(gas, state)
        if dt is not None and not math.isclose(coupled.sub_steps(gas, dt) * dt, gas.dt,
                                               rel_tol=1e-9):
            raise ValueError(f"run: dt = {dt!r} s must divide the gas step Δt_f = {gas.dt} s")
    elif gas_state is not None:
        raise ValueError("run: a gas_state needs its gas (a GasConfig)")

    def fitted(limit):  # the particle Δt: `limit`, or with a gas the largest Δt_f/n <= limit
        return gas.dt / coupled.sub_steps(gas, limit) if with_gas else limit

    eng = engine_for(config, state, material, gas)
    adaptive = dt is None
    if not adaptive:
        state = state._replace(dt=jnp.asarray(fitted(dt), dtype=jnp.float64))
    n = int(state.bodies.position.shape[0])
    t0 = float(state.time)
    series: dict = {}
    bar = None
    if progress:
        from tqdm.auto import tqdm
        if t_end is not None:  # simulated seconds
            bar = tqdm(total=t_end - t0, unit="s", dynamic_ncols=True,
                       bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s [{elapsed}<{remaining}"
                                  "{postfix}]")
        else:
            bar = tqdm(total=n_steps, unit="step", dynamic_ncols=True)
    reallocations = retries = chunks = taken = 0
    dt_limit = math.inf
    try:
        while True:
            if adaptive:
                step_dt = fitted(min(float(eng.timestep(state, material, wall_material)),
                                     dt_limit))
                state = state._replace(dt=jnp.asarray(step_dt, dtype=jnp.float64))
            step_dt = float(state.dt)
            if t_end is not None:  # whole gas steps with a gas, else particle steps
                period, now = (gas.dt, float(gas_state.time)) if with_gas else (
                    step_dt, float(state.time))
                left = int(math.ceil((t_end - now) / period - 1e-9))
            else:
                left = n_steps - taken
            if left <= 0:
                break
            n_active = min(chunk_steps, left)
            start, gas_start = state, gas_state
            for _ in range(max_retries + 1):
                tic = _time.perf_counter()
                if with_gas:
                    end, gas_end, report, gas_report = eng.coupled_chunk(
                        start, gas_start, material, wall_material, n_active)
                else:
                    (end, report), gas_end, gas_report = eng.chunk(
                        start, material, wall_material, n_active), None, None
                report, gas_report = jax.device_get((report, gas_report))
                wall = _time.perf_counter() - tic
                failing = (eng, start, gas_start, material, wall_material, n_active)
                if not report.finite:
                    _fail(*failing, NonFiniteError(
                        f"non-finite values in the chunk from step {int(start.step)}"))
                if int(end.neighbors.error) & neighbors.OVERFLOW_BITS:
                    eng, start = _reallocate(config, start, end, material, gas)
                    reallocations += 1
                    continue
                if report.max_overlap_ratio > config.max_overlap_ratio:
                    _fail(*failing, StabilityError("interpenetrating contacts"))
                stiff = float(report.max_stiffness)
                per_period = 2 * math.pi / (math.sqrt(stiff) * step_dt) if stiff > 0 else math.inf
                if adaptive and per_period < max(config.min_steps_per_period,
                                                 0.5 * config.steps_per_period):
                    dt_limit = 2 * math.pi / (math.sqrt(stiff) * config.steps_per_period)
                    step_dt = fitted(dt_limit)
                    start = start._replace(dt=jnp.asarray(step_dt, dtype=jnp.float64))
                    retries += 1
                    continue
                if per_period < config.min_steps_per_period:
                    _fail(*failing, StabilityError("an under-resolved contact"))
                if bool(jnp.any(dem.outside(config, end.bodies.position))):
                    _fail(*failing, DomainError("a particle left the box"))
                if with_gas and not gas_report.converged:
                    raise GasSolverError(
                        f"a gas solve missed its tolerance in the chunk from t = "
                        f"{float(gas_start.time):.6g} s: continuity residual up to "
                        f"{gas_report.continuity:.3g} 1/s (pressure_tol = {gas.pressure_tol}), "
                        f"{gas_report.iterations} CG iterations (max_iterations = "
                        f"{gas.max_iterations}); raise max_iterations or lower Δt_f")
                break
            else:
                raise StabilityError(f"chunk at step {int(start.step)} still failing after "
                                     f"{max_retries} re-allocations or Δt reductions")
            state, gas_state = end, gas_end
            dt_limit *= 1.1
            chunks += 1
            taken += n_active
            steps = n_active * (coupled.sub_steps(gas, step_dt) if with_gas else 1)
            m = jax.device_get(eng.measure(state, material, wall_material))
            gas_stats = {} if not with_gas else dict(
                inlet_velocity=float(gas_report.inlet_velocity),
                pressure_drop=float(gas_report.pressure_drop),
                gas_iterations=int(gas_report.iterations))
            stats = ChunkStats(
                time=float(state.time), step=int(state.step), dt=step_dt, steps=steps,
                kinetic_energy=float(m["kinetic_energy"]), contacts=int(m["contacts"]),
                wall_contacts=int(m["wall_contacts"]),
                mean_coordination=float(m["mean_coordination"]),
                rebuilds=int(state.neighbors.rebuilds),
                cell_list_builds=int(state.neighbors.cell_list_builds), reallocations=reallocations,
                retries=retries, wall_seconds=wall,
                particle_steps_per_second=n * steps / wall if wall > 0 else math.inf,
                gas=gas_stats)
            for k, v in stats.scalars().items():
                series.setdefault(k, []).append(v)
            if bar is not None:
                bar.update((stats.time - bar.n - t0) if t_end is not None else n_active)
                bar.set_postfix_str(f"{stats.particle_steps_per_second:.3g} p-steps/s, "
                                    f"dt={step_dt:.3g}s, contacts={stats.contacts}"
                                    + (f", ΔP={gas_stats['pressure_drop']:.3g}Pa"
                                       if with_gas else ""))
            if recorder is not None:
                recorder.append_series(**stats.scalars())
                if chunks % frame_every == 0:
                    fields = jax.device_get(eng.frame(state, material, wall_material))
                    fields = {k: np.asarray(v) for k, v in fields.items()}
                    if with_gas:
                        fields["grid"] = jax.device_get(eng.gas_frame(gas_state))
                    recorder.write_frame(stats.time, fields)
            if on_chunk is not None and on_chunk(state, stats):
                break
    finally:
        if bar is not None:
            bar.close()
    return RunResult(state, {k: np.asarray(v) for k, v in series.items()}, eng, gas_state)
