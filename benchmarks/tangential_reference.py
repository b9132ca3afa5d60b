"""The documented tangential model (docs/model.md §3, §5) as a fixed-step run written apart from
jaxbed's code path: a sphere hitting a wall, Hertz–Tsuji f_n, Mindlin k_t = 8G*√(r*δ),
η_t = α√(m* k_t), the trial −k_t ξ − η_t v_c capped at μ|f_n| with the spring reset ξ = −f_t/k_t
on slip (symplectic Euler). It is the truth of `benchmarks/oblique_accuracy.py` and of
`tests/test_collision.py` for oblique impacts, at many steps per contact."""

from __future__ import annotations

import math

from jaxbed import materials
from jaxbed.materials import Material

SPEED = 0.1  # m/s, the normal impact speed


def wall_impact(material: Material, radius: float, theta: float, steps_per_contact: int,
                speed: float = SPEED) -> tuple[float, float]:
    """(e_t, |ω| r / v_t,in): the rebound's tangential velocity of the centre and its spin times
    the radius, both over the incoming tangential velocity, of a sphere of `radius` hitting a
    wall of its own material at `speed` and `theta` from the normal, without spin."""
    c = materials.wall_constants(material, radius)
    k, m, g, a, mu, r = (float(x) for x in (c.k_n, c.m_eff, c.g_eff, c.alpha, c.friction,
                                             c.r_eff))
    inertia = 0.4 * m * r * r
    v_in = speed * math.tan(theta)
    vn, vt, w, delta, xi = speed, v_in, 0.0, 0.0, 0.0
    dt = 2.87 * (m * m / (k * k * speed)) ** 0.2 / steps_per_contact  # t_c / steps
    while True:
        fn = ft = 0.0
        if delta > 0:
            fn = k * delta**1.5 + a * math.sqrt(m * k) * delta**0.25 * vn
            kt = 8 * g * math.sqrt(r * delta)
            ft = -kt * xi - a * math.sqrt(m * kt) * (vt - r * w)
            if abs(ft) > mu * abs(fn):
                ft = math.copysign(mu * abs(fn), ft)
                xi = -ft / kt
        vn, vt, w = vn - fn / m * dt, vt + ft / m * dt, w - r * ft / inertia * dt
        if delta > 0 or vn > 0:
            delta += vn * dt
        if delta <= 0 and fn != 0:
            return vt / v_in, abs(w) * r / v_in
        xi = xi + (vt - r * w) * dt if delta > 0 else 0.0
