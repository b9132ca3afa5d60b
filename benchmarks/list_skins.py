"""What the neighbour skins cost in a moving bed (issue 3; `jaxbed.neighbors`, two tiers).

A built-in scene (default `settle`: 800 Table 1 particles falling onto the floor, no gas) runs for
`--t-end` s from its initial state once per (skin, list_skin) pair, through `jaxbed.run` (the
production path: compiled chunks, host checks, the §7 Δt), after a short untimed run that compiles
the engine. Rows: wall time, particle steps, ns per particle-step, slot rebuilds, cell-list builds,
pair slots at the end and the final kinetic energy, which must not depend on the skins (the force
sums do not depend on the lists). The first pair, skin = list_skin, is the single-tier list of
earlier versions: every rebuild goes through jax-md's cell list.

    python -m benchmarks.list_skins                      # settle, 0.01 s, 3 pairs (≈ 2 min)
    python -m benchmarks.list_skins --scene demo --t-end 0.02
    python -m benchmarks.list_skins --quick              # settle, 2 ms
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jaxbed  # noqa: F401  (float64)
from benchmarks.common import format_table, machine_info, write_results
from jaxbed.driver import run
from jaxbed.model import build
from jaxbed.scenes import load_scene

PAIRS_UM = ((12.0, 12.0), (2.0, 12.0), (1.0, 12.0))  # (skin, list_skin), µm
COLUMNS = [("skin_um", "skin µm", ".1f"), ("list_skin_um", "list skin µm", ".1f"),
           ("wall_s", "wall s", ".1f"), ("steps", "steps", "d"),
           ("ns_per_particle_step", "ns/p-step", ".0f"), ("slot_rebuilds", "slot rebuilds", "d"),
           ("cell_list_builds", "cell-list builds", "d"), ("pair_slots", "slots", "d"),
           ("kinetic_energy", "final KE J", ".6e")]


def time_scene(scene, t_end: float) -> dict:
    """Wall time and list statistics of `scene` run for `t_end` s (after a compiling run)."""
    model, state = build(scene)
    gas = model.gas
    options = dict(dt=scene.run.dt, progress=False)
    warm = 2 * gas.dt if gas is not None else 20 * float(state.particles.dt)
    run(model, state, t_end=warm, chunk_steps=1, **options)
    tic = time.perf_counter()
    result = run(model, state, t_end=t_end, chunk_steps=50 if gas is not None else 10**6,
                 **options)
    wall = time.perf_counter() - tic
    end = result.state.particles
    n, steps = int(end.bodies.radius.shape[0]), int(end.step)
    return dict(wall_s=wall, steps=steps, ns_per_particle_step=1e9 * wall / (n * steps),
                slot_rebuilds=int(end.neighbors.rebuilds),
                cell_list_builds=int(end.neighbors.cell_list_builds),
                pair_slots=int(end.neighbors.i.shape[0]),
                reallocations=int(result.series["reallocations"][-1]),
                kinetic_energy=float(result.series["kinetic_energy"][-1]))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="settle")
    p.add_argument("--t-end", type=float, default=0.01, help="simulated time per run (s)")
    p.add_argument("--quick", action="store_true", help="smoke test: 2 ms")
    args = p.parse_args(argv)
    t_end = 2e-3 if args.quick else args.t_end
    base = load_scene(args.scene)
    info = machine_info()
    print(f"{info['cpu']}, {info['cores']} cores | scene {base.name}, {t_end} s | load average "
          f"{info['load_average_1_5_15min']}", flush=True)
    rows = []
    for skin, list_skin in PAIRS_UM:
        scene = dataclasses.replace(base, dem=dataclasses.replace(
            base.dem, skin=skin * 1e-6, list_skin=list_skin * 1e-6))
        rows.append(dict(skin_um=skin, list_skin_um=list_skin, **time_scene(scene, t_end)))
        print(format_table(rows[-1:], COLUMNS), flush=True)
    print(format_table(rows, COLUMNS))
    write_results("list_skins_quick" if args.quick else "list_skins", rows,
                  dict(scene=base.name, t_end=t_end, pairs_um=PAIRS_UM))


if __name__ == "__main__":
    main()
