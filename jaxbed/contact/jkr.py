"""JKR (Johnson–Kendall–Roberts) adhesive elastic contact with Tsuji damping (docs/model.md §4,
'JKR').

The elastic force and the adhesion come together from the contact radius a, on the stable
branch of δ = a²/r* − √(2πΔγa/E*). In units of the radius a_c = (πΔγr*²/(8E*))^{1/3} and the
overlap δ_c = (3/4)(π²Δγ²r*/E*²)^{1/3} at which a held contact breaks, A = a/a_c and
D = δ/δ_c obey one universal relation, 3D = A² − 4√A (A ≥ 1 for D ≥ −1), and the force is
πΔγr*·(A³/6 − A^{3/2}). `contact_radius` solves it in closed form (Ferrari), without iteration.

A contact is made when δ first reaches 0 and held while δ > −δ_c (displacement-controlled, the
default), or while δ is above the overlap of the pull-off force, −0.4807 δ_c (load-controlled,
LAMMPS' convention): the slot's stored contact normal (`ContactHistory.normal`, zero outside a
contact) says whether it is held.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from jaxbed.contact.window import half_width
from jaxbed.lazy import jnp
from jaxbed.contact.constants import PairConstants


# Reduced overlaps D = δ/δ_c where a held contact breaks: displacement-controlled at the end of
# the stable branch, or load-controlled where the force is the pull-off force (A^{3/2} = 3).
DISPLACEMENT_CONTROLLED = -1.0
LOAD_CONTROLLED = (3.0 ** (4.0 / 3.0) - 4.0 * 3.0 ** (1.0 / 3.0)) / 3.0  # −0.48075


def critical_overlap(c: PairConstants):
    """δ_c = (3/4)(π²Δγ²r*/E*²)^{1/3} (m): a held contact breaks at δ = −δ_c."""
    return 0.75 * jnp.cbrt(math.pi**2 * c.work_of_adhesion**2 * c.r_eff / c.e_eff**2)


def critical_radius(c: PairConstants):
    """a_c = (πΔγr*²/(8E*))^{1/3} (m): the contact radius where a held contact breaks."""
    return jnp.cbrt(math.pi * c.work_of_adhesion * c.r_eff**2 / (8.0 * c.e_eff))


def force_scale(c: PairConstants):
    """πΔγr* (N): the JKR forces in its units are A³/6 − A^{3/2}; the pull-off force is 1.5
    (`adhesion.get("jkr").pull_off_force`)."""
    return math.pi * c.work_of_adhesion * c.r_eff


def reduced_radius(reduced_overlap):
    """A(D) ≥ 1 on the stable branch of 3D = A² − 4√A, for D = δ/δ_c ≥ −1 (closed form).

    With s = √A the relation is the quartic s⁴ − 4s − 3D = 0, whose resolvent cubic
    y³ + 3Dy − 2 = 0 has the root y = 2u²/(u⁴ + Du² + D²), u³ = 1 + √(1 + D³) (Cardano,
    written without cancellation); then s = (√(2y) + √(4√(2/y) − 2y))/2. D = −1 gives A = 1,
    D = 0 gives A = 2^{4/3}. Below −1 the value at −1 (the caller does not use it there).
    """
    d = jnp.maximum(reduced_overlap, -1.0)
    q = 1.0 + d**3
    u = jnp.cbrt(1.0 + jnp.sqrt(jnp.where(q > 1e-300, q, 1e-300)))
    u2 = u * u
    y = 2.0 * u2 / (u2 * u2 + d * u2 + d * d)
    root = jnp.sqrt(2.0 * y)
    spread = 4.0 * jnp.sqrt(2.0 / y) - 2.0 * y
    # √ of a double root at D = −1: a safe argument keeps its gradient finite there
    spread = jnp.where(spread > 1e-300, spread, 1e-300)
    s = 0.5 * (root + jnp.sqrt(spread))
    return s * s


def contact_radius(overlap, c: PairConstants):
    """a(δ) (m) on the stable branch, for δ ≥ −δ_c."""
    return critical_radius(c) * reduced_radius(overlap / critical_overlap(c))


def elastic_forces(radius, c: PairConstants):
    """(4E*a³/(3r*), √(8πΔγE*a³)) (N): the repulsion and the adhesion whose difference is the
    JKR force at contact radius a."""
    a3 = radius**3
    return (4.0 * c.e_eff * a3 / (3.0 * c.r_eff),
            jnp.sqrt(8.0 * math.pi * c.work_of_adhesion * c.e_eff * a3))


# Below this length of a window, over its midpoint's distance D + 1 from the root singularity at
# D = −1, its mean is the midpoint's Taylor series, exact there to ~1e-12 as the difference of
# antiderivatives is above it.
_SERIES_BELOW = 1e-3


def _window_means(low, high):
    """Means over D ∈ [low, high] (reduced, −1 ≤ low ≤ high) of the repulsion A³/6 and the
    adhesion A^{3/2}: exact for an overlap linear in time (§6).

    Above `_SERIES_BELOW` from the antiderivatives in A (dD = (2/3)(A − A^{−1/2}) dA):
    ∫A³/6 dD = (2/3)(A⁵/30 − A^{7/2}/21), ∫A^{3/2} dD = (2/3)(2A^{7/2}/7 − A²/2). Below, the
    midpoint value plus (high − low)²/24 times the second derivative in D, with t = A^{3/2}:
    (9/8)√A t(t − 5/2)/(t − 1)³ and −(27/8)√A (t/2 + 1)/(t − 1)³.
    """
    middle, length = 0.5 * (low + high), high - low
    exact = length > _SERIES_BELOW * (middle + 1.0)
    a_low, a_high, a = (reduced_radius(x) for x in (low, high, middle))

    def repulsion_integral(x):
        return (2.0 / 3.0) * (x**5 / 30.0 - x**3.5 / 21.0)

    def adhesion_integral(x):
        return (2.0 / 3.0) * (2.0 * x**3.5 / 7.0 - 0.5 * x * x)

    span = jnp.where(exact, length, 1.0)
    t = a * jnp.sqrt(a)
    cube = jnp.where(exact, 1.0, (t - 1.0) ** 3)
    square = length * length / 24.0
    series_repulsion = a**3 / 6.0 + square * (9.0 / 8.0) * jnp.sqrt(a) * t * (t - 2.5) / cube
    series_adhesion = t - square * (27.0 / 8.0) * jnp.sqrt(a) * (0.5 * t + 1.0) / cube
    return (jnp.where(exact, (repulsion_integral(a_high) - repulsion_integral(a_low)) / span,
                      series_repulsion),
            jnp.where(exact, (adhesion_integral(a_high) - adhesion_integral(a_low)) / span,
                      series_adhesion))


def hysteresis_energy(c: PairConstants, breaks_at=DISPLACEMENT_CONTROLLED):
    """ΔW = −∫_{D_b δ_c}^{0} F dδ (J): what an undamped collision loses to the held contact, the
    work between making it at δ = 0 and breaking it at D_b δ_c (`breaks_at`, default −1). In
    reduced units ∫ (A³/6 − A^{3/2}) dD with dD = (2/3)(A − A^{−1/2}) dA, from A(D_b) to 2^{4/3}."""
    def antiderivative(a):
        return (2.0 / 3.0) * (a**5 / 30.0 - a**3.5 / 3.0 + a * a / 2.0)

    integral = antiderivative(2.0 ** (4.0 / 3.0)) - antiderivative(reduced_radius(breaks_at))
    return -integral * force_scale(c) * critical_overlap(c)


class JKRForces(NamedTuple):
    """A batch of JKR contacts at the force time (§4, §6)."""

    repulsion: Any  # 4E*a³/(3r*) + the Tsuji dashpot (N): `ContactForces.normal_force`
    adhesion: Any  # √(8πΔγE*a³) (N): `ContactForces.adhesion`
    held: Any  # the contact is made or held after this evaluation
    start: Any  # the overlap it acts from: 0, or D_b δ_c for a contact held before (m)
    radius: Any  # contact radius a at the covered part's midpoint (m); a_c(0) where covered = 0
    covered: Any  # the fraction of the kick window the contact acts over


def at_force_time(overlap, predicted_approach, held_before, last_net, c: PairConstants, dt,
                  breaks_at=DISPLACEMENT_CONTROLLED):
    """The JKR force of a slot at the force time of a Verlet step of `dt` (§4, §6).

    The force acts over the part of the kick window [δ − w, δ + w] (w = ½|v̂|Δt) above the
    overlap where the contact starts: 0, or D_b δ_c (`breaks_at`) for a contact `held_before`.
    It is the
    window's mean of the force (`_window_means`, zero outside the covered part), so the jumps
    where a contact is made (to −(4/3)πΔγr*) and broken (from −(5/6)πΔγr*) become ramps, as
    the constant adhesion's, and the root singularity of a(δ) at −δ_c is integrated exactly.
    The dashpot (at the covered part's midpoint radius) η = α√((4/3)m*E*a) (§3's α√(m*K_n)δ^{1/4} as Δγ → 0)
    is solved implicitly with the slot's `last_net` as in `normal.at_force_time`; Δt = 0 gives
    the point law at `predicted_approach`.
    """
    start = jnp.where(held_before, breaks_at * critical_overlap(c), 0.0)
    width = half_width(predicted_approach, dt)
    low = jnp.maximum(overlap - width, start)
    high = overlap + width
    span = jnp.where(width > 0, 2.0 * width, 1.0)
    covered = jnp.where(width > 0, jnp.clip(high - low, 0.0, None) / span,
                        (overlap > start).astype(overlap.dtype))
    acting = covered > 0
    # outside the window's reach a safe empty window at D = 0, weighted by covered = 0
    scale = critical_overlap(c)
    low = jnp.where(acting, low, 0.0) / scale
    high = jnp.where(acting, high, 0.0) / scale
    repulsion, adhesion = _window_means(low, high)
    repulsion = covered * force_scale(c) * repulsion
    adhesion = covered * force_scale(c) * adhesion
    radius = critical_radius(c) * reduced_radius(0.5 * (low + high))
    eta = covered * c.alpha * jnp.sqrt((4.0 / 3.0) * c.m_eff * c.e_eff * radius)
    h = 0.5 * dt / c.m_eff
    static = repulsion - adhesion
    approach = (predicted_approach + h * (last_net - static)) / (1.0 + h * eta)
    return JKRForces(repulsion + eta * approach, adhesion, overlap > start, start, radius,
                     covered)
