"""Tangential spring with rotation remap and Coulomb slip (docs/model.md §5)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

from jaxbed.contact.vector import cross, dot, safe_divide, safe_norm
from jaxbed.lazy import jnp

if TYPE_CHECKING:
    from jaxbed.contact.constants import PairConstants


def rotate_spring(spring, old_normal, normal, spin_sum, dt):
    """Carry ξ with a rotating contact (§5 step 1, paper eqs. 11–14), keeping its length."""
    length = safe_norm(spring)
    turned = spring + cross(cross(old_normal, normal), spring)
    twist = 0.5 * dot(spin_sum, normal)[..., None] * normal
    turned = turned + dt * cross(twist, turned)
    turned = turned - dot(turned, normal)[..., None] * normal
    return turned * safe_divide(length, safe_norm(turned))[..., None]


@dataclasses.dataclass(frozen=True)
class Coulomb:
    """A convention for the normal force that sets the slip limit μ_f |·| (§5 step 3): the
    paper's Tsuji part only (the default), or those of other codes, net of adhesion or offset
    by twice the pull-off force."""

    name: str
    normal: Callable  # (f_n, F_adh) -> the normal force the limit takes the magnitude of


def _tsuji(f_n, f_adh):
    return jnp.abs(f_n)


def _net(f_n, f_adh):
    return jnp.abs(f_n - f_adh)


def _offset(f_n, f_adh):
    return jnp.abs(f_n + 2.0 * f_adh)


_COULOMB = {c.name: c for c in (Coulomb("tsuji", _tsuji), Coulomb("net", _net),
                                Coulomb("offset", _offset))}
COULOMB_CONVENTIONS = tuple(_COULOMB)


def coulomb(convention: str) -> Coulomb:
    """The Coulomb convention named `convention` (one of `COULOMB_CONVENTIONS`)."""
    if convention not in _COULOMB:
        raise ValueError(f"coulomb={convention!r}: choose one of {COULOMB_CONVENTIONS}")
    return _COULOMB[convention]


class Stiffness(NamedTuple):
    """What the tangential law takes from the normal law of a batch of contacts (§5, §6)."""

    touching: Any  # the contact exists after this evaluation: it keeps a spring
    acting: Any  # the kick window reaches the contact: the dashpot acts (touching or not)
    k_t: Any  # the spring (N/m): Mindlin's 8 G* a at contact radius a, or the linear law's
    # (4 G*/E*) k_n; zero out of contact
    eta_t: Any  # the dashpot α √(m* k_t), as a mean over the kick window (N s/m)
    travel: Any  # the time the spring grows over in this step: Δt times the part in contact


def hertz_stiffness(overlap, c: PairConstants, dt, swept=None, travel=None) -> Stiffness:
    """Mindlin's k_t = 8 G* √(r* δ) at the overlap; with the normal law's `swept` powers of the
    kick window (§6) the dashpot η_t ∝ δ^{1/4} is their mean of δ₊^{1/4}, as the normal
    dashpot's, and ξ grows only over `travel`, the part of the drift in contact
    (`window.drift_fraction` × Δt). Where a contact starts the trial force and the Coulomb
    limit are then means over the same window and the spring the continuous model's at the
    force time, so their ratio is the continuous model's (a point η_t against a swept limit,
    or a spring grown over the kick window, half a step ahead, made contacts near the
    stick–slip threshold slip at their first steps)."""
    touching = overlap > 0
    k_t = jnp.where(touching,
                    8.0 * c.g_eff * jnp.sqrt(c.r_eff * jnp.where(touching, overlap, 1.0)), 0.0)
    return _stiffness(touching, k_t, c, dt, swept, travel, lambda powers: c.alpha * jnp.sqrt(
        8.0 * c.m_eff * c.g_eff * jnp.sqrt(c.r_eff)) * powers.quarter)


def linear_stiffness(overlap, c: PairConstants, dt, swept=None, travel=None) -> Stiffness:
    """The linear law's k_t = (4 G*/E*) k_n, which is Mindlin's ratio of k_t to the normal
    stiffness dF_n/dδ (2 (1 − ν)/(2 − ν) for like materials), and its dashpot α √(m* k_t),
    weighted by the part of the kick window in contact and grown over `travel`, as
    `hertz_stiffness` weights and grows Hertz's (§3 'Linear spring–dashpot', §6)."""
    touching = overlap > 0
    spring = 4.0 * c.g_eff / c.e_eff * c.k_n
    return _stiffness(touching, jnp.where(touching, spring, 0.0), c, dt, swept, travel,
                      lambda powers: c.alpha * jnp.sqrt(c.m_eff * spring) * powers.step)


def _stiffness(touching, k_t, c: PairConstants, dt, swept, travel, swept_dashpot) -> Stiffness:
    """The point law's η_t = α √(m* k_t), or, with the kick window's `swept` powers, the
    dashpot `swept_dashpot(swept)` (its mean over the window) and the spring grown over
    `travel` (default Δt)."""
    if swept is None:
        return Stiffness(touching, touching, k_t, c.alpha * jnp.sqrt(c.m_eff * k_t), dt)
    return Stiffness(touching, swept.step > 0, k_t, swept_dashpot(swept),
                     dt if travel is None else travel)


def radius_stiffness(touching, radius, covered, c: PairConstants, travel) -> Stiffness:
    """k_t = 8 G* a at a normal law's contact radius a (JKR, §4), its dashpot weighted by the
    `covered` part of the kick window and its spring grown over `travel` (s), as
    `hertz_stiffness` weights and grows Hertz's."""
    k_t = jnp.where(touching, 8.0 * c.g_eff * radius, 0.0)
    eta_t = covered * c.alpha * jnp.sqrt(8.0 * c.m_eff * c.g_eff * radius)
    return Stiffness(touching, covered > 0, k_t, eta_t, travel)


def spring_force(spring, tangential_velocity, kick_velocity, s: Stiffness, limit_force,
                 c: PairConstants):
    """Advance ξ by v_t times `s.travel` (the drift's `tangential_velocity`), form
    f_t = −k_t ξ − η_t v_t (the dashpot at the force time's `kick_velocity`, §6) and cap it at
    μ_f·limit (§5 steps 2–3).

    Where the kick window reaches a contact that does not exist at the force time (it starts
    or ends inside the window, `s.acting` but not `s.touching`) the dashpot's mean acts, capped
    by the swept normal force's limit, as the normal dashpot's does; no spring is kept there.

    Returns (f_t on particle i, new ξ, slipping flag). Outside contact both are zero.
    """
    spring = spring + tangential_velocity * jnp.expand_dims(s.travel, -1)
    trial = -s.k_t[..., None] * spring - s.eta_t[..., None] * kick_velocity
    magnitude = safe_norm(trial)
    cap = c.friction * limit_force
    slipping = s.acting & (magnitude > cap)
    capped = trial * safe_divide(cap, magnitude)[..., None]
    force = jnp.where(slipping[..., None], capped, trial)
    spring = jnp.where(slipping[..., None], -capped * safe_divide(1.0, s.k_t)[..., None], spring)
    return (jnp.where(s.acting[..., None], force, 0.0),
            jnp.where(s.touching[..., None], spring, 0.0), s.touching & slipping)
