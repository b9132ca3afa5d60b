"""Memory and time of a gradient through a coupled bed against its forward run
(`coupled.make_coupled_rollout`, docs/gradients.md).

The demo bed (300 adhesive particles, coupled gas) after a 10 ms fall; the observable is the
mean particle height after `gas_steps` gas steps of `sub_steps` particle steps each (16 × 647
= 10 352 particle steps by default), its derivative with respect to log E. Memory is XLA's own
account of the compiled program (`Compiled.memory_analysis`: the temporary buffers), time the
best of `repeats` compiled calls, for three checkpointing choices (`remat`: per gas step,
nested in blocks of sub-steps, none). The gradient without `jax.checkpoint` is only compiled,
for its memory (running it needs that memory). The gradients must agree to 1e-3. Usage,
from the repository root:

    python -m benchmarks.gradient_cost [--quick]
"""

from __future__ import annotations

import argparse
import math

from benchmarks import common

NAME = "gradient_cost"


def _temporary_bytes(compiled) -> int | None:
    analysis = compiled.memory_analysis()
    return None if analysis is None else int(analysis.temp_size_in_bytes)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 gas steps, one repeat")
    parser.add_argument("--name", default=None,
                        help=f"results/NAME.{{json,csv}} (default {NAME}, or {NAME}_quick)")
    args = parser.parse_args(argv)
    import jax
    import jax.numpy as jnp

    import jaxbed
    from jaxbed import coupled
    from jaxbed.scenes import load_scene

    gas_steps, repeats = (4, 1) if args.quick else (16, 3)
    model, state = jaxbed.build(load_scene("demo"))
    state = jaxbed.run(model, state, t_end=0.01, chunk_steps=10, progress=False).state
    sub_steps = coupled.sub_steps(model.gas, float(state.particles.dt))
    particles = state.particles._replace(dt=jnp.asarray(model.gas.dt / sub_steps))
    material = model.materials.particle
    x = math.log(material.youngs_modulus)

    def height(log_e, remat):
        rollout = coupled.make_coupled_rollout(model.config, model.gas, model.fns, sub_steps,
                                               gas_steps, remat=remat)
        out, _, _ = rollout(particles, state.gas, material.replace(youngs_modulus=jnp.exp(log_e)))
        return jnp.mean(out.bodies.position[:, 2])

    programs = {"forward": jax.jit(lambda y: height(y, "gas_step")),
                "gradient, checkpoint per gas step": jax.jit(jax.grad(
                    lambda y: height(y, "gas_step"))),
                "gradient, nested checkpoints (blocks of √n_sub sub-steps)": jax.jit(jax.grad(
                    lambda y: height(y, "nested"))),
                "gradient, no checkpoint": jax.jit(jax.grad(lambda y: height(y, "none")))}
    rows, gradients = [], []
    for name, program in programs.items():
        compiled = program.lower(x).compile()
        row = {"program": name, "temporary_MiB": (_temporary_bytes(compiled) or 0) / 2**20,
               "seconds": None, "value": None}
        if name != "gradient, no checkpoint":
            row["seconds"] = common.best_time(lambda: compiled(x), repeats)
            row["value"] = float(compiled(x))
            if name != "forward":
                gradients.append(row["value"])
        rows.append(row)
    spread = (max(gradients) - min(gradients)) / abs(gradients[0])
    print(f"checkpointed gradients {gradients}: relative spread {spread:.1e} (the recomputed "
          "forward steps may round differently; a chaotic bed amplifies that)")
    if spread > 1e-3:
        raise AssertionError(f"the checkpointed gradients differ: {gradients}")
    steps = gas_steps * sub_steps
    for row in rows:
        row.update(particle_steps=steps, particles=int(particles.bodies.radius.shape[0]),
                   time_vs_forward=(row["seconds"] / rows[0]["seconds"]
                                    if row["seconds"] is not None else None),
                   memory_vs_forward=row["temporary_MiB"] / max(rows[0]["temporary_MiB"], 1e-9))
    print(f"{steps} particle steps ({gas_steps} gas steps × {sub_steps}) of "
          f"{rows[0]['particles']} particles")
    print(common.format_table(rows, [
        ("program", "program", "s"), ("seconds", "time (s)", ".3f"),
        ("time_vs_forward", "× forward", ".2f"), ("temporary_MiB", "temporary MiB", ".1f"),
        ("memory_vs_forward", "× forward", ".1f")]))
    common.write_results(args.name or (NAME if not args.quick else f"{NAME}_quick"), rows,
                         {"scene": "demo", "gas_steps": gas_steps, "sub_steps": sub_steps,
                          "repeats": repeats, "gradient_relative_spread": spread})


if __name__ == "__main__":
    main()
