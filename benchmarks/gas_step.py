"""Cost of the gas phase on this machine (PHYSICS.md §9): one gas step on the Table 1 grid
(2×20×50) with a packed bed of 34 952 particles, the particle-to-grid deposition alone, and
the per-particle gas forces the DEM sub-steps need; and the CG iterations per step.

    python benchmarks/gas_step.py [--steps 40]     (jaxbed installed, or PYTHONPATH=.)

Prints a table and writes benchmarks/results/gas_step.txt.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxbed  # noqa: F401  (float64)
from jaxbed.gas import GasConfig, coupling, initial_state, make_gas_step, particle_forces

N = 34952


def packed_bed(config, n, seed=0):
    """Random positions in the lowest 60 % of the column (mean ε ≈ 0.47 there), Table 1 sizes,
    small random velocities."""
    rng = np.random.default_rng(seed)
    lx, ly, lz = config.lengths
    pos = rng.uniform([0, 30e-6, 30e-6], [lx, ly - 30e-6, 0.6 * lz], size=(n, 3))
    d = np.clip(rng.normal(60e-6, 6e-6, n), 47.6e-6, 72.4e-6)
    vel = rng.normal(0.0, 2e-3, size=(n, 3))
    return (jnp.asarray(pos), jnp.asarray(vel), jnp.asarray(math.pi / 6 * d**3), jnp.asarray(d))


def timed(fn, *args, repeats=20):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return np.median(times), np.min(times)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=40)
    args = parser.parse_args()
    config = GasConfig()
    pos, vel, vol, d = packed_bed(config, N)
    state = initial_state(config, pos, vol)
    step = make_gas_step(config)
    t0 = time.perf_counter()
    jax.block_until_ready(step.lower(state, pos, vel, vol, d).compile())
    compile_s = time.perf_counter() - t0
    pressure_iterations, momentum_iterations, residuals = [], [], []
    for _ in range(args.steps):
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
        ("gas step (deposition + drag + 2 solves)", *timed(step, state, pos, vel, vol, d)),
        ("deposition: ε + drag coefficients and sources", *timed(deposition, pos, vel, vol, d,
                                                                 state.velocity)),
        ("deposition: ε only (stencil + 1 segment_sum)", *timed(volume, pos, vol)),
        ("particle_forces (interpolation + drag law)", *timed(forces, state, pos, vel, vol, d)),
    ]
    lines = [f"jax {jax.__version__}, {jax.devices()[0].device_kind}, N = {N}, grid {config.shape}",
             f"compile of the gas step: {compile_s:.1f} s",
             f"CG iterations per step (last {args.steps}): pressure "
             f"{min(pressure_iterations)}-{max(pressure_iterations)} "
             f"(median {int(np.median(pressure_iterations))}), momentum "
             f"{min(momentum_iterations)}-{max(momentum_iterations)}; max continuity residual "
             f"{max(residuals):.2e} 1/s"]
    lines += [f"{name:48s} median {med * 1e3:7.2f} ms  min {best * 1e3:7.2f} ms"
              for name, med, best in rows]
    text = "\n".join(lines)
    print(text)
    out = pathlib.Path(__file__).parent / "results" / "gas_step.txt"
    out.parent.mkdir(exist_ok=True)
    out.write_text(text + "\n")


if __name__ == "__main__":
    main()
