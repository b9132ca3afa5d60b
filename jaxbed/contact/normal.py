"""Hertz normal force with Tsuji damping (docs/model.md §3)."""

from __future__ import annotations

import jax.numpy as jnp

from jaxbed.materials import PairConstants


def hertz_tsuji(overlap, approach_speed, c: PairConstants):
    """Repulsive normal magnitude f_n = K_n δ^{3/2} + α √(m* K_n) δ^{1/4} v_n (N), for δ > 0.

    Not clipped at zero (§3). Zero for δ <= 0, with finite gradients there: the powers are
    taken of a safe substitute outside contact (δ^{3/2} as δ√δ, δ^{1/4} as √√δ, docs/facts.md).
    """
    touching = overlap > 0
    d = jnp.where(touching, overlap, 1.0)
    root = jnp.sqrt(d)
    f = c.k_n * d * root + c.alpha * jnp.sqrt(c.m_eff * c.k_n) * jnp.sqrt(root) * approach_speed
    return jnp.where(touching, f, 0.0)


def hertz_energy(overlap, c: PairConstants):
    """Elastic energy stored in the Hertz spring, (2/5) K_n δ^{5/2} (J); zero out of contact."""
    touching = overlap > 0
    d = jnp.where(touching, overlap, 1.0)
    return jnp.where(touching, 0.4 * c.k_n * d * d * jnp.sqrt(d), 0.0)
