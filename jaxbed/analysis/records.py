"""The paper's measurements read from a record file (`jaxbed.io.Recorder`, docs/model.md §10):
coordination numbers per frame, the tangential force ratios of a frame's contacts (needs a run
with `record_contacts`), and the gas fraction fields for the bubble analysis."""

from __future__ import annotations

import os

import numpy as np

from jaxbed import io
from jaxbed.analysis.forces import contact_force_ratios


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


def gas_fractions(path: str | os.PathLike) -> tuple[np.ndarray, list[np.ndarray], float]:
    """(frame times (s), ε of each frame indexed (x, y, z), the cell size (m)) for
    `bubbles.find`; raises ValueError for a record without gas."""
    times = io.frame_times(path)
    frames = [io.read_frame(path, k).get("grid") for k in range(len(times))]
    if not frames or frames[0] is None:
        raise ValueError(f"{path}: the frames hold no gas fields")
    spacing = np.atleast_1d(frames[0]["spacing"])
    return times, [g["gas_fraction"] for g in frames], float(spacing[0])
