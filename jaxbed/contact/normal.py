"""Hertz normal force with Tsuji damping (docs/model.md §3), at a point or swept over a kick
window (§6)."""

from __future__ import annotations

import jax.numpy as jnp

from jaxbed.contact.window import half_width, swept_powers
from jaxbed.materials import PairConstants


def hertz_tsuji(overlap, approach_speed, c: PairConstants):
    """Repulsive normal magnitude f_n = K_n δ^{3/2} + α √(m* K_n) δ^{1/4} v_n (N), for δ > 0: the
    point law (`ContactModel(swept=False)`; the default sweeps it, `at_force_time`, §6).

    Not clipped at zero (§3). Zero for δ <= 0, with finite gradients there: the powers are
    taken of a safe substitute outside contact (δ^{3/2} as δ√δ, δ^{1/4} as √√δ, docs/facts.md).
    """
    touching = overlap > 0
    d = jnp.where(touching, overlap, 1.0)
    root = jnp.sqrt(d)
    f = c.k_n * d * root + c.alpha * jnp.sqrt(c.m_eff * c.k_n) * jnp.sqrt(root) * approach_speed
    return jnp.where(touching, f, 0.0)


def at_force_time(overlap, predicted_approach, last_net, c: PairConstants, dt, adhesion_force):
    """(f_n, F_adh, the window's `SweptPowers`) of a slot at the force time of a Verlet step of
    `dt` (§6); the tangential law sweeps its dashpot and spring with the same powers (§5).

    Hertz, dashpot and adhesion are swept over the kick window (w = ½|v̂|Δt, v̂ the
    `predicted_approach`, from the last forces). The dashpot's velocity is the slot's own
    trapezoidal solve: the prediction v̂ = v_drift + ½Δt a_old carries the slot's net normal
    force of its last evaluation, `last_net` (f_n − F_adh, the slot's memory), which is replaced
    by the new one, the dashpot implicitly:
    v (1 + ½Δt η/m*) = v̂ + ½Δt (F_old − F_elastic+adhesive)/m*. Other slots' changes stay
    predicted. For a lone pair this is the implicit trapezoidal rule; Δt = 0 gives the point
    forces at the drift velocity.
    """
    dashpot = c.alpha * jnp.sqrt(c.m_eff * c.k_n)
    width = half_width(predicted_approach, dt)
    powers, f_adh = swept_powers(overlap, width), adhesion_force(overlap, c, width)
    static = c.k_n * powers.three_halves - f_adh  # elastic − adhesive
    eta = dashpot * powers.quarter
    h = 0.5 * dt / c.m_eff
    approach = (predicted_approach + h * (last_net - static)) / (1.0 + h * eta)
    return static + f_adh + eta * approach, f_adh, powers


def hertz_energy(overlap, c: PairConstants):
    """Elastic energy stored in the Hertz spring, (2/5) K_n δ^{5/2} (J); zero out of contact."""
    touching = overlap > 0
    d = jnp.where(touching, overlap, 1.0)
    return jnp.where(touching, 0.4 * c.k_n * d * d * jnp.sqrt(d), 0.0)
