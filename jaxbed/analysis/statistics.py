"""Time averages of correlated samples with honest uncertainties (docs/model.md §10): the
blocking method of Flyvbjerg & Petersen (J. Chem. Phys. 91, 461, 1989)."""

from __future__ import annotations

import dataclasses

import numpy as np

MIN_BLOCKS = 4  # the coarsest blocking level kept: fewer blocks give no error estimate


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
    """Mean and standard error of a series of correlated samples: the samples are averaged in
    pairs again and again; at each level the naive standard error of the block means is
    computed, and the error is read where it stops growing (two successive levels agreeing
    within their own uncertainty), else at the coarsest level with ≥ MIN_BLOCKS blocks."""
    x = np.asarray(samples, dtype=float).ravel()
    if x.size < 2 or not np.all(np.isfinite(x)):
        raise ValueError(f"block_average: needs >= 2 finite samples (got {x.size})")
    levels = []  # (error, its uncertainty, block length)
    block = 1
    while x.size >= MIN_BLOCKS:
        err = np.std(x, ddof=1) / np.sqrt(x.size)
        levels.append((err, err / np.sqrt(2.0 * (x.size - 1)), block))
        x = 0.5 * (x[: x.size // 2 * 2:2] + x[1: x.size // 2 * 2:2])
        block *= 2
    mean = float(np.mean(np.asarray(samples, dtype=float)))
    n = int(np.asarray(samples).size)
    if not levels:  # 2 or 3 samples: the naive error
        return Average(mean, float(np.std(samples, ddof=1) / np.sqrt(n)), n, 1, False)
    for (err, sigma, size), (nxt, nsigma, _) in zip(levels, levels[1:]):
        if err > 0 and abs(nxt - err) <= np.hypot(sigma, nsigma):
            return Average(mean, float(max(err, nxt)), n, size, True)
    err, _, size = max(levels, key=lambda level: level[0])
    return Average(mean, float(err), n, size, False)
