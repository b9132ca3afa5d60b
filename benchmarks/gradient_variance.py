"""The spread of a bed gradient over an ensemble, against the horizon (docs/gradients.md).

K members of the demo bed (100 adhesive particles after a 6 ms fall, coupled gas), each the
same bed with its velocities perturbed by 1 µm/s (independent realisations of a chaotic run),
are differentiated through H gas steps of 200 particle steps (`coupled.make_coupled_rollout`,
vmapped over the members): d(mean height)/d(log E) by AD per member, and the trend across
parameters as the central difference with h = 0.1 (a 10 % change of E), per member. For each H
the table gives the members' mean and spread of both. Usage, from the repository root:

    python -m benchmarks.gradient_variance [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from benchmarks import common

NAME = "gradient_variance"
N_SUB = 200
TREND_STEP = 0.1  # in log E


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="H = 1, 2 and 4 members")
    args = parser.parse_args(argv)
    import jax
    import jax.numpy as jnp

    import jaxbed
    from jaxbed import coupled, ensemble
    from jaxbed.scenes import load_scene

    horizons, members = ((1, 2), 4) if args.quick else ((1, 2, 4, 8), 8)
    scene = load_scene("demo")
    scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles, count=100))
    model, state = jaxbed.build(scene)
    state = jaxbed.run(model, state, t_end=6e-3, chunk_steps=10, progress=False).state
    particles = state.particles._replace(dt=jnp.asarray(model.gas.dt / N_SUB))
    kicks = 1e-6 * jax.random.normal(jax.random.PRNGKey(0), (members,) + particles.bodies.velocity.shape)
    batch = ensemble.stack([particles._replace(bodies=particles.bodies._replace(
        velocity=particles.bodies.velocity + kick)) for kick in kicks])
    material = model.materials.particle
    x = math.log(material.youngs_modulus)
    rows = []
    for horizon in horizons:
        rollout = coupled.make_coupled_rollout(model.config, model.gas, model.fns, N_SUB, horizon)

        def height(log_e, p):
            out, _, _ = rollout(p, state.gas, material.replace(youngs_modulus=jnp.exp(log_e)))
            return jnp.mean(out.bodies.position[:, 2])

        grad = jax.jit(jax.vmap(jax.grad(height), in_axes=(None, 0)))
        value = jax.jit(jax.vmap(height, in_axes=(None, 0)))
        ad = np.asarray(grad(x, batch))
        trend = (np.asarray(value(x + TREND_STEP, batch))
                 - np.asarray(value(x - TREND_STEP, batch))) / (2 * TREND_STEP)
        rows.append({"gas_steps": horizon, "particle_steps": horizon * N_SUB, "members": members,
                     "ad_mean": float(ad.mean()), "ad_std": float(ad.std(ddof=1)),
                     "trend_mean": float(trend.mean()), "trend_std": float(trend.std(ddof=1)),
                     "ad_relative_spread": float(ad.std(ddof=1) / abs(ad.mean())),
                     "ensemble_ad_vs_trend": float(ad.mean() / trend.mean())})
        print(f"H = {horizon}: AD {ad.mean():.3e} ± {ad.std(ddof=1):.2e}, trend "
              f"{trend.mean():.3e} ± {trend.std(ddof=1):.2e}", flush=True)
    print(common.format_table(rows, [
        ("gas_steps", "gas steps", "d"), ("particle_steps", "particle steps", "d"),
        ("ad_mean", "AD mean", ".3e"), ("ad_std", "AD spread", ".2e"),
        ("trend_mean", "trend mean", ".3e"), ("trend_std", "trend spread", ".2e"),
        ("ad_relative_spread", "AD spread / |mean|", ".2f"),
        ("ensemble_ad_vs_trend", "AD mean / trend", ".2f")]))
    common.write_results(NAME if not args.quick else f"{NAME}_quick", rows,
                         {"scene": "demo", "particles": 100, "sub_steps": N_SUB,
                          "trend_step_log_e": TREND_STEP, "velocity_kick_m_s": 1e-6})


if __name__ == "__main__":
    main()
