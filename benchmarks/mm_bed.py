"""The millimetre bed (`mm_bubbling`): a second of a walled pseudo-2-D Geldart-B bed on this
machine, and what it measures, on the scene's cubic gas cells and on cells of three sides.

Runs the built-in scene (4000 glass beads of 1 mm, walls on all six faces, the linear law, air
at 1.2 m/s) to its t_end through the production path, on its 3 × 15 × 45 cubic cells of 2 mm
and on 3 × 14 × 40 cells of 2 × 2.14 × 2.25 mm (`[gas] cells`), or reads records of such runs,
and reports for each grid: the wall time of its chunks (compilation aside) against the plan;
ΔP against the bed's buoyant weight and its fluctuation; the bed height against the packed
height of the same beads (φ = 0.6); and time-averaged profiles of the gas fraction and the
beads' vertical velocity across the width at two heights. Averages are over the frames after
`--since` (the bed starts as a loose packing and takes a few tenths of a second to fluidize).

    python -m benchmarks.mm_bed                          # run both grids (≈ 2 × 10 min here)
    python -m benchmarks.mm_bed --record out/mm_bubbling.h5 --record out/cells/mm_bubbling.h5
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile

import numpy as np

import jaxbed  # noqa: F401  (float64)
from benchmarks.common import format_table, write_results
from jaxbed import cost, io
from jaxbed.analysis import records
from jaxbed.scenes import load_scene, scene_from_dict, with_settings
from jaxbed.simulate import run_scene

SCENE = "mm_bubbling"
GRIDS = (None, [3, 14, 40])  # the scene's cubic cells, and `[gas] cells` of three sides
SINCE = 0.3  # s: averages start here
HEIGHTS = (6e-3, 14e-3)  # m: inside the fluidized bed (packed height ≈ 19 mm)
COLUMNS = [("cells", "cells", "s"), ("height_mm", "z mm", ".3g"), ("y_mm", "y mm", ".3g"),
           ("gas_fraction", "ε", ".3f"), ("particle_velocity", "v_z m/s", ".3f"),
           ("samples", "samples", "d")]


def grid_label(scene) -> str:
    """"3×15×45 of 2×2×2 mm": the gas grid of `scene`."""
    sides = "×".join(f"{h * 1e3:.3g}" for h in scene.gas.spacing)
    return f"{'×'.join(map(str, scene.gas.shape))} of {sides} mm"


def analyse(record: pathlib.Path, since: float) -> tuple[str, dict, list[dict]]:
    """The grid, the bed's summary and its profile rows from `record`."""
    scene = scene_from_dict(io.read_metadata(record)["config"])
    label = grid_label(scene)
    state = records.bed_state(record, since)
    series = io.read_series(record)
    planned = cost.estimate(scene, float(series["time"][-1]))
    summary = {
        "simulated_s": float(series["time"][-1]), "wall_s": float(np.sum(series["wall_seconds"])),
        "planned_s": planned.seconds, "since_s": since,
        "pressure_drop_pa": state.pressure_drop, "pressure_drop_error_pa": state.pressure_drop_error,
        "pressure_drop_sd_pa": state.pressure_drop_sd, "weight_per_area_pa": state.weight_per_area,
        "pressure_drop_over_weight": state.pressure_drop / state.weight_per_area,
        "bed_height_m": state.height, "bed_height_error_m": state.height_error,
        "packed_height_m": state.packed_height,
        "bed_height_over_packed": state.height / state.packed_height}
    rows = [{"cells": label, "height_mm": p.height * 1e3, "y_mm": y * 1e3,
             "gas_fraction": float(e), "particle_velocity": None if np.isnan(v) else float(v),
             "samples": int(n)}
            for p in records.width_profiles(record, HEIGHTS, since)
            for y, e, v, n in zip(p.y, p.gas_fraction, p.particle_velocity, p.samples)]
    return label, summary, rows


def run_grids() -> list[pathlib.Path]:
    """Records of the scene on each of `GRIDS`."""
    out = []
    for cells in GRIDS:
        scene = load_scene(SCENE)
        if cells is not None:
            scene = with_settings(scene, {"gas.cells": cells})
        out.append(run_scene(scene, pathlib.Path(tempfile.mkdtemp()))[0])
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--record", type=pathlib.Path, action="append",
                        help="a record of the scene to analyse (repeat for each grid)")
    parser.add_argument("--since", type=float, default=SINCE, help="average from this time (s)")
    args = parser.parse_args(argv)
    summaries, rows = {}, []
    for record in args.record or run_grids():
        label, summary, profile = analyse(record, args.since)
        summaries[label] = summary
        rows += profile
        print(label)
        for key, value in summary.items():
            print(f"  {key:28s} {value:.4g}")
    print(format_table(rows, COLUMNS))
    for path in write_results("mm_bed", rows, {"scene": SCENE, "heights_m": list(HEIGHTS),
                                               "since_s": args.since},
                              extra={"summaries": summaries}):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
