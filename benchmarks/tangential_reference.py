"""The documented tangential model (docs/model.md §3, §5), solved apart from jaxbed's code path
for a sphere hitting a wall or an equal sphere: Hertz–Tsuji f_n, Mindlin k_t = 8G*√(r*δ),
η_t = α√(m* k_t), the trial −k_t ξ − η_t v_c capped at μ|f_n| with the spring reset
ξ = −f_t/k_t on slip.
`wall_impact` runs the documented algorithm with a fixed step (symplectic Euler, first order);
`event_located_wall_impact` solves its dt → 0 limit in continuous time, each stick or slip
phase by scipy with its end located as an event. The two agree to about 1e-4
(tests/test_collision.py); the second is the truth of `benchmarks/oblique_accuracy.py` and of
the tests' oblique impacts."""

from __future__ import annotations

import math

from jaxbed import materials
from jaxbed.materials import Material

SPEED = 0.1  # m/s, the normal impact speed


def _wall_contact(material: Material, radius: float, speed: float, pair: bool = False):
    """(K_n, m*, G*, α, μ, r*, I, t_c) of the sphere–wall contact, or with `pair` of two equal
    spheres, as floats; t_c is the Hertz contact time at `speed`. An equal pair's relative
    motion is a sphere of mass m* and radius r* on a wall (its slip velocity changes by
    f_t (1/m* + r*²/I) = 7 f_t/m, as the pair's, with I = (2/5) m* r*²)."""
    c = (materials.pair_constants(material, radius, radius) if pair
         else materials.wall_constants(material, radius))
    k, m, g, a, mu, r = (float(x) for x in (c.k_n, c.m_eff, c.g_eff, c.alpha, c.friction,
                                             c.r_eff))
    return k, m, g, a, mu, r, 0.4 * m * r * r, 2.87 * (m * m / (k * k * speed)) ** 0.2


def wall_impact(material: Material, radius: float, theta: float, steps_per_contact: int,
                speed: float = SPEED, pair: bool = False) -> tuple[float, float]:
    """(e_t, |ω| r / v_t,in): the rebound's tangential velocity of the centre and its spin times
    the radius, both over the incoming tangential velocity, of a sphere of `radius` hitting a
    wall of its own material at `speed` and `theta` from the normal, without spin; with `pair`,
    of two such spheres (the relative velocity, and each sphere's spin: half the reduced
    body's |ω| r*, `_wall_contact`)."""
    k, m, g, a, mu, r, inertia, t_c = _wall_contact(material, radius, speed, pair)
    lever = 0.5 if pair else 1.0
    v_in = speed * math.tan(theta)
    vn, vt, w, delta, xi = speed, v_in, 0.0, 0.0, 0.0
    dt = t_c / steps_per_contact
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
            return vt / v_in, lever * abs(w) * r / v_in
        xi = xi + (vt - r * w) * dt if delta > 0 else 0.0


def event_located_wall_impact(material: Material, radius: float, theta: float,
                              speed: float = SPEED, tol: float = 1e-11,
                              pair: bool = False) -> tuple[float, float]:
    """(e_t, |ω| r / v_t,in) of the same impact as `wall_impact` (`pair` too), in continuous
    time: scipy's DOP853 integrates each mode and locates its end as an event, so no step size
    enters.

    The modes are the dt → 0 limit of the documented algorithm. Stick: ξ' = v_s (the contact
    point's slip velocity v_t − ωr) and f_t = −k_t ξ − η_t v_s. When |f_t| reaches μ|f_n| with
    the force of sign σ, the spring is reset to ξ = −σμ|f_n|/k_t. If the contact point moves with
    the force (σ v_s > 0, the spring unloading faster than the limit falls), that reset brings
    the force below the limit, by η_t|v_s|, and the contact sticks on. Otherwise it slips:
    f_t = σμ|f_n|, the spring held at −f_t/k_t, until v_s reaches zero and it sticks again.
    The contact ends where δ returns to zero."""
    from scipy.integrate import solve_ivp

    k, m, g, a, mu, r, inertia, t_c = _wall_contact(material, radius, speed, pair)
    lever = 0.5 if pair else 1.0
    v_in = speed * math.tan(theta)
    max_step = t_c / 2000  # short enough that no step holds two crossings of an event

    def forces(y, sigma):
        delta, vn, vt, w, xi = y
        d = max(delta, 0.0)
        fn = k * d**1.5 + a * math.sqrt(m * k) * d**0.25 * vn
        kt = 8 * g * math.sqrt(r * d)
        slip = vt - r * w
        ft = sigma * mu * abs(fn) if sigma else -kt * xi - a * math.sqrt(m * kt) * slip
        return fn, ft, kt, slip

    def rhs(_, y, sigma):
        fn, ft, _, slip = forces(y, sigma)
        return [y[1], -fn / m, ft / m, -r * ft / inertia, 0.0 if sigma else slip]

    def ended(_, y, sigma):
        return y[0]

    def reaches_limit(_, y, sigma):  # stick: |f_t| reaches μ|f_n| from below
        fn, ft, _, _ = forces(y, sigma)
        return abs(ft) - mu * abs(fn) if not sigma else -1.0

    def stops_sliding(_, y, sigma):  # slip: v_s reaches zero
        return forces(y, sigma)[3] if sigma else 1.0

    ended.terminal, ended.direction = True, -1
    reaches_limit.terminal, reaches_limit.direction = True, 1
    stops_sliding.terminal = True
    # the first instants: δ ≈ v t, where |f_t|/|f_n| → √(6 G*/E*) tan θ decides the mode
    t0 = 1e-9 * t_c
    y = [speed * t0, speed, v_in, 0.0, v_in * t0]
    fn, ft, kt, slip = forces(y, 0)
    sigma = 0 if abs(ft) <= mu * abs(fn) else (1 if ft > 0 else -1)
    def switch(y, sigma):
        """The mode after an event of mode `sigma` at state `y`, and the state."""
        fn, ft, kt, slip = forces(y, sigma)
        if sigma:  # sliding stopped: stick, the spring where it was held, v_s exactly zero
            return 0, [*y[:3], y[2] / r, -ft / kt]
        sign, limit = (1 if ft > 0 else -1), mu * abs(fn)
        if sign * slip > 2 * limit / (a * math.sqrt(m * kt)):  # f_t − η_t v_s passes −limit
            sign = -sign
        return (sign if sign * slip < 0 else 0), [*y[:4], -sign * limit / kt]

    t = t0
    for _ in range(1000):
        start = t
        sol = solve_ivp(rhs, (t, 10 * t_c), y, method="DOP853", rtol=tol, atol=tol * 1e-9,
                        events=(ended, reaches_limit, stops_sliding), args=(sigma,),
                        first_step=1e-6 * t_c, max_step=max_step)
        t, y = float(sol.t[-1]), list(sol.y[:, -1])
        if not sigma and t - start < 1e-12 * t_c:
            # resets accumulating at this instant (the force at the limit as sliding stops,
            # their spacing growing from zero): stick through the first 1e-7 t_c of them
            # unchecked, then clamp; the force is within the limit's there, so the error is
            # of order 1e-7
            sol = solve_ivp(rhs, (t, t + 1e-7 * t_c), y, method="DOP853", rtol=tol,
                            atol=tol * 1e-9, events=(ended,), args=(sigma,))
            t, y = float(sol.t[-1]), list(sol.y[:, -1])
            fn, ft, _, _ = forces(y, sigma)
            if not sol.t_events[0].size:
                if abs(ft) > mu * abs(fn):
                    sigma, y = switch(y, sigma)
                continue
        if sol.t_events[0].size:
            return y[2] / v_in, lever * abs(y[3]) * r / v_in
        if sol.status != 1:
            raise RuntimeError(f"theta = {theta}: the contact did not end within 10 t_c")
        sigma, y = switch(y, sigma)
    raise RuntimeError(f"theta = {theta}: more than 1000 stick–slip switches")
