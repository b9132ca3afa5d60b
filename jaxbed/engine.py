"""The compiled functions of one model: a chunk of steps — particles alone, or gas steps with
their particle sub-steps — and what the driver reads between chunks (docs/model.md §6–§10).

Every compiled function takes a `State` and `Materials` (`jaxbed.state`). The step order lives in
`jaxbed.dem` (`make_dem_steps`) and `jaxbed.coupled` (`make_coupled_steps`); a chunk only picks
which of the two a model needs, so a scene without gas never compiles a gas term.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxbed import coupled, dem, neighbors
from jaxbed.config import DEMConfig, GasConfig
from jaxbed.dem import ParticleState
from jaxbed.state import Materials, State

# XLA:CPU compiles the engine's loops with its legacy loop emitters: on the per-slot contact
# loops they run 10-20 % faster than its new fusion emitters (benchmarks/dem_throughput.py).
# Results differ from a default compilation by rounding only (≈ 1e-12 relative in the velocities
# after 300 steps of a 4400-particle bed).
CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


def jit(fn, **kwargs):
    """`jax.jit` with `CPU_COMPILER_OPTIONS` when the default backend is the CPU (the engine's
    compiled functions use it; so can loops built on the step makers)."""
    options = CPU_COMPILER_OPTIONS if jax.default_backend() == "cpu" else None
    return jax.jit(fn, compiler_options=options, **kwargs)


class Report(NamedTuple):
    """What a chunk carried out of its loops, for the driver's checks (`jaxbed.guard`)."""

    particles: dem.StepInfo  # maxima over the particle steps
    gas: coupled.GasReport | None  # over the gas steps; None without gas


@dataclasses.dataclass(frozen=True, eq=False)
class Engine:
    """The compiled functions of one (DEMConfig, lists, gas) — build with `engine`."""

    config: DEMConfig
    fns: neighbors.NeighborFns
    gas: GasConfig | None
    step: Callable  # dem.make_dem_step (not jitted), for user scans
    chunk: Callable  # (State, Materials, n) -> (State, Report); n particle steps, or gas steps
    ensemble_chunk: Callable  # the chunk over a leading member axis of State and Materials;
    # every member rebuilds its lists when any needs to (`dem.make_refresh`)
    gas_update: Callable | None  # (gas_state, bodies, inlet_velocity=None) -> (gas_state,
    # ExternalForce, GasInfo)
    probe: Callable  # (particles, Materials, n, length, external) -> (particles, per-step trace)
    coupled_probe: Callable | None  # (State, Materials, length) -> (State, trace): one gas step,
    # its `length` particle sub-steps probed (the failure path, `jaxbed.guard.locate`)
    prime: Callable  # (particles, Materials) -> particles with forces at their positions
    timestep: Callable  # (particles, Materials) -> Δt of §7
    measure: Callable  # (particles, Materials) -> dict of scalars (the series)
    contacts: Callable  # (particles, Materials) -> dem.Contacts
    contact_list: Callable  # (particles, Materials) -> per-slot contact arrays (dem.contact_list)
    frame: Callable  # (State, Materials) -> dict of per-particle (and grid) fields


_ENGINES: dict = {}


def engine(config: DEMConfig, fns: neighbors.NeighborFns, gas: GasConfig | None = None) -> Engine:
    """The compiled functions of a scene with the lists `fns` and, optionally, a gas (cached:
    equal scenes and buffer sizes share compilations; materials are dynamic arguments)."""
    key = (config, fns, gas)
    if key not in _ENGINES:
        _ENGINES[key] = _build(config, fns, gas)
    return _ENGINES[key]


def _on_particles(fn):
    """fn(particles, material, wall_material, ...) as fn(particles, Materials, ...)."""
    return lambda particles, m, *args: fn(particles, m.particle, m.wall, *args)


MEMBER_AXIS = "member"  # the vmapped axis of `Engine.ensemble_chunk`


def _make_chunk(config: DEMConfig, fns, gas: GasConfig | None, member_axis: str | None = None):
    if gas is None:
        steps = dem.make_dem_steps(config, fns, member_axis)

        def chunk(state: State, m: Materials, n):
            particles, info = steps(state.particles, m.particle, m.wall, n)
            return State(particles, None), Report(info, None)
    else:
        steps = coupled.make_coupled_steps(config, gas, fns, member_axis)

        def chunk(state: State, m: Materials, n):
            particles, gas_state, info, gas_report = steps(state.particles, state.gas,
                                                           m.particle, m.wall, n,
                                                           m.inlet_velocity)
            return State(particles, gas_state), Report(info, gas_report)
    return chunk


def _build(config: DEMConfig, fns, gas: GasConfig | None) -> Engine:
    step = dem.make_dem_step(config, fns)

    def frame(state: State, m: Materials):
        b = state.particles.bodies
        c = dem.contacts(config, state.particles, m.particle, m.wall)
        fields = dict(position=b.position, velocity=b.velocity, spin=b.spin, radius=b.radius,
                      force=b.force, coordination=dem.coordination(state.particles, c))
        if gas is not None:
            fields["grid"] = coupled.grid_fields(gas, state.gas)
        return fields

    gas_update = None if gas is None else jax.jit(coupled.make_gas_update(gas, config.gravity))
    batched = jax.vmap(_make_chunk(config, fns, gas, MEMBER_AXIS), in_axes=(0, 0, None),
                       axis_name=MEMBER_AXIS)
    probe = _make_probe(config, step)
    return Engine(
        config, fns, gas, step, jit(_make_chunk(config, fns, gas)), jit(batched), gas_update,
        jit(probe, static_argnames="length"),
        None if gas is None else jit(_make_coupled_probe(config, gas, probe),
                                     static_argnames="length"),
        jit(_on_particles(dem.make_prime(config))),
        jax.jit(_on_particles(lambda s, m, w: dem.stable_timestep(config, s, m, w))),
        jax.jit(_on_particles(lambda s, m, w: dem.measurements(config, s, m, w))),
        jax.jit(_on_particles(lambda s, m, w: dem.contacts(config, s, m, w))),
        jax.jit(_on_particles(lambda s, m, w: dem.contact_list(config, s, m, w))), jax.jit(frame))


def _make_probe(config: DEMConfig, step):
    """probe(particles, Materials, n, length, external=None) -> (particles, trace): the chunk's
    particle steps rerun one by one, recording per step the worst contact and any non-finite or
    escaped particle (the failure path only, `jaxbed.guard.locate`)."""

    def worst(state: ParticleState, m: Materials):
        c = dem.contacts(config, state, m.particle, m.wall)
        nb = state.neighbors
        ratio = c.pair_overlap / c.pair_constants.r_eff
        law = config.model.normal_law
        stiff = dem.omega_squared(c.pair_overlap, c.pair_constants, law)
        pair_ids = jnp.stack([nb.i, nb.j], -1)
        if config.walls:  # walls appear as particle −1 − wall index
            ratio = jnp.concatenate([ratio, c.wall_overlap / c.wall_constants.r_eff])
            stiff = jnp.concatenate([stiff, dem.omega_squared(c.wall_overlap, c.wall_constants,
                                                              law)])
            pair_ids = jnp.concatenate([pair_ids, jnp.stack([nb.wall_particle, -1 - nb.wall], -1)])
        k, s = jnp.argmax(ratio), jnp.argmax(stiff)
        return dict(ratio=ratio[k], ratio_pair=pair_ids[k], stiffness=stiff[s],
                    stiffness_pair=pair_ids[s])

    def probe(state: ParticleState, m: Materials, n, length, external=None):
        def body(state, k):
            state = jax.lax.cond(k < n, lambda s: step(s, m.particle, m.wall, external)[0],
                                 lambda s: s, state)
            b = state.bodies
            bad = ~(jnp.all(jnp.isfinite(b.velocity), -1) & jnp.all(jnp.isfinite(b.spin), -1))
            out = dem.outside(config, b.position)
            return state, dict(step=state.step, time=state.time, nonfinite=jnp.any(bad),
                               nonfinite_particle=jnp.argmax(bad), outside=jnp.any(out),
                               outside_particle=jnp.argmax(out),
                               outside_position=b.position[jnp.argmax(out)], **worst(state, m))

        return jax.lax.scan(body, state, jnp.arange(length))

    return probe


def _make_coupled_probe(config: DEMConfig, gas: GasConfig, probe):
    """coupled_probe(State, Materials, length) -> (State, trace): one coupled step, its stages in
    `coupled.make_stages`' order, the `length` particle sub-steps run by `probe`."""

    def coupled_probe(state: State, m: Materials, length):
        def particle_steps(particles, material, wall_material, n, external):
            return probe(particles, Materials(material, wall_material), n, length, external)

        stages = coupled.make_stages(config, gas, particle_steps)
        particles, gas_state, _, _, trace = stages(state.particles, state.gas, m.particle, m.wall,
                                                    length, m.inlet_velocity)
        return State(particles, gas_state), trace

    return coupled_probe


__all__ = ["CPU_COMPILER_OPTIONS", "Engine", "Report", "engine", "jit"]
