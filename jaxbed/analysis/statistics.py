"""Time averages of correlated samples with honest uncertainties (docs/studies.md, 'Errors of
time averages'): the blocking method of Flyvbjerg & Petersen (J. Chem. Phys. 91, 461, 1989),
the block length chosen by the criterion of Lee, Needs & Drummond (Phys. Rev. B 83, 245106,
2011)."""

from __future__ import annotations

import dataclasses

import numpy as np

MIN_BLOCKS = 4  # the coarsest blocking level kept: fewer blocks give no error estimate
# A series whose least-squares line explains more than this share of its variance is still
# moving over its window (a lifted plug, a bed still settling): its time average describes no
# steady state (docs/studies.md, 'Is the window steady?').
DRIFTING_R_SQUARED = 0.5


@dataclasses.dataclass(frozen=True)
class Average:
    """A time average: mean, standard error, the samples it used and the block length (in
    samples) at which the error estimate was read. `independent` is False when the error had
    not yet levelled off at the coarsest level (the samples are correlated over a large part
    of the run, so the error is a lower bound)."""

    mean: float
    error: float
    samples: int
    block: int
    independent: bool


def block_average(samples) -> Average:
    """Mean and standard error of a series of n correlated samples: the samples are averaged
    in pairs again and again; at each level (blocks of B samples) the naive standard error
    s_B of the block means is computed, and the error is read at the smallest B with
    B³ > 2 n (s_B / s_1)⁴ (Lee et al.: blocks long against the correlation time the growth
    s_B / s_1 implies). Where no level with ≥ MIN_BLOCKS blocks meets it, the largest s_B is
    returned as a lower bound, `independent` False: the run is short for the quantity."""
    x = np.asarray(samples, dtype=float).ravel()
    if x.size < 2 or not np.all(np.isfinite(x)):
        raise ValueError(f"block_average: needs >= 2 finite samples (got {x.size})")
    mean, n = float(np.mean(x)), x.size
    if n < MIN_BLOCKS:  # 2 or 3 samples: the naive error
        return Average(mean, float(np.std(x, ddof=1) / np.sqrt(n)), n, 1, False)
    levels = []  # (error, block length)
    block = 1
    while x.size >= MIN_BLOCKS:
        levels.append((float(np.std(x, ddof=1) / np.sqrt(x.size)), block))
        x = 0.5 * (x[: x.size // 2 * 2:2] + x[1: x.size // 2 * 2:2])
        block *= 2
    first = levels[0][0]
    for err, size in levels:
        if first == 0.0 or size**3 > 2 * n * (err / first) ** 4:
            return Average(mean, err, n, size, True)
    err, size = max(levels)
    return Average(mean, err, n, size, False)


def ratio_average(totals, counts) -> Average:
    """The mean of samples pooled over a series of groups (the bubbles of each frame), given
    each group's sum `totals` and size `counts`: Σ totals / Σ counts. Its error is that of a
    ratio of means (the delta method): the blocked error (`block_average`) of the groups'
    residuals (total − mean · count) / mean count, blocked over groups in their order, so it
    does not depend on how the samples are ordered within a group. `samples` is Σ counts,
    `block` a number of groups."""
    totals, counts = np.asarray(totals, dtype=float), np.asarray(counts, dtype=float)
    if totals.shape != counts.shape or totals.ndim != 1 or np.any(counts < 0):
        raise ValueError("ratio_average: needs one total and one count >= 0 per group")
    if counts.sum() <= 0:
        raise ValueError("ratio_average: no samples in any group")
    mean = totals.sum() / counts.sum()
    residuals = block_average((totals - mean * counts) / counts.mean())
    return Average(float(mean), residuals.error, int(counts.sum()), residuals.block,
                   residuals.independent)


@dataclasses.dataclass(frozen=True)
class Drift:
    """The least-squares line through a series over its window: `rate` (units per second),
    `change` (rate × the window's length: how far the series moved along the line),
    `r_squared` (the share of the series' variance the line explains: near 1 for a series
    still moving, near 0 for one fluctuating about its mean) and `drifting`
    (r_squared > DRIFTING_R_SQUARED)."""

    rate: float
    change: float
    r_squared: float
    drifting: bool


def linear_drift(times, samples) -> Drift:
    """The `Drift` of `samples` taken at `times` (s): whether their time average is that of a
    steady state or of a series still on its way somewhere."""
    t, x = (np.asarray(a, dtype=float).ravel() for a in (times, samples))
    if t.shape != x.shape or t.size < 3 or np.ptp(t) <= 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"linear_drift: needs >= 3 finite samples at distinct times "
                         f"(got {x.size})")
    rate, offset = np.polyfit(t, x, 1)
    spread = float(np.var(x))
    r_squared = 1.0 - float(np.var(x - (rate * t + offset))) / spread if spread > 0 else 0.0
    return Drift(float(rate), float(rate * np.ptp(t)), r_squared,
                 r_squared > DRIFTING_R_SQUARED)
