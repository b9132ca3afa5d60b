"""PNG summaries of a recorded run (HDF5 from `jaxbed.io.Recorder`), without pyplot state."""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import numpy as np
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure

from jaxbed import io
from jaxbed.analysis import FluidizationFit, coordination_pdf
from jaxbed.analysis.records import weight_per_area


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


def plot_series(series: dict[str, np.ndarray], path: Path, title: str = "") -> Path:
    """Kinetic energy, mean coordination and, with a gas, the pressure drop against time
    (from t = 0)."""
    names = [n for n in ("kinetic_energy", "mean_coordination", "pressure_drop") if n in series]
    fig = Figure(figsize=(6, 2.2 * max(len(names), 1)))
    axes = fig.subplots(max(len(names), 1), 1, sharex=True, squeeze=False)[:, 0]
    t = series["time"]
    labels = {"kinetic_energy": "kinetic energy (J)", "mean_coordination": "mean coordination",
              "pressure_drop": "pressure drop (Pa)"}
    for ax, name in zip(axes, names):
        y = series[name]
        ax.plot(t, y)
        if name == "kinetic_energy" and np.all(y > 0):
            ax.set_yscale("log")
        ax.set_ylabel(labels[name])
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(left=0.0)
    axes[0].set_title(title)
    return _save(fig, path)


def plot_side_view(frame: dict, path: Path, box=None, title: str = "") -> Path:
    """Particles seen along the thin x axis (y–z plane), at true size, coloured by diameter;
    the whole column when `box` (Lx, Ly, Lz) (m) is given."""
    pos, diameter = frame["position"], 2.0 * frame["radius"]
    pad = diameter.max() * 1e3
    if box is not None:
        y_lim, z_lim = (0.0, box[1] * 1e3), (0.0, box[2] * 1e3)
    else:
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
    ax.set_title(f"{title}{', ' if title else ''}t = {frame['time']:.4g} s")
    fig.colorbar(circles, ax=ax, label="diameter (µm)", fraction=0.05, shrink=min(1.0, 3 * aspect))
    return _save(fig, path)


def plot_coordination_pdf(counts, time: float, path: Path, title: str = "") -> Path:
    """Coordination-number PDF (docs/model.md §10, Fig. 6a) of one frame."""
    k, p = coordination_pdf(counts)
    fig = Figure(figsize=(5, 3.5))
    ax = fig.subplots()
    ax.bar(k, p, width=0.8)
    ax.set_xlabel("coordination number")
    ax.set_ylabel("probability")
    ax.set_title(f"{title}{', ' if title else ''}t = {time:.4g} s, mean {np.mean(counts):.3g}")
    return _save(fig, path)


def plot_gas_fraction(eps, cell_size, path: Path, times=None, title: str = "") -> Path:
    """Gas-fraction maps averaged over x (y across, z up; docs/model.md §10, Figs. 2, 7), one panel
    per frame, colour scale 0.3–1. `eps`: (nx, ny, nz) or (frames, nx, ny, nz); `cell_size`: h
    (m), or (hx, hy, hz); `times` (s), one per frame, title the panels."""
    maps = np.asarray(eps, dtype=float)
    maps = maps[None] if maps.ndim == 3 else maps
    if maps.ndim != 4:
        raise ValueError(f"eps: shape {np.shape(eps)}, expected (nx, ny, nz) or "
                         f"(frames, nx, ny, nz)")
    if times is not None and len(times) != len(maps):
        raise ValueError(f"times: {len(times)} given for {len(maps)} frames")
    _, hy, hz = np.broadcast_to(np.asarray(cell_size, dtype=float), (3,)) * 1e3
    ny, nz = maps.shape[2:]
    panel_width = max(4.2 * ny * hy / (nz * hz), 0.9)  # inches, for 4.2 inch tall maps
    fig = Figure(figsize=(1.5 + len(maps) * (panel_width + 0.3), 5.0))
    axes = fig.subplots(1, len(maps), sharey=True, squeeze=False)[0]
    for k, (ax, m) in enumerate(zip(axes, maps.mean(axis=1))):
        image = ax.imshow(m.T, origin="lower", extent=(0.0, ny * hy, 0.0, nz * hz), vmin=0.3,
                          vmax=1.0, cmap="viridis", interpolation="nearest")
        ax.set_xlabel("y (mm)")
        if times is not None:
            ax.set_title(f"t = {times[k]:.3g} s", fontsize=7)
    axes[0].set_ylabel("z (mm)")
    fig.suptitle(title)
    fig.colorbar(image, ax=list(axes), label="gas fraction ε")
    return _save(fig, path)


def plot_pressure_history(time, dp, weight_per_area: float | None, path: Path,
                          title: str = "") -> Path:
    """ΔP against time (§10) at a constant inlet, beside the bed's weight per area (the ΔP of a
    fluidized bed, Fig. 9's plateau)."""
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    ax.plot(time, dp, lw=0.8, color="0.3", label="ΔP")
    if weight_per_area is not None:
        ax.axhline(weight_per_area, color="C2", ls=":", label=f"weight / area "
                   f"{weight_per_area:.3g} Pa")
    return _save_pressure_axes(fig, ax, "time (s)", title, path)


def _save_pressure_axes(fig: Figure, ax, xlabel: str, title: str, path: Path) -> Path:
    """The ΔP plots' axes from 0, labels, grid and legend; saved."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("pressure drop ΔP (Pa)")
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=0.0)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def plot_pressure_drop(u, dp, fit: FluidizationFit | None, path: Path, title: str = "") -> Path:
    """ΔP against superficial U (§10, Fig. 9) with, from `fit` (`minimum_fluidization`; None for
    the bare curve), the fixed-bed line, the measured plateau, the weight per area, u_mf and the
    bubbling onset."""
    u, dp = np.asarray(u, dtype=float), np.asarray(dp, dtype=float)
    order = np.argsort(u, kind="stable")
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    ax.plot(u[order] * 1e3, dp[order], ".-", ms=3, lw=0.6, color="0.3", label="ΔP")
    if fit is not None:
        u_line = fit.u_mf if fit.fluidized else u.max()
        ax.plot([0.0, u_line * 1e3], [0.0, fit.slope * u_line], "C0--",
                label=f"fixed bed, {fit.slope:.3g} Pa s/m")
        ax.axhline(fit.weight_per_area, color="C2", ls=":", label="weight / area")
        if fit.fluidized:
            ax.axhline(fit.plateau, color="C0", lw=0.8, label=f"plateau {fit.plateau:.3g} Pa")
            ax.axvline(fit.u_mf * 1e3, color="C1", label=f"u_mf = {fit.u_mf * 1e3:.3g} mm/s")
        if np.isfinite(fit.u_bubbling):
            ax.axvline(fit.u_bubbling * 1e3, color="C3",
                       label=f"bubbling from {fit.u_bubbling * 1e3:.3g} mm/s")
    return _save_pressure_axes(fig, ax, "superficial inlet velocity U (mm/s)", title, path)


def plot_run(h5_path: str | os.PathLike, out_dir: str | os.PathLike) -> list[Path]:
    """Write `<stem>_series.png`, `<stem>_pressure_drop.png` (ΔP(t) beside the bed's weight
    per area at a constant inlet, ΔP(U) under a ramp), `<stem>_side.png` (the whole column),
    `<stem>_coordination.png` and `<stem>_gas_fraction.png` (the last three from the final
    frame; each only when its data was recorded), titled with the scene; returns the paths."""
    h5_path, out_dir = Path(h5_path), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = h5_path.stem
    meta = io.read_metadata(h5_path)
    scene, config = meta.get("scene", stem), meta.get("config", {})
    written = []
    series = io.read_series(h5_path)
    frames = io.frame_times(h5_path).size
    last = io.read_frame(h5_path, -1) if frames else {}
    if "time" in series and series["time"].size:
        written.append(plot_series(series, out_dir / f"{stem}_series.png", scene))
    if "inlet_velocity" in series and "pressure_drop" in series and series["pressure_drop"].size:
        written.append(_pressure_plot(series, last, config, out_dir / f"{stem}_pressure_drop.png",
                                      scene))
    if "radius" in last:
        box = config["box"] if "box" in config else None
        written.append(plot_side_view(last, out_dir / f"{stem}_side.png", None if box is None
                                      else (box["lx"], box["ly"], box["lz"]), scene))
    if "coordination" in last:
        written.append(plot_coordination_pdf(last["coordination"], last["time"],
                                             out_dir / f"{stem}_coordination.png", scene))
    if "gas_fraction" in last.get("grid", {}):
        grid = last["grid"]
        written.append(plot_gas_fraction(grid["gas_fraction"], grid["spacing"],
                                         out_dir / f"{stem}_gas_fraction.png",
                                         times=[last["time"]], title=scene))
    return written


def _pressure_plot(series, last: dict, config: dict, path: Path, scene: str) -> Path:
    """ΔP(U) under a ramp; ΔP(t) with the weight per area (from the scene's box, material and
    gravity, and the particles of the last frame) at a constant inlet."""
    u, dp = series["inlet_velocity"], series["pressure_drop"]
    if np.ptp(u) > 1e-9 * max(np.max(np.abs(u)), 1e-30):
        return plot_pressure_drop(u, dp, None, path, f"{scene}: ΔP against the inlet velocity")
    weight = None
    if "radius" in last and {"box", "material", "dem"} <= set(config):  # a scene's record
        if config["dem"]["gravity"] > 0:
            weight = weight_per_area(config, last["radius"])
    return plot_pressure_history(series["time"], dp, weight, path,
                                 f"{scene}: U = {u[0] * 1e3:.3g} mm/s")


def _member_label(row: dict) -> str:
    return ", ".join(f"{k.split('.')[-1]} = {v:g}" if isinstance(v, float) else
                     f"{k.split('.')[-1]} = {v}" for k, v in row["settings"].items()) or row["name"]


def plot_study_pdfs(rows: list[dict], key: str, label: tuple[float, str], path: Path,
                    title: str = "", empty: str = "no samples") -> Path:
    """One PDF (`measures[key]` of `jaxbed.report.measure`) per study member, with its sample
    count in the legend (docs/studies.md); `label`: (scale of x from SI, the x label). With no
    samples in any member the axes say `empty`."""
    scale, xlabel = label
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    for row in rows:
        pdf = row["measures"].get(key)
        if pdf and pdf["samples"]:
            style = {"drawstyle": "steps-mid"} if key != "coordination_pdf" else {"marker": "o"}
            ax.plot(np.asarray(pdf["x"]) * scale, np.asarray(pdf["density"]) / scale,
                    label=f"{_member_label(row)} (n = {pdf['samples']})", **style)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("probability" if key == "coordination_pdf" else "probability density")
    ax.set_title(title)
    if ax.lines:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, f"{empty} in any member", transform=ax.transAxes, ha="center",
                va="center", color="0.4")
        ax.set_xticks([])
        ax.set_yticks([])
    return _save(fig, path)


def plot_study_ramps(rows: list[dict], path: Path, title: str = "") -> Path:
    """Fig. 9 of a study: ΔP over the weight per area against U, one line per member with a
    ramped inlet (`measures["ramp"]` of `jaxbed.report.measure`), and its u_mf (dashed), the
    onset of ΔP fluctuations (dotted), of steady central bubbles (dash-dot) and of steady
    bubbles in the bed, wall-touching ones too (dash-dot-dot), where found."""
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    for k, row in enumerate(r for r in rows if "ramp" in r["measures"]):
        ramp, colour = row["measures"]["ramp"], f"C{k}"
        u = np.asarray(ramp["u"]) * 1e3
        ax.plot(u, np.asarray(ramp["pressure_drop"]) / row["measures"]["weight_per_area"],
                lw=0.7, color=colour, label=_member_label(row))
        for key, style in (("u_mf", "--"), ("u_bubbling", ":"), ("u_bubbles", "-."),
                           ("u_bed_bubbles", (0, (6, 2, 1, 2, 1, 2)))):
            if np.isfinite(ramp.get(key, np.nan)):
                ax.axvline(ramp[key] * 1e3, color=colour, ls=style, lw=1.0)
    ax.axhline(1.0, color="0.5", lw=0.6)
    ax.set_xlabel("superficial inlet velocity U (mm/s)")
    ax.set_ylabel("ΔP / (weight per area)")
    ax.set_title(f"{title}\nu_mf dashed, ΔP fluctuations dotted, steady central bubbles "
                 "dash-dot, steady bubbles in the bed dash-dot-dot", fontsize=8)
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7)
    return _save(fig, path)


def plot_study_means(rows: list[dict], varied: list[str], keys, labels: dict, path: Path,
                     title: str = "") -> Path:
    """Time averages with their errors against the first varied value, one line per
    combination of the others (docs/studies.md); `labels[key]`: (scale from SI, the y label).
    A measure no member has a value of (no bubbles anywhere) gets no panel."""
    keys = [k for k in keys
            if any(np.isfinite(r["measures"].get(k, {}).get("mean", np.nan)) for r in rows)]
    fig = Figure(figsize=(6, 2.1 * max(len(keys), 1)), layout="constrained")
    axes = fig.subplots(max(len(keys), 1), 1, sharex=True, squeeze=False)[:, 0]
    first, rest = varied[0], varied[1:]
    groups: dict = {}
    for row in rows:
        groups.setdefault(tuple(str(row["settings"][k]) for k in rest), []).append(row)
    numeric = all(isinstance(r["settings"][first], (int, float)) for r in rows)
    for ax, key in zip(axes, keys):
        scale, label = labels[key]
        for group, members in groups.items():
            members = sorted(members, key=lambda r: r["settings"][first]) if numeric else members
            have = [r for r in members if key in r["measures"]]
            x = [r["settings"][first] if numeric else str(r["settings"][first]) for r in have]
            ax.errorbar(x, [scale * r["measures"][key]["mean"] for r in have],
                        yerr=[scale * r["measures"][key]["error"] for r in have], marker="o",
                        capsize=3,
                        label=", ".join(f"{k.split('.')[-1]} = {v}" for k, v in zip(rest, group)))
        ax.set_ylabel(textwrap.fill(label, 24), fontsize=8)
        values = [r["settings"][first] for r in rows]
        if numeric and min(values) > 0 and max(values) >= 10 * min(values):
            ax.set_xscale("log")
    if not keys:
        axes[0].text(0.5, 0.5, "no measures", transform=axes[0].transAxes, ha="center")
    fig.align_ylabels(axes)
    axes[-1].set_xlabel(first)
    axes[0].set_title(title)
    if rest and keys:
        axes[0].legend(fontsize=7)
    return _save(fig, path)
