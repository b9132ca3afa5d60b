"""Calibration of contact parameters to bed measurements (docs/gradients.md 'Calibration to bed
measurements').

A *window* is a short coupled run from a recorded bed state: `n_gas` gas steps of Δt_f, each
with `n_sub` particle steps (`coupled.make_coupled_step`). Its observables (`bed_observables`:
bed height, translational and rotational granular temperature) are taken at the end of every gas
step. A bed is chaotic, so its observables are differentiable and their gradients meaningful
only over short horizons (about one gas step, docs/gradients.md): a calibration therefore asks
many short windows, from states along a recorded run, and not one long run.

`make_window_observables` builds observables(log_params, windows) for the material fields to
fit, in logarithms (`FIELDS`: Tsuji α, Δγ, μ). `make_residuals` turns them into the relative
differences from target observables, each kind of observable scaled by the root mean square of
its targets. `fit` minimises their squares by Levenberg–Marquardt (scipy's trust-region
least squares) with Jacobians by forward-mode AD through the windows (`jax.jacfwd`: one
tangent per parameter, memory flat in the horizon, cheaper than reverse mode for a few
parameters); `fit_derivative_free` does it by Nelder–Mead on the same residuals, for
comparison on the same budget. `predicted_spread` gives the Gauss–Newton spread of the fitted
logarithms under a relative measurement noise: how well a set of windows identifies each field.
"""

from __future__ import annotations

import functools
import time
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from jaxbed import coupled, dem, integrate
from jaxbed.state import State, check_inlet_velocity
from jaxbed.ensemble import stack
from jaxbed.gas.grid import GasState
from jaxbed.model import Model

FIELDS = ("alpha", "work_of_adhesion", "friction")  # the contact parameters a bed fit adjusts
OBSERVABLES = ("bed height", "translational granular temperature",
               "rotational granular temperature")  # what `bed_observables` returns, in order


class Windows(NamedTuple):
    """Starting states of the windows, with a leading window axis."""

    particles: dem.ParticleState
    gas: GasState
    inlet_velocity: Any = None  # (K,) each window's superficial inlet velocity U (m/s), or
    # None: the scene's inlet for all


class BedFit(NamedTuple):
    """Result of `fit` and `fit_derivative_free`."""

    values: dict  # field: fitted value
    log_params: np.ndarray  # the fitted logarithms, in the order of the fields
    cost_history: np.ndarray  # ½ Σ residual² at every forward evaluation, in order
    evaluations: int  # forward runs of the windows
    jacobians: int  # forward-mode Jacobians (each costs about 1 + len(fields) forward runs)
    wall_s: float
    converged: bool  # the optimiser's own stopping test met, not the budget
    message: str


def bed_observables(bodies: integrate.Bodies) -> jnp.ndarray:
    """(bed height, T, Θ) of `bodies` (docs/gradients.md): the mean particle height z (m), the
    translational granular temperature T = ⟨|v − ⟨v⟩|²⟩/3 and the rotational one
    Θ = ⟨(I/m)|ω|²⟩/3 (m²/s²), means over the particles."""
    fluctuation = bodies.velocity - jnp.mean(bodies.velocity, axis=0)
    spin_speed2 = integrate.inertia(bodies) / bodies.mass * jnp.sum(bodies.spin**2, axis=1)
    return jnp.stack([jnp.mean(bodies.position[:, 2]),
                      jnp.mean(jnp.sum(fluctuation**2, axis=1)) / 3,
                      jnp.mean(spin_speed2) / 3])


def make_windows(model: Model, states: Sequence[State], n_sub: int,
                 inlet_velocities: Sequence[float] | None = None) -> tuple[Model, Windows]:
    """Windows starting from each of `states` (with gas; from runs of `model`, whose buffers
    may have grown along the way), in one set of list buffers that holds each of them, their
    particle step set to Δt_f/n_sub, which must not exceed any state's own (docs/model.md §7).
    `inlet_velocities`: one superficial inlet velocity per window (m/s; `Materials.inlet_velocity`),
    for an experiment at several U (a bed-expansion curve); None: the scene's inlet.
    Returns the model of those buffers and the windows."""
    if model.gas is None:
        raise ValueError("make_windows: a bed calibration needs a scene with gas")
    if not states:
        raise ValueError("make_windows: give at least one state")
    inlet = None
    if inlet_velocities is not None:
        if len(inlet_velocities) != len(states):
            raise ValueError(f"make_windows: {len(inlet_velocities)} inlet velocities for "
                             f"{len(states)} windows")
        inlet = jnp.asarray(inlet_velocities, dtype=float)
        check_inlet_velocity(model.gas, inlet)
    dt = min(float(s.particles.dt) for s in states)
    if model.gas.dt / n_sub > dt * (1 + 1e-9):
        raise ValueError(f"n_sub = {n_sub}: Δt_f/n_sub = {model.gas.dt / n_sub:.3g} s exceeds the "
                         f"states' particle step {dt:.3g} s (docs/model.md §7); give n_sub >= "
                         f"{coupled.sub_steps(model.gas, dt)}")
    model, placed = model.fitted(states)
    step = jnp.asarray(model.gas.dt / n_sub)
    return model, Windows(stack([s.particles._replace(dt=step) for s in placed]),
                          stack([s.gas for s in placed]), inlet)


def make_window_observables(model: Model, n_sub: int, n_gas: int,
                            fields: Sequence[str] = FIELDS,
                            observe: Callable = bed_observables) -> Callable:
    """observables(log_params, windows) -> (values (K, n_gas, n_obs), ok (K,)): `observe` of the
    bodies after each of `n_gas` gas steps of `n_sub` particle steps (the windows' Δt, see
    `make_windows`) of each window, the particle material's `fields` set to exp(log_params);
    ok: every pressure solve converged and no list overflowed."""
    if model.gas is None:
        raise ValueError("make_window_observables: a bed calibration needs a scene with gas")
    if n_gas < 1 or n_sub < 1:
        raise ValueError(f"n_gas = {n_gas}, n_sub = {n_sub}: a window has at least one step")
    fields = tuple(fields)
    unknown = set(fields) - set(model.materials.particle.__dataclass_fields__)
    if unknown:
        raise ValueError(f"fields {sorted(unknown)}: not fields of jaxbed.Material")
    base, wall = model.materials.particle, model.materials.wall
    step = coupled.make_coupled_step(model.config, model.gas, model.fns, n_sub)

    def window(log_params, particles, gas_state, inlet_velocity):
        material = base.replace(**{f: jnp.exp(x) for f, x in zip(fields, log_params)})

        def body(carry, _):
            p, g, info = step(*carry, material, wall, inlet_velocity)
            return (p, g), (observe(p.bodies), info.converged)

        start = _depending_on(log_params, particles, gas_state)
        (p, _), (values, converged) = jax.lax.scan(body, start, None, length=n_gas)
        return values, jnp.all(converged) & (p.neighbors.error == 0)

    def observables(log_params, windows: Windows):
        inlet = None if windows.inlet_velocity is None else 0
        return jax.vmap(window, in_axes=(None, 0, 0, inlet))(log_params, windows.particles,
                                                             windows.gas, windows.inlet_velocity)

    observables.fields = fields  # what measure and make_residuals read, so the orders agree
    return observables


def _depending_on(x, particles, gas_state):
    """The window's start, with 0·Σx added to every field a step changes (the bodies' motion
    and forces, the contact springs, the gas velocity, pressure and ε): the same values, but
    to JAX's transformations these fields depend on x from the start. The window's scans then
    begin with a tangent (and, under the Jacobian's vmap, a batch axis) in every carry that
    would gain one in the first step, and `jvp` and `vmap` of the nested loops find their
    fixed points sooner instead of transforming every loop body again: tracing the Jacobian of
    two 20-particle windows took 19.7 s without this, 12.0 s with it, and runs as fast (0.40 s).
    (Giving every float leaf a tangent, radii and masses too, traced in 8.6 s but ran 25 %
    slower.)"""
    zero = 0.0 * jnp.sum(x)

    def dependent(tree):
        return jax.tree.map(lambda a: a + zero.astype(a.dtype), tree)

    b = particles.bodies
    bodies = b._replace(**dependent(dict(position=b.position, velocity=b.velocity, spin=b.spin,
                                         force=b.force, torque=b.torque)))
    particles = particles._replace(bodies=bodies, pair_history=dependent(particles.pair_history),
                                   wall_history=dependent(particles.wall_history))
    gas_state = gas_state._replace(velocity=dependent(gas_state.velocity),
                                   pressure=dependent(gas_state.pressure),
                                   eps=dependent(gas_state.eps))
    return particles, gas_state


class Residuals(NamedTuple):
    """Built by `make_residuals`; both functions take the logarithms of the fields, in order."""

    fields: tuple
    values: Callable  # log_params -> residuals, flat (K · n_gas · n_obs,)
    with_jacobian: Callable  # log_params -> (residuals, Jacobian (K · n_gas · n_obs, n_fields))
    scale: np.ndarray  # (n_obs,) the root mean square of each kind of target


def log_params(values: dict, fields: Sequence[str] = FIELDS) -> np.ndarray:
    """The logarithms of `values` (field: value, each > 0) in the order of `fields`."""
    missing = [f for f in fields if f not in values]
    if missing:
        raise ValueError(f"values: give {missing} too (the fields fitted are {list(fields)})")
    bad = {f: values[f] for f in fields if not float(values[f]) > 0}
    if bad:
        raise ValueError(f"{bad}: the fitted fields must be > 0 (the fit works in logarithms)")
    return np.log([float(values[f]) for f in fields])


def measure(observables: Callable, windows: Windows, values: dict,
            fields: Sequence[str] | None = None) -> np.ndarray:
    """The observables (K, n_gas, n_obs) of `windows` with the fields at `values`: a synthetic
    experiment with known parameters. `fields`: see `make_residuals`."""
    x = jnp.asarray(log_params(values, _fields_of(observables, fields)))
    shape = jax.eval_shape(observables, x, windows)[0].shape
    value, _ = _compiled(observables)  # the residuals' program (target 0, scale 1): one compile
    out, ok = value(x, windows, np.zeros(shape), np.ones(shape[-1]))
    _check(ok, values)
    return np.asarray(out)


def with_noise(target: np.ndarray, relative: float, seed: int = 0) -> np.ndarray:
    """`target` × (1 + `relative` · N(0, 1)), independently per entry: a measurement's noise."""
    rng = np.random.default_rng(seed)
    return target * (1 + relative * rng.standard_normal(np.shape(target)))


def make_residuals(observables: Callable, windows: Windows, target,
                   fields: Sequence[str] | None = None) -> Residuals:
    """Residuals (observables − target)/scale of `observables` on `windows`, each kind of
    observable scaled by the root mean square of its targets, so that every kind weighs alike.
    The Jacobian is forward-mode AD (`jax.jacfwd`) through the windows. Both raise if a window
    fails (a pressure solve or a list overflow): a fit never sees a silently wrong value.
    `fields`: those `observables` takes, in order — by default the ones
    `make_window_observables` recorded on it; give them for any other function."""
    fields = _fields_of(observables, fields)
    target = np.asarray(target, dtype=float)
    scale = np.sqrt(np.mean(target**2, axis=(0, 1)))
    if not np.all(scale > 0):
        raise ValueError("target: an observable is zero in every window and step")
    value, jacobian = _compiled(observables)

    def values(x):
        r, ok = value(jnp.asarray(x, dtype=float), windows, target, scale)
        _check(ok, dict(zip(fields, np.exp(x))))
        return np.asarray(r).ravel()

    def with_jacobian(x):
        jac, (r, ok) = jacobian(jnp.asarray(x, dtype=float), windows, target, scale)
        _check(ok, dict(zip(fields, np.exp(x))))
        return np.asarray(r), np.asarray(jac)

    return Residuals(fields, values, with_jacobian, scale)


@functools.lru_cache(maxsize=8)
def _compiled(observables: Callable):
    """The jitted residuals and (residuals, Jacobian) of `observables`, the windows and target
    their arguments: refits of one set of observables (other targets, noisy repeats) compile
    nothing."""

    def residual(x, windows, target, scale):  # (K, n_gas, n_obs)
        out, ok = observables(x, windows)
        return (out - target) / scale, ok

    def jacobian(x, windows, target, scale):  # -> (J, (r, ok)): jax.jacfwd keeping the primal
        def along(tangent):
            return jax.jvp(lambda y: residual(y, windows, target, scale), (x,), (tangent,),
                           has_aux=True)

        r, dr, ok = jax.vmap(along)(jnp.eye(x.size, dtype=x.dtype))
        # the pressure solves batch the primal too: its copies are equal
        return dr.reshape(x.size, -1).T, (r[0].ravel(), jnp.all(ok, axis=0))

    return jax.jit(residual), jax.jit(jacobian)


def fit(residuals: Residuals, start: dict, *, max_evaluations: int = 40, xtol: float = 1e-6,
        ftol: float = 1e-10) -> BedFit:
    """Least squares of `residuals` from `start` (field: value) by Levenberg–Marquardt
    (scipy's 'trf' trust region) in the fields' logarithms, with forward-mode AD Jacobians.
    Stops when a step changes the logarithms by less than `xtol` or the cost by less than
    `ftol` (relative), or after `max_evaluations` forward runs."""
    history, counts = [], {"jacobians": 0}

    def cost_of(x):
        r = residuals.values(x)
        history.append(0.5 * float(r @ r))
        return r

    def jacobian(x, *_):
        counts["jacobians"] += 1
        return residuals.with_jacobian(x)[1]

    t0 = time.perf_counter()
    out = scipy.optimize.least_squares(cost_of, log_params(start, residuals.fields), jac=jacobian,
                                       method="trf", x_scale=1.0, xtol=xtol, ftol=ftol,
                                       gtol=1e-12, max_nfev=max_evaluations)
    return _result(residuals, out.x, history, counts["jacobians"], time.perf_counter() - t0,
                   out.status > 0, out.message)


def fit_derivative_free(residuals: Residuals, start: dict, *, max_evaluations: int = 100,
                        initial_step: float = 0.3, xtol: float = 1e-6) -> BedFit:
    """The same least squares by Nelder–Mead (derivative-free), from a simplex of steps of
    `initial_step` in each logarithm, at most `max_evaluations` forward runs."""
    history = []

    def cost_of(x):
        r = residuals.values(x)
        history.append(0.5 * float(r @ r))
        return history[-1]

    x0 = log_params(start, residuals.fields)
    simplex = np.vstack([x0, x0 + initial_step * np.eye(len(x0))])
    t0 = time.perf_counter()
    out = scipy.optimize.minimize(cost_of, x0, method="Nelder-Mead",
                                  options=dict(maxfev=max_evaluations, initial_simplex=simplex,
                                               xatol=xtol, fatol=0.0))
    return _result(residuals, out.x, history, 0, time.perf_counter() - t0, bool(out.success),
                   str(out.message))


def predicted_spread(residuals: Residuals, values: dict, target, relative_noise: float) -> dict:
    """Gauss–Newton standard deviation of each fitted logarithm (≈ its relative spread) under
    independent relative measurement noise `relative_noise` on every target entry, linearised
    at `values`: (JᵀJ)⁻¹ Jᵀ S² J (JᵀJ)⁻¹ with S the noise in residual units."""
    _, jac = residuals.with_jacobian(log_params(values, residuals.fields))
    noise = relative_noise * (np.abs(np.asarray(target)) / residuals.scale).ravel()
    inverse = np.linalg.inv(jac.T @ jac)
    covariance = inverse @ (jac.T * noise**2) @ jac @ inverse
    return dict(zip(residuals.fields, np.sqrt(np.diag(covariance))))


def _result(residuals, x, history, jacobians, wall, converged, message) -> BedFit:
    values = {f: float(v) for f, v in zip(residuals.fields, np.exp(x))}
    return BedFit(values, np.asarray(x), np.asarray(history), len(history), jacobians, wall,
                  converged, message)


def _fields_of(observables: Callable, fields) -> tuple:
    """The fields `observables` takes: its own record (`make_window_observables`), or `fields`
    for any other function; both given must agree, else the logarithms would go to other
    fields."""
    own = getattr(observables, "fields", None)
    if fields is None:
        if own is None:
            raise ValueError("fields: give the fields this observables function takes, in order")
        return own
    if own is not None and tuple(fields) != own:
        raise ValueError(f"fields = {tuple(fields)}: the observables were built for {own}")
    return tuple(fields)


def _check(ok, values) -> None:
    failed = np.flatnonzero(~np.asarray(ok))
    if failed.size:
        raise RuntimeError(f"windows {failed.tolist()} failed at {values}: a pressure solve did "
                           "not converge or a neighbour list overflowed (size the model's "
                           "buffers for these parameters)")
