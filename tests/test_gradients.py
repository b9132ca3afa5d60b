"""Gradients of a bed observable through coupled gas steps (`coupled.make_coupled_rollout`):
reverse-mode AD against central differences of the same discrete map, in float64."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import pytest

import jaxbed
from jaxbed import coupled
from jaxbed.scenes import load_scene

N_SUB, N_GAS = 200, 3  # 600 particle steps of 1e-6 s under 3 gas steps


@pytest.mark.slow  # ≈ 75 s, nearly all compilation: CI's ten minutes run the DEM and gas gradients
def test_the_gradient_of_the_bed_height_through_gas_steps_is_the_central_difference():
    """d(mean particle height after 3 gas steps)/d(log E) and /dU (the inlet velocity, given as
    `inlet_velocity`), checkpointed per gas step and nested, for 60 adhesive particles of the demo bed released on its floor into the
    gas. The map is piecewise smooth (contacts start and end, adhesion switches, Coulomb
    clamps): central differences agree with AD only for steps small enough not to cross an
    event (on a settled bed h = 1e-6 agrees to 2e-5, while h = 1e-3 gives the opposite sign)."""
    scene = load_scene("demo")
    scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles, count=60))
    model, state = jaxbed.build(scene)
    particles = state.particles._replace(dt=jnp.asarray(model.gas.dt / N_SUB))
    material = model.materials.particle

    def height(log_e, u, remat="gas_step"):
        rollout = coupled.make_coupled_rollout(model.config, model.gas, model.fns, N_SUB, N_GAS,
                                               remat=remat)
        out, _, converged = rollout(particles, state.gas,
                                    material.replace(youngs_modulus=jnp.exp(log_e)), None, u)
        return jnp.mean(out.bodies.position[:, 2]), converged

    x, u = math.log(material.youngs_modulus), scene.gas.inlet.velocity
    (value, converged), g = jax.jit(jax.value_and_grad(height, argnums=(0, 1),
                                                       has_aux=True))(x, u)
    assert bool(jnp.all(converged))
    forward = jax.jit(lambda y, v: height(y, v)[0])
    h, hu = 1e-6, 1e-6 * u
    fd = (forward(x + h, u) - forward(x - h, u)) / (2 * h)
    fd_u = (forward(x, u + hu) - forward(x, u - hu)) / (2 * hu)
    assert abs(float(g[0])) > 0 and float(g[1]) > 0  # more gas lifts the particles
    assert float(g[0]) == pytest.approx(float(fd), rel=1e-3)
    assert float(g[1]) == pytest.approx(float(fd_u), rel=1e-3)
    assert float(forward(x, u)) == float(value)
    nested = jax.jit(jax.grad(lambda y, v: height(y, v, "nested")[0], argnums=(0, 1)))(x, u)
    for a, b in zip(nested, g):  # blocks of √n_sub checkpointed sub-steps: the same gradient
        assert float(a) == pytest.approx(float(b), rel=1e-12)
