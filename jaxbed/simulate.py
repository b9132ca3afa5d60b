"""A scene, run end to end: particles drawn and packed, the bed run — coupled to its gas when the
scene has one — and recorded (HDF5 + XDMF), the final state checkpointed for reuse
(docs/model.md §1, §7, §9, §10)."""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp

from jaxbed import dem, io, neighbors, particles, run
from jaxbed.gas import GasConfig, GasState, Inlet, grid
from jaxbed.materials import GRAVITY
from jaxbed.scenes import Scene


def dem_config(scene: Scene) -> dem.DEMConfig:
    """The engine's static configuration of `scene`."""
    options = {} if scene.run.steps_per_period is None else {
        "steps_per_period": scene.run.steps_per_period}
    return dem.DEMConfig(box=(scene.box.lx, scene.box.ly, scene.box.lz),
                         model=scene.contact_model(), walls=scene.physics.walls,
                         gravity=GRAVITY if scene.physics.gravity else 0.0,
                         skin=scene.run.skin, list_skin=scene.run.list_skin, **options)


def gas_config(scene: Scene) -> GasConfig:
    """The gas phase of `scene` (§9): cells tiling its box, its inlet (uniform, ramped or jet)."""
    g, b = scene.gas, scene.box
    shape = tuple(int(round(length / g.cell_size)) for length in (b.lx, b.ly, b.lz))
    inlet = {"velocity": g.inlet_velocity}
    if g.ramp_time > 0:
        inlet.update(ramp_times=(0.0, g.ramp_time), ramp_velocities=(0.0, g.inlet_velocity))
    if g.jet_velocity > 0:
        inlet.update(jet_velocity=g.jet_velocity, jet_width=g.jet_width)
    return GasConfig(shape=shape, cell_size=g.cell_size, density=g.density,
                     viscosity=g.viscosity, dt=g.dt, inlet=Inlet(**inlet),
                     gravity=(0.0, 0.0, -GRAVITY if scene.physics.gravity else 0.0),
                     periodic_x=g.periodic_x)


def initial_state(scene: Scene, config: dem.DEMConfig) -> dem.ParticleState:
    """Diameters from the scene's truncated Gaussian, loosely packed from the floor, at rest."""
    p = scene.particles
    size_key, pack_key = jax.random.split(jax.random.PRNGKey(scene.run.seed))
    diameter = particles.truncated_gaussian_diameters(
        size_key, p.count, p.mean_diameter, p.sd_diameter, (p.min_diameter, p.max_diameter))
    radius = 0.5 * diameter
    position = particles.lattice_packing(pack_key, radius, config.box)
    return particles.make_state(config, scene.material, position, radius, dt=scene.run.dt)


def run_scene(scene: Scene, out_dir, t_end: float | None = None, progress: bool = True) -> list[Path]:
    """Run `scene` for `t_end` (default: the scene's) and write `out_dir/<name>.h5` (frames about
    every `run.frame_interval` and the `series` group), `<name>.xdmf` and `<name>_final.h5`, a
    checkpoint of the final particle state (read it back with `load_state`); a scene with gas
    also writes `<name>_gas_final.h5` (`load_gas_state`). Returns those paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config = dem_config(scene)
    state = initial_state(scene, config)
    gas = gas_config(scene) if scene.physics.gas else None
    interval = gas.dt if gas is not None else float(state.dt)
    chunk_steps = max(1, math.ceil(scene.run.frame_interval / interval - 1e-9))
    h5_path = out_dir / f"{scene.name}.h5"
    with io.Recorder(h5_path, scene.name, {"config": scene.as_dict()}) as recorder:
        result = run.run(config, state, scene.material, t_end=t_end or scene.run.t_end,
                         dt=scene.run.dt, chunk_steps=chunk_steps, recorder=recorder,
                         progress=progress, gas=gas)
    final = result.state
    capacities = neighbors.spec_of(dem.neighbor_spec(config, final.bodies.radius, scene.material),
                                   final.neighbors).capacities
    written = [h5_path, recorder.xdmf_path, io.save_checkpoint(
        out_dir / f"{scene.name}_final.h5", final,
        {"scene": scene.name, "particles": int(final.bodies.radius.shape[0]),
         "capacities": [int(c) for c in capacities]})]
    if gas is not None:
        written.append(io.save_checkpoint(out_dir / f"{scene.name}_gas_final.h5",
                                          result.gas_state, {"scene": scene.name}))
    return written


def load_state(path) -> dem.ParticleState:
    """The particle state saved by `run_scene` (e.g. a settled bed to start other runs from)."""
    meta = io.read_metadata(path)
    like = particles.state_like(meta["particles"], neighbors.Capacities(*meta["capacities"]))
    return io.load_checkpoint(path, like)[0]


def load_gas_state(path, gas: GasConfig) -> GasState:
    """The gas state saved by `run_scene` for a scene whose gas is `gas` (`gas_config`)."""
    cells = jnp.zeros(gas.shape)
    like = GasState(grid.zeros_faces(gas), cells, cells, jnp.zeros(()))
    return io.load_checkpoint(path, like)[0]
