"""Normal forces averaged over the overlaps a kick window sweeps (docs/model.md §6, 'Contact
events inside a step').

Velocity Verlet applies the force at x_{n+1} as the impulse of the window [t_{n+1} − Δt/2,
t_{n+1} + Δt/2] (the midpoint rule). The normal force terms are powers δ₊^p of the overlap,
p = 3/2 (Hertz), 1/4 (Tsuji damping), 0 (constant adhesion), which are not smooth at δ = 0, so
the midpoint rule loses its second order over the windows where a contact starts or ends (the
jump of the constant adhesion makes it first order). Over one window the overlap moves by
about v_n Δt, so the force applied here is the mean of δ₊^p over [δ − w, δ + w], w = ½|v_n|Δt,
from its antiderivative: exact for an overlap linear in time, the point value plus an O(w²)
term inside a contact, and a ramp instead of a step where a contact starts.
"""

from __future__ import annotations

import jax.numpy as jnp

POWERS = (0.0, 0.25, 1.5)  # adhesion step, Tsuji damping, Hertz


def half_width(approach_speed, dt):
    """w = ½ |v_n| Δt: half the overlap travelled in one kick window (m)."""
    return 0.5 * jnp.abs(approach_speed) * dt


def _rise(x, power):
    """x₊^{p+1}/(p+1) (the antiderivative of x₊^p), with finite gradients at x = 0."""
    positive = x > 0
    s = jnp.where(positive, x, 1.0)
    if power == 0.0:
        value = s
    elif power == 0.25:
        value = 0.8 * s * jnp.sqrt(jnp.sqrt(s))
    elif power == 1.5:
        value = 0.4 * s * s * jnp.sqrt(s)
    else:
        raise ValueError(f"power {power}: choose one of {POWERS}")
    return jnp.where(positive, value, 0.0)


def _point(x, power):
    """x₊^p at x > 0 (callers mask x <= 0)."""
    if power == 0.0:
        return jnp.ones_like(x)
    root = jnp.sqrt(x)
    return jnp.sqrt(root) if power == 0.25 else x * root


def swept_power(overlap, width, power):
    """Mean of δ₊^p over [δ − w, δ + w] (`width` = w >= 0), p in `POWERS`; δ₊^p where w = 0.

    Where w is below ε^{1/5} δ (ε: the machine epsilon) the difference of antiderivatives would
    cancel, so the series δ^p (1 + p(p−1)/6 (w/δ)²) is used; both are accurate to ≈ ε^{4/5}
    there, so the switch is continuous to round-off. Finite gradients everywhere.
    """
    overlap = jnp.asarray(overlap)
    tolerance = jnp.finfo(overlap.dtype).eps ** 0.2
    series = width <= tolerance * overlap  # implies δ > 0 unless w = δ = 0
    touching = overlap > 0
    d = jnp.where(touching, overlap, 1.0)
    ratio = jnp.where(series, width, 0.0) / d
    point = _point(d, power) * (1.0 + power * (power - 1.0) / 6.0 * ratio * ratio)
    point = jnp.where(touching, point, 0.0)
    use_mean = ~series & (width > 0)
    w = jnp.where(use_mean, width, 1.0)
    mean = (_rise(overlap + w, power) - _rise(overlap - w, power)) / (2.0 * w)
    return jnp.where(use_mean, mean, point)
