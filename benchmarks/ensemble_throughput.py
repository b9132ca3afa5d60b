"""Ensemble throughput: B members batched in one vmapped chunk (`jaxbed.ensemble`) against the
same B members run one after the other, and against one member alone (docs/ensembles.md).

The bed is the demo scene's (coupled gas, 300 adhesive particles, E = 3.16e6 Pa) after a short
fall, the members differ in E (3.16e6 … 1e7 Pa) and share one fixed Δt. Each measurement is
the best of `repeats` compiled chunks of `gas_steps` gas steps. Usage, from the repository root:

    python -m benchmarks.ensemble_throughput [--quick]
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks import common

NAME = "ensemble_throughput"
DT = 2e-7  # s, divides the gas step of 2e-4 s: 1000 particle steps per gas step


def _members(size: int) -> np.ndarray:
    return np.geomspace(3.162e6, 1e7, size) if size > 1 else np.array([3.162e6])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="B = 1, 2 and one repeat")
    parser.add_argument("--name", default=None,
                        help=f"results/NAME.{{json,csv}} (default {NAME}, or {NAME}_quick)")
    args = parser.parse_args(argv)
    import jax

    import jaxbed
    from jaxbed import ensemble
    from jaxbed.state import Materials
    from jaxbed.scenes import load_scene

    sizes, repeats, gas_steps = ((1, 2), 1, 2) if args.quick else ((1, 2, 4, 8), 3, 5)
    scene = load_scene("demo")
    model, state = jaxbed.build(scene)
    state = jaxbed.run(model, state, t_end=0.01, dt=DT, chunk_steps=10, progress=False).state
    n = state.particles.bodies.radius.shape[0]
    rows = []
    for size in sizes:
        moduli = _members(size)
        materials = Materials(ensemble.sweep(model.materials.particle, youngs_modulus=list(moduli)))
        batched = ensemble.stack([state] * size)
        chunk = model.engine.ensemble_chunk
        t_batched = common.best_time(lambda: chunk(batched, materials, gas_steps), repeats)

        def one_by_one():
            out = []
            for b in range(size):
                out.append(model.engine.chunk(state, ensemble.member(materials, b), gas_steps))
            return out

        t_sequential = common.best_time(one_by_one, repeats)
        steps = gas_steps * round(model.gas.dt / DT)
        rows.append({"members": size, "particles": n, "particle_steps": size * n * steps,
                     "batched_s": t_batched, "sequential_s": t_sequential,
                     "batched_ns_per_particle_step": 1e9 * t_batched / (size * n * steps),
                     "sequential_ns_per_particle_step": 1e9 * t_sequential / (size * n * steps),
                     "speedup": t_sequential / t_batched})
    one = rows[0]["batched_ns_per_particle_step"]
    for row in rows:
        row["cost_per_member_vs_one"] = row["batched_ns_per_particle_step"] / one
    print(common.format_table(rows, [
        ("members", "B", "d"), ("batched_s", "batched (s)", ".3f"),
        ("sequential_s", "one by one (s)", ".3f"),
        ("batched_ns_per_particle_step", "batched ns/p-step", ".0f"),
        ("sequential_ns_per_particle_step", "one by one ns/p-step", ".0f"),
        ("speedup", "speed-up", ".2f"), ("cost_per_member_vs_one", "vs B=1", ".2f")]))
    print(f"device: {jax.devices()[0].device_kind}, {len(jax.devices())} device(s)")
    common.write_results(args.name or (NAME if not args.quick else f"{NAME}_quick"), rows,
                         {"scene": "demo", "dt": DT, "gas_steps": gas_steps, "repeats": repeats,
                          "device": str(jax.devices()[0].device_kind)})


if __name__ == "__main__":
    main()
