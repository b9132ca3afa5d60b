"""DEM throughput of jaxbed against LAMMPS on packed-and-relaxed beds: ns per particle-step and
per contact, scaling with N, and what each physics switch costs (issue 3, items 8 and 11).

Beds (cached under benchmarks/.beds/, rebuilt when missing): Table 1 sizes (§1, the
library's `particles.truncated_gaussian_diameters`) in the Table 1 cross-section (Lx = 0.36 mm,
Ly = 3.6 mm, Lz = 9 mm); above 34 952 particles the box is widened in x by whole multiples of
Lx (139 808 = 4 × 34 952 in Lx = 1.44 mm, x periodic, 17 neighbour cells), so every bed is
≈ 5 mm or less tall and the bed pressure stays that of Table 1. Settling 35k or 140k particles
under gravity is too slow here, so each bed is *packed and relaxed*, not settled:
1. packed: centres uniform at random up to the height H where the spheres fill 62 % of [0, H]
   (61.5 %, 61 % if that does not converge: shallow beds lose more to the floor and lid), pushed
   apart under a lid at H (`particles.random_packing`) until no overlap exceeds 10 nm. Near jamming this
   leaves a random dense packing (bulk φ ≈ 0.62) with ≈ 5 contacts and ≈ 9.4 list partners per
   particle, like a settled bed, unlike a lattice packing (coordination ≈ 2.8);
2. relaxed: 2000 jaxbed steps (`jaxbed.run`) of 2e-7 s with gravity, walls and the full model,
   velocities and spins zeroed every 250 steps (a quench, which damps the elastic waves) and
   at the end; then the buffers are compacted to their occupancy with `neighbors.headroom`
   (`Model.compact`; DEMConfig's capacity_factor unless `--capacity-factor` says otherwise). The
   contacts come to their adhesive equilibrium, but 0.4 ms is too short for the weight of a deep
   bed to load them (the compression wave from the floor crosses ≈ 7 layers per 250 steps), so
   the timed window starts at rest and the bed's upper part falls freely by < 1 µm during it.
The relaxed state (lists and springs included) is what both codes time.

Timing, at Δt = 1e-7 s, full model (Hertz–Tsuji §3, constant adhesion §4, friction with
history §5, walls and gravity §6, the swept law of §6):
- jaxbed, in both `ContactModel.precision`s (float64; mixed: the law in float32 after float64
  geometry): `jaxbed.engine.Engine.chunk` (the driver's compiled loop) on the relaxed state, once to
  compile (a short chunk), then best of `--repeats` chunks of `--steps` steps, each from the relaxed state,
  waited for with block_until_ready. One process; XLA:CPU decides how many threads it uses
  (reported as CPU time / wall time).
- LAMMPS: `lammps_peer.run_lammps` on the same positions, radii and velocities (all zero after
  the quench, as are the spins; its springs start at zero, jaxbed's carry the relaxation's),
  its own loop time, best of `--lammps-repeats`: the adhesive model (granular + a lepton
  overlay for the constant adhesion, `lammps_peer`) on 1 and 2 MPI ranks, and its native
  granular style without adhesion — its fastest path — on 2.
Both codes use the same neighbour skin (`--skin`, default jaxbed's pair-slot skin, 2 µm;
jaxbed's cell-list candidates keep their 10 µm list skin). The bed is at rest, so neither
rebuilds a list in the timed window: the skin sets how many pairs each step visits (every one
costs jaxbed a full contact-law evaluation, LAMMPS a distance test). Particles are numbered in
spatial order (`particles.spatial_order`), as LAMMPS sorts its atoms.
Two ratios per jaxbed row: against the faster adhesive LAMMPS, and against native LAMMPS
without adhesion (jaxbed still running its full model), printed on lines of their own. Rows record the contacts (δ > 0, particle pairs)
at the end of the timed window, the list partners per particle, the neighbour rebuilds in the
window, CPU use, and the 1-minute load average before and after (the machine is shared).

At the first size (4400 by default) it also times each physics switch (adhesion, friction —
which also drops torques and spring history —, walls) off, in jaxbed and where LAMMPS can in
LAMMPS, and the full model with the point law in place of the swept one (LAMMPS' own scheme,
so its LAMMPS columns are LAMMPS' full model), a breakdown of the jaxbed step into separately
compiled parts (force evaluation, its gathers, contact law and per-particle sums, pairs without
walls, the Verlet step, the rebuild test, a slot rebuild from the candidates, a cell-list
rebuild), and the top XLA:CPU operations of a traced 100-step chunk (jax.profiler).

    python -m benchmarks.dem_throughput                  # 4400, 34 952, 139 808 (≈ 10 min;
                                                         # building the beds once: ≈ 10 min more)
    python -m benchmarks.dem_throughput --n 34952 --steps 500
    python -m benchmarks.dem_throughput --quick          # 4400, 200 steps (≈ 1.5 min)
    python -m benchmarks.dem_throughput --n 34952 139808 --capacity-factor 1.25 --no-switches
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import gzip
import json
import math
import os
import pathlib
import re
import resource
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxbed  # noqa: F401  (float64)
from benchmarks.common import RESULTS_DIR, best_time, format_table, machine_info, write_results
from benchmarks.lammps_peer import SKIN, TABLE1_BOX, run_lammps
from jaxbed import assembly, dem, io, materials, neighbors, particles, space
from jaxbed.config import candidate_skin
from jaxbed.driver import run
from jaxbed.engine import jit
from jaxbed.state import Materials, State
from jaxbed.model import load_state, make_state, save_state
from jaxbed.contact import ContactModel, make_contact_force

SIZES = (4400, 34952, 139808)
DEFAULT_STEPS = {4400: 2000, 34952: 500, 139808: 200}
TABLE1_N = 34952  # particles per Table 1 box width (§1)
DT = 1e-7  # s
BEDS_DIR = pathlib.Path(__file__).parent / ".beds"  # a cache, not a result
FILL_FRACTIONS = (0.62, 0.615, 0.61)  # of the random packing's [0, H]: the densest that converges
PACKING_TOLERANCE = 1e-8  # m, largest overlap left by random_packing
RELAX_DT, RELAX_STEPS, QUENCH_EVERY = 2e-7, 2000, 250
SEED = 0
WARM_STEPS = 20  # the compiling chunk
PRECISIONS = ("float64", "mixed")  # jaxbed's ContactModel.precision, both timed at each size
LAMMPS_VARIANTS = {True: "adhesive (lepton)",  # run_lammps(adhesion=...): on every --ranks
                   False: "native, no adhesion"}  # its fastest path: on the most ranks only
SWITCHES = {  # name: (ContactModel, walls), each the full model with one thing off
    "full model": (ContactModel(), True),
    "no adhesion": (ContactModel(adhesion="none"), True),
    "no friction (no torques, no springs)": (ContactModel(friction=False), True),
    "no walls": (ContactModel(), False),
    "normal force only (no adhesion, no friction)": (ContactModel(adhesion="none", friction=False),
                                                     True),
    # not a physics term: the contact events unresolved inside a step (§6), as LAMMPS runs them
    "swept law (point law instead, LAMMPS' scheme)": (ContactModel(swept=False), True),
}


def bed_box(n: int) -> tuple:
    """Table 1 box widened in x by ceil(n / 34 952) (m)."""
    lx, ly, lz = TABLE1_BOX
    return (lx * max(1, math.ceil(n / TABLE1_N)), ly, lz)


def _quenched(state):
    b = state.bodies
    return state._replace(bodies=b._replace(velocity=jnp.zeros_like(b.velocity),
                                            spin=jnp.zeros_like(b.spin)))


def build_bed(n: int, material: materials.Material, seed: int = SEED):
    """Packed and relaxed bed of n Table 1 particles (module docstring). Returns
    (model, state, info)."""
    box = bed_box(n)
    config = dem.DEMConfig(box=box, skin=SKIN)
    tic = time.perf_counter()
    radius = 0.5 * np.asarray(particles.truncated_gaussian_diameters(jax.random.PRNGKey(seed), n))
    for fill in FILL_FRACTIONS:
        try:
            position = particles.random_packing(radius, box, fill, seed=seed,
                                                tolerance=PACKING_TOLERANCE)
            break
        except RuntimeError as err:
            print(f"  {err}; trying a lower fill fraction", flush=True)
    else:
        raise RuntimeError(f"random_packing: no fill fraction of {FILL_FRACTIONS} converged")
    order = particles.spatial_order(position, 2.0 * radius.max())  # neighbours close in memory
    position, radius = position[order], radius[order]
    packed_s = time.perf_counter() - tic
    model, state = make_state(config, material, position, radius, dt=RELAX_DT,
                              expect_packed=False)
    kinetic = []
    for _ in range(RELAX_STEPS // QUENCH_EVERY):
        model, state, series, _ = run(model, state, n_steps=QUENCH_EVERY, dt=RELAX_DT,
                                   chunk_steps=QUENCH_EVERY, progress=False)
        kinetic.append(float(series["kinetic_energy"][-1]) / n)
        state = State(model.engine.prime(_quenched(state.particles), model.materials))
    model, state = model.compact(state)
    info = dict(n=n, box=list(box), seed=seed, fill_fraction=fill,
                packing_tolerance_m=PACKING_TOLERANCE, relax_dt_s=RELAX_DT,
                relax_steps=RELAX_STEPS, quench_every=QUENCH_EVERY, packing_s=packed_s,
                build_s=time.perf_counter() - tic,
                kinetic_energy_per_particle_J_per_quench=kinetic)
    return model, state, info


def load_or_build_bed(n: int, material: materials.Material, skin: float = SKIN,
                      capacity_factor: float = dem.DEMConfig.capacity_factor):
    """The cached bed of n particles, or a new one (then cached), with pair slots for `skin`
    and buffers sized with `capacity_factor` (`neighbors.headroom`). Returns
    (config, state, info)."""
    BEDS_DIR.mkdir(parents=True, exist_ok=True)
    path = BEDS_DIR / (f"bed_N{n}_x{bed_box(n)[0] * 1e3:.2f}mm_fill{max(FILL_FRACTIONS)}_relax"
                       f"{RELAX_STEPS}x{RELAX_DT:g}_seed{SEED}_zyx.h5")
    config = dem.DEMConfig(box=bed_box(n), skin=skin, capacity_factor=capacity_factor)
    if path.exists():
        try:
            state = load_state(path).particles
            info = json.loads(io.read_metadata(path)["info"])
            info["cache"] = str(path.relative_to(RESULTS_DIR.parents[1]))
            return config, compact(config, state, material), info
        except (KeyError, ValueError) as err:  # the state layout changed: rebuild
            print(f"cached bed {path.name} unreadable ({err!r}); rebuilding")
    print(f"building the packed-and-relaxed bed of {n} particles (cached in {path.name}) ...",
          flush=True)
    model, state, info = build_bed(n, material)
    save_state(path, model, state, {"info": json.dumps(info)})
    info["cache"] = str(path.relative_to(RESULTS_DIR.parents[1]))
    return config, compact(config, state.particles, material), info


def model_of(config, state, material):
    """The model of the particle state `state` in the buffers it has (`make_state`)."""
    b = state.bodies
    return make_state(config, material, b.position, b.radius,
                      capacities=neighbors.capacities_of(state.neighbors))[0]


def compact(config, state, material):
    """The particle state `state` with buffers fitted to its occupancy (`Model.compact`)."""
    return model_of(config, state, material).compact(State(state))[1].particles


def bed_description(config, state, material) -> dict:
    """Height, bulk packing fraction, contacts, list partners, kinetic energy of a bed."""
    eng = model_of(config, state, material).engine
    m = jax.device_get(eng.measure(state, Materials(material)))
    b = state.bodies
    n = int(b.radius.shape[0])
    z, r = np.asarray(b.position[:, 2]), np.asarray(b.radius)
    top = float(np.max(z + r))
    slab = (z > 0.25 * top) & (z < 0.75 * top)
    lx, ly, _ = config.box
    spec = dem.neighbor_spec(config, b.radius, material)
    close = neighbors.measure(spec, b.position, b.radius).pairs
    overlap = eng.contacts(state, Materials(material))
    return dict(bed_top_mm=1e3 * top,
                bulk_packing_fraction=float(np.sum(4 / 3 * np.pi * r[slab] ** 3)
                                            / (lx * ly * 0.5 * top)),
                contacts=int(m["contacts"]), wall_contacts=int(m["wall_contacts"]),
                coordination=float(m["mean_coordination"]),
                list_partners_per_particle=2.0 * close / n,
                pair_slots=int(state.neighbors.i.shape[0]),
                max_overlap_ratio=float(jnp.max(overlap.pair_overlap
                                                / overlap.pair_constants.r_eff)),
                kinetic_energy_per_particle_J=float(m["kinetic_energy"]) / n)


def _load() -> float:
    return os.getloadavg()[0]


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def time_jaxbed(config, state, material, steps: int, repeats: int) -> dict:
    """Best of `repeats` chunks of `steps` steps from `state`, after a compiling chunk."""
    eng, m = model_of(config, state, material).engine, Materials(material)
    state = eng.prime(state._replace(dt=jnp.asarray(DT)), m)
    tic = time.perf_counter()
    jax.block_until_ready(eng.chunk(State(state), m, min(steps, WARM_STEPS)))
    compile_s = time.perf_counter() - tic
    load_before, best, best_cpu = _load(), math.inf, 0.0
    for _ in range(repeats):
        cpu, tic = os.times(), time.perf_counter()
        end, _ = jax.block_until_ready(eng.chunk(State(state), m, steps))
        end = end.particles
        wall = time.perf_counter() - tic
        now = os.times()
        if wall < best:
            best, best_cpu = wall, (now.user - cpu.user) + (now.system - cpu.system)
    if int(end.neighbors.error) & neighbors.OVERFLOW_BITS:
        raise RuntimeError(f"list overflow in the timed window: "
                           f"{neighbors.overflow_message(int(end.neighbors.error))}")
    n = int(state.bodies.radius.shape[0])
    contacts = int(jax.device_get(eng.measure(end, m))["contacts"])
    return dict(code="jaxbed", ranks=1, steps=steps, wall_s=best,
                ns_per_particle_step=1e9 * best / (n * steps),
                ns_per_contact_step=1e9 * best / (max(contacts, 1) * steps),
                contacts_end=contacts,
                rebuilds=int(end.neighbors.rebuilds) - int(state.neighbors.rebuilds),
                cpu_use_percent=100.0 * best_cpu / best, compile_s=compile_s,
                load_before=load_before, load_after=_load(), peak_rss_mb=_peak_rss_mb())


_LAMMPS_BUILDS = re.compile(r"Neighbor list builds = (\d+)")
_LAMMPS_NEIGHS = re.compile(r"Ave neighs/atom = ([0-9.eE+-]+)")
_LAMMPS_SECTION = re.compile(r"^(Pair|Neigh|Comm|Modify|Output|Other)\s*\|.*\|\s*([0-9.]+)\s*$",
                             re.M)


def time_lammps(state, box, steps: int, ranks: int, repeats: int, adhesion=True,
                friction=True, skin: float = SKIN) -> dict:
    """Best of `repeats` LAMMPS runs of the same bed (positions, radii, velocities)."""
    b = state.bodies
    load_before = _load()
    runs = [run_lammps(np.asarray(b.position), np.asarray(b.radius), box, steps=steps, dt=DT,
                       ranks=ranks, adhesion=adhesion, friction=friction,
                       velocities=np.asarray(b.velocity), skin=skin) for _ in range(repeats)]
    out = min(runs, key=lambda o: o["wall_s"])
    log = out["log_tail"]
    builds, neighs = _LAMMPS_BUILDS.search(log), _LAMMPS_NEIGHS.search(log)
    return dict(code="LAMMPS", ranks=ranks, steps=steps, wall_s=out["wall_s"],
                ns_per_particle_step=out["ns_per_particle_step"],
                ns_per_contact_step=1e9 * out["wall_s"] / (max(out["n_contacts"], 1) * steps),
                contacts_end=out["n_contacts"], rebuilds=int(builds[1]) if builds else None,
                cpu_use_percent=out["cpu_use_percent"],
                list_partners_per_particle=2.0 * float(neighs[1]) if neighs else None,
                lammps_time_percent={k: float(v) for k, v in _LAMMPS_SECTION.findall(log)},
                lammps_version=out["lammps_version"], load_before=load_before,
                load_after=_load())


def time_switches(full_config, state, material, steps: int, repeats: int, lammps_repeats: int,
                  ranks, full: dict) -> list[dict]:
    """Each switch off on the same bed (fresh lists and springs); the full model's row is `full`."""
    b = state.bodies
    box = full_config.box
    rows = []
    for name, (model, walls) in SWITCHES.items():
        config = dataclasses.replace(full_config, model=model, walls=walls)
        if name == "full model":
            jb = full
        else:
            s = make_state(config, material, b.position, b.radius, b.velocity, b.spin, dt=DT,
                           expect_packed=False)[1].particles
            jb = time_jaxbed(config, compact(config, s, material), material, steps, repeats)
        row = dict(switch=name, jaxbed_ns=jb["ns_per_particle_step"],
                   saves_ns=full["ns_per_particle_step"] - jb["ns_per_particle_step"],
                   saves_percent=100 * (1 - jb["ns_per_particle_step"]
                                        / full["ns_per_particle_step"]),
                   jaxbed_load_before=jb["load_before"], jaxbed_load_after=jb["load_after"])
        for r in ranks:
            lm = None
            if walls:  # run_lammps always has walls
                lm = time_lammps(state, box, steps, r, lammps_repeats,
                                 adhesion=model.adhesion_model.adhesive, friction=model.friction,
                                 skin=config.skin)
            row[f"lammps_{r}_ranks_ns"] = None if lm is None else lm["ns_per_particle_step"]
        rows.append(row)
    return rows


def breakdown(config, state, material, repeats: int = 10) -> list[dict]:
    """ns per particle of separately compiled parts of the jaxbed step on this bed."""
    eng = model_of(config, state, material).engine
    state = eng.prime(state._replace(dt=jnp.asarray(DT)), Materials(material))
    b, nb = state.bodies, state.neighbors
    n = int(b.radius.shape[0])
    histories = (state.pair_history, state.wall_history)
    forces = jit(dem.make_forces(config))
    pair_forces = jit(dem.make_forces(dataclasses.replace(config, walls=False, gravity=0.0)))
    advance = jit(dem.make_advance(config))
    needs = jit(dem.make_refresh(config, eng.fns)[1])

    @jit
    def gather(b, nb):
        return [x[k] for x in (b.position, b.velocity, b.spin, b.radius, b.mass)
                for k in (nb.i, nb.j)]

    @jit
    def sums(f, arm, nb):
        return (neighbors.particle_sums(f, nb.partner_slots, antisymmetric=True),
                b.radius[:, None] * neighbors.particle_sums(arm, nb.partner_slots, False))

    @jit
    def rebuild(nb, position, radius, pair_history, wall_history):
        new = eng.fns.rebuild(nb, position, radius)
        return new, neighbors.remap_memories(nb, new, pair_history, wall_history, n)

    update = jit(eng.fns.update)
    spec = eng.fns.spec
    spare = 0.5 * (spec.candidate_skin - spec.skin)
    nudged = b.position.at[0, 2].add(0.5 * (0.5 * spec.skin + spare))  # slots, not candidates

    f = jnp.ones((nb.i.shape[0], 3))
    pair_slots = assembly.make_pair_slots(space.minimum_image(config.box))
    geometry, constants = pair_slots(b, nb.i, nb.j, nb.j < n, material, state.dt)
    laws = {friction: jit(make_contact_force(dataclasses.replace(config.model,
                                                                      friction=friction)))
            for friction in (True, False)}
    parts = {
        "force evaluation (pairs, walls, gravity)":
            lambda: forces(b, nb, *histories, material, None, state.dt),
        "  pairs only (no walls, no gravity)":
            lambda: pair_forces(b, nb, *histories, material, None, state.dt),
        "  gathers of the pair slots (x, v, ω, r, m at i and j)": lambda: gather(b, nb),
        "  pair contact law alone, on gathered slots": lambda: laws[True](
            constants, geometry, state.pair_history, state.dt),
        "  pair contact law alone, without friction": lambda: laws[False](
            constants, geometry, state.pair_history, state.dt),
        "  per-particle sums of force and torque (partner table)": lambda: sums(f, f, nb),
        "one Verlet step (forces + kicks, drift, wrap)": lambda: advance(state, material, None),
        "rebuild test (moved > skin/2?)": lambda: needs(state),
        "one slot rebuild from the candidates, with spring remap": lambda: update(
            nb, nudged, b.radius, *histories),
        "one cell-list and slot rebuild, with spring remap":
            lambda: rebuild(nb, b.position, b.radius, *histories),
    }
    return [dict(part=name, ns_per_particle=1e9 * best_time(fn, repeats) / n)
            for name, fn in parts.items()]


def trace_chunk(config, state, material, steps: int, top: int = 15) -> list[dict]:
    """Where a chunk's time goes: the XLA:CPU operations of one traced chunk of `steps` steps
    (jax.profiler, Perfetto trace), by total time; µs per step and share of all operation time
    (operations on XLA's threads overlap, so the total exceeds the wall time when both run)."""
    eng, m = model_of(config, state, material).engine, Materials(material)
    state = State(eng.prime(state._replace(dt=jnp.asarray(DT)), m))
    jax.block_until_ready(eng.chunk(state, m, min(steps, WARM_STEPS)))
    with tempfile.TemporaryDirectory(prefix="dem_throughput_trace_") as folder:
        with jax.profiler.trace(folder, create_perfetto_trace=True):
            jax.block_until_ready(eng.chunk(state, m, steps))
        with gzip.open(next(pathlib.Path(folder).rglob("*.trace.json.gz"))) as f:
            events = json.load(f)["traceEvents"]
    spent = collections.Counter()
    for e in events:
        if e.get("ph") == "X" and e.get("args", {}).get("hlo_module") == "jit_chunk":
            spent[e["args"].get("hlo_op", e["name"])] += e["dur"]
    total = sum(spent.values())
    return [dict(operation=name, us_per_step=us / steps, percent=100.0 * us / total)
            for name, us in spent.most_common(top)]


def scaling(rows: list[dict]) -> list[dict]:
    """Per code, variant and ranks: ns/particle-step against N, relative to the smallest N, and
    the local exponent a of wall time ∝ N^a between successive sizes."""
    out = []
    keys = sorted({(r["code"], r["variant"], r["ranks"]) for r in rows})
    for code, variant, ranks in keys:
        series = sorted((r["n"], r["ns_per_particle_step"]) for r in rows
                        if (r["code"], r["variant"], r["ranks"]) == (code, variant, ranks))
        for k, (n, ns) in enumerate(series):
            exponent = None
            if k:
                n0, ns0 = series[k - 1]
                exponent = 1 + math.log(ns / ns0) / math.log(n / n0)
            out.append(dict(code=code, variant=variant, ranks=ranks, n=n,
                            ns_per_particle_step=ns, relative_to_smallest_n=ns / series[0][1],
                            exponent=exponent))
    return out


MAIN_COLUMNS = [("n", "N", "d"), ("code", "code", "s"), ("variant", "variant", "s"),
                ("ranks", "ranks", "d"),
                ("ns_per_particle_step", "ns/p-step", ".0f"),
                ("ns_per_contact_step", "ns/contact", ".0f"), ("contacts_end", "contacts", "d"),
                ("coordination", "coord.", ".2f"),
                ("list_partners_per_particle", "partners", ".2f"), ("rebuilds", "rebuilds", "d"),
                ("cpu_use_percent", "CPU %", ".0f"), ("load_before", "load0", ".2f"),
                ("load_after", "load1", ".2f")]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, nargs="+", default=list(SIZES), help="bed sizes")
    p.add_argument("--steps", type=int, nargs="+", default=None,
                   help="steps per timed run: one for all sizes or one per size "
                        f"(default {DEFAULT_STEPS}, else ≈ 1e7 particle-steps)")
    p.add_argument("--repeats", type=int, default=5, help="jaxbed timed chunks (best shown)")
    p.add_argument("--lammps-repeats", type=int, default=3)
    p.add_argument("--skin", type=float, default=SKIN,
                   help=f"neighbour skin of both codes (m; default {SKIN})")
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2], help="LAMMPS MPI ranks")
    p.add_argument("--no-lammps", action="store_true",
                   help="jaxbed only (a machine without LAMMPS, e.g. a GPU's: no ratios)")
    p.add_argument("--capacity-factor", type=float, default=dem.DEMConfig.capacity_factor,
                   help="jaxbed's list buffers hold occupancy × this (+ 2 √occupancy; default "
                        f"DEMConfig's, {dem.DEMConfig.capacity_factor}); every empty pair slot "
                        "costs a full contact-law evaluation")
    p.add_argument("--no-switches", action="store_true",
                   help="skip the switch costs and the step breakdown at the first size")
    p.add_argument("--quick", action="store_true", help="smoke test: 4400 particles, 200 steps")
    p.add_argument("--name", default=None, help="results/NAME.{json,csv} (default "
                   "dem_throughput, or dem_throughput_quick with --quick)")
    args = p.parse_args(argv)
    if args.quick:
        args.n, args.steps, args.repeats, args.lammps_repeats = [4400], [200], 2, 1
    steps = args.steps or [DEFAULT_STEPS.get(n, max(100, 10**7 // n // 100 * 100))
                           for n in args.n]
    if len(steps) == 1:
        steps = steps * len(args.n)
    if len(steps) != len(args.n) or min(steps) < 1:
        p.error("--steps: give one count >= 1, or one per --n")
    material = materials.Material()
    info = machine_info()
    print(f"{info['cpu']}, {info['cores']} cores | jax {jax.__version__} | Δt = {DT} s, full model, "
          f"{' and '.join(PRECISIONS)} | load average {info['load_average_1_5_15min']}", flush=True)
    rows, beds, switches, parts, trace = [], [], [], [], []
    for k, (n, s) in enumerate(zip(args.n, steps)):
        config, state, bed = load_or_build_bed(n, material, args.skin, args.capacity_factor)
        bed.update(bed_description(config, state, material))
        beds.append(bed)
        print(f"bed N = {n}: box x {config.box[0] * 1e3:.2f} mm, top {bed['bed_top_mm']:.2f} mm, "
              f"bulk φ {bed['bulk_packing_fraction']:.3f}, coordination {bed['coordination']:.2f}"
              f", {bed['list_partners_per_particle']:.2f} list partners/particle, "
              f"{bed['pair_slots']} pair slots, KE/N {bed['kinetic_energy_per_particle_J']:.2e} J",
              flush=True)
        common = dict(n=n, box_x_mm=1e3 * config.box[0], coordination=bed["coordination"])
        size_rows = []
        for precision in PRECISIONS:
            c = dataclasses.replace(config, model=dataclasses.replace(config.model,
                                                                      precision=precision))
            size_rows.append(dict(common, variant=precision,
                                  **time_jaxbed(c, state, material, s, args.repeats),
                                  list_partners_per_particle=bed["list_partners_per_particle"],
                                  pair_slots=bed["pair_slots"]))
        if not args.no_lammps:
            _add_lammps(size_rows, common, state, config.box, s, args)
        rows += size_rows
        print(format_table(size_rows, MAIN_COLUMNS), flush=True)
        for jb in (r for r in size_rows if r["code"] == "jaxbed" and not args.no_lammps):
            print(f"N = {n}, jaxbed {jb['variant']}: / LAMMPS with adhesion "
                  f"({jb['fastest_lammps_ranks']} ranks) = {jb['ratio_to_fastest_lammps']:.2f}; "
                  f"/ LAMMPS native granular without adhesion ({jb['native_lammps_ranks']} "
                  f"ranks) = {jb['ratio_to_native_lammps']:.2f}; peak RSS "
                  f"{jb['peak_rss_mb']:.0f} MB", flush=True)
        jb = size_rows[0]  # float64: the switch costs and the breakdown
        if k == 0 and not args.no_switches and not args.no_lammps:
            switches = time_switches(config, state, material, s, args.repeats,
                                     args.lammps_repeats, args.ranks, jb)
            print(format_table(switches, [("switch", f"switch off, N = {n}", "s"),
                                          ("jaxbed_ns", "jaxbed ns/p-step", ".0f"),
                                          ("saves_percent", "saves %", ".0f")]
                               + [(f"lammps_{r}_ranks_ns", f"LAMMPS {r} ranks", ".0f")
                                  for r in args.ranks]), flush=True)
            parts = [dict(n=n, **row) for row in breakdown(config, state, material)]
            print(format_table(parts, [("part", f"jaxbed step parts, N = {n}", "s"),
                                       ("ns_per_particle", "ns/particle", ".0f")]), flush=True)
            trace = [dict(n=n, **row) for row in trace_chunk(config, state, material, 100)]
            print(format_table(trace, [("operation", f"top XLA operations of a chunk, N = {n}",
                                        "s"), ("us_per_step", "µs/step", ".0f"),
                                       ("percent", "% of op time", ".1f")]), flush=True)
    scale = scaling(rows)
    print(format_table(rows, MAIN_COLUMNS))
    if len(args.n) > 1:
        print(format_table(scale, [("code", "code", "s"), ("variant", "variant", "s"),
                                   ("ranks", "ranks", "d"), ("n", "N", "d"),
                                   ("ns_per_particle_step", "ns/p-step", ".0f"),
                                   ("relative_to_smallest_n", "× smallest N", ".2f"),
                                   ("exponent", "time ∝ N^a", ".2f")]))
    name = args.name or ("dem_throughput_quick" if args.quick else "dem_throughput")
    write_results(name, rows, dict(n=args.n, steps=steps, dt=DT, repeats=args.repeats,
                                   lammps_repeats=args.lammps_repeats,
                                   ranks=None if args.no_lammps else args.ranks,
                                   skin=args.skin, capacity_factor=args.capacity_factor,
                                   list_skin=candidate_skin(args.skin),
                                   precisions=PRECISIONS, model="full",
                                   bed="packed and relaxed (see beds)"),
                  extra=dict(beds=beds, switches=switches, breakdown=parts, trace=trace,
                             scaling=scale))
    for jb in (r for r in rows if r["code"] == "jaxbed" and not args.no_lammps):
        print(f"N = {jb['n']}: jaxbed full model ({jb['variant']}) / LAMMPS native granular "
              f"without adhesion = {jb['ratio_to_native_lammps']:.2f}")


def _add_lammps(size_rows: list, common: dict, state, box, steps: int, args) -> None:
    """LAMMPS' rows of one size (adhesive on every rank count, native on the most), and each
    jaxbed row's ratios to the fastest of each."""
    for adhesion, variant in LAMMPS_VARIANTS.items():
        for r in (args.ranks if adhesion else [max(args.ranks)]):
            size_rows.append(dict(common, variant=variant, **time_lammps(
                state, box, steps, r, args.lammps_repeats, adhesion=adhesion, skin=args.skin)))
    peers = {adhesion: min((r for r in size_rows if r["variant"] == variant),
                           key=lambda r: r["ns_per_particle_step"])
             for adhesion, variant in LAMMPS_VARIANTS.items()}
    for jb in (r for r in size_rows if r["code"] == "jaxbed"):
        jb["ratio_to_fastest_lammps"] = (jb["ns_per_particle_step"]
                                         / peers[True]["ns_per_particle_step"])
        jb["ratio_to_native_lammps"] = (jb["ns_per_particle_step"]
                                        / peers[False]["ns_per_particle_step"])
        jb["fastest_lammps_ranks"] = peers[True]["ranks"]
        jb["native_lammps_ranks"] = peers[False]["ranks"]


if __name__ == "__main__":
    main()
