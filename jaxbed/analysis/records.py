"""The paper's measurements read from a record file (`jaxbed.io.Recorder`, docs/model.md §10):
coordination numbers per frame, the tangential force ratios of a frame's contacts (needs a run
with `record_contacts`), the gas fraction fields for the bubble analysis, and a fluidized bed's
ΔP against its weight, its expansion and its profiles across the width."""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

from jaxbed import io
from jaxbed.analysis import fluidization
from jaxbed.analysis.forces import contact_force_ratios
from jaxbed.analysis.statistics import block_average


def coordination(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(frame times (s), contacts per particle (frames, N)) of every frame (Figs. 6, 11, 12)."""
    times = io.frame_times(path)
    return times, np.stack([io.read_frame(path, k)["coordination"] for k in range(len(times))])


def force_ratios(path: str | os.PathLike, frame: int = -1,
                 friction: float | None = None) -> np.ndarray:
    """|f_t| / (μ_f F_pull-off) of every particle–particle contact of `frame` (Fig. 13); μ_f
    defaults to the record's scene material. Raises ValueError for a record without contacts
    (run with `record_contacts`) or without adhesion (no pull-off force)."""
    contacts = io.read_frame(path, frame).get("contacts")
    if contacts is None:
        raise ValueError(f"{path}: frame {frame} holds no contacts; run with record_contacts")
    if friction is None:
        friction = io.read_metadata(path)["config"]["material"]["friction"]
    return contact_force_ratios(contacts, friction)


def gas_fractions(path: str | os.PathLike) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """(frame times (s), ε of each frame indexed (x, y, z), the cells' sides (3,) (m)) for
    `bubbles.find`; raises ValueError for a record without gas."""
    times = io.frame_times(path)
    frames = [io.read_frame(path, k).get("grid") for k in range(len(times))]
    if not frames or frames[0] is None:
        raise ValueError(f"{path}: the frames hold no gas fields")
    return times, [g["gas_fraction"] for g in frames], grid_spacing(frames[0])


def grid_spacing(grid: dict) -> np.ndarray:
    """The sides (h_x, h_y, h_z) (m) of a frame's gas cells (`grid["spacing"]`, one number for
    cubes)."""
    return np.broadcast_to(np.asarray(grid["spacing"], dtype=float), (3,)).copy()


def _frames_since(path, since: float) -> list[int]:
    times = io.frame_times(path)
    chosen = [k for k, t in enumerate(times) if t >= since]
    if not chosen:
        raise ValueError(f"{path}: no frame at or after t = {since} s (last: {times[-1]:.4g} s)")
    return chosen


def width_profiles(path: str | os.PathLike, heights, since: float = 0.0):
    """`fluidization.width_profiles` at `heights` (m) over the frames at or after `since` (s):
    time-averaged gas fraction and particle vertical velocity across the width."""
    frames = [io.read_frame(path, k) for k in _frames_since(path, since)]
    if "grid" not in frames[0]:
        raise ValueError(f"{path}: the frames hold no gas fields")
    cell = grid_spacing(frames[0]["grid"])
    return fluidization.width_profiles(
        heights, np.stack([f["grid"]["gas_fraction"] for f in frames]),
        np.stack([f["position"] for f in frames]), np.stack([f["velocity"] for f in frames]),
        cell)


def weight_per_area(config: dict, radius, buoyant: bool = False) -> float:
    """The bed's weight per cross-section (Pa) of a record's scene (`config`, its metadata) and
    particle radii; `buoyant`: less the gas the particles displace (`bed_weight_per_area`)."""
    volumes = 4.0 / 3.0 * np.pi * np.asarray(radius) ** 3
    box = [config["box"][a] for a in ("lx", "ly", "lz")]
    gas_density = config["gas"]["density"] if buoyant and "gas" in config else 0.0
    return fluidization.bed_weight_per_area(config["material"]["density"] * volumes, box,
                                            config["dem"]["gravity"], gas_density, volumes)


class BedState(NamedTuple):
    """A fluidized bed's means over frames at or after `since` (§10)."""

    since: float  # s
    pressure_drop: float  # mean ΔP of the series (Pa)
    pressure_drop_sd: float  # its standard deviation (Pa): the bubbles' fluctuations
    pressure_drop_error: float  # the mean's standard error, block-averaged (Pa)
    weight_per_area: float  # the bed's buoyant weight over the cross-section (Pa)
    height: float  # mean bed height, 99 % of the particle volume below (m)
    height_error: float  # the mean's standard error over the frames, block-averaged (m)
    packed_height: float  # the same particles at a solid fraction of 0.6 (m)


def bed_state(path: str | os.PathLike, since: float = 0.0, packed_fraction: float = 0.6):
    """ΔP against the weight and the bed's expansion (H against the packed height) of a
    record's frames and series at or after `since` (s)."""
    meta = io.read_metadata(path)["config"]
    series = io.read_series(path)
    late = series["time"] >= since
    if not np.any(late):
        raise ValueError(f"{path}: no series point at or after t = {since} s")
    frames = [io.read_frame(path, k) for k in _frames_since(path, since)]
    radius = frames[0]["radius"]
    volume = float(np.sum(4.0 / 3.0 * np.pi * radius**3))
    heights = block_average([fluidization.bed_height(f["position"], f["radius"]) for f in frames])
    dp = series["pressure_drop"][late]
    dp_mean = block_average(dp)
    area = meta["box"]["lx"] * meta["box"]["ly"]
    return BedState(since, dp_mean.mean, float(np.std(dp)), dp_mean.error,
                    weight_per_area(meta, radius, buoyant=True), heights.mean, heights.error,
                    volume / (area * packed_fraction))
