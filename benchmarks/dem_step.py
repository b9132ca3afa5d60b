"""Throughput of the DEM step on a packed bed: ns per particle-step (issue 3; docs/facts.md 'Kernel
speed on XLA:CPU', 'LAMMPS as the CPU peer').

The bed is `benchmarks.lammps_peer.packed_bed` (4400 Table 1 particles in a dense random packing,
`particles.random_packing`, from the floor of the Table 1 box; the lattice of results recorded
before this change had coordination ≈ 2.8), the one `lammps_peer` times LAMMPS on, run under gravity with walls at
Δt = 1e-7 s in float64, as LAMMPS does. Rows: the full model (constant adhesion + friction), no
adhesion, normal force only; each times chunks of `jaxbed.engine.Engine.chunk` (the production
path) after one compiling call, in rounds interleaved between the models (the best chunk is
reported: the machine is shared). A second table times one force evaluation in three neighbour
layouts on the same bed: jax-md's Dense rows (every pair twice, row sums, no scatter), jax-md's
OrderedSparse list (every pair within the scalar cutoff once, two `segment_sum`s), and jaxbed's
half list (OrderedSparse filtered to r_i + r_j + skin, sorted by pair).

    python -m benchmarks.dem_step [--quick] [--n 4400] [--steps 6000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxbed  # noqa: F401  (float64)
from benchmarks.common import format_table, machine_info, write_results
from benchmarks.lammps_peer import SKIN, TABLE1_BOX, packed_bed
from jaxbed import assembly, dem, materials, neighbors, space
from jaxbed.contact import ContactHistory, ContactModel
from jaxbed.integrate import Bodies
from jaxbed.model import make_state

MODELS = {"full (adhesion + friction)": ContactModel(),
          "full, point law (swept=False)": ContactModel(swept=False),
          "no adhesion (friction)": ContactModel(adhesion="none"),
          "normal only": ContactModel(adhesion="none", friction=False)}


def prepare(contact_model, positions, radii, chunk, dt=1e-7):
    """The bed's model and state for `contact_model`, compiled by one chunk."""
    config = dem.DEMConfig(box=TABLE1_BOX, model=contact_model, skin=SKIN)
    model, state = make_state(config, materials.Material(), positions, radii, dt=dt,
                              expect_packed=False)
    tic = time.perf_counter()
    warm, _ = jax.block_until_ready(model.engine.chunk(state, model.materials, chunk))
    return dict(model=model, state=warm, times=[],
                compile_and_first_chunk_s=time.perf_counter() - tic)


def time_chunks(case, chunks, chunk):
    """Time `chunks` chunks of `chunk` steps, continuing the case's trajectory."""
    model, s = case["model"], case["state"]
    for _ in range(chunks):
        tic = time.perf_counter()
        s, _ = jax.block_until_ready(model.engine.chunk(s, model.materials, chunk))
        case["times"].append(time.perf_counter() - tic)
    case["state"] = s


def summary(case, n, chunk):
    model, s, times = case["model"], case["state"].particles, case["times"]
    m = jax.device_get(model.engine.measure(s, model.materials))
    return dict(ns_per_particle_step=1e9 * min(times) / (n * chunk),
                ns_median=1e9 * float(np.median(times)) / (n * chunk),
                compile_and_first_chunk_s=case["compile_and_first_chunk_s"],
                contacts=int(m["contacts"]), wall_contacts=int(m["wall_contacts"]),
                mean_coordination=float(m["mean_coordination"]),
                pair_slots=int(s.neighbors.i.shape[0]), rebuilds=int(s.neighbors.rebuilds),
                overflow=bool(int(s.neighbors.error) & neighbors.OVERFLOW_BITS))


def time_layouts(positions, radii, repeats=20):
    """One force evaluation (normal + adhesion + tangential, torques) in two layouts."""
    from jax_md import partition

    config = dem.DEMConfig(box=TABLE1_BOX, skin=SKIN)
    material = materials.Material()
    n = len(radii)
    pos, r = jnp.asarray(positions), jnp.asarray(radii)
    vel = jnp.asarray(np.random.default_rng(0).normal(0, 1e-3, (n, 3)))
    spin = jnp.asarray(np.random.default_rng(1).normal(0, 10.0, (n, 3)))
    spec = dem.neighbor_spec(config, r, material)
    displacement = space.minimum_image(TABLE1_BOX)
    pair_forces = assembly.make_pair_forces(config.model, displacement)
    zeros = jnp.zeros_like(pos)
    bodies = Bodies(pos, vel, spin, r, jnp.ones_like(r), zeros, zeros)

    def jax_md_list(fmt):
        return partition.neighbor_list(displacement, np.asarray(TABLE1_BOX), spec.cutoff, 0.0,
                                       capacity_multiplier=1.25, format=fmt).allocate(pos)

    dense = jax_md_list(partition.NeighborListFormat.Dense)
    ordered = jax_md_list(partition.NeighborListFormat.OrderedSparse)
    fns, half = neighbors.allocate(spec, pos, r, 1.25)

    def kernel(i, j, valid, history):  # the bed's assembly on this layout's slots
        s = pair_forces(bodies, i, j, valid, history, material, 1e-7)
        return s.forces, s.torque_arm

    @jax.jit
    def dense_forces(idx, history):
        f, arm = kernel(jnp.arange(n)[:, None], idx, idx < n, history)
        return jnp.sum(f.force, 1), r[:, None] * jnp.sum(arm, 1), f.history

    @jax.jit
    def half_forces(i, j, history):
        f, arm = kernel(i, j, j < n, history)
        seg = jax.ops.segment_sum
        force = seg(f.force, i, n, indices_are_sorted=True) - seg(f.force, j, n)
        torque = r[:, None] * (seg(arm, i, n, indices_are_sorted=True) + seg(arm, j, n))
        return force, torque, f.history

    def best(fn, *args):
        jax.block_until_ready(fn(*args))
        out = []
        for _ in range(repeats):
            tic = time.perf_counter()
            jax.block_until_ready(fn(*args))
            out.append(time.perf_counter() - tic)
        return 1e9 * min(out) / n, fn(*args)

    t_dense, (f_dense, *_) = best(dense_forces, dense.idx, ContactHistory.zeros(dense.idx.shape))
    t_half, (f_half, *_) = best(half_forces, half.i, half.j, ContactHistory.zeros(half.i.shape))
    j, i = ordered.idx
    t_ordered, (f_ordered, *_) = best(half_forces, i, j, ContactHistory.zeros(i.shape))

    def differs(f):
        return float(jnp.max(jnp.abs(f - f_half)) / jnp.max(jnp.abs(f_half)))

    return [dict(layout=f"jax-md Dense rows (N, {dense.idx.shape[1]})",
                 slots_per_particle=dense.idx.shape[1], ns_per_particle=t_dense,
                 relative_difference=differs(f_dense)),
            dict(layout="jax-md OrderedSparse (scalar cutoff)", slots_per_particle=i.shape[0] / n,
                 ns_per_particle=t_ordered, relative_difference=differs(f_ordered)),
            dict(layout="jaxbed half list (r_i + r_j + skin)",
                 slots_per_particle=half.i.shape[0] / n, ns_per_particle=t_half,
                 relative_difference=0.0)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--n", type=int, default=4400)
    p.add_argument("--steps", type=int, default=6000, help="timed steps per model")
    p.add_argument("--chunk", type=int, default=500)
    p.add_argument("--rounds", type=int, default=3, help="interleaved timing rounds")
    args = p.parse_args(argv)
    n, steps, chunk = (600, 300, 100) if args.quick else (args.n, args.steps, args.chunk)
    positions, radii = packed_bed(n)
    print(machine_info()["cpu"], "| jax", jax.__version__, "| N =", n, "| float64, Δt = 1e-7 s")
    cases = {name: prepare(contact_model, positions, radii, chunk)
             for name, contact_model in MODELS.items()}
    for _ in range(args.rounds):  # interleaved, so that every model meets the quiet moments
        for case in cases.values():
            time_chunks(case, max(1, steps // chunk // args.rounds), chunk)
    rows = [dict(model=name, **summary(case, n, chunk)) for name, case in cases.items()]
    print(format_table(rows, [("model", "model", "s"),
                              ("ns_per_particle_step", "ns/p-step", ".0f"),
                              ("ns_median", "median", ".0f"), ("contacts", "contacts", "d"),
                              ("pair_slots", "slots", "d"), ("rebuilds", "rebuilds", "d"),
                              ("compile_and_first_chunk_s", "compile s", ".1f")]))
    layouts = time_layouts(positions, radii)
    print(format_table(layouts, [("layout", "force evaluation layout", "s"),
                                 ("slots_per_particle", "slots/particle", ".1f"),
                                 ("ns_per_particle", "ns/particle", ".0f"),
                                 ("relative_difference", "max rel. diff", ".1e")]))
    name = "dem_step_quick" if args.quick else "dem_step"
    write_results(name, rows, dict(n=n, steps=steps, chunk=chunk, rounds=args.rounds, dt=1e-7,
                                   skin=SKIN, box=TABLE1_BOX, precision="float64"),
                  extra=dict(layouts=layouts))


if __name__ == "__main__":
    main()
