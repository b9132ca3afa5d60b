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
    signed: Callable  # (f_n, F_adh) -> the normal force the limit takes the magnitude of

    def normal(self, f_n, f_adh):
        """The limit's normal force F_N = |`signed`| (N)."""
        return jnp.abs(self.signed(f_n, f_adh))


def _tsuji(f_n, f_adh):
    return f_n


def _net(f_n, f_adh):
    return f_n - f_adh


def _offset(f_n, f_adh):
    return f_n + 2.0 * f_adh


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
    """Advance ξ by v_t times `s.travel` (the drift's `tangential_velocity`), then form and cap
    the force (`capped_force`, §5 steps 2–3)."""
    stretched = spring + tangential_velocity * jnp.expand_dims(s.travel, -1)
    return capped_force(stretched, kick_velocity, s, limit_force, c)


def capped_force(spring, kick_velocity, s: Stiffness, limit_force, c: PairConstants):
    """Form f_t = −k_t ξ − η_t v_t at the stretched spring ξ (the dashpot at the force time's
    `kick_velocity`, §6) and cap it at μ_f·limit (§5 steps 2–3).

    Where the kick window reaches a contact that does not exist at the force time (it starts
    or ends inside the window, `s.acting` but not `s.touching`) the dashpot's mean acts, capped
    by the swept normal force's limit, as the normal dashpot's does; no spring is kept there.

    Returns (f_t on particle i, new ξ, slipping flag). Outside contact both are zero.
    """
    trial = -s.k_t[..., None] * spring - s.eta_t[..., None] * kick_velocity
    magnitude = safe_norm(trial)
    cap = c.friction * limit_force
    slipping = s.acting & (magnitude > cap)
    capped = trial * safe_divide(cap, magnitude)[..., None]
    force = jnp.where(slipping[..., None], capped, trial)
    spring = jnp.where(slipping[..., None], -capped * safe_divide(1.0, s.k_t)[..., None], spring)
    return (jnp.where(s.acting[..., None], force, 0.0),
            jnp.where(s.touching[..., None], spring, 0.0), s.touching & slipping)


# --- stick/slip events located inside a step (§6, 'Contact events inside a step', item 3) -----

# a spring whose force k_t|ξ| is within this fraction of the limit at a step's start holds it:
# it was reset there (the start's k_t and limit are rebuilt from the history, to about 1e-6)
HELD = 1e-4


def _unit(v):
    return v * safe_divide(1.0, safe_norm(v))[..., None]


def _slip_end(direction, start_velocity, end_velocity, start):
    """The fraction of the step where a slip that begins at `start`, with the force along
    `direction`, ends: where the contact point, its velocity linear from `start_velocity` to
    `end_velocity` over the step, stops moving against the force (§5: slip lasts while
    f_t · v_t < 0); `start` if it does not move against it there, 1 if it still does at the
    step's end."""
    p0, p1 = dot(direction, start_velocity), dot(direction, end_velocity)
    at_start = p0 + start * (p1 - p0)
    root = safe_divide(p0, p0 - p1)
    return jnp.where(at_start >= 0, start, jnp.where(p1 < 0, 1.0, root))


def located_spring(spring, drift_velocity, kick_velocity, now: Stiffness, before: Stiffness,
                   normal_before, normal_now, friction):
    """ξ at the force time, stretched across the step by the continuous model of §5 with its
    stick/slip events located inside the step (§6 item 3), for a contact that lasts through it.

    `spring`: ξ at the step's start (rotated to n̂); `before`, `now`: k_t and η_t there and at
    the force time; `normal_before`, `normal_now`: the signed normal force of the Coulomb limit
    (`Coulomb.signed`) there. Over the step v_t is linear (the drift's `drift_velocity` at its
    middle, `kick_velocity` at its end), and so are the trial force, k_t and the limit. A slip
    starts where the limit passes through zero (the spring is then zero, the force against
    v_t), at the step's start if the spring holds the limit there (k_t|ξ| within `HELD` of
    μ_f F_N: it was reset at the last evaluation) and the contact point moves against its
    force, or where the stick trial reaches the limit. While slipping the spring holds
    −f_t/k_t, following the limit; the slip ends where the contact point stops moving against
    the force (at once if it moves with it: the spring is reset and sticks on), and the spring
    then grows by ∫ v_t dt. Elsewhere ξ + v_t Δt, as `spring_force`. The result is capped by
    `capped_force`.
    """
    duration = jnp.expand_dims(now.travel, -1)
    v0 = 2.0 * drift_velocity - kick_velocity
    stuck = spring + drift_velocity * duration
    trial_0 = -before.k_t[..., None] * spring - before.eta_t[..., None] * v0
    trial_1 = -now.k_t[..., None] * stuck - now.eta_t[..., None] * kick_velocity
    limit_0, limit_1 = friction * jnp.abs(normal_before), friction * jnp.abs(normal_now)
    excess_0, excess_1 = safe_norm(trial_0) - limit_0, safe_norm(trial_1) - limit_1
    vanishes = normal_before * normal_now < 0
    held = (limit_0 > 0) & (before.k_t * safe_norm(spring) >= (1.0 - HELD) * limit_0)
    slipping = held & (dot(spring, v0) > 0)  # the contact point moves against −k_t ξ
    at_zero = safe_divide(normal_before, normal_before - normal_now)
    at_limit = jnp.clip(safe_divide(excess_0, excess_0 - excess_1), 0.0, 1.0)
    velocity = lambda s: v0 + s[..., None] * (kick_velocity - v0)
    reached = trial_0 + at_limit[..., None] * (trial_1 - trial_0)
    start = jnp.where(vanishes, at_zero, jnp.where(slipping, 0.0, at_limit))
    direction = _unit(jnp.where(vanishes[..., None], -velocity(at_zero),
                                jnp.where(slipping[..., None], -spring, reached)))
    k_reached = before.k_t + at_limit * (now.k_t - before.k_t)
    length = jnp.where(vanishes, 0.0, jnp.where(
        slipping, safe_norm(spring),
        safe_divide(limit_0 + at_limit * (limit_1 - limit_0), k_reached)))
    end = _slip_end(direction, v0, kick_velocity, start)
    held = length + (safe_divide(limit_1, now.k_t) - length) * safe_divide(end - start,
                                                                           1.0 - start)
    located = (-direction * held[..., None]
               + (1.0 - end)[..., None] * duration * velocity(0.5 * (1.0 + end)))
    event = vanishes | slipping | (excess_1 > 0)
    return jnp.where(event[..., None], located, stuck)
