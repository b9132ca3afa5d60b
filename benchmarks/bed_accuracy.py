"""Time against error of a coupled bed (issue 15, item 2): which N_c, skins, gas step and
precision a fluidized bed needs.

Two beds (`--bed`), each settled without gas for its `settle` s once per seed
(`Study.settling_scene`; the seed draws the diameters and the packing), then blown for its
`t_end` s and measured from its `average_from` s on (`jaxbed.report.measure`):
- `demo`, the demo column (`jaxbed/scenes/demo.toml`: 300 adhesive Table 1 particles,
  E = 3.16e6 Pa, 2 × 2 × 12 gas cells, U = 20 mm/s): the mean coordination, the pressure drop
  ΔP, the bed height and the fraction of frames' gas cells above the bubble threshold (ε > 0.8
  in the bed: the column is too narrow for central bubbles, so this is its bubble statistic);
- `bubbling`, a bed that bubbles: the base scene of the `restitution_narrow` study, the reduced
  bed of the studies (`bubbling.toml`: the paper's slab and cells, walls at y) cut to 6 × 26
  cells and 2 900 particles, at the demo's E: the same four and the number per frame and mean
  volume of the bubbles in the bed (most touch a wall in a bed this narrow, so all are
  counted, the freeboard left out).

Each configuration changes one setting of the default (`CONFIGS`); `reference` refines both
steps (N_c = 100, Δt_f = 1e-4 s). Every configuration runs from the same settled beds, so the
error of an observable is the mean over seeds of the paired difference X(config) − X(reference),
and its statistical noise the standard error of those differences: a bubbling bed is chaotic, so
after a few milliseconds two runs that differ only in rounding are as far apart as two seeds,
and only an error larger than about twice that noise is a discretisation error. The cost is the
median wall time per simulated second over the measured chunks (on a machine shared with
other jobs: `load` says how shared).

Runs are checkpointed under `out/<result name>/` and a rerun resumes them; the table, the
Pareto plot (error against wall time) and the JSON/CSV go to benchmarks/results/
(`bed_accuracy.*` for the demo column, `bed_accuracy_bubbling.*`).

    python -m benchmarks.bed_accuracy                 # demo: 3 seeds × 13 configurations (≈ 1.8 h)
    python -m benchmarks.bed_accuracy --bed bubbling  # 3 seeds × 7 configurations (≈ 2 h here)
    python -m benchmarks.bed_accuracy --seeds 0 1     # fewer seeds
    python -m benchmarks.bed_accuracy --quick         # demo, 2 seeds, 3 configurations, 0.03 s
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import re
from typing import NamedTuple

import numpy as np

from benchmarks import common
from jaxbed import io, report
from jaxbed.analysis import bed_height, records
from jaxbed.scenes import Scene, load_scene, with_settings
from jaxbed.simulate import run_scene, settled_bed
from jaxbed.study import AT_REST, Study, load_study

BUBBLE_THRESHOLD = 0.8
# name: the settings that differ from the scene's defaults (N_c = 50, skin 2 µm, list skin
# 10 µm, Δt_f = 2e-4 s, float64, the swept contact law)
CONFIGS = {
    "reference": {"dem.steps_per_period": 100, "gas.dt": 1e-4},
    "default": {},
    "N_c = 25": {"dem.steps_per_period": 25},
    "N_c = 35": {"dem.steps_per_period": 35},
    "N_c = 70": {"dem.steps_per_period": 70},
    "Δt_f = 4e-4 s": {"gas.dt": 4e-4},
    "Δt_f = 1e-4 s": {"gas.dt": 1e-4},
    "skin 1 µm": {"dem.skin": 1e-6},
    "skin 4 µm": {"dem.skin": 4e-6},
    "list skin 5 µm": {"dem.list_skin": 5e-6},
    "list skin 20 µm": {"dem.list_skin": 20e-6},
    "mixed precision": {"contact.precision": "mixed"},
    "point law (swept = false)": {"contact.swept": False},
}
QUICK_CONFIGS = ("reference", "default", "mixed precision")
OBSERVABLES = {"mean_coordination": "mean coordination", "pressure_drop": "ΔP (Pa)",
               "bed_height": "bed height (m)", "bubble_fraction": "bed cells with ε > 0.8"}
# A bed 6 cells wide: most of its bubbles touch a wall, so the central ones are too few to count
BUBBLES = {"bed_bubble_count": "bubbles in the bed per frame",
           "bed_bubble_volume": "bubble volume (m³)"}
SHORT = {"mean_coordination": "coord", "pressure_drop": "ΔP", "bed_height": "height",
         "bubble_fraction": "ε>0.8", "bed_bubble_count": "bubbles", "bed_bubble_volume": "volume"}


class Bed(NamedTuple):
    """A bed the front is measured on: a built-in scene with `settings`, its settling, run and
    averaging times (s), the configurations run by default, its observables."""

    result: str  # the results' name (benchmarks/results/<result>.*) and run folder (out/<result>)
    source: str  # where `scene` comes from
    scene: Scene
    settle: float
    t_end: float
    average_from: float
    configs: tuple
    observables: dict
    title: str


BEDS = {
    "demo": Bed("bed_accuracy", "demo", load_scene("demo"), 0.02, 0.1, 0.04, tuple(CONFIGS),
                OBSERVABLES, "Demo column"),
    # The reduced bed of the studies cut to 6 x 26 cells: 2 900 particles settle about 8 cells
    # deep, E as the demo's, so Δt is the cheapest. Blown, the bed lifts as a plug that has
    # broken into bubbles by 0.05 s. The skins are left out (they cannot change the physics,
    # only which pairs are visited).
    "bubbling": Bed("bed_accuracy_bubbling", "the base scene of the restitution_narrow study",
                    load_study("restitution_narrow").scene, 0.03, 0.1, 0.05,
                    ("reference", "default", "N_c = 25", "N_c = 35", "Δt_f = 4e-4 s",
                     "mixed precision", "point law (swept = false)"),
                    {**OBSERVABLES, **BUBBLES},
                    "Small bubbling bed (2 900 particles, 6 × 26 cells)"),
}


def _folder_name(config: str) -> str:
    """A file-name-safe word for a configuration's label ("Δt_f = 4e-4 s" -> "dt_f_4e_4_s")."""
    return re.sub(r"[^A-Za-z0-9]+", "_", config.replace("Δ", "d").replace("µ", "u")).strip("_")


def base_scene(bed: Bed, seed: int):
    return with_settings(bed.scene, {"run.seed": seed})


def settled(bed: Bed, seed: int, out: pathlib.Path, settle: float) -> pathlib.Path:
    """`bed` of `seed` settled without gas, made once (`simulate.settled_bed`)."""
    study = Study(f"{bed.result}-seed{seed}", "", base_scene(bed, seed), {}, bed.t_end,
                  bed.average_from, settle=settle)
    return settled_bed(study.settling_scene(), out / f"seed{seed}" / "settled.h5", AT_REST,
                       progress=False)


def run_config(bed: Bed, config: str, seed: int, initial: pathlib.Path, out: pathlib.Path,
               t_end: float) -> tuple[pathlib.Path, bool]:
    """The record of `config` from the settled bed `initial`, run (or resumed) if not
    finished, and whether it ran now."""
    name = _folder_name(config)
    scene = with_settings(base_scene(bed, seed), {**CONFIGS[config], "name": name,
                                                  "initial": str(initial), "run.t_end": t_end})
    folder = out / f"seed{seed}" / name
    record = scene.record_path(folder)
    if (folder / f"{name}_final.h5").exists():
        return record, False
    from jaxbed.driver import Checkpoints

    resume = record.exists() and bool(Checkpoints.paths(folder, name))
    run_scene(scene, folder, progress=False, resume=resume, overwrite=not resume,
              checkpoint_seconds=60.0)
    return record, True


def bubble_fraction(record: pathlib.Path, average_from: float) -> float:
    """The mean over the frames from `average_from` of the fraction of gas cells below the
    bed height with ε above `BUBBLE_THRESHOLD`."""
    fractions = []
    for k in np.flatnonzero(io.frame_times(record) >= average_from):
        frame = io.read_frame(record, k)
        eps = np.asarray(frame["grid"]["gas_fraction"])
        h = records.grid_spacing(frame["grid"])[2]
        top = bed_height(frame["position"], frame["radius"])
        fractions.append(float(np.mean(eps[..., : max(1, int(math.ceil(top / h)))]
                                       > BUBBLE_THRESHOLD)))
    return float(np.mean(fractions))


def observe(record: pathlib.Path, average_from: float, observables: dict) -> dict:
    m = report.measure(record, average_from, BUBBLE_THRESHOLD)
    m["bubble_fraction"] = {"mean": bubble_fraction(record, average_from)}
    return {"wall_s_per_simulated_s": m["wall_seconds_per_simulated_second"],
            **{key: m[key]["mean"] for key in observables}}


def errors(values: dict, configs, seeds, observables: dict) -> list[dict]:
    """Per configuration: the cost and, per observable, the paired error against the reference
    (mean over seeds, relative to the reference mean), its standard error and whether it is
    significant (> 2 standard errors)."""
    rows = []
    for config in configs:
        row = {"config": config, **CONFIGS[config], "seeds": len(seeds),
               "wall_s_per_simulated_s": float(np.mean(
                   [values[config, s]["wall_s_per_simulated_s"] for s in seeds]))}
        worst = 0.0
        for key in observables:
            ref = np.array([values["reference", s][key] for s in seeds])
            diff = np.array([values[config, s][key] for s in seeds]) - ref
            scale = abs(float(np.mean(ref))) or 1.0
            error = float(np.mean(diff)) / scale
            noise = float(np.std(diff, ddof=1) / math.sqrt(len(seeds))) / scale \
                if len(seeds) > 1 else math.nan
            row[f"{key}_value"] = float(np.mean([values[config, s][key] for s in seeds]))
            row[f"{key}_error"], row[f"{key}_noise"] = error, noise
            row[f"{key}_significant"] = bool(abs(error) > 2 * noise) if noise == noise else None
            worst = max(worst, abs(error))
        row["worst_error"] = worst
        rows.append(row)
    pareto(rows)
    return rows


def pareto(rows: list[dict]) -> None:
    """Mark the configurations no other beats in both cost and worst error (the reference,
    the truth here, is left out)."""
    field = [r for r in rows if r["config"] != "reference"]
    for r in rows:
        r["pareto"] = r in field and not any(
            o["wall_s_per_simulated_s"] <= r["wall_s_per_simulated_s"]
            and o["worst_error"] <= r["worst_error"] and o is not r
            and (o["wall_s_per_simulated_s"], o["worst_error"])
            != (r["wall_s_per_simulated_s"], r["worst_error"]) for o in field)


def plot(rows: list[dict], path: pathlib.Path, observables: dict, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(observables), figsize=(4.2 * len(observables), 4.4),
                             sharex=True)
    for ax, (key, label) in zip(axes, observables.items()):
        for r in rows:
            if r["config"] == "reference":
                continue
            x, y, e = r["wall_s_per_simulated_s"], abs(r[f"{key}_error"]), r[f"{key}_noise"]
            ax.plot(x, max(y, 1e-6), "o" if r["pareto"] else "s",
                    color="C3" if r["pareto"] else "C0", ms=5)
            if e == e:  # the noise floor of this difference: two standard errors
                ax.plot(x, 2 * e, "_", color="grey", ms=12, mew=2)
            ax.annotate(r["config"], (x, max(y, 1e-6)), fontsize=6, xytext=(3, 2),
                        textcoords="offset points")
        ax.set_yscale("log")
        ax.set_title(f"{label}", fontsize=9)
        ax.set_xlabel("wall s per simulated s")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("|relative error| vs reference (grey: 2 s.e. of the noise)")
    fig.suptitle(f"{title}, paired against N_c = 100, Δt_f = 1e-4 s (red: Pareto front of "
                 "the worst error)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def columns(observables: dict) -> list[tuple[str, str, str]]:
    return [("config", "configuration", "s"), ("wall_s_per_simulated_s", "wall s/sim s", ".0f")] + [
        (f"{k}_{part}", f"{SHORT[k]} {part}", ".1e")
        for k in observables for part in ("error", "noise")] + [("pareto", "Pareto", "")]


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bed", choices=list(BEDS), default="demo")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--configs", nargs="+", choices=list(CONFIGS), help="default: the bed's")
    p.add_argument("--out", type=pathlib.Path, help="run folders (resumable; default "
                   "out/<result name>)")
    p.add_argument("--quick", action="store_true", help="smoke test: 2 seeds, 3 configurations, "
                   "0.03 s")
    args = p.parse_args(argv)
    bed = BEDS[args.bed]
    seeds, configs = list(args.seeds), list(args.configs or bed.configs)
    t_end, average_from, settle, name = bed.t_end, bed.average_from, bed.settle, bed.result
    if args.quick:
        seeds, configs = [0, 1], list(QUICK_CONFIGS)
        t_end, average_from, settle, name = 0.03, 0.01, 0.01, f"{name}_quick"
    out = args.out or common.REPO / "out" / name
    if "reference" not in configs:
        configs.insert(0, "reference")
    load, reused, values = [os.getloadavg()[0]], 0, {}
    for seed in seeds:
        initial = settled(bed, seed, out, settle)
        for config in configs:
            record, ran = run_config(bed, config, seed, initial, out, t_end)
            values[config, seed] = observe(record, average_from, bed.observables)
            if ran:
                load.append(os.getloadavg()[0])
            reused += not ran
            print(f"seed {seed}, {config}: " + ", ".join(
                f"{k} {v:.4g}" for k, v in values[config, seed].items()), flush=True)
    rows = errors(values, configs, seeds, bed.observables)
    per_seed = [{"config": c, "seed": s, **values[c, s]} for c in configs for s in seeds]
    settings = {"bed": args.bed, "scene": bed.source,
                "settle_s": settle, "t_end_s": t_end, "average_from_s": average_from,
                "seeds": seeds, "bubble_threshold": BUBBLE_THRESHOLD,
                "configs": {c: CONFIGS[c] for c in configs}}
    json_path, _ = common.write_results(name, rows, settings, {
        "per_seed": per_seed, "runs_reused": reused,  # the load is of the runs made now
        "load_average_1min": {"min": min(load), "max": max(load)} if len(load) > 1 else None})
    plot(rows, json_path.with_suffix(".png"), bed.observables, bed.title)
    print(common.format_table(rows, columns(bed.observables)))
    if len(load) > 1:
        print(f"load average (1 min) during the runs: {min(load):.2f}–{max(load):.2f}")
    if reused:
        print(f"{reused} runs reused from {out} (their costs were measured when they ran)")
    print(f"wrote {json_path}, {json_path.with_suffix('.csv')}, {json_path.with_suffix('.png')}")


if __name__ == "__main__":
    main()
