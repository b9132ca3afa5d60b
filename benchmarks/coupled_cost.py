"""Cost of the coupled gas–particle step (docs/model.md §7–§9, issue 4) and the wall time per
simulated second against Young's modulus (the paper's Fig. 10).

The reduced bed is the `demo` scene (300 Table 1 particles, 2×2×12 gas cells, U = 20 mm/s,
fluidized), first run for `--settle` s at E = 3.16e6 Pa; then, for each E in ascending order,
continuing the same bed with the modulus changed:

(b) `--warmup` gas steps (the bed re-equilibrates its contacts and the §7 Δt adapts), then
    `--steps` gas steps in one chunk of `jaxbed.run`, timed on the host: the production path,
    compiled chunk, host checks and Δt refresh included. Wall time per simulated second =
    wall / (steps × Δt_f). All moduli share one compiled engine (the material is dynamic).
(a) on the bed at the end of (b): one gas step alone (`coupled.make_gas_update`, jitted: ε,
    drag and sources, the momentum and pressure solves, the frozen `dem.ExternalForce`), the
    n_sub = Δt_f/Δt DEM steps it carries (`dem.make_dem_steps` under that force, compiled as the
    engine compiles it) and the whole coupled step (`jaxbed.engine.Engine.chunk`, one gas step);
    best of `--repeats` after one untimed call. The gas share is gas / coupled.

The Table 1 bed (34 952 particles, 2×20×50 cells, `wilson2016` scene's gas) has its gas step
timed alone, on `gas_step.particle_cloud` positions (random, lower 60 % of the column, ε ≈ 0.47).
Its DEM steps are NOT timed here: their cost is jaxbed's ns per particle-step at N = 34 952 in
results/dem_throughput.json (packed-and-relaxed bed, full model, Δt = 1e-7 s) × N × n_sub, with
n_sub the reduced bed's at the same E (Δt of §7 depends on the material and the contacts' overlaps
and speeds, not on N). Its wall time per simulated second is extrapolated two ways:
  (i)  the reduced bed's × N_T1/N: the same cost per particle-step as the reduced bed;
  (ii) (gas step + ns/p-step(dem_throughput) × N_T1 × n_sub) / Δt_f: the cost per particle-step
       measured at 35k on a packed bed (≈ 4.6 contacts per particle; the fluidized reduced bed
       has far fewer, and small-N overheads instead).

    python -m benchmarks.coupled_cost [--quick] [--settle 0.02] [--warmup 5] [--steps 5]

Prints two tables and writes benchmarks/results/coupled_cost.{json,csv} (`--quick`:
coupled_cost_quick.*; the JSON holds both tables, the CSV the per-modulus rows).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxbed  # noqa: F401  (float64)
from benchmarks.common import RESULTS_DIR, best_time, format_table, machine_info, write_results
from benchmarks.gas_step import particle_cloud
from jaxbed import coupled, dem, engine
from jaxbed.driver import run
from jaxbed.state import Materials
from jaxbed.gas import initial_state
from jaxbed.integrate import Bodies
from jaxbed.model import build
from jaxbed.scenes import load_scene

MODULI = (3.162e6, 3.162e7, 3.162e8)  # Pa, the paper's study (§1, Fig. 10)
TARGET_GAS_SHARE = 0.05


def reduced_bed(count: int | None):
    """The demo scene's model and initial state, gas at rest (`count` particles if given)."""
    scene = load_scene("demo")
    if count is not None:
        scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles,
                                                                         count=count))
    return build(scene)


def table1_dem_ns_per_particle_step(path=RESULTS_DIR / "dem_throughput.json", n: int = 34952):
    """jaxbed's ns per particle-step at `n` particles from a dem_throughput run."""
    rows = json.loads(path.read_text())["rows"]
    match = [r for r in rows if r["code"] == "jaxbed" and r["n"] == n]
    if not match:
        raise RuntimeError(f"{path} has no jaxbed row at N = {n}: run benchmarks.dem_throughput")
    return float(match[0]["ns_per_particle_step"])


@functools.cache
def dem_substeps(config, fns):
    """steps(particles, material, wall_material, n, external): the particle steps of the
    coupled chunk (`dem.make_dem_steps` on the near slots, compiled as the engine compiles it),
    to time a gas step's n_sub sub-steps alone under its frozen force (`Engine.chunk` solves
    the gas too)."""
    return engine.jit(dem.make_dem_steps(config, fns, near_only=True))


def time_modulus(model, state, materials: Materials, warmup: int, steps: int, repeats: int):
    """(b) and (a) at one modulus (`materials`), continuing `state`; returns (row, model,
    state)."""
    gas, n = model.gas, int(state.particles.bodies.radius.shape[0])
    warm = run(model, state, n_steps=warmup, chunk_steps=warmup, materials=materials,
               progress=False)
    tic = time.perf_counter()
    timed = run(warm.model, warm.state, n_steps=steps, chunk_steps=steps, materials=materials,
                progress=False)
    wall = time.perf_counter() - tic
    model, state = timed.model, timed.state
    eng, p = model.engine, state.particles
    dt = float(p.dt)
    n_sub = coupled.sub_steps(gas, dt)
    external = eng.gas_update(state.gas, p.bodies)[1]
    substeps = dem_substeps(model.config, model.fns)
    gas_s = best_time(lambda: eng.gas_update(state.gas, p.bodies), repeats)
    dem_s = best_time(lambda: substeps(p, materials.particle, materials.wall, n_sub, external),
                      repeats)
    coupled_s = best_time(lambda: eng.chunk(state, materials, 1), repeats)
    s = timed.series
    row = dict(youngs_modulus=materials.particle.youngs_modulus, n=n, dt=dt, n_sub=n_sub,
               timed_gas_steps=steps, wall_s=wall,
               wall_per_simulated_s=wall / (steps * gas.dt),
               ns_per_particle_step=1e9 * wall / (n * n_sub * steps),
               chunk_wall_s=float(np.sum(s["wall_seconds"])),
               gas_step_ms=1e3 * gas_s, dem_substeps_ms=1e3 * dem_s,
               coupled_step_ms=1e3 * coupled_s, gas_share=gas_s / coupled_s,
               contacts=int(s["contacts"][-1]), mean_coordination=float(s["mean_coordination"][-1]),
               retries=int(s["retries"][-1]), pressure_drop_pa=float(np.mean(s["pressure_drop"])))
    return row, model, state


def time_table1_gas_step(n: int, repeats: int):
    """Best time (s) of one jitted gas update on the Table 1 grid with `n` particles, and the
    grid shape."""
    scene = load_scene("wilson2016")
    gas, gravity = scene.gas, scene.dem.gravity
    pos, vel, vol, d = particle_cloud(gas, n)
    radius = 0.5 * d
    zeros = jnp.zeros_like(pos)
    bodies = Bodies(pos, vel, zeros, radius, 2200.0 * vol, zeros, zeros)
    state = initial_state(gas, pos, vol, gravity=gravity)
    update = jax.jit(coupled.make_gas_update(gas, gravity))
    return best_time(lambda: update(state, bodies), repeats), gas


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="100 particles, 2 gas steps of settling, 1 + 1 per modulus, 4400 on the "
                        "Table 1 grid")
    p.add_argument("--settle", type=float, default=0.02, help="settling run at E = 3.16e6 (s)")
    p.add_argument("--warmup", type=int, default=5, help="gas steps before timing, per modulus")
    p.add_argument("--steps", type=int, default=5, help="timed gas steps per modulus")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--table1-n", type=int, default=34952)
    args = p.parse_args(argv)
    if args.quick:
        count, settle, warmup, steps, repeats, n_t1 = 100, 4e-4, 1, 1, 1, 4400
    else:
        count, settle, warmup, steps, repeats, n_t1 = (None, args.settle, args.warmup, args.steps,
                                                       args.repeats, args.table1_n)
    print(machine_info()["cpu"], "| jax", jax.__version__, jax.devices()[0].device_kind)
    model, state = reduced_bed(count)
    config, gas, material = model.config, model.gas, model.materials.particle
    n = int(state.particles.bodies.radius.shape[0])
    tic = time.perf_counter()
    settled = run(model, state, t_end=settle, chunk_steps=10, progress=False)
    settle_s = time.perf_counter() - tic
    print(f"reduced bed: {n} particles, {gas.shape} cells, U = {gas.inlet.velocity} m/s; "
          f"settled {settle} s in {settle_s:.0f} s (compilation included)")
    model, state = settled.model, settled.state
    rows = []
    for modulus in MODULI:
        materials = model.materials._replace(particle=material.replace(youngs_modulus=modulus))
        row, model, state = time_modulus(model, state, materials, warmup, steps, repeats)
        rows.append(row)
        print(f"E = {modulus:.3g} Pa: {row['wall_s']:.1f} s for {steps} gas steps", flush=True)
    table1_gas_s, table1_gas = time_table1_gas_step(n_t1, repeats)
    ns_t1 = table1_dem_ns_per_particle_step(n=34952)
    table1 = []
    for row in rows:
        dem_s = 1e-9 * ns_t1 * n_t1 * row["n_sub"]
        step_s = table1_gas_s + dem_s
        table1.append(dict(youngs_modulus=row["youngs_modulus"], n=n_t1, n_sub=row["n_sub"],
                           gas_step_ms=1e3 * table1_gas_s, dem_substeps_ms=1e3 * dem_s,
                           gas_share=table1_gas_s / step_s,
                           wall_per_simulated_s_from_ns_per_p_step=step_s / table1_gas.dt,
                           wall_per_simulated_s_scaled_by_n=row["wall_per_simulated_s"] * n_t1 / n))
    print(format_table(rows, [("youngs_modulus", "E (Pa)", ".3g"), ("dt", "Δt (s)", ".3g"),
                              ("n_sub", "n_sub", "d"), ("gas_step_ms", "gas ms", ".2f"),
                              ("dem_substeps_ms", "DEM ms", ".0f"),
                              ("coupled_step_ms", "coupled ms", ".0f"),
                              ("gas_share", "gas share", ".2%"),
                              ("wall_per_simulated_s", "wall s / sim s", ".0f"),
                              ("ns_per_particle_step", "ns/p-step", ".0f"),
                              ("contacts", "contacts", "d"), ("retries", "retries", "d")]))
    print(f"Table 1 bed ({n_t1} particles, {table1_gas.shape} cells): gas step timed "
          f"({1e3 * table1_gas_s:.1f} ms); DEM = {ns_t1:.0f} ns/p-step (dem_throughput.json, "
          f"N = 34952) × N × n_sub, not timed")
    print(format_table(table1, [("youngs_modulus", "E (Pa)", ".3g"), ("n_sub", "n_sub", "d"),
                                ("gas_step_ms", "gas ms", ".1f"),
                                ("dem_substeps_ms", "DEM ms", ".0f"),
                                ("gas_share", "gas share", ".3%"),
                                ("wall_per_simulated_s_from_ns_per_p_step",
                                 "wall s/sim s (ns/p-step)", ".3g"),
                                ("wall_per_simulated_s_scaled_by_n", "wall s/sim s (×N)", ".3g")]))
    worst = max([r["gas_share"] for r in rows] + [r["gas_share"] for r in table1])
    print(f"largest gas share of a coupled step: {worst:.2%} (target < {TARGET_GAS_SHARE:.0%})")
    write_results("coupled_cost_quick" if args.quick else "coupled_cost", rows,
                  dict(reduced_bed=dict(scene="demo", n=n, grid=list(gas.shape),
                                        inlet_velocity=gas.inlet.velocity, settle_s=settle,
                                        settle_wall_s=settle_s),
                       warmup_gas_steps=warmup, timed_gas_steps=steps, repeats=repeats,
                       gas_dt=gas.dt, steps_per_period=config.steps_per_period,
                       moduli=list(MODULI), table1_n=n_t1, table1_grid=list(table1_gas.shape),
                       table1_dem_ns_per_particle_step=ns_t1,
                       table1_dem_source="results/dem_throughput.json (jaxbed, N = 34952)",
                       precision="float64"),
                  extra=dict(table1=table1, largest_gas_share=worst,
                             target_gas_share=TARGET_GAS_SHARE))


if __name__ == "__main__":
    main()
