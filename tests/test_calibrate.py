"""Calibration by gradient descent through the collision (jaxbed.calibrate; docs/model.md §3, §4)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbed import calibrate, collision, damping
from jaxbed.contact import ContactModel
from jaxbed.materials import Material

D = 60e-6
TRUE_ALPHA, TRUE_GAMMA = 0.2, 1e-4  # the "unknown" material of the adhesive fits


@pytest.fixture(scope="module")
def alpha_fit():
    return calibrate.fit_alpha(0.85)


def test_fit_alpha_agrees_with_the_restitution_table(alpha_fit):
    # The table integrates the dimensionless collision by DOP853 (to ~1e-11); the fit descends
    # through the discrete collision at N_c = 40 000, whose e is off by ≈ 0.15/N_c² ≈ 1e-10
    # (second order, docs/model.md §6). Measured: Δα = +1.2e-10 (the point law's: 2.8e-7).
    table = float(damping.alpha_from_restitution(0.85))
    assert table == pytest.approx(0.11552, abs=1e-5)
    assert alpha_fit.converged
    assert abs(alpha_fit.alpha - table) < 1e-8
    assert abs(alpha_fit.restitution - 0.85) < 1e-9


def test_fitted_alpha_reproduces_e_in_a_finer_collision(alpha_fit):
    # At twice the fit's N_c the error of e is ≈ 2.5e-11 (second order; the point law's: 3.5e-7).
    e = calibrate.make_restitution(steps_per_period=80_000)(alpha_fit.alpha)
    assert abs(float(e) - 0.85) < 1e-6


def test_fit_alpha_loss_decreases_at_every_stage(alpha_fit):
    assert alpha_fit.steps_per_period == calibrate.ALPHA_STAGES
    for history, iterations in zip(alpha_fit.loss_history, alpha_fit.iterations):
        assert len(history) == iterations + 1
        assert np.all(np.diff(history) <= 0.0)
        assert history[-1] < history[0]
    assert alpha_fit.loss_history[-1][-1] <= 1e-18


def test_restitution_gradient_matches_the_table_slope():
    # AD through the non-adhesive collision against de/dα of the independent DOP853 table.
    alpha = damping.alpha_from_restitution(0.85)
    slope = jax.grad(calibrate.make_restitution(steps_per_period=2000))(alpha)
    h = 1e-3
    table = (damping.restitution_from_alpha(alpha + h)
             - damping.restitution_from_alpha(alpha - h)) / (2 * h)
    assert float(slope) == pytest.approx(float(table), rel=5e-3)  # measured: 1.3e-3


def test_rebound_gradient_matches_the_slope_across_many_steps():
    # Over ±2 % in Δγ the contact gains and loses dozens of steps. The point law's rebound
    # jumped by ≈ F_a Δt/m* at each (residual about a quadratic 9.4e-4 of the rebound, AD
    # −1.3e-5 m/s per unit ln Δγ against a slope of −2.2e-4). The swept law (docs/model.md §6)
    # moves the contact's end continuously: measured residual 5e-6, AD within 0.3 % of the
    # quadratic's local slope at every point.
    curve = calibrate.make_rebound_curve(Material(), D, 2 * 5.6e-4, steps_per_period=200)
    rebound = lambda log_gamma: curve(TRUE_ALPHA, TRUE_GAMMA * jnp.exp(log_gamma)).rebound
    h = jnp.linspace(-0.02, 0.02, 21)
    values = np.asarray(jax.vmap(rebound)(h))
    quadratic = np.polyfit(np.asarray(h), values, 2)
    assert np.std(values - np.polyval(quadratic, h)) < 2e-5 * values.mean()
    gradients = np.asarray(jax.vmap(jax.grad(rebound))(h))
    np.testing.assert_allclose(gradients, np.polyval(np.polyder(quadratic), np.asarray(h)),
                               rtol=0.02)


@pytest.fixture(scope="module")
def target_curve():
    """Rebounds of the library's own (unsmoothed) head-on collision at the fit's N_c."""
    truth = Material(alpha=TRUE_ALPHA, work_of_adhesion=TRUE_GAMMA)
    speeds = 5.6e-4 * np.array([1.5, 2.0, 3.0, 5.0, 8.0, 12.0])  # v_c ≈ 5.6e-4 m/s for truth
    out = collision.head_on(truth, D, D, jnp.asarray(speeds), model=calibrate.CONSTANT_ADHESION,
                            steps_per_period=200)
    assert not np.any(out.stuck)
    return speeds, np.asarray(out.rebound)


def test_fit_adhesion_recovers_alpha_and_work_of_adhesion(target_curve):
    # The targets are the same discrete map the fit runs (N_c = 200, swept law, smooth in its
    # parameters): measured errors 1.2e-9 in α, 4.1e-9 in Δγ (the point law's exit-step jitter
    # had left 0.18 % and 0.77 % after smoothing).
    speeds, rebounds = target_curve
    fit = calibrate.fit_adhesion(Material(), D, speeds=speeds, rebounds=rebounds)
    assert fit.alpha == pytest.approx(TRUE_ALPHA, rel=1e-6)
    assert fit.work_of_adhesion == pytest.approx(TRUE_GAMMA, rel=1e-6)
    assert fit.loss_history[-1] < 1e-3 * fit.loss_history[0]
    history = fit.loss_history
    # non-increasing up to the smoothed rebound's rounding (≈ 1e-7 of the loss at the floor)
    assert fit.converged and np.all(np.diff(history) <= 1e-6 * history[1:])


def test_fit_adhesion_to_critical_velocity():
    # Independent check of the Δγ^{5/6} scaling: the bisection at the fitted Δγ finds the target
    # v_c (both bisections resolve v_c to ~5e-7).
    model = calibrate.CONSTANT_ADHESION
    target = collision.critical_velocity(Material(work_of_adhesion=2e-4), D, D, model=model,
                                         steps_per_period=200).velocity
    fit = calibrate.fit_adhesion(Material(), D, critical_velocity=float(target))
    assert fit.converged
    assert fit.alpha == pytest.approx(float(Material().damping_constant()), rel=1e-12)
    assert fit.work_of_adhesion == pytest.approx(2e-4, rel=1e-5)


@pytest.mark.parametrize("call, match", [
    (lambda: calibrate.fit_alpha(1.5), "target_restitution"),
    (lambda: calibrate.fit_alpha(0.85, alpha_init=0.0), "alpha_init"),
    (lambda: calibrate.fit_adhesion(critical_velocity=1e-3, speeds=[1e-3]), "either"),
    (lambda: calibrate.fit_adhesion(), "either"),
    (lambda: calibrate.fit_adhesion(speeds=[1e-3, 2e-3], rebounds=[0.0, 0.0]), "sticks"),
    (lambda: calibrate.fit_adhesion(critical_velocity=1e-3,
                                    model=ContactModel(adhesion="dmt")), "constant"),
    (lambda: calibrate.minimize(lambda x: x**2, 1.0, max_iterations=0), "max_iterations"),
])
def test_bad_input_is_refused(call, match):
    with pytest.raises(ValueError, match=match):
        call()
