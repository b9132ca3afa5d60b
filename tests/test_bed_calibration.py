"""Calibration to bed measurements (`jaxbed.calibrate.beds`): the fitting machinery against a
model whose answer is known, its spread against Monte Carlo, and the refusals. The coupled
windows themselves are exercised by notebooks/05 (their Jacobian against central differences,
a fit from 2× off) and measured by benchmarks/bed_calibration.py."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxbed
from jaxbed.calibrate import beds
from jaxbed.scenes import load_scene

FIELDS = ("alpha", "friction")
TRUTH = {"alpha": 0.3, "friction": 0.4}
RATES = jnp.array([[1.0, 0.2], [0.3, 1.5], [0.7, 0.7], [2.0, 0.1]])  # (K windows, fields)


def power_law(log_params, windows):
    """Observables (K, 2 steps, 2 kinds) = prefactor × α^a_k μ^b_k: smooth, identifiable."""
    scale = jnp.exp(RATES @ log_params)  # (K,)
    values = windows[:, :, None] * scale[:, None, None] * jnp.array([1.0, 3.0])
    return values, jnp.ones(values.shape[0], dtype=bool)


WINDOWS = jnp.array([[1.0, 2.0], [0.5, 1.0], [2.0, 1.5], [1.0, 0.3]])


def test_levenberg_marquardt_recovers_known_parameters_from_2x_off_and_nelder_mead_gets_close():
    target = beds.measure(power_law, WINDOWS, TRUTH, FIELDS)
    residuals = beds.make_residuals(power_law, WINDOWS, target, FIELDS)
    for factor in (2.0, 0.5):
        start = {f: v * factor for f, v in TRUTH.items()}
        fit = beds.fit(residuals, start)
        assert fit.converged and fit.jacobians > 0
        assert fit.values == pytest.approx(TRUTH, rel=1e-6)
        assert fit.cost_history[0] > 1e-2 > 1e-12 > fit.cost_history[-1]
        free = beds.fit_derivative_free(residuals, start, max_evaluations=200)
        assert free.jacobians == 0 and free.evaluations <= 210
        assert free.values == pytest.approx(TRUTH, rel=1e-3)


def test_predicted_spread_matches_fits_to_noisy_measurements():
    """Gauss–Newton's spread against the spread of fits to 100 noisy experiments (a linear
    enough model at 1 % noise: they agree within the sampling error of 100 fits, ≈ 7 %)."""
    target = beds.measure(power_law, WINDOWS, TRUTH, FIELDS)
    predicted = beds.predicted_spread(beds.make_residuals(power_law, WINDOWS, target, FIELDS),
                                      TRUTH, target, 0.01)
    fitted = []
    for seed in range(100):
        noisy = beds.with_noise(target, 0.01, seed)
        fit = beds.fit(beds.make_residuals(power_law, WINDOWS, noisy, FIELDS), TRUTH)
        fitted.append(fit.log_params)
    observed = np.std(fitted, axis=0, ddof=1)
    for k, field in enumerate(FIELDS):
        assert observed[k] == pytest.approx(predicted[field], rel=0.2)


def test_a_failed_window_stops_the_fit_and_is_named():
    def failing(log_params, windows):
        values, ok = power_law(log_params, windows)
        return values, ok.at[2].set(False)

    target = beds.measure(power_law, WINDOWS, TRUTH, FIELDS)
    residuals = beds.make_residuals(failing, WINDOWS, target, FIELDS)
    with pytest.raises(RuntimeError, match=r"windows \[2\]"):
        beds.fit(residuals, TRUTH)


def test_bad_calibrations_are_refused():
    with pytest.raises(ValueError, match="friction"):
        beds.log_params({"alpha": 0.1}, FIELDS)
    with pytest.raises(ValueError, match="> 0"):
        beds.log_params({"alpha": 0.1, "friction": 0.0}, FIELDS)
    with pytest.raises(ValueError, match="give the fields"):
        beds.make_residuals(power_law, WINDOWS, np.ones((4, 2, 2)))
    recorded = lambda x, w: power_law(x, w)  # noqa: E731
    recorded.fields = FIELDS
    with pytest.raises(ValueError, match="built for"):
        beds.measure(recorded, WINDOWS, TRUTH, FIELDS[::-1])
    with pytest.raises(ValueError, match="zero in every window"):
        beds.make_residuals(power_law, WINDOWS, np.zeros((4, 2, 2)), FIELDS)
    scene = load_scene("demo")
    model, state = jaxbed.build(dataclasses.replace(
        scene, particles=dataclasses.replace(scene.particles, count=20)))
    with pytest.raises(ValueError, match="not fields of jaxbed.Material"):
        beds.make_window_observables(model, 647, 1, ("alpha", "stickiness"))
    with pytest.raises(ValueError, match="n_sub >= "):
        beds.make_windows(model, [state], 10)
    with pytest.raises(ValueError, match="needs a scene with gas"):
        beds.make_windows(dataclasses.replace(model, gas=None), [state], 647)
