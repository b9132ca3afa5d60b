"""Tangential spring with rotation remap and Coulomb slip (docs/model.md §5)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

from jaxbed.contact import window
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
# a tangential velocity below this many ulps of the slot's relative speed is rounding (that of
# a head-on contact's v − (v·n̂)n̂): it gives a slip no direction
ROUNDING = 1e4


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


class LocatedStep(NamedTuple):
    """A step of a lasting contact with its stick/slip events located (§6 item 3): the spring
    at the force time and the lines that the trial force, the limit and the dashpot follow
    across the kick window, as values at the force time and changes over one step."""

    spring: Any  # ξ at the force time, before the cap, (..., 3)
    trial: Any  # |f_t| of the trial (N): the stick trial where it reaches the limit in the
    # window's first half, else the trial at the located spring
    trial_step: Any
    limit: Any  # μ_f F_N (N)
    limit_step: Any
    dashpot: Any  # η_t v_t along the trial (N): what a reset takes off the force
    dashpot_step: Any


def _slip_start(spring, trial_0, trial_1, v0, v1, speed, before: Stiffness, now: Stiffness,
                limit_0, limit_1, normal_before, normal_now):
    """(where in the step a slip starts, the direction of its force, the spring's length there;
    and whether the stick trial crosses the limit inside the step): where the limit passes
    through zero (length zero, the force against v_t), at the start if the spring holds the
    limit there (within `HELD`) and the contact point moves against its force, or where the
    stick trial reaches the limit (1 where none does); a v_t of mere `ROUNDING` of the slot's
    relative `speed` starts none at the limit's zero."""
    excess_0, excess_1 = safe_norm(trial_0) - limit_0, safe_norm(trial_1) - limit_1
    at_zero = safe_divide(normal_before, normal_before - normal_now)
    velocity_at_zero = v0 + at_zero[..., None] * (v1 - v0)
    resolved = ROUNDING * jnp.finfo(jnp.result_type(speed)).eps * speed
    vanishes = (normal_before * normal_now < 0) & (safe_norm(velocity_at_zero) > resolved)
    held = (limit_0 > 0) & (before.k_t * safe_norm(spring) >= (1.0 - HELD) * limit_0)
    slipping = held & (dot(spring, v0) > 0)  # the contact point moves against −k_t ξ
    crosses = ~vanishes & ~slipping & (excess_1 > 0)
    at_limit = jnp.clip(safe_divide(excess_0, excess_0 - excess_1), 0.0, 1.0)
    reached = trial_0 + at_limit[..., None] * (trial_1 - trial_0)
    start = jnp.where(vanishes, at_zero, jnp.where(slipping, 0.0, jnp.where(crosses, at_limit,
                                                                             1.0)))
    direction = _unit(jnp.where(vanishes[..., None], -velocity_at_zero,
                                jnp.where(slipping[..., None], -spring, reached)))
    k_reached = before.k_t + at_limit * (now.k_t - before.k_t)
    length = jnp.where(vanishes, 0.0, jnp.where(
        slipping, safe_norm(spring),
        safe_divide(limit_0 + at_limit * (limit_1 - limit_0), k_reached)))
    return start, direction, length, crosses


def located_spring(spring, drift_velocity, kick_velocity, speed, now: Stiffness,
                   before: Stiffness, normal_before, normal_now, friction) -> LocatedStep:
    """The step of a contact that lasts through it, stretched by the continuous model of §5
    with its stick/slip events located inside the step (§6 item 3).

    `spring`: ξ at the step's start (rotated to n̂); `speed`: the slot's relative speed at the
    force time (normal part included); `before`, `now`: k_t and η_t there and at
    the force time; `normal_before`, `normal_now`: the signed normal force of the Coulomb limit
    (`Coulomb.signed`) there. Over the step v_t is linear (the drift's `drift_velocity` at its
    middle, `kick_velocity` at its end), and so are the trial force, k_t and the limit. A slip
    starts where `_slip_start` finds it; while slipping the spring holds −f_t/k_t, following
    the limit; the slip ends where the contact point stops moving against the force (at once
    if it moves with it: the spring is reset and sticks on), and the spring then grows by
    ∫ v_t dt. Without an event ξ + v_t Δt, as `spring_force`. The trial's line across the kick
    window runs through the stick trial where it crosses the limit in the step, else through
    the trial at the located spring, with the change from the step's start.
    """
    duration = jnp.expand_dims(now.travel, -1)
    v0 = 2.0 * drift_velocity - kick_velocity
    stuck = spring + drift_velocity * duration
    trial = lambda k_t, eta_t, xi, v: -k_t[..., None] * xi - eta_t[..., None] * v
    trial_0 = trial(before.k_t, before.eta_t, spring, v0)
    trial_1 = trial(now.k_t, now.eta_t, stuck, kick_velocity)
    limit_0, limit_1 = friction * jnp.abs(normal_before), friction * jnp.abs(normal_now)
    start, direction, length, crosses = _slip_start(spring, trial_0, trial_1, v0, kick_velocity,
                                                    speed, before, now, limit_0, limit_1,
                                                    normal_before, normal_now)
    end = _slip_end(direction, v0, kick_velocity, start)
    pinned = length + (safe_divide(limit_1, now.k_t) - length) * safe_divide(end - start,
                                                                             1.0 - start)
    velocity = v0 + (0.5 * (1.0 + end))[..., None] * (kick_velocity - v0)
    located = -direction * pinned[..., None] + (1.0 - end)[..., None] * duration * velocity
    located = jnp.where((start < 1.0)[..., None], located, stuck)
    return _window_lines(located, trial(now.k_t, now.eta_t, located, kick_velocity), trial_0,
                         trial_1, crosses & (start >= 0.5), v0, kick_velocity, now, limit_0,
                         limit_1, normal_before * normal_now > 0)


def _window_lines(located, trial, trial_0, trial_1, crossed, v0, v1, now: Stiffness, limit_0,
                  limit_1, signed_alike) -> LocatedStep:
    """The `LocatedStep` of a step whose stick trial `trial_1` `crossed` the limit in the kick
    window's first half (the window then starts on it), else of the trial at the `located`
    spring; the trial changes as the stick trial did over the step (from `trial_0`). Where the
    limit passes through zero in the step or the window (|F_N| is not linear there) the lines
    are flat: the window takes the point value."""
    line = jnp.where(crossed[..., None], trial_1, trial)
    along = _unit(line)
    linear = signed_alike & (limit_1 > 0.5 * jnp.abs(limit_1 - limit_0))
    rate = jnp.where(linear, 1.0, 0.0)
    line = jnp.where(linear, safe_norm(line), safe_norm(trial))
    return LocatedStep(located, line, rate * (safe_norm(trial_1) - safe_norm(trial_0)),
                       limit_1, rate * (limit_1 - limit_0), now.eta_t * dot(along, v1),
                       rate * now.eta_t * dot(along, v1 - v0))


def window_force(force, step: LocatedStep):
    """The capped `force` at the force time scaled to the kick window's mean of the force's
    magnitude, the trial, the limit and the dashpot linear across the window (§6 item 3).
    Where the trial reaches the limit inside the window, at s (in steps from the force time),
    the force follows the limit after it if the contact point moves against the force there
    (a slip: the mean of min(|trial|, limit)), else it drops by the dashpot's η_t v_t, the
    spring reset and sticking on (and never above the limit: resets repeat where it rises
    again). The point value (the midpoint rule) misses the kink by up to 1/8 of the change of
    slope times Δt, and the drop by its size times |s|."""
    excess = step.trial - step.limit
    rising = step.trial_step - step.limit_step
    at = safe_divide(-excess, rising)
    inside = (rising > 0) & (jnp.abs(at) <= 0.5)
    resets = inside & (step.dashpot + at * step.dashpot_step > 0)
    slipping = step.trial - window.swept_powers(excess, 0.5 * jnp.abs(rising)).one
    dropped = step.trial - (step.dashpot + at * step.dashpot_step) * (0.5 - at)
    return _unit(force) * jnp.where(resets, jnp.minimum(dropped, slipping), slipping)[..., None]
