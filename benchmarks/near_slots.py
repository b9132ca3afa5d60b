"""The contact law on the near slots only against every slot (`jaxbed.dem.make_pair_sums`).

A fluidized bed carries many pair slots that do not touch (the slots hold every pair within
r_i + r_j + skin); `near_only` runs the law only on the slots whose pair can touch in the step
(`dem.near_pairs`) and gives every other slot the law's exact zero. Each row times, in one
process and alternating, the engine's chunk built both ways from the same state: the coupled
chunk (`coupled.make_coupled_steps`, gas steps of Δt_f with their particle sub-steps) for a
blown bed, the particle chunk (`dem.make_dem_steps`) for a bed without gas. It reports ns per
particle-step (best and median of the repeats), the share of slots that are near at the start,
and how far the two chunks' ends lie apart (round-off: the sums add in another order).

Beds: `demo` blown for `--warm` s from its initial packing (the built-in scene; its 576 slots
are below `dem.NEAR_SLOTS_FROM`, so both chunks run on all slots: a check of the threshold); the
packed 4400-particle bed of `benchmarks.dem_throughput` (no gas: a dense bed, where most slots
touch); and, with `--initial PATH`, the reduced bed (`bubbling`) at a study member's checkpoint
(`--modulus`, `--adhesion` its material), in the buffers it ran with — a branched bed keeps
those of the settled bed it came from, and buffers never shrink during a run — and fitted to
its occupancy (`Model.compact`).

    python -m benchmarks.near_slots                  # demo and packed bed (≈ 3 min)
    python -m benchmarks.near_slots --initial out/studies/elastic_modulus/elastic_modulus-02/elastic_modulus-02_final.h5 --modulus 3.162e6
    python -m benchmarks.near_slots --quick          # demo only, short
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp

import jaxbed  # noqa: F401  (float64)
from benchmarks.common import format_table, write_results
from jaxbed import coupled, dem, engine, materials
from jaxbed.driver import run
from jaxbed.state import Materials
from jaxbed.model import Saved, State, build, load_state
from jaxbed.scenes import load_scene, with_settings

COLUMNS = [("bed", "bed", "s"), ("n", "N", "d"), ("pair_slots", "slots", "d"),
           ("near_share", "near share", ".3f"), ("steps", "steps", "d"),
           ("near_best_ns", "near ns", ".0f"), ("near_median_ns", "(median)", ".0f"),
           ("all_best_ns", "all ns", ".0f"), ("all_median_ns", "(median)", ".0f"),
           ("speedup", "all/near", ".2f"), ("max_dx_m", "max |dx| m", ".1e"),
           ("max_dv_rel", "max |dv| rel.", ".1e")]


def _chunks(model, state: State, length: int):
    """{near_only: chunk(state) -> state} of `model`: `length` gas steps of the coupled chunk
    when it has a gas, else `length` particle steps."""
    m, fns, config = model.materials, model.fns, model.config
    out = {}
    for near_only in (True, False):
        if model.gas is None:
            steps = engine.jit(dem.make_dem_steps(config, fns, near_only=near_only))
            out[near_only] = lambda s, steps=steps: State(
                steps(s.particles, m.particle, m.wall, length)[0], None)
        else:
            steps = engine.jit(coupled.make_coupled_steps(config, model.gas, fns,
                                                          near_only=near_only))
            out[near_only] = lambda s, steps=steps: State(*steps(
                s.particles, s.gas, m.particle, m.wall, length, m.inlet_velocity)[:2])
    return out


def compare(label: str, model, state: State, chunk_length: int, repeats: int) -> dict:
    """One row: the chunk both ways from `state`, alternating `repeats` times."""
    chunks = _chunks(model, state, chunk_length)
    ends = {k: jax.block_until_ready(chunk(state)) for k, chunk in chunks.items()}
    times = {k: [] for k in chunks}
    for _ in range(repeats):
        for k, chunk in chunks.items():
            tic = time.perf_counter()
            jax.block_until_ready(chunk(state))
            times[k].append(time.perf_counter() - tic)
    p = state.particles
    n, steps = int(p.bodies.radius.shape[0]), int(ends[True].particles.step) - int(p.step)
    near = dem.near_pairs(model.config, p.bodies, p.neighbors, model.materials.particle, p.dt)
    a, b = ends[True].particles.bodies, ends[False].particles.bodies
    ns = {k: [1e9 * t / (n * steps) for t in v] for k, v in times.items()}
    return dict(bed=label, n=n, pair_slots=int(p.neighbors.i.shape[0]),
                near_share=float(jnp.mean(near)), steps=steps,
                near_best_ns=min(ns[True]), near_median_ns=statistics.median(ns[True]),
                all_best_ns=min(ns[False]), all_median_ns=statistics.median(ns[False]),
                speedup=min(ns[False]) / min(ns[True]),
                max_dx_m=float(jnp.max(jnp.abs(a.position - b.position))),
                max_dv_rel=float(jnp.max(jnp.abs(a.velocity - b.velocity))
                                 / jnp.max(jnp.abs(b.velocity))))


def blown_demo(warm: float):
    model, state = build(load_scene("demo"))
    result = run(model, state, t_end=warm, chunk_steps=1000, progress=False)
    return result.model, result.state


def packed_bed():
    from benchmarks import dem_throughput

    material = materials.Material()
    config, particles, _ = dem_throughput.load_or_build_bed(4400, material)
    model = dem_throughput.model_of(config, particles, material)
    particles = model.engine.prime(particles._replace(dt=jnp.asarray(dem_throughput.DT)),
                                   Materials(material))
    return model, State(particles, None)


def reduced_bed(initial: str, modulus: float, adhesion: str, fitted: bool):
    """The reduced bed at `initial` (a study member's checkpoint, with its gas) in the buffers
    it ran with (a branched bed keeps the settled bed's), or `fitted` to its occupancy."""
    scene = with_settings(load_scene("bubbling"), {"material.youngs_modulus": modulus,
                                                   "contact.adhesion": adhesion})
    state = load_state(initial)
    model, state = build(scene, resume=Saved(state))
    if fitted:
        model, state = model.compact(state)
    return model, state


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--warm", type=float, default=0.02, help="demo blown this long first (s)")
    p.add_argument("--repeats", type=int, default=4)
    p.add_argument("--initial", default=None, help="a saved reduced bed (study checkpoint)")
    p.add_argument("--modulus", type=float, default=materials.Material().youngs_modulus)
    p.add_argument("--adhesion", default="constant")
    p.add_argument("--quick", action="store_true", help="smoke test: demo, 2 ms blown")
    args = p.parse_args(argv)
    rows = []
    warm = 2e-3 if args.quick else args.warm
    beds = [(f"demo, blown {warm:g} s", lambda: blown_demo(warm), 4)]
    if not args.quick:
        beds.append(("packed 4400, no gas", packed_bed, 400))
    if args.initial:
        for fitted in (False, True):
            beds.append((f"reduced bed, {'buffers fitted' if fitted else 'as run'}",
                         lambda f=fitted: reduced_bed(args.initial, args.modulus, args.adhesion,
                                                      f), 4))
    for label, make, length in beds:
        model, state = make()
        rows.append(compare(label, model, state, length, args.repeats))
        print(format_table(rows[-1:], COLUMNS), flush=True)
    print(format_table(rows, COLUMNS))
    name = "near_slots_quick" if args.quick else "near_slots"
    write_results(name, rows, dict(warm_s=warm, repeats=args.repeats, initial=args.initial,
                                   modulus=args.modulus, adhesion=args.adhesion,
                                   chunk="4 gas steps (coupled) or 400 particle steps"))
    return rows


if __name__ == "__main__":
    main()
