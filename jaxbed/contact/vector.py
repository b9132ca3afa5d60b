"""Small vector helpers with finite gradients at zero (docs/facts.md: the double-where form)."""

from __future__ import annotations

from jaxbed.lazy import jnp


def dot(a, b):
    return jnp.sum(a * b, axis=-1)


def cross(a, b):
    """a × b over the last axis, written elementwise."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return jnp.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def safe_norm(v):
    """|v|, with a zero (not NaN) gradient at v = 0."""
    sq = dot(v, v)
    nonzero = sq > 0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1.0)), 0.0)


def safe_divide(num, den):
    """num/den where den != 0, else 0, with finite gradients."""
    ok = den != 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)
