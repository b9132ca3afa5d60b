"""The fields of a recorded run: what its measurements need, as arrays (docs/studies.md).

`record_fields` reads them from a record (and, for a run resumed from a compact restart, from
the fields of the run before it, kept beside the record); `export_fields` writes them to a
small `.npz` that `jaxbed.report.measure_fields`, notebooks and plots read without the record.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from jaxbed import io
from jaxbed.analysis import bed_height
from jaxbed.analysis.records import weight_per_area
from jaxbed.analysis.forces import contact_force_ratios
from jaxbed.contact import adhesion

FORCE_RATIO_BINS = np.linspace(0.0, 1.05, 43)  # |f_t|/(μ F_pull-off): the Coulomb limit is 1

EARLIER = "_earlier.npz"  # beside a record `<run>.h5` resumed from a restart: what came before
_PER_FRAME = ("times", "bed_height", "coordination_histogram", "force_ratio_histogram",
              "force_ratio_samples", "gas_fraction")
_PER_CHUNK = ("series_time", "mean_coordination", "wall_seconds", "pressure_drop",
              "inlet_velocity")


def record_fields(record: str | os.PathLike, frames: int | None = None,
                  samples: int | None = None) -> dict:
    """What the measurements need of a record, as arrays (the keys of `export_fields`): of its
    first `frames` frames and `samples` chunks (default all), after the fields of the run before
    it when the record was resumed from a restart (`<run>_earlier.npz` beside it,
    `jaxbed.restart`)."""
    fields = _fields(record, frames, samples)
    earlier = earlier_path(record)
    if earlier.exists():
        with np.load(earlier) as data:
            first = dict(data)
        fields = first if fields is None else _joined(first, fields)
    if fields is None:
        missing = "chunk" if "time" not in io.read_series(record) else "frame"
        raise ValueError(f"{record}: no {missing} recorded yet")
    return fields


def earlier_path(record: str | os.PathLike) -> Path:
    """Where the fields of the run before a record's (resumed from a compact restart) lie."""
    return Path(record).with_name(Path(record).stem + EARLIER)


def _joined(first: dict, then: dict) -> dict:
    """The fields of two consecutive parts of a run as one."""
    out = dict(then)
    for key in set(first) & set(then):
        if key in _PER_FRAME or key in _PER_CHUNK:
            a, b = np.asarray(first[key]), np.asarray(then[key])
            if a.ndim == 2 and key.endswith("_histogram"):  # as wide as the wider part
                width = max(a.shape[1], b.shape[1])
                a, b = (np.pad(x, ((0, 0), (0, width - x.shape[1]))) for x in (a, b))
            out[key] = np.concatenate([a, b.astype(a.dtype)])
    return out


def _fields(record: str | os.PathLike, n_frames: int | None, n_samples: int | None):
    """`record_fields` of the record alone; None before its first chunk and frame."""
    meta = io.read_metadata(record)["config"]
    series, times = io.read_series(record), io.frame_times(record)[:n_frames]
    series = {k: v[:n_samples] for k, v in series.items()}
    if "time" not in series or not len(times):  # stopped before its first chunk or frame
        return None
    frames = [io.read_frame(record, k) for k in range(len(times))]
    top = max(int(np.max(f["coordination"], initial=0)) for f in frames)
    out = {"times": times,
           "bed_height": np.array([bed_height(f["position"], f["radius"]) for f in frames]),
           "coordination_histogram": np.stack([np.bincount(f["coordination"], minlength=top + 1)
                                               for f in frames]),
           "series_time": series["time"], "mean_coordination": series["mean_coordination"],
           "wall_seconds": series["wall_seconds"]}
    if "contacts" in frames[-1] and adhesion.get(meta["contact"]["adhesion"]).adhesive:
        ratios = [contact_force_ratios(f["contacts"], meta["material"]["friction"])
                  for f in frames]
        out["force_ratio_histogram"] = np.stack([np.histogram(r, FORCE_RATIO_BINS)[0]
                                                 for r in ratios])
        out["force_ratio_samples"] = np.array([r.size for r in ratios])
    if "pressure_drop" in series:
        out.update(pressure_drop=series["pressure_drop"], inlet_velocity=series["inlet_velocity"],
                   weight_per_area=weight_per_area(meta, frames[0]["radius"]),
                   gas_fraction=np.stack([f["grid"]["gas_fraction"] for f in frames]),
                   cell_size=np.asarray(frames[0]["grid"]["spacing"], dtype=float),
                   periodic_x=bool(meta["gas"].get("periodic_x")))
    return out


def export_fields(record: str | os.PathLike, path: str | os.PathLike) -> Path:
    """A small `.npz` of a coupled run for notebooks, plots and `measure_fields` without the
    record: the frames' times, gas fractions (frames, nx, ny, nz; float32), bed heights,
    coordination histograms (frames, contacts + 1) and, for an adhesive run with contacts,
    force-ratio histograms (frames, FORCE_RATIO_BINS) with their sample counts; the cell size,
    and the series' times, pressure drops (beside the bed's weight per area), inlet
    velocities, mean coordination and wall times."""
    fields = record_fields(record)
    if "gas_fraction" not in fields:
        raise ValueError(f"{record}: the frames hold no gas fields")
    final = Path(record).with_name(f"{Path(record).stem}_final.h5")
    np.savez_compressed(path, **{**fields, "finished": final.exists(),
                                 "gas_fraction": fields["gas_fraction"].astype(np.float32)})
    return Path(path)
