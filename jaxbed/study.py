"""Parameter studies (docs/studies.md): a study file names a base scene, an optional settling
of its bed without gas that every member branches from, the values to vary (a grid over any
scene value, as `jaxbed run --set` names them) and the duration. `run_study` runs every
member, each checkpointed after every chunk, and a rerun resumes where it stopped;
`jaxbed.study_report` reads the records into tables and figures."""

from __future__ import annotations

import dataclasses
import itertools
import json
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from jaxbed.materials import Material
from jaxbed.scenes import (Scene, SceneError, load_scene, scene_from_dict, upgraded,
                           with_settings)

_KEYS = ("name", "description", "scene", "settle", "t_end", "average_from", "sample_height", "set",
         "vary")
SETTLED = "settled.h5"  # the bed every member branches from, in the study's folder
AT_REST = 1e-16  # J per particle: the settling stops below this mean kinetic energy
_NOT_VARIED_AFTER_SETTLING = ("particles", "box", "initial", "run.seed")


@dataclasses.dataclass(frozen=True)
class Member:
    """One run of a study: its name (`<study>-<k>`), the values it sets and its scene."""

    name: str
    settings: dict
    scene: Scene


@dataclasses.dataclass(frozen=True)
class Study:
    """A validated study: `scene` is the base scene with the study's fixed `set` values;
    `vary` maps scene keys to the values to combine; `settle` (s) is the settling without gas
    before the members start, or None to start from the scene's own initial bed;
    `sample_height` (m), where the report samples the bubbles' rise velocity (Fig. 14)."""

    name: str
    description: str
    scene: Scene
    vary: dict
    t_end: float
    average_from: float
    settle: float | None = None
    sample_height: float | None = None

    def __post_init__(self):
        if not 0 <= self.average_from < self.t_end:
            raise SceneError(f"study {self.name}: average_from = {self.average_from} must lie in "
                             f"[0, t_end = {self.t_end}) s")
        if self.settle is not None and not self.settle > 0:
            raise SceneError(f"study {self.name}: settle = {self.settle} must be > 0 s")
        if self.sample_height is not None and not 0 < self.sample_height < self.scene.dem.box[2]:
            raise SceneError(f"study {self.name}: sample_height = {self.sample_height} must lie "
                             f"inside the box (0, {self.scene.dem.box[2]}) m")
        for key, values in self.vary.items():
            if not isinstance(values, list) or not values:
                raise SceneError(f"study {self.name}: vary.{key} must be a non-empty array")
            if self.settle is not None and key.startswith(_NOT_VARIED_AFTER_SETTLING):
                raise SceneError(f"study {self.name}: vary.{key}: the members branch from one "
                                 "settled bed, so its particles, box and seed are the study's")
        self.members()  # every member a valid scene

    def members(self, settled: str | Path | None = None) -> list[Member]:
        """Every combination of the varied values, in the order of the file (the last key
        varying fastest); with `settled`, each member branches from that checkpoint."""
        keys = list(self.vary)
        out = []
        for k, values in enumerate(itertools.product(*(self.vary[key] for key in keys))):
            settings = dict(zip(keys, values))
            name = f"{self.name}-{k:02d}"
            fixed = {"name": name, "run.t_end": self.t_end}
            if settled is not None:
                fixed["initial"] = str(Path(settled).resolve())
            out.append(Member(name, settings, with_settings(self.scene, {**settings, **fixed},
                                                            f"study {self.name}, member {name}")))
        return out

    def settling_scene(self) -> Scene:
        """The base scene without its gas, run for `settle` seconds: the members' bed."""
        data = self.scene.as_dict()
        data.pop("gas", None)
        data["name"] = f"{self.name}-settle"
        data["run"].update(t_end=self.settle, frame_interval=self.settle)
        return scene_from_dict(data)

    def as_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "t_end": self.t_end,
                "average_from": self.average_from, "settle": self.settle,
                "sample_height": self.sample_height, "vary": self.vary,
                "scene": self.scene.as_dict()}


def list_studies() -> dict[str, str]:
    """Built-in study names and their descriptions."""
    return {name: load_study(name).description for name in sorted(_builtin_files())}


def _builtin_files() -> dict:
    folder = resources.files("jaxbed.studies")
    return {f.name[:-5]: f for f in folder.iterdir() if f.name.endswith(".toml")}


def load_study(name_or_path: str | Path) -> Study:
    """A built-in study by name, or a study TOML file by path; its `scene` is a built-in scene
    or a scene file (a path relative to the study file)."""
    path = Path(name_or_path)
    if not path.is_file():
        builtins = _builtin_files()
        if str(name_or_path) not in builtins:
            raise SceneError(f"unknown study {str(name_or_path)!r}: no such file, and not a "
                             f"built-in ({', '.join(sorted(builtins))})")
        path = Path(str(builtins[str(name_or_path)]))
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise SceneError(f"{path}: cannot read the study: {err}") from None
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise SceneError(f"{path}: unknown key {unknown[0]!r}; a study allows: {', '.join(_KEYS)}")
    if "scene" not in data:
        raise SceneError(f"{path}: missing key 'scene' (a built-in scene or a scene file)")
    local = path.parent / data["scene"]
    scene = load_scene(local if local.is_file() else data["scene"])
    scene = with_settings(scene, data.get("set", {}), f"{path}: set")
    t_end = float(data.get("t_end", scene.run.t_end))
    return Study(name=data.get("name", path.stem), description=data.get("description", ""),
                 scene=scene, vary=data.get("vary", {}), t_end=t_end,
                 average_from=float(data.get("average_from", 0.0)),
                 settle=_optional(data, "settle"), sample_height=_optional(data, "sample_height"))


def _optional(data: dict, key: str) -> float | None:
    return None if data.get(key) is None else float(data[key])


def run_study(study: Study, out_dir: str | Path, progress: bool = True,
              members: Sequence[int | str] | None = None, batched: bool = False,
              restarts: str | Path | None = None) -> list[Path]:
    """Run every member of `study` into `out_dir/<member>/` (`simulate.run_scene`, a checkpoint
    after every chunk); members already finished are kept, an interrupted one resumes from
    its newest checkpoint, so a rerun loses at most one chunk. `members` (indices or names)
    runs only those, in the study's order — the cheap ones first, or a share of a study per
    machine. `batched`: members not yet started whose scenes differ only in the particle
    material run together as one ensemble (`_run_batch`). `restarts`: a folder of compact
    restarts (`write_restarts`; `jaxbed.restart`): the settled bed and each member go on from
    `restarts/<study>/` where their restart there is later than what `out_dir` holds (a
    fresh clone's empty folder, say). Returns the records of the members run."""
    from jaxbed.simulate import run_scene, settled_bed

    chosen = set(member_names(study, members))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_plan(study, out_dir)
    packed = None if restarts is None else Path(restarts) / study.name
    settled = None
    if study.settle is not None:
        if packed is not None:
            _unpack_settled(study, packed, out_dir / SETTLED)
        settled = settled_bed(study.settling_scene(), out_dir / SETTLED, AT_REST, progress)
    todo = [m for m in study.members(settled) if m.name in chosen]
    waiting = [m for m in todo if not _finished(out_dir, m)]
    if batched:
        for group in _batches([m for m in waiting if not _started(out_dir, m, packed)]):
            if len(group) > 1:
                _run_batch(group, out_dir, progress)
    for member in waiting:
        if not _finished(out_dir, member):  # a batch above may have run it
            resume = _started(out_dir, member, packed)
            run_scene(member.scene, out_dir / member.name, progress=progress, resume=resume,
                      overwrite=not resume, checkpoint_seconds=None, checkpoint_chunks=1,
                      restarts=packed)
    return [m.scene.record_path(out_dir / m.name) for m in todo]


def write_restarts(out_dir: str | Path, folder: str | Path) -> list[Path]:
    """The compact restarts of the study in `out_dir` (`jaxbed.restart`), written to
    `folder/<study>/`: its settled bed while members remain to run, and each unfinished
    member's newest checkpoint with its fields so far; the restarts of finished members (and
    of the settled bed once all are) are removed from there. Returns the restarts written."""
    from jaxbed import io, restart
    from jaxbed.model import load_state
    from jaxbed.simulate import write_restart

    out_dir = Path(out_dir)
    plan = read_plan(out_dir)
    to = Path(folder) / plan["name"]
    names = [m["name"] for m in plan["members"]]
    unfinished = [n for n in names if not (out_dir / n / f"{n}_final.h5").exists()]
    for name in set(names) - set(unfinished):
        restart.path_of(to, name).unlink(missing_ok=True)
    written = []
    settled, settling = out_dir / SETTLED, _settling_name()
    if unfinished and settled.exists():
        meta = io.read_metadata(settled)
        written.append(restart.write(restart.path_of(to, Path(SETTLED).stem),
                                     load_state(settled), {"scene": meta["scene"],
                                                           "time": meta["time"]}))
    elif unfinished:  # still settling: the settling's newest checkpoint, if it has one
        path = write_restart(out_dir, settling, to)
        written += [path] if path is not None else []
    if settled.exists() or not unfinished:
        restart.path_of(to, settling).unlink(missing_ok=True)
    if not unfinished:
        restart.path_of(to, Path(SETTLED).stem).unlink(missing_ok=True)
    for name in unfinished:
        path = write_restart(out_dir / name, name, to)
        if path is not None:
            written.append(path)
    return written


def _settling_name() -> str:
    """The name of the settling's checkpoints (`simulate.settled_bed`)."""
    return f"{Path(SETTLED).stem}-settling"


def _unpack_settled(study: Study, packed: Path, path: Path) -> None:
    """`path`, the settled bed, from its restart in `packed` when it is not there yet; or, for
    a settling packed before its end, its checkpoint, where it is later than the folder's."""
    from jaxbed import restart
    from jaxbed.driver import Checkpoints, Counters
    from jaxbed.model import build, save_state

    if path.exists():
        return
    source = restart.path_of(packed, path.stem)
    if source.exists():
        bed = restart.read(source)
        model, state = build(study.settling_scene(), resume=bed)
        save_state(path, model, state, bed.meta)
        return
    source, name = restart.path_of(packed, _settling_name()), _settling_name()
    if not source.exists():
        return
    bed = restart.read(source)
    here = Checkpoints.latest(path.parent, name)
    if here is not None and here[0].time >= float(bed.meta["time"]):
        return
    model, state = build(study.settling_scene(), resume=bed)
    Checkpoints(path.parent, name, meta=bed.meta["plan"]).save(
        model, state, Counters(**bed.meta["counters"]))


def _finished(out_dir: Path, member: Member) -> bool:
    return (out_dir / member.name / f"{member.name}_final.h5").exists()


def _started(out_dir: Path, member: Member, packed: Path | None = None) -> bool:
    """A record and a checkpoint of `member` are there, or a restart in `packed`: it resumes
    (alone)."""
    from jaxbed import restart

    folder = out_dir / member.name
    return ((member.scene.record_path(folder).exists() and _has_checkpoint(folder, member.name))
            or (packed is not None and restart.path_of(packed, member.name).exists()))


def _batches(members: list[Member]) -> list[list[Member]]:
    """`members` grouped by their scenes but for the particle material (a dynamic parameter):
    each group can run as one ensemble."""
    groups: list[list[Member]] = []
    for member in members:
        key = _without_material(member.scene)
        for group in groups:
            if _without_material(group[0].scene) == key:
                group.append(member)
                break
        else:
            groups.append([member])
    return groups


def _without_material(scene: Scene) -> Scene:
    return dataclasses.replace(scene, name="member", description="", material=Material())


def _run_batch(group: list[Member], out_dir: Path, progress: bool) -> None:
    """The members of `group` (scenes equal but for the particle material), none started, as
    one ensemble (`ensemble.run_ensemble`, docs/ensembles.md: one Δt, the smallest of theirs),
    each into its own folder as `run_scene` writes it: its record and frames, a checkpoint
    after every chunk and its final state. SIGINT or SIGTERM stops the batch after the chunk
    under way (`driver.StopRequest`, `driver.Interrupted`); an interrupted batch resumes member
    by member (`run_scene`, each at its own Δt from its newest checkpoint). A member that fails
    raises its error once the others are saved."""
    import contextlib

    from jaxbed import driver, ensemble
    from jaxbed.model import build, save_state
    from jaxbed.simulate import new_record

    built = [build(m.scene) for m in group]
    # One set of buffers, the largest of each kind (each member's hold its bed and a packed
    # bed): a growth would rerun the chunk of every member and recompile the batched program.
    # The batch runs on the first member's plan; each member's own is in its checkpoints.
    model, states = built[0][0].fitted([state for _, state in built],
                                       [model.capacities for model, _ in built])
    materials = [own.materials for own, _ in built]  # each member's own
    with contextlib.ExitStack() as stack:
        stop = stack.enter_context(driver.StopRequest())
        observers = []
        for member, (own, _) in zip(group, built):
            folder = out_dir / member.name
            recorder = stack.enter_context(new_record(member.scene, folder))
            observers.append([
                driver.Frames(recorder, 1, own.plan.record_contacts),
                driver.Checkpoints(folder, member.name, every_chunks=1, every_seconds=None,
                                   recorder=recorder, meta=own.plan.as_meta(member.scene)),
                stop])
        result = ensemble.run_ensemble(model, ensemble.stack(states), ensemble.stack(materials),
                                       progress=progress, observers=observers)
    if stop.signal is not None:  # each member checkpointed after the chunk it stopped at
        raise driver.Interrupted(f"study members {[m.name for m in group]} stopped at t = "
                                 f"{float(result.state.particles.time[0]):.6g} s, checkpointed")
    for k, b in enumerate(result.members):
        name = group[b].name
        save_state(out_dir / name / f"{name}_final.h5", result.model,
                   ensemble.member(result.state, k),
                   {"scene": name, "batched_with": [m.name for m in group]})
    if result.failures:
        b, error = next(iter(result.failures.items()))
        error.add_note(f"study member {group[b].name} (run batched with the others of "
                       f"{[m.name for m in group]})")
        raise error


def member_names(study: Study, members: Sequence[int | str] | None) -> list[str]:
    """The names of the `members` (indices or names) of `study`, in the study's order; all of
    them for None."""
    names = [m.name for m in study.members()]
    if members is None:
        return names
    chosen = set()
    for member in members:
        name = names[member] if isinstance(member, int) and 0 <= member < len(names) else member
        if name not in names:
            raise SceneError(f"study {study.name} has no member {member!r}: its members are "
                             f"0 … {len(names) - 1}, {names[0]} … {names[-1]}")
        chosen.add(name)
    return [name for name in names if name in chosen]


def _has_checkpoint(folder: Path, name: str) -> bool:
    from jaxbed.driver import Checkpoints

    return bool(Checkpoints.paths(folder, name))


def write_plan(study: Study, out_dir: Path) -> None:
    """`out_dir/study.json`: the study and its members' settings; a folder holding another
    study's runs is refused, naming the first value that differs. A plan written before a
    key of `scenes.ADDED_LATER` existed is read with that key at the value the code then ran as."""
    plan = json.loads(json.dumps({**study.as_dict(), "members": [
        {"name": m.name, "settings": m.settings} for m in study.members()]}))
    path = out_dir / "study.json"
    if path.exists():
        differs = _first_difference(_upgraded(json.loads(path.read_text())), plan)
        if differs is not None:
            key, held, wanted = differs
            raise ValueError(f"{out_dir}: holds the runs of another study (or of this one with "
                             f"other values: {key} is {held!r} there, {wanted!r} here): use "
                             "another --out")
    path.write_text(json.dumps(plan, indent=1))


def _upgraded(plan: dict) -> dict:
    """`plan` with its scene `upgraded` (the keys added since, at the values its runs had)."""
    return {**plan, "scene": upgraded(plan["scene"])} if "scene" in plan else plan


def _first_difference(held, wanted, key: str = ""):
    """(dotted key, held value, wanted value) of the first difference, or None."""
    if isinstance(held, dict) and isinstance(wanted, dict):
        for k in list(held) + [k for k in wanted if k not in held]:
            found = _first_difference(held.get(k), wanted.get(k), f"{key}.{k}" if key else k)
            if found is not None:
                return found
        return None
    if isinstance(held, list) and isinstance(wanted, list) and len(held) == len(wanted):
        for i, (a, b) in enumerate(zip(held, wanted)):
            found = _first_difference(a, b, f"{key}[{i}]")
            if found is not None:
                return found
        return None
    return None if held == wanted else (key, held, wanted)


def read_plan(out_dir: str | Path) -> dict:
    """The plan `run_study` wrote into `out_dir` (the study and its members' settings), or, in a
    kept folder of exported fields without it, the plan its report holds (`report.json`'s
    "study", `jaxbed.report.study_report`)."""
    path, report = Path(out_dir) / "study.json", Path(out_dir) / "report.json"
    if path.is_file():
        return json.loads(path.read_text())
    if report.is_file() and "study" in (kept := json.loads(report.read_text())):
        return kept["study"]
    raise FileNotFoundError(f"{out_dir}: no study.json (not a folder of `jaxbed study run`)")
