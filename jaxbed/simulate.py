"""Runs prepared from scenes, above the driver: settling a bed, and a scene run end to end —
built, run (coupled to its gas when the scene has one), recorded (HDF5 + XDMF), checkpointed as
it goes and at its end, and resumable after a crash, or on another machine from a compact
restart (`jaxbed.restart`; docs/model.md §1, §7, §9, §10)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

from jaxbed import fields, io, restart
from jaxbed.driver import Checkpoints, Counters, Interrupted, StopRequest, run
from jaxbed.model import Model, Plan, Saved, build, save_state
from jaxbed.scenes import Scene, same_setup


def settle(model: Model, state, *, duration: float, kinetic_energy_per_particle: float = 0.0,
           observers: tuple = (), **run_options) -> tuple[Model, object]:
    """Let the particles fall and come to rest under gravity for up to `duration` (s), stopping
    early once they touch (contacts + wall contacts >= N) and the mean kinetic energy per
    particle is below `kinetic_energy_per_particle` (J); `observers` see every chunk as in
    `driver.run`. Returns (model, state) with the bed's buffers compacted to its occupancy
    (`Model.compact`)."""
    result = run(model, state, t_end=state.time + duration,
                 observers=(_at_rest(model, state, kinetic_energy_per_particle), *observers),
                 **run_options)
    return result.model.compact(result.state)


def _at_rest(model: Model, state, kinetic_energy_per_particle: float):
    """Observer: True once the particles touch (contacts + wall contacts >= N) with a mean
    kinetic energy below `kinetic_energy_per_particle` (J)."""
    if model.config.gravity <= 0:
        raise ValueError("settle: the model's gravity must be > 0")
    n = state.particles.bodies.position.shape[0]

    def at_rest(_model, _state, stats):
        return (stats.kinetic_energy < kinetic_energy_per_particle * n
                and stats.contacts + stats.wall_contacts >= n)

    return at_rest


def _stopped(stop: StopRequest, checkpoints: Checkpoints, result, what: str) -> None:
    """After a run: raise `Interrupted` if `stop` ended it, its checkpoint written."""
    if stop.signal is None:
        return
    path = checkpoints.save(result.model, result.state, result.counters)
    raise Interrupted(f"{what} stopped at t = {result.state.time:.6g} s; checkpoint {path}")


def settled_bed(scene: Scene, path, kinetic_energy_per_particle: float, progress: bool = True,
                checkpoint_seconds: float = 300.0) -> Path:
    """The checkpoint `path` of `scene`'s bed settled (`settle`, for up to its t_end), made once:
    a checkpoint already there of the same scene is kept, one of another is refused. While it
    settles, `<stem>-settling.checkpoint-*.h5` beside it every `checkpoint_seconds` of wall time
    let an interrupted settling resume where it stopped; they are removed at the end."""
    path = Path(path)
    if path.exists():
        if not same_setup(io.read_metadata(path).get("scene") or {}, scene):
            raise ValueError(f"{path}: a bed settled with another set-up; remove it or use "
                             "another folder")
        return path
    plan, name = scene.as_recorded(), f"{path.stem}-settling"
    latest = _latest_checkpoint(scene, path.parent, name)
    model, state = build(scene, resume=None if latest is None else Saved(latest[0]))
    counters = None if latest is None else latest[1]
    # a settling's own plan, whatever the scene's run: §7's Δt, chunks of 1000 steps
    model = dataclasses.replace(model, plan=Plan(t_end=max(scene.run.t_end, state.time)))
    checkpoints = Checkpoints(path.parent, name, every_seconds=checkpoint_seconds,
                              meta={"scene": plan})
    with StopRequest() as stop:
        at_rest = _at_rest(model, state, kinetic_energy_per_particle)
        result = run(model, state, progress=progress, counters=counters,
                     observers=(at_rest, checkpoints, stop))
        _stopped(stop, checkpoints, result, f"the settling of {path.name}")
    model, state = result.model.compact(result.state)
    saved = save_state(path, model, state, {"scene": plan, "time": state.time})  # atomic
    for partial in Checkpoints.paths(path.parent, name):
        partial.unlink()
    return saved


def run_scene(scene: Scene, out_dir, t_end: float | None = None, progress: bool = True, *,
              resume: bool = False, overwrite: bool = False,
              checkpoint_seconds: float | None = 300.0, checkpoint_chunks: int | None = None,
              observers: tuple = (), restarts=None) -> list[Path]:
    """Run `scene` for `t_end` (default: the scene's) and write `out_dir/<name>.h5` (frames about
    every `run.frame_interval` and the `series` group), `<name>.xdmf` (kept valid as frames are
    added) and `<name>_final.h5`, a checkpoint of the final state (`jaxbed.model.load_state`).
    Returns those paths. On the way, `<name>.checkpoint-*.h5` every `checkpoint_seconds` of wall
    time or `checkpoint_chunks` chunks (the last two kept); `resume` continues the run from the
    newest one, appending to its record, as if it had never stopped (a crash loses at most the
    chunks since). With `restarts` (a folder), `resume` goes on from
    `restarts/<name>.restart.npz` (`jaxbed.restart`) where that is later than the newest
    checkpoint or there is none: a new record from its time on, the measurement fields before
    it beside the record (`fields.earlier_path`), so `fields.record_fields` reads the whole run.
    `resume` without either starts the run from its beginning; `resume` with a `t_end` other
    than the run's extends it (a finished one too) or ends it sooner. An existing record is
    refused unless `resume` or `overwrite`. SIGINT or SIGTERM stop the run after the chunk
    under way (`driver.StopRequest`): its checkpoint is written, the record closed, and
    `driver.Interrupted` raised."""
    out_dir = Path(out_dir)
    if resume and overwrite:
        raise ValueError("run_scene: resume or overwrite, not both")
    model, state, counters, recorder = _start(scene, out_dir, t_end, progress, resume,
                                              overwrite, restarts)
    checkpoints = Checkpoints(out_dir, scene.name, every_chunks=checkpoint_chunks,
                              every_seconds=checkpoint_seconds, recorder=recorder,
                              meta=model.plan.as_meta(scene))
    with StopRequest() as stop, recorder:
        result = run(model, state, recorder=recorder, progress=progress, counters=counters,
                     observers=(checkpoints, *observers, stop))
        _stopped(stop, checkpoints, result, f"run {scene.name!r}")
        checkpoints.save(result.model, result.state, result.counters)  # to extend it later
    final = save_state(out_dir / f"{scene.name}_final.h5", result.model, result.state,
                       {"scene": scene.name, "driver": dataclasses.asdict(result.counters)})
    return [scene.record_path(out_dir), recorder.xdmf_path, final]


def _start(scene: Scene, out_dir: Path, t_end, progress: bool, resume: bool, overwrite: bool,
           restarts):
    """Where `run_scene` starts: (model, state, counters, recorder) of a compact restart later
    than the newest checkpoint, of that checkpoint, or of a new run (`build`); `t_end` other
    than the plan's extends the run or ends it sooner."""
    h5_path = scene.record_path(out_dir)
    latest = _latest_checkpoint(scene, out_dir, scene.name) if resume else None
    packed = _restart_after(scene, restarts, latest) if resume else None
    if packed is not None:
        recorder = new_record(scene, out_dir)
        model, state, counters = _from_restart(scene, packed, out_dir, t_end)
        _say(progress, f"{scene.name}: resumed at t = {state.time:.6g} s from the restart "
                       f"{restart.path_of(restarts, scene.name)}")
    elif latest is not None:
        state, counters, record, plan = latest
        model, state = build(scene, t_end, resume=Saved(state, plan))
        try:
            recorder = io.Recorder(h5_path, scene.name, resume=record)
        except OSError as err:  # truncated or overwritten
            raise OSError(f"{h5_path}: the record cannot be reopened to resume "
                          f"({str(err).splitlines()[0]}); --overwrite starts the run "
                          "again") from None
        _say(progress, f"{scene.name}: resumed at t = {state.time:.6g} s from its newest intact "
                       f"checkpoint in {out_dir}")
    else:
        if resume:
            _say(progress, f"{scene.name}: no checkpoint in {out_dir} to resume from: "
                           "starting the run from its beginning")
        elif h5_path.exists() and not overwrite:
            raise FileExistsError(f"{h5_path} exists: resume it or overwrite it")
        (model, state), counters = build(scene, t_end), None
        recorder = new_record(scene, out_dir)
    return model, state, counters, recorder


def _say(progress: bool, line: str) -> None:
    """One line on stderr, beside the progress bar (none without one)."""
    if progress:
        print(line, file=sys.stderr)


def new_record(scene: Scene, out_dir: Path) -> io.Recorder:
    """A fresh record of `scene` in `out_dir` (replacing one there, and the checkpoints and
    earlier fields of the run it held)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for stale in Checkpoints.paths(out_dir, scene.name):
        stale.unlink()
    fields.earlier_path(scene.record_path(out_dir)).unlink(missing_ok=True)
    return io.Recorder(scene.record_path(out_dir), scene.name, {"config": scene.as_dict()},
                       overwrite=True)


def _restart_after(scene: Scene, folder, latest) -> restart.Restart | None:
    """The restart of `scene`'s run in `folder`, if it is later than the checkpoint `latest`
    (`_latest_checkpoint`, or None)."""
    if folder is None or not restart.path_of(folder, scene.name).exists():
        return None
    packed = restart.read(restart.path_of(folder, scene.name))
    if latest is not None and float(packed.meta["time"]) <= latest[1].time:
        return None
    return packed


def _from_restart(scene: Scene, packed: restart.Restart, out_dir: Path, t_end):
    """The model (to `t_end` where given), state and counters of `packed`, a restart of
    `scene`'s run (its bed may have come from another folder: `initial` is not compared), and
    its earlier fields written beside the record."""
    if not same_setup(packed.meta["plan"]["scene"], scene, bed=False):
        raise ValueError(f"the restart of {scene.name!r} is of another set-up than scene "
                         f"{scene.name!r} (other values, or other --set): resume with the same, "
                         "or remove it")
    model, state = build(scene, t_end, resume=packed)
    if packed.fields:
        np.savez_compressed(fields.earlier_path(scene.record_path(out_dir)), **packed.fields)
    return model, state, Counters(**packed.meta["counters"])


def write_restart(out_dir, name: str, folder) -> Path | None:
    """The compact restart of run `name` (`jaxbed.restart`) from its newest checkpoint in
    `out_dir`, with the measurement fields of its record up to that checkpoint, written to
    `folder/<name>.restart.npz`; None without a checkpoint."""
    out_dir = Path(out_dir)
    latest = Checkpoints.latest(out_dir, name)
    if latest is None:
        return None
    state, counters, record, plan = latest
    h5_path = out_dir / f"{name}.h5"
    measured = {}
    if record is not None and min(record) > 0 and h5_path.exists():
        try:
            measured = fields.record_fields(h5_path, *record)
        except OSError as err:  # HDF5's lock: the run is writing its record
            raise OSError(f"{h5_path}: cannot be read while its run writes it "
                          f"({str(err).splitlines()[0]}); stop the run (Ctrl-C or SIGTERM: "
                          "it writes its checkpoint first), then pack") from None
    meta = {"name": name, "time": state.time, "plan": plan,
            "counters": dataclasses.asdict(counters)}
    return restart.write(restart.path_of(folder, name), state, meta, measured)


def _latest_checkpoint(scene: Scene, folder: Path, name: str):
    """The state, counters, record length and plan of run `name`'s newest checkpoint in
    `folder` (`Checkpoints.latest`), or None without one; a checkpoint of another set-up than
    `scene` is refused."""
    latest = Checkpoints.latest(folder, name)
    if latest is None:
        return None
    if not same_setup(latest[3].get("scene") or {}, scene):
        raise ValueError(f"{folder}: the checkpoint of {name!r} is of another set-up than scene "
                         f"{scene.name!r} (other values, or other --set): resume with the same, "
                         "or remove it")
    return latest


