"""PNG summaries of a recorded run (HDF5 from `jaxbed.io.Recorder`), without pyplot state."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure

from jaxbed import io
from jaxbed.analysis import coordination_pdf


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def plot_series(series: dict[str, np.ndarray], path: Path) -> Path:
    """Kinetic energy and mean coordination against time."""
    names = [n for n in ("kinetic_energy", "mean_coordination") if n in series]
    fig = Figure(figsize=(6, 2.2 * max(len(names), 1)))
    axes = fig.subplots(max(len(names), 1), 1, sharex=True, squeeze=False)[:, 0]
    t = series["time"]
    labels = {"kinetic_energy": "kinetic energy (J)", "mean_coordination": "mean coordination"}
    for ax, name in zip(axes, names):
        y = series[name]
        ax.plot(t, y)
        if name == "kinetic_energy" and np.all(y > 0):
            ax.set_yscale("log")
        ax.set_ylabel(labels[name])
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    return _save(fig, path)


def plot_side_view(frame: dict, path: Path) -> Path:
    """Particles seen along the thin x axis (y–z plane), at true size, coloured by diameter."""
    pos, diameter = frame["position"], 2.0 * frame["radius"]
    pad = diameter.max() * 1e3
    y_lim = (pos[:, 1].min() * 1e3 - pad, pos[:, 1].max() * 1e3 + pad)
    z_lim = (min(0.0, pos[:, 2].min() * 1e3 - pad), pos[:, 2].max() * 1e3 + pad)
    aspect = (z_lim[1] - z_lim[0]) / (y_lim[1] - y_lim[0])
    fig = Figure(figsize=(6.5, float(np.clip(5.0 * aspect, 1.2, 9.0)) + 1.2))
    ax = fig.subplots()
    circles = EllipseCollection(diameter * 1e3, diameter * 1e3, np.zeros_like(diameter), units="xy",
                                offsets=pos[:, 1:] * 1e3, offset_transform=ax.transData,
                                cmap="viridis", edgecolors="none")
    circles.set_array(diameter * 1e6)
    ax.add_collection(circles)
    ax.set_xlim(*y_lim)
    ax.set_ylim(*z_lim)
    ax.set_aspect("equal")
    ax.set_xlabel("y (mm)")
    ax.set_ylabel("z (mm)")
    ax.set_title(f"t = {frame['time']:.4g} s")
    fig.colorbar(circles, ax=ax, label="diameter (µm)", fraction=0.05, shrink=min(1.0, 3 * aspect))
    return _save(fig, path)


def plot_coordination_pdf(counts, time: float, path: Path) -> Path:
    """Coordination-number PDF (PHYSICS.md §10, Fig. 6a) of one frame."""
    k, p = coordination_pdf(counts)
    fig = Figure(figsize=(5, 3.5))
    ax = fig.subplots()
    ax.bar(k, p, width=0.8)
    ax.set_xlabel("coordination number")
    ax.set_ylabel("probability")
    ax.set_title(f"t = {time:.4g} s, mean {np.mean(counts):.3g}")
    return _save(fig, path)


def plot_run(h5_path: str | os.PathLike, out_dir: str | os.PathLike) -> list[Path]:
    """Write `<stem>_series.png`, `<stem>_side.png` and `<stem>_coordination.png` (the last two
    from the final frame; each only when its data was recorded); returns the paths."""
    h5_path, out_dir = Path(h5_path), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = h5_path.stem
    written = []
    series = io.read_series(h5_path)
    if "time" in series and series["time"].size:
        written.append(plot_series(series, out_dir / f"{stem}_series.png"))
    if io.frame_times(h5_path).size:
        frame = io.read_frame(h5_path, -1)
        if "radius" in frame:
            written.append(plot_side_view(frame, out_dir / f"{stem}_side.png"))
        if "coordination" in frame:
            written.append(plot_coordination_pdf(frame["coordination"], frame["time"],
                                                 out_dir / f"{stem}_coordination.png"))
    return written
