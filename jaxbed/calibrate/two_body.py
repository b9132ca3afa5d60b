"""Calibration of contact parameters to two-body collisions (docs/model.md §3, §4).

`fit_alpha` finds the Tsuji damping constant α that gives a target restitution e (§3), by
gradient descent through `collision.head_on` without adhesion: an independent route to the table
of `damping.alpha_from_restitution`. `fit_adhesion` finds (α, Δγ) that reproduce a target rebound
curve, or Δγ that reproduces a target critical velocity v_c (§4, §10). Every fit minimises in
log variables with optax L-BFGS inside one jitted `lax.while_loop` (`minimize`).

The discrete collision is a smooth function of its parameters because the contact law resolves
contact events inside a step (docs/model.md §6): a contact's start and end move continuously
with a parameter instead of adding or dropping whole steps. Without adhesion AD gradients were
already sound (de/dα within 0.13 % of the DOP853 table's at N_c = 2000); with the constant
adhesion the point law's rebound jumped by ≈ F_a Δt/m* whenever the number of touching steps
changed, and AD, seeing a fixed step count, missed the adhesion impulse's change with the
contact time (AD ∂r/∂ln Δγ = +1.8e-5 m/s against −2.2e-4 from the slope across many steps;
L-BFGS converged 20–50 % away from the true (α, Δγ)). With the swept law, at v = 2 v_c (α = 0.2,
Δγ = 1e-4, N_c = 200), the rebound lies within 5e-6 (relative) of a quadratic over ±2 % in Δγ
and AD matches its slope to 1 % at every point.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxbed import collision
from jaxbed.config import ContactModel
from jaxbed.materials import Material

NO_ADHESION = ContactModel(adhesion="none", friction=False)  # head-on: friction never acts
CONSTANT_ADHESION = ContactModel(adhesion="constant", friction=False)
ALPHA_STAGES = (200, 40_000)  # N_c of the continuation in fit_alpha
ALPHA_PERIODS = 1.5  # run length in periods; contacts last 0.47 (e = 0.99) … 1.25 (e = 0.01)


class Minimum(NamedTuple):
    """Result of `minimize`."""

    params: Any  # the minimiser (same pytree as the start)
    loss: float  # loss at params
    loss_history: np.ndarray  # loss at the start and after each iteration
    iterations: int
    converged: bool  # stopped on `tolerance` or `rtol` before `max_iterations`


def minimize(loss: Callable, params, *, max_iterations: int = 50, tolerance: float = 0.0,
             rtol: float = 1e-10) -> Minimum:
    """Minimise the scalar `loss(params)` with optax L-BFGS (zoom line search), all iterations
    inside one jitted while_loop. Stops, converged, when loss <= `tolerance` or when an
    iteration lowers the loss by no more than `rtol` times itself (a minimum to within the
    loss's resolution, or a line search that found no lower point); else, not converged,
    after `max_iterations`."""
    if max_iterations < 1:
        raise ValueError(f"max_iterations = {max_iterations}: must be >= 1")
    solver = optax.lbfgs()
    value_and_grad = optax.value_and_grad_from_state(loss)
    tolerance, rtol = float(tolerance), float(rtol)

    def step(carry):
        x, state, history, k, _ = carry
        value, grad = value_and_grad(x, state=state)
        updates, state = solver.update(grad, state, x, value=value, grad=grad, value_fn=loss)
        new = optax.tree.get(state, "value")
        return (optax.apply_updates(x, updates), state, history.at[k + 1].set(new), k + 1,
                (value - new <= rtol * jnp.abs(value)) | (new <= tolerance))

    def running(carry):
        return (carry[3] < max_iterations) & ~carry[4]

    @jax.jit
    def run(x):
        value = loss(x)
        history = jnp.full(max_iterations + 1, jnp.nan).at[0].set(value)
        carry = (x, solver.init(x), history, jnp.asarray(0), value <= tolerance)
        x, _, history, k, done = jax.lax.while_loop(running, step, carry)
        return x, history, k, done

    x, history, k, done = run(params)
    history = np.asarray(history[: int(k) + 1])
    return Minimum(x, float(history[-1]), history, int(k), bool(done))


# ---------------------------------------------------------------------------------- restitution


class AlphaFit(NamedTuple):
    """Result of `fit_alpha`; one entry per continuation stage where a tuple."""

    alpha: float  # fitted Tsuji α
    restitution: float  # e of the fitted α at the finest stage
    steps_per_period: tuple  # N_c of each stage
    loss_history: tuple  # (e − e_target)² per iteration, one array per stage
    iterations: tuple
    converged: bool  # the finest stage reached |e − e_target| <= tolerance


def make_restitution(material: Material = Material(), d=60e-6, speed=0.1, *,
                     steps_per_period: int = ALPHA_STAGES[-1], periods: float = ALPHA_PERIODS):
    """Build restitution(alpha) -> e of a head-on collision of two spheres of diameter `d` (m)
    at `speed` (m/s) without adhesion (§3): the rebound/impact speed ratio, 0 if still in
    contact when the run ends."""

    def restitution(alpha):
        out = collision.head_on(material.replace(alpha=alpha), d, d, speed, model=NO_ADHESION,
                                steps_per_period=steps_per_period, periods=periods)
        return out.rebound / speed

    return restitution


def fit_alpha(target_restitution, material: Material = Material(), d=60e-6, speed=0.1, *,
              alpha_init: float = 0.5, stages=ALPHA_STAGES, tolerance: float = 1e-9,
              max_iterations: int = 30) -> AlphaFit:
    """Tsuji α whose head-on collision without adhesion rebounds with `target_restitution` (§3).

    L-BFGS on log α for the loss (e(α) − e_target)², first at the coarsest N_c of `stages`,
    then from that α at each finer one; `tolerance` is on |e − e_target| at each stage. The
    fitted α carries the discrete collision's error in e at the finest N_c, second order in Δt
    with the swept contact law (docs/model.md §6; ≈ 0.15/N_c² for e = 0.85): at the default
    40 000, α_fit − α(e) of `damping.alpha_from_restitution` is +1.2e-10 for e = 0.85 (the point
    law's was first order: +2.8e-7 there, −1.7e-5 at e = 0.3). Finer `stages` reduce it.
    """
    e = float(target_restitution)
    if not 0.0 < e <= 1.0:
        raise ValueError(f"target_restitution = {target_restitution!r}: must lie in (0, 1]")
    if alpha_init <= 0:
        raise ValueError(f"alpha_init = {alpha_init!r}: must be > 0 (the fit works in log α)")
    if not stages:
        raise ValueError("stages: give at least one steps_per_period")
    log_alpha = jnp.log(jnp.asarray(alpha_init, dtype=float))
    histories, iterations = [], []
    for n_c in stages:
        restitution = make_restitution(material, d, speed, steps_per_period=int(n_c))
        fit = minimize(lambda x: (restitution(jnp.exp(x)) - e) ** 2, log_alpha,
                       max_iterations=max_iterations, tolerance=tolerance**2)
        log_alpha = fit.params
        histories.append(fit.loss_history)
        iterations.append(fit.iterations)
    alpha = float(jnp.exp(log_alpha))
    achieved = float(restitution(alpha))
    return AlphaFit(alpha, achieved, tuple(int(n) for n in stages), tuple(histories),
                    tuple(iterations), abs(achieved - e) <= tolerance)


# ----------------------------------------------------------------------------------- adhesion


class AdhesionFit(NamedTuple):
    """Result of `fit_adhesion`."""

    alpha: float  # fitted (or, for a v_c target, held) Tsuji α
    work_of_adhesion: float  # fitted Δγ (J/m²)
    loss_history: np.ndarray
    iterations: int
    converged: bool  # as `Minimum.converged`


def make_rebound_curve(material: Material = Material(), d=60e-6, speeds=0.01, *,
                       model: ContactModel = CONSTANT_ADHESION,
                       steps_per_period: int = 200):
    """Build rebound_curve(alpha, work_of_adhesion) -> Collision of head-on impacts of two
    spheres of diameter `d` (m) at each of `speeds` (m/s), §3–§4 (paper Fig. 5), run for
    `collision.DEFAULT_PERIODS` contact periods."""
    speeds = jnp.asarray(speeds, dtype=float)
    n_steps = int(math.ceil(collision.DEFAULT_PERIODS * steps_per_period))

    def rebound_curve(alpha, work_of_adhesion):
        m = material.replace(alpha=alpha, work_of_adhesion=work_of_adhesion)
        return collision.head_on(m, d, d, speeds, model=model,
                                 steps_per_period=steps_per_period, n_steps=n_steps)

    return rebound_curve


def make_rebound_loss(rebound_curve: Callable, speeds, rebounds):
    """Build loss(log_params) = mean over the bouncing samples of ((r(v) − r_target)/v)², with
    log_params = (ln α, ln Δγ). Samples whose target sticks (rebound 0) are dropped: the rebound
    is discontinuous at v_c, stuck samples carry no gradient. A sample the model sticks at
    counts its whole target rebound (no gradient), so sticking everywhere is no minimum."""
    speeds = jnp.asarray(speeds, dtype=float)
    rebounds = jnp.asarray(rebounds, dtype=float)
    bouncing = rebounds > 0
    if not bool(jnp.any(bouncing)):
        raise ValueError("rebounds: every target sample sticks (rebound 0); give samples above v_c")

    def loss(log_params):
        out = rebound_curve(jnp.exp(log_params[0]), jnp.exp(log_params[1]))
        residual = jnp.where(out.stuck, rebounds, out.rebound - rebounds) / speeds
        return jnp.sum(jnp.where(bouncing, residual**2, 0.0)) / jnp.sum(bouncing)

    return loss


def fit_adhesion(material: Material = Material(), d=60e-6, *, speeds=None, rebounds=None,
                 critical_velocity=None, alpha_init=None, work_of_adhesion_init=None,
                 model: ContactModel = CONSTANT_ADHESION, steps_per_period: int = 200,
                 tolerance: float = 1e-16, rtol: float = 1e-10,
                 max_iterations: int = 60) -> AdhesionFit:
    """Fit the adhesive head-on collision of two spheres of diameter `d` (m) to a target (§4).

    Give either
    - `speeds`, `rebounds` (m/s): a rebound curve (paper Fig. 5). Both α and Δγ are fitted by
      L-BFGS on (ln α, ln Δγ) with the loss of `make_rebound_loss`, which is smooth only away
      from v_c (rebound ∝ √(v − v_c) there, and 0 below): use samples in the bouncing regime,
      v ≳ 1.5 v_c. The model is the discrete map at `steps_per_period`, whose error is
      O(Δt²) (docs/model.md §6), so fit data measured with a like map, or raise N_c.
    - `critical_velocity` (m/s): the smallest sticking-free head-on speed (paper Fig. 4). One
      number fixes one parameter, so α is held (`alpha_init`, else the material's) and Δγ is
      fitted. `collision.critical_velocity` is a bisection, not differentiable; instead the
      constant-adhesion collision is scaled: with δ in units of (F_a/K_n)^{2/3} and time in
      √(m*/K_n)(F_a/K_n)^{-1/6} the head-on equation, its Δt rule (§7) and its sticking test
      depend on α alone, so v_c = V_c(α)·`collision.velocity_scale` ∝ Δγ^{5/6} exactly.
      V_c(α) is bisected once at the initial Δγ, and L-BFGS fits ln Δγ to
      (ln v_c(Δγ) − ln v_c_target)², differentiating the scale.
    Starting values: `alpha_init` (default the material's α), `work_of_adhesion_init` (default
    the material's Δγ). `tolerance` and `rtol` are on the loss, as in `minimize`.
    """
    curve = speeds is not None or rebounds is not None
    if curve == (critical_velocity is not None):
        raise ValueError("fit_adhesion: give either speeds and rebounds, or critical_velocity")
    if not model.adhesion_model.adhesive:
        raise ValueError("model.adhesion = 'none': an adhesive fit needs an adhesion model")
    alpha0 = float(material.damping_constant() if alpha_init is None else alpha_init)
    gamma0 = float(material.work_of_adhesion if work_of_adhesion_init is None
                   else work_of_adhesion_init)
    if alpha0 <= 0 or gamma0 <= 0:
        raise ValueError(f"alpha_init = {alpha0}, work_of_adhesion_init = {gamma0}: both must be"
                         " > 0 (the fit works in their logarithms)")
    options = dict(max_iterations=max_iterations, tolerance=tolerance, rtol=rtol)
    if curve:
        if speeds is None or rebounds is None or np.shape(speeds) != np.shape(rebounds):
            raise ValueError("speeds and rebounds: give both, with the same shape")
        rebound_curve = make_rebound_curve(material, d, speeds, model=model,
                                           steps_per_period=steps_per_period)
        fit = minimize(make_rebound_loss(rebound_curve, speeds, rebounds),
                       jnp.log(jnp.array([alpha0, gamma0])), **options)
        alpha, gamma = (float(v) for v in jnp.exp(fit.params))
        return AdhesionFit(alpha, gamma, fit.loss_history, fit.iterations, fit.converged)
    loss = _critical_velocity_loss(material.replace(alpha=alpha0, work_of_adhesion=gamma0), d,
                                   critical_velocity, model, steps_per_period)
    fit = minimize(loss, jnp.log(jnp.asarray(gamma0)), **options)
    return AdhesionFit(alpha0, float(jnp.exp(fit.params)), fit.loss_history, fit.iterations,
                       fit.converged)


def _critical_velocity_loss(start: Material, d, critical_velocity, model: ContactModel,
                            steps_per_period: int):
    """loss(ln Δγ) = (ln v_c(Δγ) − ln v_c_target)², v_c = V_c(α) · velocity_scale(Δγ) with V_c
    bisected once at `start` (`fit_adhesion`)."""
    if not model.adhesion_model.head_on_scales:
        raise ValueError(f"model.adhesion = {model.adhesion!r}: the v_c ∝ Δγ^(5/6) scaling is"
                         " exact only for 'constant' and 'jkr' adhesion")
    if not critical_velocity > 0:
        raise ValueError(f"critical_velocity = {critical_velocity!r}: must be > 0 m/s")
    v_c = collision.critical_velocity(start, d, d, model=model, steps_per_period=steps_per_period)
    if not bool(v_c.bracketed):
        raise ValueError("critical_velocity: the bisection bracket does not contain v_c at the "
                         "initial parameters")
    reduced = v_c.velocity / collision.velocity_scale(start, d, d)  # V_c(α)
    target = math.log(float(critical_velocity))

    def loss(log_gamma):
        scale = collision.velocity_scale(start.replace(work_of_adhesion=jnp.exp(log_gamma)), d, d)
        return (jnp.log(reduced * scale) - target) ** 2

    return loss
