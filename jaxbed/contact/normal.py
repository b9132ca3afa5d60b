"""Normal laws (docs/model.md §3): Hertz with Tsuji damping, and the linear spring–dashpot, at a
point or swept over a kick window (§6).

Both are f_n = k δ^p + α √(m* k) δ^{(p−1)/2} v_n for δ > 0, not clipped at zero:
- Hertz–Tsuji (`HERTZ`, the paper's): p = 3/2, k = K_n = (4/3) E* √r*, α from e by Tsuji's
  table (`jaxbed.damping`);
- linear (`LINEAR`, LAMMPS' `hooke`): p = 1, k = k_n, the contact material's `stiffness`
  (N/m), and α = 2ζ, ζ = −ln e/√(π² + ln² e), which gives the restitution e exactly.
A `NormalLaw` is what the rest of the code needs of one: the pair constants' k and α, the
forces, the stored energy, the §7 spring and impact overlap, and the tangential spring that goes
with it (§5). `ContactModel.normal` names it; `PairConstants.k_n` and `.alpha` are its k and α.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import TYPE_CHECKING, Callable

from jaxbed import damping
from jaxbed.contact import tangential
from jaxbed.contact.window import half_width, swept_powers
from jaxbed.lazy import jnp

if TYPE_CHECKING:
    from jaxbed.contact.constants import PairConstants

NEWTON_STEPS = 40


@dataclasses.dataclass(frozen=True)
class NormalLaw:
    """A normal law f_n = k δ^p + α √(m* k) δ^{(p−1)/2} v_n (static, hashable)."""

    name: str
    stiffness: Callable  # (contact material, E*, r*, xp) -> k
    alpha: Callable  # (restitution, xp) -> the α that gives it (`Material.damping_constant`)
    elastic: Callable  # (δ > 0, k) -> k δ^p
    dashpot: Callable  # (δ > 0) -> δ^{(p−1)/2}
    swept: Callable  # (SweptPowers, k) -> (the window's mean of k δ₊^p, of δ₊^{(p−1)/2})
    energy: Callable  # (δ > 0, k) -> k δ^{p+1}/(p+1), J
    spring: Callable  # (δ, constants, xp) -> k_eq, the linear spring storing that energy (§7)
    impact_overlap: Callable  # (speed, constants, F_adh, xp) -> δ_max of a head-on impact (§7)
    tangential: Callable  # (δ, constants, dt, swept powers, travel) -> tangential.Stiffness


def point_force(overlap, approach_speed, c: PairConstants, law: NormalLaw):
    """Repulsive normal magnitude f_n = k δ^p + α √(m* k) δ^{(p−1)/2} v_n (N), for δ > 0: the point
    law (`ContactModel(swept=False)`; the default sweeps it, `at_force_time`, §6).

    Not clipped at zero (§3). Zero for δ <= 0, with finite gradients there: the powers are
    taken of a safe substitute outside contact (δ^{3/2} as δ√δ, δ^{1/4} as √√δ, docs/facts.md).
    """
    touching = overlap > 0
    d = jnp.where(touching, overlap, 1.0)
    f = law.elastic(d, c.k_n) + c.alpha * jnp.sqrt(c.m_eff * c.k_n) * law.dashpot(d) * approach_speed
    return jnp.where(touching, f, 0.0)


def hertz_tsuji(overlap, approach_speed, c: PairConstants):
    """The point law of Hertz–Tsuji, f_n = K_n δ^{3/2} + α √(m* K_n) δ^{1/4} v_n (§3)."""
    return point_force(overlap, approach_speed, c, HERTZ)


def at_force_time(overlap, predicted_approach, last_net, c: PairConstants, dt, adhesion_force,
                  law: NormalLaw):
    """(f_n, F_adh, the window's `SweptPowers`) of a slot at the force time of a Verlet step of
    `dt` (§6); the tangential law sweeps its dashpot and spring with the same powers (§5).

    Spring, dashpot and adhesion are swept over the kick window (w = ½|v̂|Δt, v̂ the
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
    elastic, dashpot_mean = law.swept(powers, c.k_n)
    static = elastic - f_adh  # elastic − adhesive
    eta = dashpot * dashpot_mean
    h = 0.5 * dt / c.m_eff
    approach = (predicted_approach + h * (last_net - static)) / (1.0 + h * eta)
    return static + f_adh + eta * approach, f_adh, powers


def elastic_energy(overlap, c: PairConstants, law: NormalLaw):
    """Elastic energy stored in the normal spring, k δ^{p+1}/(p+1) (J); zero out of contact."""
    touching = overlap > 0
    return jnp.where(touching, law.energy(jnp.where(touching, overlap, 1.0), c.k_n), 0.0)


def hertz_energy(overlap, c: PairConstants):
    """Elastic energy stored in the Hertz spring, (2/5) K_n δ^{5/2} (J); zero out of contact."""
    return elastic_energy(overlap, c, HERTZ)


# --- Hertz–Tsuji (§3) ------------------------------------------------------------------------

def _hertz_stiffness(material, e_eff, r_eff, xp):
    return (4.0 / 3.0) * e_eff * xp.sqrt(r_eff)


def _hertz_impact_guess(energy, c: PairConstants, adhesion_force):
    elastic = (2.5 * energy / c.k_n) ** 0.4
    well = (2.5 * adhesion_force / c.k_n) ** (2.0 / 3.0)  # (2/5)K δ^{3/2} = F_adh
    return 2.0 * (elastic + well)  # f(guess) > 0; f is convex, so Newton descends to the root


def _hertz_newton_step(d, energy, c: PairConstants, adhesion_force):
    f = 0.4 * c.k_n * d**2.5 - adhesion_force * d - energy
    return d - f / (c.k_n * d**1.5 - adhesion_force)


@functools.cache
def _compiled_hertz_impact_overlap():
    """`_hertz_impact_overlap` on the engine, jitted once: called eagerly, a fresh loop body
    would be traced every call."""
    import jax

    def solve(speed, c: PairConstants, adhesion_force):
        energy = 0.5 * c.m_eff * speed**2
        return jax.lax.fori_loop(0, NEWTON_STEPS,
                                 lambda _, d: _hertz_newton_step(d, energy, c, adhesion_force),
                                 _hertz_impact_guess(energy, c, adhesion_force))

    return jax.jit(solve)


def _hertz_impact_overlap(speed, c: PairConstants, adhesion_force, xp):
    """(2/5) K_n δ^{5/2} − F_adh δ = ½ m* v², damping neglected, by Newton's method from above;
    `xp` = numpy runs its steps on the host."""
    if xp is jnp:
        return _compiled_hertz_impact_overlap()(speed, c, adhesion_force)
    energy = 0.5 * c.m_eff * speed**2
    d = _hertz_impact_guess(energy, c, adhesion_force)
    for _ in range(NEWTON_STEPS):
        d = _hertz_newton_step(d, energy, c, adhesion_force)
    return d


def _hertz_swept(powers, k):
    return k * powers.three_halves, powers.quarter


HERTZ = NormalLaw(
    "hertz", stiffness=_hertz_stiffness,
    alpha=damping.alpha_from_restitution,
    elastic=lambda d, k: k * d * jnp.sqrt(d), dashpot=lambda d: jnp.sqrt(jnp.sqrt(d)),
    swept=_hertz_swept, energy=lambda d, k: 0.4 * k * d * d * jnp.sqrt(d),
    spring=lambda d, c, xp: 0.8 * c.k_n * xp.sqrt(d), impact_overlap=_hertz_impact_overlap,
    tangential=tangential.hertz_stiffness)


# --- the linear spring–dashpot (§3 'Linear spring–dashpot') -----------------------------------

def _linear_stiffness(material, e_eff, r_eff, xp):
    if material.stiffness is None:
        raise ValueError("the linear normal law (contact.normal = 'linear') needs the "
                         "material's stiffness k_n (N/m): Material(stiffness=...)")
    return material.stiffness + 0.0 * e_eff * r_eff  # k_n, broadcast over the contacts


def _linear_impact_overlap(speed, c: PairConstants, adhesion_force, xp):
    """½ k δ² − F_adh δ = ½ m* v², damping neglected: δ = (F_adh + √(F_adh² + k m* v²))/k."""
    return (adhesion_force + xp.sqrt(adhesion_force**2 + c.k_n * c.m_eff * speed**2)) / c.k_n


def _constant(d):
    return jnp.ones_like(d)


def _linear_swept(powers, k):
    return k * powers.one, powers.step


LINEAR = NormalLaw(
    "linear", stiffness=_linear_stiffness, alpha=damping.linear_alpha,
    elastic=lambda d, k: k * d, dashpot=_constant, swept=_linear_swept,
    energy=lambda d, k: 0.5 * k * d * d, spring=lambda d, c, xp: c.k_n + 0.0 * d,
    impact_overlap=_linear_impact_overlap, tangential=tangential.linear_stiffness)

_LAWS = {law.name: law for law in (HERTZ, LINEAR)}
LAWS = tuple(_LAWS)


def get(name: str) -> NormalLaw:
    """The normal law named `name` (one of `LAWS`)."""
    if name not in _LAWS:
        raise ValueError(f"normal law {name!r}: choose one of {LAWS}")
    return _LAWS[name]
