"""Ensembles: B members in one vmapped chunk equal B runs one by one; a failing member is
named and dropped while the others go on; an overflow in one member grows the buffers of all;
a gas ensemble's series hold each member's inlet velocity; the member axis sharded over two
devices gives the same members (a subprocess with two XLA host devices; marked slow)."""

import dataclasses
import os
import subprocess
import sys
import textwrap

import h5py
import jax
import numpy as np
import pytest

import jaxbed
from jaxbed import driver, ensemble
from jaxbed.state import Materials
from jaxbed.guard import SimulationError
from jaxbed.scenes import load_scene

DT = 2e-7  # s
MODULI = [3.162e6, 1e7]


def _bed(fallen: bool = True):
    """60 particles settling (no gas); `fallen`: two thousand steps in, some in contact."""
    scene = load_scene("settle")
    scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles, count=60))
    model, state = jaxbed.build(scene)
    if not fallen:
        return model, state
    return model, jaxbed.run(model, state, n_steps=2000, chunk_steps=1000, dt=DT,
                             progress=False).state


@pytest.fixture(scope="module")
def bed():
    return _bed()


def _alone(model, state, modulus, n_steps):
    material = dataclasses.replace(model.materials.particle, youngs_modulus=modulus)
    return jaxbed.run(model, state, n_steps=n_steps, chunk_steps=500, dt=DT, progress=False,
                      materials=Materials(material))


def test_members_equal_their_runs_alone(bed, tmp_path):
    model, state = bed
    materials = Materials(ensemble.sweep(model.materials.particle, youngs_modulus=MODULI))
    own = [driver.Series() for _ in MODULI]  # each member's observers, as a run alone has them
    result = ensemble.run_ensemble(model, state, materials, n_steps=1000, chunk_steps=500, dt=DT,
                                   observers=[[series] for series in own])
    assert result.members == (0, 1) and not result.failures
    assert result.series["time"].shape == (2, 2)
    for b, modulus in enumerate(MODULI):
        alone = _alone(model, state, modulus, 1000)
        seen = own[b].arrays()
        for name in ("time", "step", "contacts", "wall_contacts"):
            np.testing.assert_array_equal(seen[name], alone.series[name])
        np.testing.assert_allclose(seen["kinetic_energy"], alone.series["kinetic_energy"],
                                   rtol=1e-9)
        mine = ensemble.member(result.state, b).particles.bodies
        np.testing.assert_allclose(np.asarray(mine.position),
                                   np.asarray(alone.state.particles.bodies.position),
                                   rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.asarray(mine.velocity),
                                   np.asarray(alone.state.particles.bodies.velocity),
                                   rtol=1e-9, atol=1e-12)
        assert result.series["contacts"][-1, b] == alone.series["contacts"][-1]
    # the members differ: E matters
    a, b = (np.asarray(ensemble.member(result.state, k).particles.bodies.velocity) for k in (0, 1))
    assert np.max(np.abs(a - b)) > 1e-6
    path = ensemble.save(tmp_path / "ensemble.h5", result, {"scene": "demo"})
    with h5py.File(path) as f:
        assert f["series/time"].shape == (2, 2)
        assert f.attrs["scene"] == "demo"


def test_a_failing_member_is_named_and_the_others_go_on(bed):
    model, state = bed
    b = state.particles.bodies
    thrown = b.velocity.at[:, 2].add(50.0)  # every particle up at 50 m/s: out through the top
    states = ensemble.stack([state, state._replace(particles=state.particles._replace(
        bodies=b._replace(velocity=thrown)))])
    materials = Materials(ensemble.sweep(model.materials.particle, youngs_modulus=MODULI))
    result = ensemble.run_ensemble(model, states, materials, n_steps=1000, chunk_steps=500, dt=DT)
    assert result.members == (0,)
    assert isinstance(result.failures[1], SimulationError)
    assert np.isnan(result.series["kinetic_energy"][-1, 1])
    alone = _alone(model, state, MODULI[0], 1000)
    np.testing.assert_allclose(np.asarray(result.state.particles.bodies.position[0]),
                               np.asarray(alone.state.particles.bodies.position), atol=1e-15)


def test_an_overflow_in_one_member_grows_the_buffers_of_all():
    """Buffers fitted to a loose bed at rest (`Model.compact`); one member is thrown at the floor
    and overflows its wall slots: the batch grows the buffers of both and reruns the chunk. The
    member at rest, which alone never grows them, counts the re-allocation, and each member
    still equals its run alone."""
    tight, still = _bed(fallen=False)
    tight, still = tight.compact(still)
    b = still.particles.bodies
    thrown = still._replace(particles=still.particles._replace(
        bodies=b._replace(velocity=b.velocity.at[:, 2].add(-0.5))))
    own = [driver.Series() for _ in MODULI]
    materials = Materials(ensemble.sweep(tight.materials.particle, youngs_modulus=MODULI))
    result = ensemble.run_ensemble(tight, ensemble.stack([still, thrown]), materials,
                                   n_steps=1000, chunk_steps=500, dt=DT,
                                   observers=[[series] for series in own])
    assert result.members == (0, 1) and result.model.capacities.walls > tight.capacities.walls
    for k, start in enumerate((still, thrown)):
        alone = _alone(tight, start, MODULI[k], 1000)
        assert alone.series["reallocations"][-1] == k  # alone, only the thrown member grows them
        np.testing.assert_array_equal(own[k].arrays()["reallocations"], [1, 1])
        np.testing.assert_allclose(
            np.asarray(ensemble.member(result.state, k).particles.bodies.position),
            np.asarray(alone.state.particles.bodies.position), rtol=0, atol=1e-15)


def test_an_observer_that_returns_true_stops_the_batch(bed):
    """As in `jaxbed.run`, an observer returning True stops the run after that chunk: here one
    member's, after the first of four chunks; both members stop there."""
    model, state = bed
    materials = Materials(ensemble.sweep(model.materials.particle, youngs_modulus=MODULI))
    seen = [driver.Series() for _ in MODULI]
    stop_at_once = [lambda *_: True]
    result = ensemble.run_ensemble(model, state, materials, n_steps=400, chunk_steps=100, dt=DT,
                                   observers=[[seen[0]], [seen[1], *stop_at_once]])
    assert result.series["time"].shape == (1, 2) and result.members == (0, 1)
    assert all(len(s.arrays()["time"]) == 1 for s in seen)


SHARDED = textwrap.dedent("""
    import os, sys
    flags = os.environ.get("XLA_FLAGS", "")  # the suite's, and two devices
    os.environ["XLA_FLAGS"] = flags + " --xla_force_host_platform_device_count=2"
    sys.path.insert(0, {tests!r})
    import jax, numpy as np
    from jaxbed import ensemble
    from test_ensemble import _sharded_against
    assert len(jax.devices()) == 2
    result = _sharded_against(jax.devices())
    assert result.members == (0, 1, 2) and not result.failures, result.members
    np.save({out!r}, np.asarray(result.state.particles.bodies.velocity))
    print("DEVICES", len(result.state.particles.bodies.velocity.sharding.device_set))
""")


def _sharded_against(devices):
    """A three-modulus ensemble from the bed before it falls, its members over `devices` (on
    two devices, padded to four by a copy of the first member)."""
    model, state = _bed(fallen=False)
    materials = Materials(ensemble.sweep(model.materials.particle,
                                         youngs_modulus=MODULI + [5e6]))
    return ensemble.run_ensemble(model, state, materials, n_steps=1000, chunk_steps=500, dt=DT,
                                 devices=devices)


@pytest.mark.slow  # ≈ 65 s here, mostly a second process compiling; CI shards in notebook 05
def test_the_member_axis_shards_over_two_devices(tmp_path):
    """A subprocess with two XLA host devices runs the ensemble sharded (three members, padded
    to four); this process, with one device, runs it batched: the members agree."""
    saved = tmp_path / "sharded.npy"
    code = SHARDED.format(tests=os.path.dirname(__file__), out=str(saved))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert out.returncode == 0, out.stderr[-2000:]
    devices = next(line for line in out.stdout.splitlines() if line.startswith("DEVICES"))
    assert devices.split()[1] == "2"  # the members really were on two devices
    batched = _sharded_against(jax.devices()[:1])
    assert len(batched.state.particles.bodies.velocity.sharding.device_set) == 1
    np.testing.assert_allclose(np.load(saved), np.asarray(batched.state.particles.bodies.velocity),
                               rtol=0, atol=1e-12)


def test_sweep_materials_batches_the_inlet_velocity_with_the_material_fields(bed):
    model, state = bed
    swept = ensemble.sweep_materials(model.materials, inlet_velocity=[0.01, 0.02],
                                     youngs_modulus=MODULI)
    assert swept.inlet_velocity.shape == (2,) and ensemble.size_of(swept) == 2
    np.testing.assert_array_equal(np.asarray(swept.particle.youngs_modulus), MODULI)
    inlet_only = ensemble.sweep_materials(model.materials, inlet_velocity=[0.01, 0.02, 0.03])
    assert ensemble.size_of(inlet_only) == 3
    assert float(inlet_only.particle.friction[2]) == model.materials.particle.friction
    with pytest.raises(ValueError, match="same number of values"):
        ensemble.sweep_materials(model.materials, inlet_velocity=[0.01], youngs_modulus=MODULI)
    with pytest.raises(ValueError, match="no gas"):  # this bed has none
        ensemble.run_ensemble(model, state, swept, n_steps=1, dt=DT)


def test_a_gas_ensemble_series_holds_what_each_member_was_blown_at():
    """With a gas, the series hold each member's inlet velocity, pressure drop and CG
    iterations, as its own observers' series do (docs/ensembles.md)."""
    scene = load_scene("demo")
    scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles, count=60))
    model, state = jaxbed.build(scene)
    materials = ensemble.sweep_materials(model.materials, inlet_velocity=[0.01, 0.02])
    own = [driver.Series() for _ in range(2)]
    result = ensemble.run_ensemble(model, state, materials, n_steps=1, chunk_steps=1,
                                   observers=[[series] for series in own])
    np.testing.assert_array_equal(result.series["inlet_velocity"], [[0.01, 0.02]])
    for b, series in enumerate(own):
        for name in ("inlet_velocity", "pressure_drop", "gas_iterations"):
            np.testing.assert_array_equal(result.series[name][:, b], series.arrays()[name])
