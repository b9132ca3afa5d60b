"""The coupled gas–particle driver (docs/model.md §8–§10): a fluidized bed carried by its gas, its
records (gas frames in the HDF5/XDMF, series), a bit-identical restart, and bad set-ups refused.

One bed is run once (module fixture) through `simulate.run_scene`, the path `jaxbed run` takes:
non-adhesive, frictionless soft spheres of Table 1 size in a column of 2 × COLUMN × 12 gas cells,
blown well above minimum fluidization. Frictionless particles against vertical walls leave the
gas and the floor as the only vertical supports.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed import coupled, io, neighbors, simulate
from jaxbed.driver import run
from jaxbed.state import Materials, check_inlet_velocity
from jaxbed.guard import GasSolverError
from jaxbed.config import DEMConfig
from jaxbed.model import build, load_state, make_state
from jaxbed.gas import GasConfig, Inlet
from jaxbed.materials import GRAVITY, Material
from jaxbed.scenes import scene_from_dict

CELL = 0.18e-3
U = 0.02  # m/s, ≈ 6 u_mf of these particles (Ergun, ε_mf ≈ 0.45)


def _fluidized(count: int, column: int, height: int, t_end: float, steps_per_period: int = 50):
    """`count` soft (E = 1e4 Pa), frictionless, non-adhesive spheres of Table 1 size in
    2 × `column` × `height` gas cells, blown at U for `t_end` s, N_c = `steps_per_period`."""
    return scene_from_dict({
        "name": "fluidized",
        "material": {"youngs_modulus": 1e4, "work_of_adhesion": 0.0},
        "particles": {"count": count},
        "box": {"lx": 2 * CELL, "ly": column * CELL, "lz": height * CELL},
        "contact": {"adhesion": "none", "friction": False},
        "dem": {"steps_per_period": steps_per_period},
        "run": {"t_end": t_end, "frame_interval": 2.5e-3},
        "gas": {"periodic_x": True, "inlet": {"velocity": U}},
    })


COLUMN = 2  # gas cells across y
T_END, T_AVERAGE = 0.12, 0.04  # s: ΔP is averaged over [T_AVERAGE, T_END]
# N_c = 20: ΔP carries the gas, not the contacts (−4.7 % of the weight against −4.8 % at
# N_c = 50, 2026-12-18) in 2.5× fewer steps (the module's bed 121 → 102 s here, the latter
# beside a study run); its engine compiled at LLVM level 1, as it runs more than it compiles
# (48 → 29 s, 2026-12-23)
SCENE = _fluidized(300, COLUMN, 12, T_END, steps_per_period=20)


@pytest.fixture(scope="module")
def bed(tmp_path_factory, optimised):
    out = tmp_path_factory.mktemp("fluidized")
    with optimised():
        h5, xdmf, checkpoint = simulate.run_scene(SCENE, out, progress=False)
    return dict(h5=h5, xdmf=xdmf, checkpoint=checkpoint, series=io.read_series(h5))


def _weight_per_area(state, gas: GasConfig):
    """Particle weight plus the gas column's (the §9 pressure includes ρ_f g z) per area (Pa)."""
    lx, ly, lz = gas.lengths
    return float(jnp.sum(state.bodies.mass)) * GRAVITY / (lx * ly) + gas.density * GRAVITY * lz


def _mean_pressure_drop_and_weight(scene, series, t_average):
    model, state = build(scene)
    late = series["time"] > t_average
    return series["pressure_drop"][late].mean(), _weight_per_area(state.particles, model.gas)


def test_fluidized_bed_pressure_drop_equals_its_weight_per_area(bed):
    s = bed["series"]
    mean, weight = _mean_pressure_drop_and_weight(SCENE, s, T_AVERAGE)
    # Measured: −5.0 % for this bed (2026-12-18; −1.6 % in an earlier version of the contact
    # law); −4.6 to −5.8 % for other packings and a 2 × 4 column, with averages from
    # 0.03–0.1 s to 0.12–0.2 s (−7.0 % over 0.03–0.08 s): so small a bed slugs in so narrow
    # a column (ΔP swings ±1 Pa over ≈ 0.05 s), ≈ 2 % of its weight rests on the floor while a slug
    # collapses (contact forces sampled each chunk), and with 3 diameters a cell ΔP and the gas
    # force on the particles differ by 1–3 % at an instant. The 3 % of a fluidized bed holds for
    # a deeper, wider one (the slow test below); this one is held to 7 %.
    assert mean == pytest.approx(weight, rel=0.07)
    # the bed is lifted by its gas: before that, while it falls onto the inlet, ΔP is below
    assert s["pressure_drop"][0] < 0.8 * weight
    np.testing.assert_allclose(s["inlet_velocity"], U, rtol=1e-12)
    assert np.all(s["gas_iterations"] > 0)


@pytest.mark.slow
def test_a_deeper_wider_fluidized_bed_carries_its_weight_within_3_percent(tmp_path):
    """3600 particles in 2 × 8 × 28 cells (a bed ≈ 7 cells deep when packed), 0.2 s: the
    time-averaged ΔP over [0.05, 0.2] s is the weight per area (measured −1.7 %; ≈ 2.5 min)."""
    scene = _fluidized(3600, 8, 28, 0.2)
    h5 = simulate.run_scene(scene, tmp_path, progress=False)[0]
    mean, weight = _mean_pressure_drop_and_weight(scene, io.read_series(h5), 0.05)
    assert mean == pytest.approx(weight, rel=0.03)


def test_gas_frames_sit_beside_the_particles_in_the_record(bed):
    last = io.read_frame(bed["h5"], -1)
    shape = SCENE.gas.shape
    grid = last["grid"]
    assert grid["gas_fraction"].shape == shape and grid["pressure"].shape == shape
    assert grid["gas_velocity"].shape == shape + (3,)
    eps = grid["gas_fraction"]
    assert np.all((eps > 0) & (eps <= 1))
    # the gas fraction holds the particle volume: Σ (1 − ε) V_cell = Σ V_p (no cell clipped)
    solid = np.sum(1.0 - eps) * CELL**3
    volume = np.sum(4.0 / 3.0 * math.pi * last["radius"] ** 3)
    assert solid == pytest.approx(volume, rel=1e-9)
    text = bed["xdmf"].read_text()
    assert 'Name="gas"' in text and "gas_fraction" in text and "3DCoRectMesh" in text


def _restarted(bed, gas=None):
    """(model, state) of the bed's final checkpoint, its gas config `gas` (default the scene's)."""
    gas = gas or SCENE.gas
    state = load_state(bed["checkpoint"])
    p = state.particles  # the buffers of its arrays
    model, _ = make_state(SCENE.dem, SCENE.material, p.bodies.position, p.bodies.radius,
                          gas=gas, capacities=neighbors.capacities_of(p.neighbors))
    return model, state


def test_a_coupled_run_restarts_bit_identically(bed):
    model, state = _restarted(bed)
    np.testing.assert_array_equal(np.asarray(state.gas.eps),
                                  io.read_frame(bed["h5"], -1)["grid"]["gas_fraction"])
    options = dict(chunk_steps=2, progress=False)
    straight = run(model, state, n_steps=4, **options)
    half = run(model, state, n_steps=2, **options)
    resumed = run(half.model, half.state, n_steps=2, **options)
    for a, b in zip(jax.tree_util.tree_leaves(straight.state),
                    jax.tree_util.tree_leaves(resumed.state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(straight.state.gas.time) == pytest.approx(float(state.gas.time)
                                                           + 4 * model.gas.dt)


def test_a_failing_coupled_step_is_located_at_its_particle_sub_step(bed):
    """The top particle thrown at the lid, to reach it half-way through a chunk's second gas
    step and go too deep into these soft walls within the third: the replay of the chunk's
    coupled steps (`Engine.coupled_probe`, the stages in `coupled.make_stages`' order) passes
    the first and names the particle, the wall and a sub-step after it."""
    from jaxbed.guard import StabilityError

    model, state = _restarted(bed)
    n_sub = coupled.sub_steps(model.gas, float(state.particles.dt))
    b = state.particles.bodies
    top = int(jnp.argmax(b.position[:, 2]))
    speed = (SCENE.dem.box[2] - float(b.position[top, 2])) / (1.5 * model.gas.dt)
    thrown = state._replace(particles=state.particles._replace(
        bodies=b._replace(velocity=b.velocity.at[top].set(jnp.array([0.0, 0.0, speed])))))
    start = int(thrown.particles.step)
    with pytest.raises(StabilityError, match=f"particle {top} and wall 3: the particles "
                                             "interpenetrate") as caught:
        run(model, thrown, n_steps=3, chunk_steps=3, progress=False)
    step = int(str(caught.value).split("step ")[1].split()[0])
    assert start + n_sub < step <= start + 3 * n_sub


def test_bad_coupled_set_ups_are_refused_and_a_failing_gas_solve_stops_the_run(bed):
    model, state = _restarted(bed)
    with pytest.raises(ValueError, match="must be the same"):
        _restarted(bed, dataclasses.replace(model.gas, shape=(2, COLUMN, 13)))
    with pytest.raises(ValueError, match="must divide the gas step"):
        run(model, state, n_steps=1, dt=3e-6, progress=False)
    starved, _ = _restarted(bed, dataclasses.replace(model.gas, max_iterations=2))  # CG: ≈ 30
    with pytest.raises(GasSolverError, match=r"missed its tolerance.*max_iterations = 2"):
        run(starved, state, n_steps=1, progress=False)
    with pytest.raises(ValueError, match="has a gas exactly when its model has one"):
        run(dataclasses.replace(model, gas=None), state, n_steps=1, progress=False)


def test_the_gas_of_a_coupled_model_falls_with_its_particles():
    """A bed on the Moon made in Python: DEMConfig.gravity = 1.62 m/s², and a GasConfig, which
    has no gravity of its own. Its gas starts hydrostatic, P = ρ_f 1.62 (Lz − z), and a gas
    step with no inflow past particles at rest keeps it there (under 9.81 m/s² it would not)."""
    moon = 1.62
    gas = GasConfig(shape=(2, 2, 6), periodic_x=True, inlet=Inlet(velocity=0.0))
    config = DEMConfig(box=gas.lengths, gravity=moon)
    sites = (np.arange(2) + 0.5) * CELL
    position = np.stack(np.meshgrid(sites, sites, sites, indexing="ij"), -1).reshape(-1, 3)
    model, state = make_state(config, Material(), position, np.full(len(position), 30e-6),
                              gas=gas)
    z = (np.arange(gas.shape[2]) + 0.5) * CELL
    hydrostatic = np.broadcast_to(gas.density * moon * (gas.lengths[2] - z), gas.shape)
    np.testing.assert_allclose(state.gas.pressure, hydrostatic, rtol=1e-12)
    stepped, _, info = model.engine.gas_update(state.gas, state.particles.bodies)
    assert bool(info.converged)
    np.testing.assert_allclose(stepped.pressure, hydrostatic, rtol=1e-9)


def test_the_scan_form_of_a_coupled_step_is_the_driven_one(bed):
    """`coupled.make_coupled_step` (one gas step and its sub-steps in a lax.scan: the jit/grad
    form) advances a bed as the driver's chunk does, to rounding (the driver compiles with
    `engine.CPU_COMPILER_OPTIONS`) — both blown at a dynamic inlet velocity 1.5 U in place of
    the scene's U (`Materials.inlet_velocity`, which the series reports)."""
    model, state = _restarted(bed)
    gas = model.gas
    n_sub = coupled.sub_steps(gas, float(state.particles.dt))
    particles = state.particles._replace(dt=jnp.asarray(gas.dt / n_sub))
    faster = Materials(SCENE.material, None, 1.5 * U)
    driven = run(model, state, n_steps=1, dt=gas.dt / n_sub, progress=False, materials=faster)
    assert driven.series["inlet_velocity"][-1] == pytest.approx(1.5 * U, rel=1e-15)
    step = jax.jit(coupled.make_coupled_step(model.config, gas, model.fns, n_sub))
    scanned, scanned_gas, info = step(particles, state.gas, SCENE.material, None, 1.5 * U)
    assert bool(info.converged)
    np.testing.assert_allclose(np.asarray(scanned.bodies.position),
                               np.asarray(driven.state.particles.bodies.position), rtol=0,
                               atol=1e-15)
    np.testing.assert_allclose(np.asarray(scanned.bodies.velocity),
                               np.asarray(driven.state.particles.bodies.velocity), rtol=1e-9,
                               atol=1e-15)
    np.testing.assert_allclose(np.asarray(scanned_gas.pressure),
                               np.asarray(driven.state.gas.pressure), rtol=1e-12, atol=0)
    np.testing.assert_allclose(np.asarray(scanned_gas.velocity.z[:, :, 0]),
                               1.5 * U / np.asarray(scanned_gas.eps[:, :, 0]), rtol=1e-12)
    with pytest.raises(ValueError, match="no gas"):
        check_inlet_velocity(None, faster.inlet_velocity)
    with pytest.raises(ValueError, match="finite and >= 0"):
        run(model, state, n_steps=1, progress=False, materials=faster._replace(inlet_velocity=-U))
