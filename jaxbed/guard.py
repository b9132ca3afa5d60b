"""The driver's policy between chunks, on the host: what a chunk's report means
(docs/model.md §7, §9).

`judge` is pure: from a chunk's report and end state it returns one verdict — `Ok`, `Reallocate`
(a list overflowed: grow the buffers and rerun the chunk, so no contact is ever dropped),
`Retry` (adaptive Δt: the stiffest contact was resolved by fewer than
max(min_steps_per_period, N_c/2) steps per period; rerun with a smaller Δt) or `Fail` (an error
to raise). `combine` turns the verdicts of a batch's members (one for a single run) into what
the batch does. `locate` replays a failing chunk step by step — gas step by gas step with a gas — and
returns the error of its first failing step, naming the step and the particles.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxbed import coupled, dem, neighbors
from jaxbed.engine import Engine, Report
from jaxbed.state import Materials, State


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


class Ok(NamedTuple):
    """Keep the chunk."""


class Reallocate(NamedTuple):
    """A list buffer overflowed: grow it and rerun the chunk."""


class Retry(NamedTuple):
    """Rerun the chunk with Δt at most `dt_limit` (s)."""

    dt_limit: float


class Fail(NamedTuple):
    """Stop the run with `error`, or with the error `locate` finds when `locate` is set."""

    error: SimulationError
    locate: bool = True


def steps_per_period(stiffness: float, dt: float) -> float:
    """Steps of `dt` per period of the equivalent linear spring of squared frequency
    `stiffness` (§7); inf without contacts."""
    return 2 * math.pi / (math.sqrt(stiffness) * dt) if stiffness > 0 else math.inf


def judge(engine: Engine, start: State, end: State, report: Report, adaptive: bool):
    """The verdict on the chunk from `start` to `end` (host side, pure)."""
    config, gas, p = engine.config, engine.gas, report.particles
    if not p.finite:
        return Fail(NonFiniteError(
            f"non-finite values in the chunk from step {int(start.particles.step)}"))
    if int(end.particles.neighbors.error) & neighbors.OVERFLOW_BITS:
        return Reallocate()
    if p.max_overlap_ratio > config.max_overlap_ratio:
        return Fail(StabilityError("interpenetrating contacts"))
    stiff = float(p.max_stiffness)
    per_period = steps_per_period(stiff, float(start.particles.dt))
    if adaptive and per_period < max(config.min_steps_per_period,
                                     0.5 * config.steps_per_period):
        return Retry(2 * math.pi / (math.sqrt(stiff) * config.steps_per_period))
    if per_period < config.min_steps_per_period:
        return Fail(StabilityError("an under-resolved contact"))
    if bool(jnp.any(dem.outside(config, end.particles.bodies.position))):
        return Fail(DomainError("a particle left the box"))
    if gas is not None and not report.gas.converged:
        g = report.gas
        return Fail(GasSolverError(
            f"a gas solve missed its tolerance in the chunk from t = {float(start.gas.time):.6g}"
            f" s: continuity residual up to {g.continuity:.3g} 1/s (pressure_tol = "
            f"{gas.pressure_tol}), {g.iterations} CG iterations (max_iterations = "
            f"{gas.max_iterations}); raise max_iterations or lower Δt_f"), locate=False)
    return Ok()


class Batch(NamedTuple):
    """What a batch of members does after a chunk (`combine`)."""

    failed: tuple  # the members whose verdict is `Fail`: dropped (a single run raises)
    action: Ok | Reallocate | Retry  # for the others, all together


def combine(verdicts) -> Batch:
    """The batch's decision from its members' verdicts (pure): the failed members go; the rest
    grow their buffers if any of them overflowed, else rerun with the smallest Δt limit any of
    them asks for, else keep the chunk. Buffers come before Δt: an overflow drops contacts, so
    the Δt the chunk asked for is not known until it reruns with them."""
    failed = tuple(b for b, v in enumerate(verdicts) if isinstance(v, Fail))
    rest = [v for v in verdicts if not isinstance(v, Fail)]
    if any(isinstance(v, Reallocate) for v in rest):
        return Batch(failed, Reallocate())
    limits = [v.dt_limit for v in rest if isinstance(v, Retry)]
    return Batch(failed, Retry(min(limits)) if limits else Ok())


def locate(engine: Engine, start: State, materials: Materials, n: int):
    """Replay the chunk of `n` steps (gas steps with a gas) from `start`; return the error of its
    first failing particle step, or None."""
    dt = float(start.particles.dt)
    if engine.gas is None:
        _, trace = engine.probe(start.particles, materials, n, length=n)
        return _error(engine.config, jax.device_get(trace), n, dt)
    state, n_sub = start, coupled.sub_steps(engine.gas, dt)
    for _ in range(n):  # the engine replays each coupled step in its own order of stages
        state, trace = engine.coupled_probe(state, materials, length=n_sub)
        error = _error(engine.config, jax.device_get(trace), n_sub, dt)
        if error is not None:
            return error
    return None


def _first_failure(config, trace, n: int, dt: float):
    active = np.arange(len(trace["step"])) < n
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
        return None, None
    what = min(first, key=lambda k: (first[k], list(failures).index(k)))
    return what, first[what]


def _error(config, trace, n: int, dt: float):
    """The located error of the first failing step of a probe's `trace` of `n` steps, or None."""
    what, k = _first_failure(config, trace, n, dt)
    if what is None:
        return None
    at = f"step {trace['step'][k]} (t = {trace['time'][k]:.6g} s)"

    def pair(key):
        a, b = trace[f"{key}_pair"][k]
        return f"particles {a} and {b}" if b >= 0 else f"particle {a} and wall {-1 - b}"

    if what == "nonfinite":
        return NonFiniteError(f"non-finite velocity or spin at {at}, first at particle "
                              f"{trace['nonfinite_particle'][k]}")
    if what == "outside":
        return DomainError(f"particle {trace['outside_particle'][k]} left the box {config.box} "
                           f"at {at}, position {trace['outside_position'][k]}")
    if what == "overlap":
        return StabilityError(
            f"overlap δ/r* = {trace['ratio'][k]:.3g} > max_overlap_ratio = "
            f"{config.max_overlap_ratio} at {at}, {pair('ratio')}: the particles interpenetrate "
            f"(Δt too large for the impact speeds, or an overlapping initial packing)")
    return StabilityError(
        f"Δt = {dt:.4g} s resolves the contact period of {pair('stiffness')} with "
        f"{steps_per_period(trace['stiffness'][k], dt):.3g} steps (< min_steps_per_period = "
        f"{config.min_steps_per_period}) at {at}: the timestep is above the stability limit "
        f"(§7 asks for T/Δt = N_c = {config.steps_per_period})")
