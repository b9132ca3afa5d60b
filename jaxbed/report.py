"""The measurements of a recorded bed run and the tables and figures of a study (docs/studies.md,
docs/model.md §10): time averages from `average_from` on, with block-averaging errors; PDFs
with their sample counts."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import shutil
import warnings
from pathlib import Path

import numpy as np

from jaxbed import io
from jaxbed.analysis import bubbles, bubbling_onset, minimum_fluidization
from jaxbed.analysis.statistics import block_average, linear_drift, ratio_average
from jaxbed.fields import FORCE_RATIO_BINS, export_fields, record_fields
from jaxbed.study import read_plan

BUBBLE_GATE_CELLS = 3.0  # a bubble's centroid moves less than this many (largest) cell sides
# between frames
PDF_BINS = 30


def _average(values) -> dict:
    """A time average as a plain dict (NaN with no or one sample)."""
    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return {"mean": float(np.mean(values)) if values.size else math.nan, "error": math.nan,
                "samples": int(values.size), "block": 0, "independent": False}
    return dataclasses.asdict(block_average(values))


def _drift(times, values) -> dict:
    """`linear_drift` as a plain dict (None with fewer than three samples)."""
    return dataclasses.asdict(linear_drift(times, values)) if np.size(values) >= 3 else None


def _pooled(totals, counts) -> dict:
    """The mean of samples pooled over frames from each frame's sum and count
    (`ratio_average`), as a plain dict (its error NaN with fewer than two samples or frames)."""
    n = int(np.sum(counts))
    if n < 2 or len(counts) < 2:
        return {"mean": float(np.sum(totals)) / n if n else math.nan, "error": math.nan,
                "samples": n, "block": 0, "independent": False}
    return dataclasses.asdict(ratio_average(totals, counts))


def _pdf(values, bins=PDF_BINS) -> dict:
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return {"x": [], "density": [], "samples": 0}
    density, edges = np.histogram(values, bins=bins, density=True)
    return {"x": (0.5 * (edges[:-1] + edges[1:])).tolist(), "density": density.tolist(),
            "samples": int(values.size)}


def measure(record: str | os.PathLike, average_from: float = 0.0, threshold: float = 0.8,
            sample_height: float | None = None) -> dict:
    """The paper's measurements of the bed of `record` over the frames and chunks at
    t >= `average_from` (s): means with errors of the coordination, the pressure drop (beside
    the bed's weight per area), the bed height and the central-bubble count; PDFs of the
    coordination, the central-bubble volumes and rise velocities (bubbles: ε > `threshold`,
    tracked between frames; with `sample_height` (m) also of those crossing it, Fig. 14), the
    same (`bed_…`) of all the bubbles in the bed, wall-touching ones too, and,
    for a record with contacts, of the force ratio; the wall time per simulated second. Under
    a ramped inlet also `ramp` (`_ramp`: ΔP(U), u_mf and the bubbling onsets, Fig. 9).
    `drift`: the least-squares trend of the bed height and the coordination over the window
    (`statistics.linear_drift`); `drifting` names those still moving."""
    return _measure(record_fields(record), average_from, threshold, sample_height, str(record))


class DriftWarning(UserWarning):
    """A member's averaging window is not steady (`drifting`)."""


def drifting(measures: dict) -> list[str]:
    """The series of `measures` (bed height, coordination) whose trend over the averaging window
    explains most of their variance: their averages describe no steady state."""
    return [name for name, d in measures.get("drift", {}).items() if d and d["drifting"]]


def measure_fields(fields: str | os.PathLike, average_from: float = 0.0,
                   threshold: float = 0.8, sample_height: float | None = None) -> dict:
    """`measure` of a run whose record was not kept, from its exported fields
    (`jaxbed.fields.export_fields`; files exported by older versions may give no coordination
    PDF, wall time or force ratios)."""
    with np.load(fields) as data:
        return _measure(dict(data), average_from, threshold, sample_height, str(fields))


def export_study(out_dir: str | os.PathLike, to: str | os.PathLike) -> list[Path]:
    """A study folder without its records: `to/study.json` (the plan) and
    `to/<member>_fields.npz` (`jaxbed.fields.export_fields`) of every member with a recorded
    chunk, a few hundred kB each, which `study_report(to)` measures as it would the records.
    Once the report is written, `report.json` holds the plan too, so a kept folder needs no
    `study.json` (`jaxbed.study.read_plan`). Refuses a `to` that holds another study's plan."""
    out_dir, to = Path(out_dir), Path(to)
    plan = read_plan(out_dir)
    held = any((to / name).exists() for name in ("study.json", "report.json"))
    if held and read_plan(to) != plan:
        raise ValueError(f"{to}: holds the plan of another study (or other values) than {out_dir}")
    to.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(out_dir / "study.json", to / "study.json")
    written = [to / "study.json"]
    for name in (m["name"] for m in plan["members"]):
        record = out_dir / name / f"{name}.h5"
        if record.exists() and "time" in io.read_series(record):
            written.append(export_fields(record, to / f"{name}_fields.npz"))
    return written


def _measure(fields: dict, average_from: float, threshold: float,
             sample_height: float | None, source: str) -> dict:
    """`measure` of the arrays `record_fields` gives (or an older export of them, which may lack
    the coordination and force-ratio histograms, wall times and inlet velocities)."""
    t, times = fields["series_time"], fields["times"]
    late, kept = t >= average_from, times >= average_from
    if kept.sum() < 2 or late.sum() < 2:
        raise ValueError(f"{source}: fewer than two frames after t = {average_from} s")
    out = {"t_start": float(average_from), "t_end": float(t[-1]), "frames": int(kept.sum()),
           "mean_coordination": _average(fields["mean_coordination"][late]),
           "bed_height": _average(fields["bed_height"][kept]),
           "drift": {"bed_height": _drift(times[kept], fields["bed_height"][kept]),
                     "mean_coordination": _drift(t[late], fields["mean_coordination"][late])}}
    if "wall_seconds" in fields:
        out["wall_seconds_per_simulated_second"] = float(
            np.median(fields["wall_seconds"][late] / np.diff(t, prepend=0.0)[late]))
    if "coordination_histogram" in fields:
        counts = fields["coordination_histogram"][kept].sum(axis=0)
        counts = counts[: np.flatnonzero(counts)[-1] + 1]
        out["coordination_pdf"] = {"x": list(range(counts.size)),
                                   "density": (counts / counts.sum()).tolist(),
                                   "samples": int(counts.sum())}
    if "force_ratio_histogram" in fields:
        out["force_ratio_pdf"] = _force_ratio_pdf(fields["force_ratio_histogram"][kept].sum(0),
                                                  int(fields["force_ratio_samples"][kept].sum()))
    if "pressure_drop" in fields:
        out["pressure_drop"] = _average(fields["pressure_drop"][late])
        out["weight_per_area"] = float(fields["weight_per_area"])
        periodic = (bool(fields["periodic_x"]), False, False)
        every = [bubbles.find(np.asarray(eps, dtype=float), np.asarray(fields["cell_size"]),
                              threshold, periodic) for eps in fields["gas_fraction"][kept]]
        found = [bubbles.central(b) for b in every]
        # the bubbles in the bed, wall-touching ones too (for beds too narrow for central
        # ones): their centroid below the frame's bed height, the freeboard left out
        bed = [bubbles.select(b, b.centroid[:, 2] < top)
               for b, top in zip(every, fields["bed_height"][kept])]
        out.update(_bubbles(found, times[kept], sample_height))
        out.update({f"bed_{key}": value for key, value in _bubbles(bed, times[kept]).items()})
        if "inlet_velocity" in fields and np.ptp(fields["inlet_velocity"][late]) > 0:
            out["ramp"] = _ramp(t[late], fields["inlet_velocity"][late],
                                fields["pressure_drop"][late], times[kept],
                                [len(b) for b in found], [len(b) for b in bed],
                                fields["bed_height"][kept], out["weight_per_area"])
    return out


def _bubbles(found: list, times, height: float | None = None) -> dict:
    """The bubbles `found` in frames at `times`: their number per frame, volumes, and rise
    velocities tracked (and sampled where they cross `height`)."""
    tracks = bubbles.track(found, times, gate=BUBBLE_GATE_CELLS * float(max(found[0].cell_size)))
    volumes = np.concatenate([b.volume for b in found])
    links = len(found) - 1  # link k joins frame k to frame k + 1
    out = {"bubble_count": _average([len(b) for b in found]),
           "bubble_volume": _pooled([b.volume.sum() for b in found], [len(b) for b in found]),
           "bubble_volume_pdf": _pdf(volumes),
           "bubble_velocity": _pooled(
               np.bincount(tracks.link_frame, tracks.rise_velocity, minlength=links),
               np.bincount(tracks.link_frame, minlength=links)),
           "bubble_velocity_pdf": _pdf(tracks.rise_velocity)}
    if height is not None:
        crossing = bubbles.sample_at_height(tracks, height)
        out["velocity_at_height"] = _average(crossing.rise_velocity[np.argsort(crossing.time)])
        out["velocity_at_height_pdf"] = _pdf(crossing.rise_velocity)
    return out


def _ramp(t, u, dp, frame_times, bubble_counts, bed_bubble_counts, bed_heights,
          weight_per_area: float) -> dict:
    """Fig. 9 off a ramped inlet: the chunks' ΔP `dp` (Pa) against U `u` (m/s) at times `t`,
    the fit of `minimum_fluidization` (u_mf, plateau, the onset of ΔP fluctuations;
    `fit_error` where the ramp has no fixed-bed branch to fit), the frames' U, bubble counts
    and bed heights (the bed's expansion), `u_bubbles`, the U from which central bubbles are
    seen in five frames in a row (`bubbling_onset`), and `u_bed_bubbles`, the same of the
    bubbles in the bed, wall-touching ones too (for beds too narrow for central bubbles)."""
    u_frames = np.interp(frame_times, t, u)
    out = {"u": u.tolist(), "pressure_drop": dp.tolist(), "frame_u": u_frames.tolist(),
           "frame_bubble_counts": list(bubble_counts),
           "frame_bed_bubble_counts": list(bed_bubble_counts),
           "frame_bed_height": np.asarray(bed_heights, dtype=float).tolist(),
           "u_bubbles": bubbling_onset(u_frames, bubble_counts),
           "u_bed_bubbles": bubbling_onset(u_frames, bed_bubble_counts)}
    try:
        fit = minimum_fluidization(u, dp, weight_per_area)
    except ValueError as err:
        return {**out, "fit_error": str(err)}
    return {**out, **{k: float(v) if k != "fluidized" else bool(v)
                      for k, v in fit._asdict().items()}}


def _force_ratio_pdf(counts, samples: int) -> dict:
    """The PDF of |f_t|/(μ F_pull-off) (Fig. 13) from its counts in FORCE_RATIO_BINS, as `_pdf`
    writes one (`samples`: every contact, those beyond the last bin too; all of them there:
    a density of zeros)."""
    if samples == 0:
        return {"x": [], "density": [], "samples": 0}
    density = counts / np.diff(FORCE_RATIO_BINS) / max(counts.sum(), 1)
    centres = 0.5 * (FORCE_RATIO_BINS[:-1] + FORCE_RATIO_BINS[1:])
    return {"x": centres.tolist(), "density": density.tolist(), "samples": samples}


SCALARS = ("mean_coordination", "pressure_drop", "bed_height", "bubble_count", "bubble_volume",
           "bubble_velocity", "velocity_at_height", "bed_bubble_count", "bed_bubble_volume",
           "bed_bubble_velocity")
RAMP_VELOCITIES = ("u_mf", "u_bubbling", "u_bubbles", "u_bed_bubbles")  # m/s, `_ramp`
# What the figures show of each measure: (scale from SI, label with the shown unit).
LABELS = {"mean_coordination": (1.0, "mean coordination"),
          "pressure_drop": (1.0, "pressure drop (Pa)"),
          "bed_height": (1e3, "bed height (mm)"),
          "bubble_count": (1.0, "central bubbles per frame"),
          "bubble_volume": (1e9, "central bubble volume (mm³)"),
          "bubble_velocity": (1e3, "central bubble rise velocity (mm/s)"),
          "velocity_at_height": (1e3, "rise velocity at the sampling height (mm/s)"),
          "bed_bubble_count": (1.0, "bubbles in the bed per frame (walls too)"),
          "bed_bubble_volume": (1e9, "bubble volume in the bed, walls too (mm³)"),
          "bed_bubble_velocity": (1e3, "bubble rise velocity in the bed, walls too (mm/s)"),
          "bed_bubble_volume_pdf": (1e9, "bubble volume in the bed, walls too (mm³)"),
          "bed_bubble_velocity_pdf": (1e3, "bubble rise velocity in the bed, walls too (mm/s)"),
          "velocity_at_height_pdf": (1e3, "rise velocity at the sampling height (mm/s)"),
          "coordination_pdf": (1.0, "coordination number"),
          "bubble_volume_pdf": (1e9, "central bubble volume (mm³)"),
          "bubble_velocity_pdf": (1e3, "central bubble rise velocity (mm/s)"),
          "force_ratio_pdf": (1.0, "|f_t| / (μ F_pull-off)")}
EMPTY = {"coordination_pdf": "no contacts", "force_ratio_pdf": "no contacts",
         "velocity_at_height_pdf": "no bubble crossed the sampling height"}  # else: no bubbles


def study_report(out_dir: str | os.PathLike, threshold: float = 0.8) -> list[Path]:
    """`out_dir/report.json` (every member's settings, state and `measure`), `summary.csv`
    (a row per member: its settings, means and errors) and the study's figures (PDFs and
    means against the first varied value) for the folder of `jaxbed study run`. A member whose
    record is gone but whose exported fields `out_dir/<member>_fields.npz` are there is
    measured from them (`measure_fields`). Members not run, or run for less than two frames
    past `average_from`, are listed without measures. A `DriftWarning` names each member whose
    window is not steady (`drifting`)."""
    from jaxbed.plots import plot_study_means, plot_study_pdfs, plot_study_ramps

    out_dir = Path(out_dir)
    plan = read_plan(out_dir)
    rows = [_member_row(out_dir, member, plan, threshold) for member in plan["members"]]
    for row in rows:
        if moving := drifting(row.get("measures", {})):
            warnings.warn(f"{row['name']}: {' and '.join(moving)} still moving over the averaging "
                          "window: its averages are not those of a steady state (docs/studies.md, "
                          "'Is the window steady?')", DriftWarning, stacklevel=2)
    report = out_dir / "report.json"
    report.write_text(json.dumps({"study": plan, "members": rows}, indent=1))
    written = [report, _write_summary(rows, list(plan["vary"]), out_dir / "summary.csv")]
    measured = [r for r in rows if "measures" in r]
    for key in ("coordination_pdf", "bubble_volume_pdf", "bubble_velocity_pdf",
                "bed_bubble_volume_pdf", "bed_bubble_velocity_pdf", "velocity_at_height_pdf",
                "force_ratio_pdf"):
        if any(key in r["measures"] for r in measured):
            written.append(plot_study_pdfs(measured, key, LABELS[key], out_dir / f"{key}.png",
                                           plan["name"], EMPTY.get(key, "no bubbles")))
    if measured and plan["vary"]:
        written.append(plot_study_means(measured, list(plan["vary"]), SCALARS, LABELS,
                                        out_dir / "means.png", plan["name"]))
    if any("ramp" in r["measures"] for r in measured):
        written.append(plot_study_ramps(measured, out_dir / "ramp.png", plan["name"]))
    return written


def _member_row(out_dir: Path, member: dict, plan: dict, threshold: float) -> dict:
    folder, name = out_dir / member["name"], member["name"]
    record = folder / f"{name}.h5"
    row = {"name": name, "settings": member["settings"],
           "finished": (folder / f"{name}_final.h5").exists()}
    source, measured = record, measure
    if record.exists():
        state = "finished" if row["finished"] else "running or interrupted"
    else:
        source, measured = out_dir / f"{name}_fields.npz", measure_fields
        if not source.exists():
            return {**row, "status": "not run"}
        with np.load(source) as data:
            finished = bool(data["finished"]) if "finished" in data else None
        row["finished"] = bool(finished)
        state = {True: "finished", False: "running or interrupted", None: "measured"}[finished]
        state += " (from its exported fields)"
    try:
        return {**row, "status": state,
                "measures": measured(source, plan["average_from"], threshold,
                                     plan["sample_height"])}
    except ValueError as err:
        return {**row, "status": f"{state}, not measurable yet: {err}"}


def _write_summary(rows: list[dict], varied: list[str], path: Path) -> Path:
    with path.open("w", newline="") as f:
        out = csv.writer(f)
        out.writerow(["member", "status", "t_end", *varied,
                      *[f"{k}_{s}" for k in SCALARS for s in ("mean", "error")],
                      "weight_per_area", "wall_seconds_per_simulated_second", *RAMP_VELOCITIES,
                      "drifting"])
        for r in rows:
            m = r.get("measures", {})
            out.writerow([r["name"], r["status"], m.get("t_end", ""),
                          *[r["settings"][k] for k in varied],
                          *[m.get(k, {}).get(s, "") for k in SCALARS for s in ("mean", "error")],
                          m.get("weight_per_area", ""),
                          m.get("wall_seconds_per_simulated_second", ""),
                          *[m.get("ramp", {}).get(k, "") for k in RAMP_VELOCITIES],
                          " ".join(drifting(m))])
    return path
