"""How honest the blocked errors of short runs are (docs/studies.md, 'Errors of time averages').

Repeats of synthetic series with a known correlation, as long as a study's measurements (about
100 frames from t = 0.1 to 0.3 s) and longer: an AR(1) process x_k = φ x_(k-1) + η_k
(correlation time (1 + φ)/(1 − φ) samples), and white noise over a weak slow AR(1) drift (the
false plateau a bubble-volume series shows). For each, over `REPEATS` realisations: the true
error of the mean (the spread of the means), the median of `block_average`'s estimate over it,
how often the true mean lies within ± one estimated error (0.68 if the errors were exact) and
how often the estimate says it is `independent` (that it levelled off). Usage, from the
repository root:

    python -m benchmarks.blocking_errors
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from benchmarks import common
from jaxbed.analysis.statistics import block_average

NAME = "blocking_errors"
REPEATS = 1000
SERIES = [  # (samples, φ of the correlated part, its standard deviation, white noise's)
    *[(n, phi, 1.0, 0.0) for n in (100, 256, 1024) for phi in (0.0, 0.5, 0.8, 0.9)],
    *[(n, 0.98, 0.3, 1.0) for n in (100, 256, 1024)],
]


def _series(rng, n: int, phi: float, amplitude: float, white: float) -> np.ndarray:
    """A stationary AR(1) of standard deviation `amplitude` plus white noise."""
    eta = rng.normal(scale=amplitude * np.sqrt(1.0 - phi**2), size=n)
    eta[0] = rng.normal(scale=amplitude)
    return lfilter([1.0], [1.0, -phi], eta) + white * rng.normal(size=n)


def main() -> None:
    rng, rows = np.random.default_rng(0), []
    for n, phi, amplitude, white in SERIES:
        means, errors, independent = [], [], []
        for _ in range(REPEATS):
            avg = block_average(_series(rng, n, phi, amplitude, white))
            means.append(avg.mean)
            errors.append(avg.error)
            independent.append(avg.independent)
        means, errors = np.asarray(means), np.asarray(errors)
        true = float(np.sqrt(np.mean(means**2)))  # the true mean is 0
        rows.append({"samples": n, "phi": phi, "correlated_std": amplitude, "white_std": white,
                     "correlation_time": (1 + phi) / (1 - phi), "true_error": true,
                     "median_estimate_over_true": float(np.median(errors) / true),
                     "coverage_1sigma": float(np.mean(np.abs(means) <= errors)),
                     "independent_fraction": float(np.mean(independent))})
    print(common.format_table(rows, [
        ("samples", "n", "d"), ("phi", "φ", ".2f"), ("white_std", "white", ".1f"),
        ("correlation_time", "τ (samples)", ".1f"), ("true_error", "true error", ".3g"),
        ("median_estimate_over_true", "estimate / true", ".2f"),
        ("coverage_1sigma", "within ±1 error", ".2f"),
        ("independent_fraction", "independent", ".2f")]))
    paths = common.write_results(NAME, rows, {"repeats": REPEATS})
    print("wrote", *paths)


if __name__ == "__main__":
    main()
