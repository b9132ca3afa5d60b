"""Command line: `jaxbed run [SCENE] [--out DIR] [--t-end T] [--set KEY=VALUE] [--resume |
--overwrite]`, `jaxbed scenes`, `jaxbed study run STUDY --out DIR`, `jaxbed study report DIR`,
`jaxbed study export DIR --to DEST`, `jaxbed studies`, `jaxbed pack DIR [--to FOLDER]` and
`jaxbed --version`.

Arguments are checked before JAX is imported (a second, not ten); the library's errors — a bad
scene, an unstable or escaping run, a failing gas solve, a file in the way — reach the user as
one line saying what to change, with a non-zero exit code and no traceback (unless --debug).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxbed.restart import FOLDER as RESTARTS  # numpy only: no JAX import

EXIT_USAGE, EXIT_RUN, EXIT_INTERRUPTED = 2, 3, 130
SCENE_FORMAT = """\
A scene is a TOML file: name, description, initial (optional: a checkpoint to start from) and
the tables [material], [particles], [box], [contact], [dem], [run], [gas], [gas.inlet]; SI
units; every value not given is the library's default (the paper's Table 1). The documentation's
'Scenes' page (docs/scenes.md) lists every key with its unit and default; `jaxbed scenes`
lists the built-in scenes."""


def _positive(unit: str):
    """An argparse type: a number > 0 (in `unit`), refused in one line otherwise."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{text!r}: must be > 0 {unit}")
        return value

    return parse


_positive_time = _positive("s")


def _setting(text: str) -> tuple[list[str], str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: write KEY=VALUE, e.g. material.friction=0.1")
    return key.strip().split("."), value.strip()


def _command(commands, name: str, **options) -> argparse.ArgumentParser:
    """A subcommand's parser; it takes --debug too (after the subcommand's name)."""
    debug = argparse.ArgumentParser(add_help=False)
    debug.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks of errors")
    return commands.add_parser(name, parents=[debug], **options)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxbed", description="Differentiable CFD-DEM of gas-fluidized beds of adhesive powders.")
    parser.add_argument("--version", action="version", version=f"jaxbed {_version()}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run = _command(
        commands, "run", help="run a scene; write HDF5 + XDMF (ParaView) + PNG plots",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=SCENE_FORMAT,
        description="Run a scene and write DIR/<scene>.h5, DIR/<scene>.xdmf (open it in ParaView),"
                    " checkpoints and PNG plots of the run.")
    run.add_argument("scene", nargs="?", default="demo", metavar="SCENE",
                     help="a built-in scene name (see `jaxbed scenes`) or a scene TOML file "
                          "(default: demo)")
    run.add_argument("--out", type=Path, default=Path("out"), metavar="DIR",
                     help="output directory (default: out/)")
    run.add_argument("--t-end", type=_positive_time, default=None, metavar="T",
                     help="simulated time in s, overriding the scene's run.t_end")
    _settings_argument(run, "change a scene value, e.g. --set material.friction=0.1 --set "
                            "gas.inlet.velocity=0.03 (a TOML value; repeatable)")
    again = run.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the run recorded in DIR from its newest checkpoint")
    again.add_argument("--overwrite", action="store_true",
                       help="replace the record of an earlier run in DIR")
    run.add_argument("--checkpoint-every", type=_positive_time, default=300.0, metavar="S",
                     help="seconds of wall time between checkpoints (default: 300)")
    _restarts_argument(run, "with --resume, go on from FOLDER/<scene>.restart.npz where it is "
                            "later than DIR's newest checkpoint")
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    _command(commands, "scenes", help="list the built-in scenes, their size and cost here",
                        description="List the built-in scenes with their size, an estimate of "
                                    "their cost on this machine and their descriptions.")
    _study_parser(commands)
    pack = _command(
        commands, "pack", help="write the compact restarts of the runs in a folder (to commit them)",
        description="Write the compact restart (docs/outputs.md) of each run in DIR from its "
                    "newest checkpoint: for a study's folder, its settled bed and unfinished "
                    "members into FOLDER/<study>/ (the finished members' restarts removed); "
                    "else FOLDER/<run>.restart.npz of each run with a checkpoint.")
    pack.add_argument("out", type=Path, metavar="DIR",
                      help="a folder of `jaxbed run` or `jaxbed study run`")
    _restarts_argument(pack, "where to write them", flag="--to")
    _calibrate_parser(commands)
    return parser


def _calibrate_parser(commands) -> None:
    calibrate = _command(commands, "calibrate", help="calibrate contact parameters",
                         description="Contact parameters fitted by gradients (docs/model.md §4).")
    actions = calibrate.add_subparsers(dest="action", required=True, metavar="ACTION")
    soft = _command(
        actions, "soft", help="a softer material whose collisions match a scene's material",
        description="Fit, by gradients, the restitution, work of adhesion and friction of a "
                    "material at the Young's modulus --modulus so that its collisions (rebound, "
                    "tangential and contact-point velocity, over impact speeds from 1.2 to 100 "
                    "times the target's critical velocity at four angles from 0 to 1.2 rad) "
                    "match those of the "
                    "scene's material and contact law; print it as a scene's [material] table "
                    "beside the velocity-scale rule and the unscaled material "
                    "(docs/model.md §4 'Softer particles that collide like stiffer ones').")
    soft.add_argument("scene", nargs="?", default="wilson2016", metavar="SCENE",
                      help="the scene whose material is the target (default: wilson2016)")
    soft.add_argument("--modulus", type=_positive("Pa"), required=True, metavar="E",
                      help="the soft material's Young's modulus (Pa), below the target's")
    _settings_argument(soft, "change a scene value first, e.g. --set "
                             "material.youngs_modulus=3.162e8 --set contact.adhesion='jkr'")
    soft.add_argument("--cohesion-weight", type=float, default=0.0, metavar="W",
                      help="weight of the static pull-off force's mismatch in the fit "
                           "(default 0: collisions only)")
    soft.add_argument("--speeds", type=int, default=8, metavar="N",
                      help="log-spaced impact speeds from 1.2 to 100 v_c (default: 8)")
    soft.add_argument("--json", type=Path, default=None, metavar="FILE",
                      help="also write the result as JSON to FILE")


def _settings_argument(parser, help: str) -> None:
    """--set KEY=VALUE (repeatable), read into `settings` (`_scene`)."""
    parser.add_argument("--set", type=_setting, action="append", default=[], metavar="KEY=VALUE",
                        dest="settings", help=help)


def _restarts_argument(parser, what: str, flag: str = "--restarts") -> None:
    parser.add_argument(flag, type=Path, default=RESTARTS, metavar="FOLDER", dest="restarts",
                        help=f"the compact restarts' folder (default: {RESTARTS}, the "
                             f"repository's, from its root): {what}")


def _study_parser(commands) -> None:
    study = _command(commands, "study", help="run a parameter study, or report on one",
                                description="Parameter studies (docs/studies.md).")
    actions = study.add_subparsers(dest="action", required=True, metavar="ACTION")
    run = _command(actions, "run", help="run (or resume) every member of a study",
                             description="Run every member of STUDY into DIR/<member>/, each "
                                         "checkpointed after every chunk; rerun to resume.")
    run.add_argument("study", metavar="STUDY",
                     help="a built-in study name (see `jaxbed studies`) or a study TOML file")
    run.add_argument("--out", type=Path, required=True, metavar="DIR", help="the study's folder")
    run.add_argument("--members", type=_member_list, metavar="K,…",
                     help="run only these members (indices or names, comma-separated)")
    run.add_argument("--batched", action="store_true",
                     help="run the members that differ only in the particle material together, "
                          "as one ensemble (one Δt: the smallest of theirs)")
    run.add_argument("--report", action="store_true", help="write the report when all have run")
    _restarts_argument(run, "go on from FOLDER/<study>/ where its restarts are later than DIR's")
    report = _command(actions, "report", help="tables and figures of a study's folder",
                                description="Write DIR/report.json, DIR/summary.csv and PNG "
                                            "figures from the members recorded so far.")
    report.add_argument("out", type=Path, metavar="DIR", help="the folder of `jaxbed study run`")
    export = _command(actions, "export", help="a study's folder without its records",
                                description="Copy DIR/study.json and export every recorded "
                                            "member's fields (a few hundred kB each) into DEST, "
                                            "which `jaxbed study report DEST` reports.")
    export.add_argument("out", type=Path, metavar="DIR", help="the folder of `jaxbed study run`")
    export.add_argument("--to", type=Path, required=True, metavar="DEST",
                        help="the folder to export into")
    _command(commands, "studies", help="list the built-in studies and their cost here",
                        description="List the built-in studies, their members and cost.")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jaxbed")
    except PackageNotFoundError:
        return "unknown"


def _check_out(out: Path) -> None:
    """The output directory, checked before anything heavy is imported."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out}: is a file; name a directory")


def _scene(args):
    """The scene of the arguments, with its --set values (validated as the TOML loader does)."""
    import tomllib

    from jaxbed.scenes import load_scene, with_settings

    settings = {}
    for path, text in args.settings:
        try:
            settings[".".join(path)] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            settings[".".join(path)] = text  # a bare word: a string
    return with_settings(load_scene(args.scene), settings, "--set")


def summary(scene, t_end: float | None = None) -> str:
    """What a run of `scene` (to `t_end`, default its own) will do — its switches, the skins of
    its pair slots and of their candidates — and about how long it takes on this machine
    (`jaxbed.cost`)."""
    from jaxbed import cost
    from jaxbed.config import candidate_skin

    t_end = scene.run.t_end if t_end is None else t_end
    estimate = cost.estimate(scene, t_end)
    box = " × ".join(f"{x * 1e3:.3g}" for x in scene.dem.box)
    gas = "no gas" if scene.gas is None else (
        f"gas {' × '.join(map(str, scene.gas.shape))} cells of "
        f"{' × '.join(f'{h * 1e3:.3g}' for h in scene.gas.spacing)} mm, Δt_f = {scene.gas.dt:g} s")
    model = scene.dem.model
    wrapped = "".join(axis for axis, p in zip("xyz", scene.dem.periodic) if p)
    faces = (("walls on every face" if not wrapped else f"walls, {wrapped} periodic")
             if scene.dem.walls else "no walls")
    switches = ", ".join([f"{model.normal} law", f"adhesion {model.adhesion}",
                          "friction" if model.friction else "no friction", faces,
                          f"g = {scene.dem.gravity:g} m/s²",
                          f"skins {scene.dem.skin * 1e6:.3g} / "
                          f"{candidate_skin(scene.dem.skin, scene.dem.list_skin) * 1e6:.3g} µm"])
    return (f"{estimate.particles} particles"
            f"{' of ' + scene.initial if scene.initial else ''}, box {box} mm, {gas}; "
            f"{switches}; t_end = {t_end:g} s at Δt ≈ {estimate.dt:.3g} s (≈ "
            f"{estimate.steps:.3g} steps), about {cost.duration(estimate.seconds)} here")


def _run(args) -> int:
    _check_out(args.out)
    scene = _scene(args)
    record = scene.record_path(args.out)
    if record.exists() and not (args.resume or args.overwrite):
        raise FileExistsError(f"{record} exists: --resume to continue its run, --overwrite to "
                              "replace it, or another --out")
    return _run_scene_and_plots(scene, args)


def _run_scene_and_plots(scene, args) -> int:
    from jaxbed.simulate import run_scene  # the engine: imported only to run

    print(f"scene {scene.name}: {summary(scene, args.t_end)}", file=sys.stderr)
    written = [Path(p) for p in run_scene(scene, args.out, t_end=args.t_end, resume=args.resume,
                                          overwrite=args.overwrite,
                                          checkpoint_seconds=args.checkpoint_every,
                                          restarts=args.restarts)]
    if not args.no_plots:
        from jaxbed.plots import plot_run

        written += plot_run(written[0], args.out)
    for path in written:
        print(path)
    return 0


def _scenes(_args) -> int:
    from jaxbed.scenes import list_scenes, load_scene

    scenes = list_scenes()
    width = max(map(len, scenes))
    for name, description in scenes.items():
        print(f"{name:<{width}}  {summary(load_scene(name))}\n{'':<{width}}  {description}")
    return 0


def _member_list(text: str) -> list[int | str]:
    return [int(k) if k.strip().isdigit() else k.strip() for k in text.split(",")]


def _study(args) -> int:
    from jaxbed.study import load_study

    if args.action == "report":
        written = _study_report(args.out)
    elif args.action == "export":
        from jaxbed.report import export_study

        written = export_study(args.out, args.to)
    else:
        _check_out(args.out)
        study = load_study(args.study)
        _print_study_plan(study, args.members)
        from jaxbed.study import run_study

        written = run_study(study, args.out, members=args.members, batched=args.batched,
                            restarts=args.restarts)
        if args.report:
            written += _study_report(args.out)
    for path in written:
        print(path)
    return 0


def _pack(args) -> int:
    """`jaxbed pack DIR`: each restart written, with its simulated time and size."""
    if not args.out.is_dir():
        raise FileNotFoundError(f"{args.out}: no such directory")
    if (args.out / "study.json").exists():
        from jaxbed.study import write_restarts

        written = write_restarts(args.out, args.restarts)
    else:
        from jaxbed.simulate import write_restart

        names = sorted({p.name.partition(".checkpoint-")[0]
                        for p in args.out.glob("*.checkpoint-*.h5")})
        written = [write_restart(args.out, name, args.restarts) for name in names]
    if not written:
        raise FileNotFoundError(f"{args.out}: no checkpoint to pack")
    from jaxbed import restart

    for path in written:
        meta = restart.read(path).meta
        print(f"{path}  (t = {float(meta['time']):.6g} s, {path.stat().st_size / 1e6:.3g} MB)")
    return 0


def _study_report(out: Path) -> list[Path]:
    """`report.study_report`, its `DriftWarning`s printed as one line each on stderr."""
    import warnings

    from jaxbed.report import DriftWarning, study_report

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DriftWarning)
        written = study_report(out)
    for w in caught:
        if issubclass(w.category, DriftWarning):
            print(f"jaxbed: warning: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return written


def _print_study_plan(study, members) -> None:
    """What `jaxbed study run` will run: each chosen member's values and `summary` (members
    differ in Δt, and so in cost, where they vary the modulus)."""
    from jaxbed.study import member_names

    names = member_names(study, members)
    print(f"study {study.name}: {_members(len(study.members()))} of scene {study.scene.name}, "
          f"{len(names)} to run", file=sys.stderr)
    for member in study.members():
        if member.name in names:
            values = ", ".join(f"{key} = {value}" for key, value in member.settings.items())
            print(f"  {member.name} ({values}): {summary(member.scene)}", file=sys.stderr)


def _members(count: int) -> str:
    return f"{count} member{'' if count == 1 else 's'}"


def _studies(_args) -> int:
    from jaxbed import cost
    from jaxbed.study import list_studies, load_study

    for name, description in list_studies().items():
        study = load_study(name)
        seconds = sum(cost.estimate(m.scene).seconds for m in study.members())
        print(f"{name}: {_members(len(study.members()))} of {study.scene.name}, "
              f"{study.t_end:g} s each, about {cost.duration(seconds)} here\n  {description}")
    return 0


HINTS = {"StabilityError": "lower run.dt or raise dem.steps_per_period",
         "DomainError": "check the box, the gravity and the inlet velocity",
         "NonFiniteError": "check the material and the initial bed",
         "GasSolverError": "raise gas.max_iterations or lower gas.dt"}


def _failure(err: BaseException) -> tuple[int, str]:
    """The exit code and one-line message of an error a command can meet (a failed run: 3;
    bad input or a file in the way: 2). Read off the error's classes, so that an error met
    before JAX is imported is reported without importing it."""
    kinds = [kind.__name__ for kind in type(err).__mro__]
    if "SimulationError" in kinds:
        hint = next((HINTS[k] for k in kinds if k in HINTS), None)
        return EXIT_RUN, f"{err}" + (f" (to change: {hint})" if hint else "")
    return EXIT_USAGE, str(err)


def _go_on(args) -> str:
    """The command that continues the interrupted command of `args`."""
    if args.command == "study" and args.action == "run":
        members = "" if args.members is None else " --members " + ",".join(map(str, args.members))
        return f"jaxbed study run {args.study} --out {args.out}{members}"
    if args.command == "run":
        extra = "".join(f" --set {'.'.join(path)}={text}" for path, text in args.settings)
        t_end = f" --t-end {args.t_end:g}" if args.t_end is not None else ""
        return f"jaxbed run {args.scene} --out {args.out}{extra}{t_end} --resume"
    return "run the command again"


def _one_line_warning(message, category, *_args, **_kwargs) -> str:
    return f"jaxbed: warning: {message}\n"


LEGACY_EMITTERS = "--xla_cpu_use_fusion_emitters=false"


def _calibrate(args) -> int:
    """`jaxbed calibrate soft`: the fit, its rules and their residuals, as TOML and JSON."""
    import json

    import numpy as np

    from jaxbed import collision
    from jaxbed.calibrate import reduced

    scene = _scene(args)
    target, model = scene.material, scene.dem.model
    if not args.modulus < float(target.youngs_modulus):
        raise ValueError(f"--modulus {args.modulus:g}: must be below the target's "
                         f"{float(target.youngs_modulus):g} Pa")
    if not model.adhesion_model.adhesive:
        raise ValueError("contact.adhesion = 'none': without adhesion a softer particle collides"
                         " as a stiffer one already (Hertz–Tsuji restitution does not depend "
                         "on E)")
    d = scene.particles.mean_diameter if scene.particles else 60e-6
    v_c = float(collision.critical_velocity(target, d, d, model=model).velocity)
    if args.speeds < 1:
        raise ValueError(f"--speeds {args.speeds}: must be >= 1")
    sample = reduced.impacts(v_c * np.geomspace(1.2, 100.0, args.speeds),
                             angles=(0.0, 0.4, 0.8, 1.2))
    fit = reduced.reduced_stiffness(target, args.modulus, d, sample=sample, model=model,
                                    cohesion_weight=args.cohesion_weight)
    results = {"fit": (fit.material, fit.residual, fit.cohesion), **fit.rules}
    print(f"target: scene {scene.name!r}, E = {float(target.youngs_modulus):.4g} Pa, adhesion "
          f"{model.adhesion}, d = {d * 1e6:.3g} µm, v_c = {v_c:.4g} m/s; "
          f"{sample.speeds.size} impacts")
    out = {"target": _material_table(target), "adhesion": model.adhesion, "diameter": d,
           "converged": bool(fit.converged), "candidates": {}}
    for name, (m, residual, cohesion) in results.items():
        print(f"  {name:<15} rms mismatch {residual:.2e}, pull-off force {cohesion:.3f} of "
              f"the target's")
        out["candidates"][name] = {"material": _material_table(m), "residual": residual,
                                   "pull_off_force_ratio": cohesion}
    print("\n# the fit, as a scene's table (docs/scenes.md):\n[material]")
    for key, value in _material_table(fit.material).items():
        print(f"{key} = {value:.6g}")
    if not fit.converged:
        print("jaxbed: warning: the fit stopped before converging; see its residual")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _material_table(material) -> dict:
    """The calibrated keys of a `[material]` table (restitution from the fitted α)."""
    from jaxbed import damping

    return {"youngs_modulus": float(material.youngs_modulus),
            "restitution": float(damping.restitution_from_alpha(material.damping_constant())),
            "work_of_adhesion": float(material.work_of_adhesion),
            "friction": float(material.friction)}


def use_legacy_emitters() -> None:
    """XLA:CPU's legacy loop emitters for the whole process (every program compiles 15–25 %
    faster and runs as fast, docs/facts.md 'Kernel speed on XLA:CPU'), unless XLA_FLAGS names
    them; before JAX starts its backend. The command does this; a library user may too."""
    import os

    if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = " ".join(filter(None, [os.environ.get("XLA_FLAGS"),
                                                         LEGACY_EMITTERS]))


def main(argv: list[str] | None = None) -> int:
    import warnings

    use_legacy_emitters()
    warnings.formatwarning = _one_line_warning
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return {"run": _run, "scenes": _scenes, "study": _study, "studies": _studies,
                "pack": _pack, "calibrate": _calibrate}[args.command](args)
    except KeyboardInterrupt as err:  # driver.Interrupted: stopped after a chunk, checkpointed
        import signal

        from jaxbed.driver import abort_at_once  # loaded by the run that stopped

        for kind in (signal.SIGINT, signal.SIGTERM):  # a second signal during the exit
            signal.signal(kind, abort_at_once)
        stopped = f"{err}" if str(err) else "interrupted"
        parser.exit(EXIT_INTERRUPTED, f"jaxbed: {stopped}\n  to go on: {_go_on(args)}\n")
    except (ValueError, OSError, RuntimeError) as err:  # SceneError, SimulationError, files
        if args.debug:
            raise
        code, message = _failure(err)
        parser.exit(code, f"jaxbed: error: {message}\n")


if __name__ == "__main__":
    sys.exit(main())
