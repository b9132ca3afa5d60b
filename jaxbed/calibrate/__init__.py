"""Calibration of contact parameters, through the library's own simulations.

- `two_body`: to two-body collisions (docs/model.md §3, §4) — Tsuji α from a restitution
  (`fit_alpha`), (α, Δγ) from a rebound curve or Δγ from a critical velocity (`fit_adhesion`),
  by optax L-BFGS (`minimize`).
- `beds`: to bed measurements (docs/gradients.md) — (α, Δγ, μ) from the observables of many
  short coupled windows of a bed, by Levenberg–Marquardt with forward-mode AD Jacobians
  (`beds.fit`), against Nelder–Mead on the same residuals (`beds.fit_derivative_free`).
"""

from jaxbed.calibrate import beds
from jaxbed.calibrate.two_body import (
    ALPHA_STAGES, CONSTANT_ADHESION, NO_ADHESION, AdhesionFit, AlphaFit, Minimum, fit_adhesion,
    fit_alpha, make_rebound_curve, make_rebound_loss, make_restitution, minimize)

__all__ = ["beds", "ALPHA_STAGES", "CONSTANT_ADHESION", "NO_ADHESION", "AdhesionFit", "AlphaFit",
           "Minimum", "fit_adhesion", "fit_alpha", "make_rebound_curve", "make_rebound_loss",
           "make_restitution", "minimize"]
