"""Normal forces averaged over the overlaps a kick window sweeps (docs/model.md §6, 'Contact
events inside a step').

Velocity Verlet applies the force at x_{n+1} as the impulse of the window [t_{n+1} − Δt/2,
t_{n+1} + Δt/2] (the midpoint rule). The normal force terms are powers δ₊^p of the overlap,
p = 3/2 (Hertz), 1/4 (Tsuji damping), 0 (constant adhesion), which are not smooth at δ = 0, so
the midpoint rule loses its second order over the windows where a contact starts or ends (the
jump of the constant adhesion makes it first order). Over one window the overlap moves by
about v_n Δt, so the force applied here is the mean of δ₊^p over [δ − w, δ + w], w = ½|v_n|Δt:
exact for an overlap linear in time, the point value plus an O(w²) term inside a contact, and
a ramp instead of a step where a contact starts.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from jaxbed.lazy import jnp


class SweptPowers(NamedTuple):
    """Means of δ₊^p over [δ − w, δ + w] for the powers of the normal laws' forces."""

    step: Any  # p = 0: the fraction of the window in contact (constant adhesion, linear dashpot)
    quarter: Any  # p = 1/4 (Tsuji damping)
    three_halves: Any  # p = 3/2 (Hertz)
    one: Any  # p = 1 (the linear spring)


def half_width(approach_speed, dt):
    """w = ½ |v_n| Δt: half the overlap travelled in one kick window (m)."""
    return 0.5 * jnp.abs(approach_speed) * dt


def drift_fraction(overlap, drift_approach, dt, start=0.0):
    """The fraction of the drift that ended at `overlap` spent above the overlap `start` where
    the contact begins, the overlap moving linearly from δ − v_n Δt (`drift_approach` v_n, the
    drift's): what the tangential spring grows over (§5). The drift ends at the force time, so
    this is the drift interval's part, not the kick window's, which runs half a step beyond."""
    before = overlap - drift_approach * dt
    travelled = overlap - before
    inside = before >= start
    span = jnp.where(inside | (travelled <= 0), 1.0, travelled)
    return jnp.where(inside, 1.0, jnp.clip((overlap - start) / span, 0.0, 1.0))


def swept_powers(overlap, width) -> SweptPowers:
    """Means of δ₊^p over [δ − w, δ + w] (`width` = w >= 0); δ₊^p where w = 0.

    With a = δ + w, b = δ − w: mean = (a^{p+1} − b^{p+1})/((p+1)(a − b)). Where the window lies
    inside the contact (b > 0) the difference quotient is written without cancellation, in
    s = a^{1/4}, t = b^{1/4} (p = 1/4) and u = a^{1/2}, v = b^{1/2} (p = 3/2):
    (s⁵ − t⁵)/(s⁴ − t⁴) = (s⁴ + s³t + s²t² + st³ + t⁴)/(s³ + s²t + st² + t³) and
    (u⁵ − v⁵)/(u² − v²) = (u⁴ + u³v + u²v² + uv³ + v⁴)/(u + v), exact and finite at w = 0.
    Where it straddles the contact's start (b <= 0 < a) the mean is a^{p+1}/((p+1)·2w); beyond
    it (a <= 0) zero; for p = 1 the mean inside is δ itself. Four square roots in all; finite
    gradients everywhere.
    """
    overlap = jnp.asarray(overlap)
    a, b = overlap + width, overlap - width
    inside, started = b > 0, a > 0
    a_ = jnp.where(started, a, 1.0)
    b_ = jnp.where(inside, b, 1.0)
    u, v = jnp.sqrt(a_), jnp.sqrt(b_)
    s, t = jnp.sqrt(u), jnp.sqrt(v)
    quarter_inside = 0.8 * ((((s + t) * s + t * t) * s * s + (s + t) * t * t * t)
                            / ((s * s + t * t) * (s + t)))
    three_halves_inside = 0.4 * ((((u + v) * u + v * v) * u * u + (u + v) * v * v * v) / (u + v))
    span = jnp.where(inside | ~started, 1.0, 2.0 * width)  # a − b = 2w > 0 where straddling
    quarter_edge = 0.8 * a_ * s / span
    three_halves_edge = 0.4 * a_ * a_ * u / span

    def pick(inner, edge):
        return jnp.where(inside, inner, jnp.where(started, edge, 0.0))

    return SweptPowers(pick(1.0, a_ / span), pick(quarter_inside, quarter_edge),
                       pick(three_halves_inside, three_halves_edge),
                       pick(overlap, 0.5 * a_ * a_ / span))
