"""Command line: `jaxbed run [SCENE] [--out DIR] [--t-end T]` and `jaxbed scenes`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxbed.scenes import SceneError, list_scenes, load_scene


def _positive_time(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be > 0 s")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxbed", description="Differentiable CFD-DEM of gas-fluidized beds of adhesive powders.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run = commands.add_parser(
        "run", help="run a scene; write HDF5 + XDMF (ParaView) + PNG plots",
        description="Run a scene and write DIR/<scene>.h5, DIR/<scene>.xdmf (open it in ParaView) "
                    "and PNG plots of the run.")
    run.add_argument("scene", nargs="?", default="demo", metavar="SCENE",
                     help="a built-in scene name (see `jaxbed scenes`) or a scene TOML file "
                          "(default: demo)")
    run.add_argument("--out", type=Path, default=Path("out"), metavar="DIR",
                     help="output directory (default: out/)")
    run.add_argument("--t-end", type=_positive_time, default=None, metavar="T",
                     help="simulated time in s, overriding the scene's run.t_end")
    commands.add_parser("scenes", help="list the built-in scenes",
                        description="List the built-in scenes with their descriptions.")
    return parser


def _run(args) -> int:
    scene = load_scene(args.scene)
    from jaxbed.simulate import run_scene  # the engine; imported only when a run is asked for
    from jaxbed.plots import plot_run

    written = [Path(p) for p in run_scene(scene, args.out, t_end=args.t_end)]
    h5_path = next((p for p in written if p.suffix == ".h5"), args.out / f"{scene.name}.h5")
    written += plot_run(h5_path, args.out)
    for path in written:
        print(path)
    return 0


def _scenes(_args) -> int:
    scenes = list_scenes()
    width = max(map(len, scenes))
    for name, description in scenes.items():
        print(f"{name:<{width}}  {description}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return {"run": _run, "scenes": _scenes}[args.command](args)
    except SceneError as err:
        parser.exit(2, f"jaxbed: error: {err}\n")
    except KeyboardInterrupt:
        parser.exit(130, "jaxbed: interrupted\n")


if __name__ == "__main__":
    sys.exit(main())
