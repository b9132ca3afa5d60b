"""Runs prepared from scenes, above the driver: settling a bed, and a scene run end to end —
built, run (coupled to its gas when the scene has one), recorded (HDF5 + XDMF) and its final
state checkpointed for reuse (docs/model.md §1, §7, §9, §10)."""

from __future__ import annotations

import math
from pathlib import Path

from jaxbed import io
from jaxbed.model import Model, build, save_state
from jaxbed.driver import run
from jaxbed.scenes import Scene


def settle(model: Model, state, *, duration: float, kinetic_energy_per_particle: float = 0.0,
           **run_options) -> tuple[Model, object]:
    """Let the particles fall and come to rest under gravity for up to `duration` (s), stopping
    early once they touch (contacts + wall contacts >= N) and the mean kinetic energy per
    particle is below `kinetic_energy_per_particle` (J). Returns (model, state) with the bed's
    buffers compacted to its occupancy (`Model.compact`)."""
    if model.config.gravity <= 0:
        raise ValueError("settle: the model's gravity must be > 0")
    n = state.particles.bodies.position.shape[0]

    def at_rest(_model, _state, stats):
        return (stats.kinetic_energy < kinetic_energy_per_particle * n
                and stats.contacts + stats.wall_contacts >= n)

    result = run(model, state, t_end=state.time + duration, observers=(at_rest,), **run_options)
    return result.model.compact(result.state)


def run_scene(scene: Scene, out_dir, t_end: float | None = None,
              progress: bool = True) -> list[Path]:
    """Run `scene` for `t_end` (default: the scene's) and write `out_dir/<name>.h5` (frames about
    every `run.frame_interval` and the `series` group), `<name>.xdmf` and `<name>_final.h5`, a
    checkpoint of the final state (`jaxbed.model.load_state`). Returns those paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    model, state = build(scene)
    interval = model.gas.dt if model.gas is not None else float(state.particles.dt)
    chunk_steps = max(1, math.ceil(scene.run.frame_interval / interval - 1e-9))
    h5_path = out_dir / f"{scene.name}.h5"
    with io.Recorder(h5_path, scene.name, {"config": scene.as_dict()}) as recorder:
        result = run(model, state, t_end=t_end or scene.run.t_end, dt=scene.run.dt,
                     chunk_steps=chunk_steps, recorder=recorder,
                     record_contacts=scene.run.record_contacts, progress=progress)
    checkpoint = save_state(out_dir / f"{scene.name}_final.h5", result.model, result.state,
                            {"scene": scene.name})
    return [h5_path, recorder.xdmf_path, checkpoint]
