"""Soft particles calibrated to collide like stiff ones (`jaxbed.calibrate.reduced`, docs/model.md
§4): the velocity-scale rule against dimensional analysis, the gradient fit against that rule,
the cohesion trade-off, and a bed's approach speeds against a constructed frame."""

import numpy as np
import pytest

from jaxbed import ContactModel, Material, collision
from jaxbed.calibrate import reduced

STIFF = Material(youngs_modulus=3.162e8)
D = 60e-6
V_C = 1.0016e-4  # the stiff pair's critical velocity at N_c = 50 (m/s)


@pytest.mark.parametrize("adhesion", ["constant", "jkr"])
def test_the_velocity_scale_rule_keeps_head_on_collisions_exactly(adhesion):
    """With constant adhesion, and with JKR (docs/model.md §4), the head-on equation, its Δt
    rule and its sticking test depend on E and Δγ only through the velocity scale: the rule's
    rebounds are the target's to rounding, the unscaled soft pair's are not (it sticks below
    4.6 v_c with the constant law)."""
    soft = reduced.velocity_scale_rule(STIFF, 3.162e6, D)
    assert soft.work_of_adhesion == pytest.approx(5e-5 * 0.01**0.4, rel=1e-12)  # (E*_s/E*_t)^{2/5}
    model = ContactModel(adhesion=adhesion, friction=False)
    v_c = V_C if adhesion == "constant" else float(
        collision.critical_velocity(STIFF, D, D, model=model).velocity)
    speeds = np.array([1.2, 2.0, 10.0, 50.0]) * v_c
    want, got = (np.asarray(collision.head_on(m, D, D, speeds, model=model).rebound)
                 for m in (STIFF, soft))
    np.testing.assert_allclose(got, want, rtol=1e-8)
    unscaled = collision.head_on(STIFF.replace(youngs_modulus=3.162e6), D, D, speeds, model=model)
    assert bool(np.all(np.asarray(unscaled.stuck)[:2]))


def test_the_fit_finds_the_rule_from_the_unscaled_material_and_the_cohesion_trades_against_it():
    sample = reduced.impacts(np.array([1.5, 5.0, 20.0]) * V_C, angles=(0.0, 0.5))
    fit = reduced.reduced_stiffness(STIFF, 3.162e6, D, sample=sample,
                                    fit=("work_of_adhesion",), max_iterations=25)
    rule, rule_residual, rule_cohesion = fit.rules["velocity_scale"]
    assert fit.converged
    assert fit.material.work_of_adhesion == pytest.approx(rule.work_of_adhesion, rel=0.01)
    assert fit.residual <= 1.05 * rule_residual < 1e-3 < 0.1 < fit.rules["unscaled"][1]
    assert fit.critical_velocity["fit"] == pytest.approx(fit.critical_velocity["target"],
                                                         rel=0.01)
    assert fit.cohesion == pytest.approx(rule_cohesion, rel=0.01) and rule_cohesion < 0.2
    kept = reduced.reduced_stiffness(STIFF, 3.162e6, D, sample=sample, fit=("work_of_adhesion",),
                                     cohesion_weight=1e4, max_iterations=25)
    assert kept.cohesion == pytest.approx(1.0, abs=0.01) and kept.residual > 0.1


def test_approach_speeds_are_those_of_near_pairs_closing_in_across_the_periodic_x_face():
    box = (0.36e-3, 1e-3, 1e-3)
    r = np.full(6, 30e-6)
    x = np.array([[0.355e-3, 0.5e-3, 0.5e-3], [0.059e-3, 0.5e-3, 0.5e-3],  # 4 µm apart across x
                  [0.1e-3, 0.2e-3, 0.2e-3], [0.1e-3, 0.264e-3, 0.2e-3],  # 4 µm apart, receding
                  [0.2e-3, 0.8e-3, 0.8e-3], [0.2e-3, 0.859e-3, 0.8e-3]])  # touching
    v = np.zeros_like(x)
    v[0, 0], v[1, 0] = 0.003, -0.002  # closing at 5 mm/s along x
    v[3, 1] = 0.01
    v[5, 1] = -0.01
    speeds = reduced.approach_speeds(x, v, r, box, gap=6e-6)
    np.testing.assert_allclose(speeds, [0.005], rtol=1e-12)
    assert reduced.approach_speeds(x, v, r, box, gap=3e-6).size == 0


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="speeds: a list of normal approach speeds > 0"):
        reduced.impacts([0.0])
    with pytest.raises(ValueError, match=r"fit = \('stiffness',\): name some of"):
        reduced.reduced_stiffness(STIFF, 3.162e6, sample=reduced.impacts([1e-3]),
                                  fit=("stiffness",))
    with pytest.raises(ValueError, match="without adhesion a softer particle collides"):
        reduced.reduced_stiffness(STIFF, 3.162e6, sample=reduced.impacts([1e-3]),
                                  model=ContactModel(adhesion="none"))
