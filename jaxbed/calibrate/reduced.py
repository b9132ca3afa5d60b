"""Soft particles that collide like stiff ones: the reduced-stiffness calibration (docs/model.md
§4, 'Softer particles that collide like stiffer ones').

A bed is run at a Young's modulus far below its powder's to afford the time step (Δt ∝ E^-2/5),
and with adhesion a softer particle sticks more: v_c ∝ E*^-1/3 Δγ^5/6 (`collision.velocity_scale`).
`reduced_stiffness` fits, by gradients (optax L-BFGS, `two_body.minimize`), the soft material's
Tsuji α, Δγ and friction μ so that its collisions match the stiff target's over a sample of
impacts (`Impacts`: normal speeds, angles from the normal, weights, e.g. a bed's distribution of
approach speeds, `approach_speeds`): the normal rebound, the tangential velocity of the centres
and that of the contact point (spin included), each relative to the impact speed. Beside the fit
it reports the rules it is compared with:

- `unscaled`: the soft E with the target's e, μ and Δγ (what a softened bed usually runs);
- `velocity_scale`: Δγ scaled to keep the target's velocity scale, Δγ_s = Δγ_t (V_t/V_s)^{6/5}
  (= Δγ_t (E*_s/E*_t)^{2/5}), e and μ kept: the rule that keeps v_c (the principle of Hærvig et
  al. 2017). With constant adhesion, and with JKR (whose head-on collision is universal in the
  same units, §4), the head-on collision depends on E and Δγ only through that scale, so the
  rule is exact head-on; obliquely the contact normal turns by the tangential travel over the
  radius, which does not scale (≈ 1e-3 here).

`cohesion_weight` adds the relative mismatch of the static pull-off force 2π r* Δγ to the loss:
a bed's enduring contacts feel that force against gravity and drag (its Bond number), which the
collision-matching rule lowers by the same factor as Δγ. The two cannot both be kept at a lower
E; the weight chooses between them.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxbed import collision, materials
from jaxbed.calibrate.two_body import minimize
from jaxbed.config import ContactModel
from jaxbed.materials import Material

FITTED = ("alpha", "work_of_adhesion", "friction")  # the soft material's free parameters
RESPONSES = ("rebound", "tangential", "tangential_contact")  # compared, each over the speed


class Impacts(NamedTuple):
    """A sample of impacts: normal approach speeds (m/s), angles from the normal (rad) and
    weights (summing to 1), one entry per impact."""

    speeds: Any
    angles: Any
    weights: Any


def impacts(speeds, weights=None, angles=(0.0,)) -> Impacts:
    """Every speed at every angle; the weight of a speed (default equal) shared by its angles."""
    speeds = np.atleast_1d(np.asarray(speeds, dtype=float))
    angles = np.atleast_1d(np.asarray(angles, dtype=float))
    weights = np.ones_like(speeds) if weights is None else np.asarray(weights, dtype=float)
    if speeds.ndim != 1 or not np.all(np.isfinite(speeds) & (speeds > 0)):
        raise ValueError("speeds: a list of normal approach speeds > 0 (m/s)")
    if weights.shape != speeds.shape or not np.all(weights >= 0) or weights.sum() <= 0:
        raise ValueError("weights: one weight >= 0 per speed, not all zero")
    if not np.all((angles >= 0) & (angles < 0.5 * math.pi)):
        raise ValueError("angles: from the normal, in [0, π/2) rad")
    s, a = np.meshgrid(speeds, angles, indexing="ij")
    w = np.repeat(weights[:, None], angles.size, axis=1) / (weights.sum() * angles.size)
    return Impacts(jnp.asarray(s.ravel()), jnp.asarray(a.ravel()), jnp.asarray(w.ravel()))


def approach_speeds(position, velocity, radius, box, gap: float) -> np.ndarray:
    """Normal approach speeds (m/s) of the particle pairs of one frame that are closer than
    `gap` (m, surface to surface, touching ones excluded) and approaching: the impacts a bed is
    about to make. x is periodic (`box` = (Lx, Ly, Lz)). Pool several frames for a distribution."""
    from scipy.spatial import cKDTree

    x, v, r = (np.asarray(a, dtype=float) for a in (position, velocity, radius))
    lx, ly, lz = box
    wrapped = x.copy()
    wrapped[:, 0] %= lx
    pairs = cKDTree(wrapped, boxsize=[lx, 4 * ly, 4 * lz]).query_pairs(
        2 * r.max() + gap, output_type="ndarray")
    i, j = pairs.T if pairs.size else (np.zeros(0, int), np.zeros(0, int))
    d = wrapped[j] - wrapped[i]
    d[:, 0] -= lx * np.round(d[:, 0] / lx)
    distance = np.linalg.norm(d, axis=1)
    surface = distance - r[i] - r[j]
    n = d / distance[:, None]
    closing = -np.sum((v[j] - v[i]) * n, axis=1)
    near = (surface > 0) & (surface < gap) & (closing > 0)
    return closing[near]


def velocity_scale_rule(target: Material, youngs_modulus, d=60e-6) -> Material:
    """The soft material whose `collision.velocity_scale` is the target's: E replaced, Δγ scaled
    by (V_target / V_soft at the target's Δγ)^{6/5}, everything else kept."""
    soft = target.replace(youngs_modulus=youngs_modulus)
    ratio = collision.velocity_scale(target, d, d) / collision.velocity_scale(soft, d, d)
    return soft.replace(work_of_adhesion=float(target.work_of_adhesion * ratio ** 1.2))


class ReducedStiffnessFit(NamedTuple):
    """Result of `reduced_stiffness`. `residual` and each rule's: the weighted rms, over the
    impacts and `RESPONSES`, of the soft material's mismatch relative to the impact speed;
    `cohesion`: the pull-off force over the target's."""

    material: Material  # the fitted soft material
    residual: float
    cohesion: float
    rules: dict  # name -> (Material, residual, cohesion)
    critical_velocity: dict  # m/s: 'target', 'fit' and each rule's
    loss_history: np.ndarray
    iterations: int
    converged: bool


def _responses(material: Material, d, sample: Impacts, model: ContactModel, steps_per_period):
    out = collision.oblique(material, d, d, sample.speeds, sample.angles, model=model,
                            steps_per_period=steps_per_period)
    return jnp.stack([getattr(out, name) for name in RESPONSES])


def _mismatch(soft, target, sample: Impacts):
    """Weighted mean square of the responses' differences over the impact speed."""
    return jnp.sum(sample.weights * jnp.mean(((soft - target) / sample.speeds) ** 2, axis=0))


def reduced_stiffness(target: Material, youngs_modulus, d=60e-6, *, sample: Impacts,
                      model: ContactModel = ContactModel(), fit=FITTED,
                      cohesion_weight: float = 0.0, start: str = "unscaled",
                      steps_per_period: int = 50, max_iterations: int = 60,
                      rtol: float = 1e-12) -> ReducedStiffnessFit:
    """The soft material at `youngs_modulus` whose collisions of two spheres of diameter `d`
    (m) over `sample` match the `target` material's; the fields `fit` (of `FITTED`) are fitted
    in their logarithms, from the `start` rule ('unscaled' or 'velocity_scale'), by L-BFGS on
    the mean square mismatch plus `cohesion_weight` times the squared relative mismatch of the
    pull-off force. The collisions are the discrete ones at `steps_per_period` (the bed's N_c:
    what a bed integrates), with `model`'s contact law."""
    unknown = sorted(set(fit) - set(FITTED))
    if unknown or not fit:
        raise ValueError(f"fit = {fit!r}: name some of {FITTED}")
    if not model.adhesion_model.adhesive:
        raise ValueError("model.adhesion = 'none': without adhesion a softer particle collides "
                         "as a stiffer one already (Hertz–Tsuji restitution does not depend on E)")
    if not youngs_modulus > 0 or cohesion_weight < 0:
        raise ValueError("youngs_modulus must be > 0 Pa and cohesion_weight >= 0")
    rules = {"unscaled": target.replace(youngs_modulus=youngs_modulus),
             "velocity_scale": velocity_scale_rule(target, youngs_modulus, d)}
    if start not in rules:
        raise ValueError(f"start = {start!r}: choose one of {tuple(rules)}")
    wanted = _responses(target, d, sample, model, steps_per_period)
    pull_off = materials.pull_off_force(materials.pair_constants(target, 0.5 * d, 0.5 * d))
    base = rules[start].replace(alpha=rules[start].damping_constant())

    def material_of(log_params):
        return base.replace(**{name: jnp.exp(x) for name, x in zip(fit, log_params)})

    def terms(material):
        mismatch = _mismatch(_responses(material, d, sample, model, steps_per_period), wanted,
                             sample)
        cohesion = materials.pull_off_force(
            materials.pair_constants(material, 0.5 * d, 0.5 * d)) / pull_off
        return mismatch, cohesion

    def loss(log_params):
        mismatch, cohesion = terms(material_of(log_params))
        return mismatch + cohesion_weight * (cohesion - 1.0) ** 2

    start_params = jnp.log(jnp.array([float(getattr(base, name)) for name in fit]))
    found = minimize(loss, start_params, max_iterations=max_iterations, rtol=rtol)
    fitted = material_of(found.params)
    fitted = fitted.replace(**{name: float(getattr(fitted, name)) for name in fit})

    def summary(material):
        mismatch, cohesion = terms(material)
        return math.sqrt(float(mismatch)), float(cohesion)

    critical = {name: float(collision.critical_velocity(m, d, d, model=model,
                                                        steps_per_period=steps_per_period).velocity)
                for name, m in (("target", target), ("fit", fitted), *rules.items())}
    residual, cohesion = summary(fitted)
    return ReducedStiffnessFit(fitted, residual, cohesion,
                               {name: (m, *summary(m)) for name, m in rules.items()}, critical,
                               found.loss_history, found.iterations, found.converged)


__all__ = ["FITTED", "RESPONSES", "Impacts", "ReducedStiffnessFit", "approach_speeds", "impacts",
           "reduced_stiffness", "velocity_scale_rule"]
