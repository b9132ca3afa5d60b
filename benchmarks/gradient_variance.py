"""The spread of a bed gradient over an ensemble, against the horizon (docs/gradients.md).

K members of the demo bed (100 adhesive particles after a 6 ms fall, coupled gas), each the
same bed with its velocities perturbed by 1 µm/s (independent realisations of a chaotic run),
are differentiated through H gas steps of 647 particle steps, the §7 Δt at N_c = 50
(`coupled.make_coupled_rollout`,
vmapped over the members): d(mean height)/d(log E) by AD per member, and the trend across
parameters as the central difference with h = 0.1 (a 10 % change of E), per member. For each H
the table gives the members' mean and spread of both.

A second table takes the unperturbed member over one gas step and compares its AD gradient with
central differences of step h = 1e-2 … 1e-7 (in log E), for the default swept contact law and the
point law (`ContactModel(swept=False)`, docs/model.md §6): how far the discrete map is from
smooth at the scale of h, the finite-difference scatter a calibration by differences would see.
Usage, from the repository root:

    python -m benchmarks.gradient_variance [--quick] [--fd-only]
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from benchmarks import common

NAME = "gradient_variance"
TREND_STEP = 0.1  # in log E
FD_STEPS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)  # in log E
ISSUE_STEPS = (1e-3, 1e-4, 1e-5)  # the range whose scatter the summary gives


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="H = 1, 2 and 4 members")
    parser.add_argument("--fd-only", action="store_true",
                        help="only the finite-difference steps against AD (one member, H = 1)")
    args = parser.parse_args(argv)
    import jax
    import jax.numpy as jnp

    import jaxbed
    from jaxbed import coupled, ensemble
    from jaxbed.scenes import load_scene

    horizons, members = ((1, 2), 4) if args.quick else ((1, 2, 4, 8), 8)
    if args.fd_only:
        horizons = ()
    scene = load_scene("demo")
    scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles, count=100))
    model, state = jaxbed.build(scene)
    state = jaxbed.run(model, state, t_end=6e-3, chunk_steps=10, progress=False).state
    n_sub = coupled.sub_steps(model.gas, float(state.particles.dt))  # the driver's count
    particles = state.particles._replace(dt=jnp.asarray(model.gas.dt / n_sub))
    kicks = 1e-6 * jax.random.normal(jax.random.PRNGKey(0), (members,) + particles.bodies.velocity.shape)
    batch = ensemble.stack([particles._replace(bodies=particles.bodies._replace(
        velocity=particles.bodies.velocity + kick)) for kick in kicks])
    material = model.materials.particle
    x = math.log(material.youngs_modulus)
    rows = []
    for horizon in horizons:
        rollout = coupled.make_coupled_rollout(model.config, model.gas, model.fns, n_sub, horizon)

        def height(log_e, p):
            out, _, _ = rollout(p, state.gas, material.replace(youngs_modulus=jnp.exp(log_e)))
            return jnp.mean(out.bodies.position[:, 2])

        grad = jax.jit(jax.vmap(jax.grad(height), in_axes=(None, 0)))
        value = jax.jit(jax.vmap(height, in_axes=(None, 0)))
        ad = np.asarray(grad(x, batch))
        trend = (np.asarray(value(x + TREND_STEP, batch))
                 - np.asarray(value(x - TREND_STEP, batch))) / (2 * TREND_STEP)
        rows.append({"gas_steps": horizon, "particle_steps": horizon * n_sub, "members": members,
                     "ad_mean": float(ad.mean()), "ad_std": float(ad.std(ddof=1)),
                     "trend_mean": float(trend.mean()), "trend_std": float(trend.std(ddof=1)),
                     "ad_relative_spread": float(ad.std(ddof=1) / abs(ad.mean())),
                     "ensemble_ad_vs_trend": float(ad.mean() / trend.mean())})
        print(f"H = {horizon}: AD {ad.mean():.3e} ± {ad.std(ddof=1):.2e}, trend "
              f"{trend.mean():.3e} ± {trend.std(ddof=1):.2e}", flush=True)
    steps, scatter = fd_steps(jax, jnp, coupled, model, particles, state.gas, material, x,
                             n_sub)
    print(common.format_table(steps, [
        ("law", "law", "s"), ("h", "h (log E)", ".0e"), ("central_difference", "FD", ".4e"),
        ("ad", "AD", ".4e"), ("fd_over_ad", "FD / AD", ".4f")]))
    for law, spread in scatter.items():
        print(f"{law}: FD over h = {ISSUE_STEPS[0]:g} … {ISSUE_STEPS[-1]:g} spans "
              f"{spread['fd_over_ad_min']:.4f} … {spread['fd_over_ad_max']:.4f} of AD")
    name = NAME if not (args.quick or args.fd_only) else f"{NAME}_quick"
    if not rows:
        common.write_results(name, steps, {"scene": "demo", "particles": 100,
                                           "sub_steps": n_sub, "gas_steps": 1},
                             {"scatter": scatter})
        return
    print(common.format_table(rows, [
        ("gas_steps", "gas steps", "d"), ("particle_steps", "particle steps", "d"),
        ("ad_mean", "AD mean", ".3e"), ("ad_std", "AD spread", ".2e"),
        ("trend_mean", "trend mean", ".3e"), ("trend_std", "trend spread", ".2e"),
        ("ad_relative_spread", "AD spread / |mean|", ".2f"),
        ("ensemble_ad_vs_trend", "AD mean / trend", ".2f")]))
    common.write_results(name, rows,
                         {"scene": "demo", "particles": 100, "sub_steps": n_sub,
                          "trend_step_log_e": TREND_STEP, "velocity_kick_m_s": 1e-6},
                         {"fd_steps": steps, "fd_scatter": scatter})


def fd_steps(jax, jnp, coupled, model, particles, gas, material, x, n_sub):
    """Per contact law: d(mean height)/d(log E) over one gas step by AD and by central
    differences of each of `FD_STEPS`; and, over `ISSUE_STEPS`, the range of FD / AD."""
    rows, scatter = [], {}
    for law in ("swept", "point"):
        contact = dataclasses.replace(model.config.model, swept=law == "swept")
        config = dataclasses.replace(model.config, model=contact)
        rollout = coupled.make_coupled_rollout(config, model.gas, model.fns, n_sub, 1)

        def height(log_e):
            out, _, _ = rollout(particles, gas, material.replace(youngs_modulus=jnp.exp(log_e)))
            return jnp.mean(out.bodies.position[:, 2])

        ad, value = float(jax.jit(jax.grad(height))(x)), jax.jit(height)
        for h in FD_STEPS:
            fd = (float(value(x + h)) - float(value(x - h))) / (2 * h)
            rows.append({"law": law, "h": h, "central_difference": fd, "ad": ad,
                         "fd_over_ad": fd / ad})
        ratios = [r["fd_over_ad"] for r in rows if r["law"] == law and r["h"] in ISSUE_STEPS]
        scatter[law] = {"fd_over_ad_min": min(ratios), "fd_over_ad_max": max(ratios)}
    return rows, scatter


if __name__ == "__main__":
    main()
