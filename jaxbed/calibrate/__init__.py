"""Calibration of contact parameters, through the library's own simulations.

- `two_body`: to two-body collisions (docs/model.md §3, §4) — Tsuji α from a restitution
  (`fit_alpha`), (α, Δγ) from a rebound curve or Δγ from a critical velocity (`fit_adhesion`),
  by optax L-BFGS (`minimize`).
- `reduced`: soft particles that collide like stiff ones — the soft material's (α, Δγ, μ)
  fitted to a stiff target's collisions over a bed's impacts (`reduced.reduced_stiffness`),
  beside the rules it is compared with (docs/model.md §4).
- `beds`: to bed measurements (docs/gradients.md) — (α, Δγ, μ) from the observables of many
  short coupled windows of a bed, by Levenberg–Marquardt with forward-mode AD Jacobians
  (`beds.fit`), against Nelder–Mead on the same residuals (`beds.fit_derivative_free`).
"""

from jaxbed.calibrate import beds, reduced
from jaxbed.calibrate.two_body import (
    ALPHA_STAGES, CONSTANT_ADHESION, NO_ADHESION, AdhesionFit, AlphaFit, Minimum, fit_adhesion,
    fit_alpha, make_rebound_curve, make_rebound_loss, make_restitution, minimize)

__all__ = ["beds", "reduced", "ALPHA_STAGES", "CONSTANT_ADHESION", "NO_ADHESION", "AdhesionFit", "AlphaFit",
           "Minimum", "fit_adhesion", "fit_alpha", "make_rebound_curve", "make_rebound_loss",
           "make_restitution", "minimize"]
