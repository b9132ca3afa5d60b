"""Cost of the gas phase on this machine (docs/model.md §9): one gas step on the Table 1 grid
(2×20×50) with a packed bed of 34 952 particles, the particle-to-grid deposition alone, and
the per-particle gas forces the DEM sub-steps need; and the CG iterations per step. Each row is
the median and best of `--repeats` calls after one compiling call (the machine is shared).

    python -m benchmarks.gas_step [--quick] [--n 34952] [--steps 40] [--repeats 20]

Prints a table and writes benchmarks/results/gas_step.{json,csv} (`--quick`: gas_step_quick.*).
"""

from __future__ import annotations

import argparse
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxbed  # noqa: F401  (float64)
from benchmarks.common import call_times, format_table, machine_info, write_results
from jaxbed import particles
from jaxbed.gas import GasConfig, coupling, initial_state, make_gas_step, particle_forces

N = 34952


def particle_cloud(config, n, seed=0):
    """What the gas sees of a bed: n Table 1 particles (`particles.truncated_gaussian_diameters`)
    at random positions in the lowest 60 % of the column (mean ε ≈ 0.47 there; overlaps do not
    matter to the gas), small random velocities."""
    rng = np.random.default_rng(seed)
    lx, ly, lz = config.lengths
    pos = rng.uniform([0, 30e-6, 30e-6], [lx, ly - 30e-6, 0.6 * lz], size=(n, 3))
    d = np.asarray(particles.truncated_gaussian_diameters(jax.random.PRNGKey(seed), n))
    vel = rng.normal(0.0, 2e-3, size=(n, 3))
    return (jnp.asarray(pos), jnp.asarray(vel), jnp.asarray(math.pi / 6 * d**3), jnp.asarray(d))


def timed(part, fn, *args, repeats):
    """Row {part, median_ms, min_ms} of `repeats` calls of fn(*args), after a compiling call."""
    times = call_times(lambda: fn(*args), repeats)
    return dict(part=part, median_ms=1e3 * float(np.median(times)), min_ms=1e3 * min(times))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4400 particles, 10 steps, 5 repeats")
    parser.add_argument("--n", type=int, default=N)
    parser.add_argument("--steps", type=int, default=40, help="gas steps for the CG statistics")
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    n, steps, repeats = (4400, 10, 5) if args.quick else (args.n, args.steps, args.repeats)
    config = GasConfig()
    pos, vel, vol, d = particle_cloud(config, n)
    state = initial_state(config, pos, vol)
    step = make_gas_step(config)
    t0 = time.perf_counter()
    jax.block_until_ready(step.lower(state, pos, vel, vol, d).compile())
    compile_s = time.perf_counter() - t0
    pressure_iterations, momentum_iterations, residuals = [], [], []
    for _ in range(steps):
        state, info = step(state, pos, vel, vol, d)
        pressure_iterations.append(int(info.pressure.iterations))
        momentum_iterations.append(int(info.momentum.iterations))
        residuals.append(float(info.continuity))

    @jax.jit
    def deposition(pos, vel, vol, d, velocity):
        st = coupling.stencils(config, pos)
        eps = coupling.gas_fraction(config, st, vol)
        u_at = coupling.interpolate_faces(st, velocity)
        gamma = coupling.drag_coefficients(config, st, u_at, eps, vel, vol, d)
        return eps, coupling.drag_sources(config, st, gamma, vel)

    forces = jax.jit(lambda s, p, v, vo, dd: particle_forces(config, s, p, v, vo, dd).total)
    volume = jax.jit(lambda p, vo: coupling.solid_volume(config, coupling.stencils(config, p), vo))
    rows = [
        timed("gas step (deposition + drag + 2 solves)", step, state, pos, vel, vol, d,
              repeats=repeats),
        timed("deposition: ε + drag coefficients and sources", deposition, pos, vel, vol, d,
              state.velocity, repeats=repeats),
        timed("deposition: ε only (stencil + 1 segment_sum)", volume, pos, vol, repeats=repeats),
        timed("particle_forces (interpolation + drag law)", forces, state, pos, vel, vol, d,
              repeats=repeats),
    ]
    solves = dict(compile_s=compile_s,
                  pressure_iterations=dict(min=min(pressure_iterations),
                                           median=float(np.median(pressure_iterations)),
                                           max=max(pressure_iterations)),
                  momentum_iterations=dict(min=min(momentum_iterations),
                                           max=max(momentum_iterations)),
                  max_continuity_residual=max(residuals))
    print(machine_info()["cpu"], "| jax", jax.__version__, jax.devices()[0].device_kind,
          "| N =", n, "| grid", config.shape)
    print(f"compile of the gas step: {compile_s:.1f} s")
    print(f"CG iterations per step (last {steps}): pressure {min(pressure_iterations)}-"
          f"{max(pressure_iterations)} (median {np.median(pressure_iterations):.0f}), momentum "
          f"{min(momentum_iterations)}-{max(momentum_iterations)}; max continuity residual "
          f"{max(residuals):.2e} 1/s")
    print(format_table(rows, [("part", "part", "s"), ("median_ms", "median ms", ".2f"),
                              ("min_ms", "min ms", ".2f")]))
    write_results("gas_step_quick" if args.quick else "gas_step", rows,
                  dict(n=n, steps=steps, repeats=repeats, grid=list(config.shape),
                       cell_size=config.cell_size, dt=config.dt, drag=config.drag,
                       kernel=config.kernel, pressure_tol=config.pressure_tol,
                       precision="float64"),
                  extra=dict(solves=solves))


if __name__ == "__main__":
    main()
