"""The particle timestep from the equivalent linear spring (docs/model.md §7)."""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

from jaxbed import materials
from jaxbed.lazy import jnp
from jaxbed.materials import Material, PairConstants

if TYPE_CHECKING:  # jaxbed.config takes N_c's default from here
    from jaxbed.config import DEMConfig

DEFAULT_STEPS_PER_PERIOD = 50  # N_c of the bed (§7, the paper); two-body studies use more


NEWTON_STEPS = 40


def contact_period(overlap, c: PairConstants, xp=jnp):
    """T = 2π √(m*/k_eq), k_eq = (4/5) K_n δ^{1/2}: the linear spring storing the same energy
    (`xp` = numpy: on the host)."""
    return 2.0 * math.pi * xp.sqrt(c.m_eff / (0.8 * c.k_n * xp.sqrt(overlap)))


def impact_overlap(speed, c: PairConstants, adhesion_force=0.0, xp=jnp):
    """Largest overlap of a head-on impact at relative `speed` (m/s), damping neglected:
    (2/5) K_n δ^{5/2} − F_adh δ = ½ m* v². Without adhesion δ = (15 m* v²/(16 E* √r*))^{2/5}.
    By Newton's method from above; `xp` = numpy runs its steps on the host."""
    if xp is jnp:
        return _compiled_impact_overlap()(speed, c, adhesion_force)
    energy = 0.5 * c.m_eff * speed**2
    d = _impact_guess(energy, c, adhesion_force)
    for _ in range(NEWTON_STEPS):
        d = _newton_step(d, energy, c, adhesion_force)
    return d


def _impact_guess(energy, c: PairConstants, adhesion_force):
    elastic = (2.5 * energy / c.k_n) ** 0.4
    well = (2.5 * adhesion_force / c.k_n) ** (2.0 / 3.0)  # (2/5)K δ^{3/2} = F_adh
    return 2.0 * (elastic + well)  # f(guess) > 0; f is convex, so Newton descends to the root


def _newton_step(d, energy, c: PairConstants, adhesion_force):
    f = 0.4 * c.k_n * d**2.5 - adhesion_force * d - energy
    return d - f / (c.k_n * d**1.5 - adhesion_force)


@functools.cache
def _compiled_impact_overlap():
    """`impact_overlap` on the engine, jitted once: called eagerly, a fresh loop body would be
    traced every call."""
    import jax

    def solve(speed, c: PairConstants, adhesion_force):
        energy = 0.5 * c.m_eff * speed**2
        return jax.lax.fori_loop(0, NEWTON_STEPS,
                                 lambda _, d: _newton_step(d, energy, c, adhesion_force),
                                 _impact_guess(energy, c, adhesion_force))

    return jax.jit(solve)


def collision_timestep(speed, c: PairConstants, adhesion_force=0.0,
                       steps_per_period=DEFAULT_STEPS_PER_PERIOD, xp=jnp):
    """Δt = T(δ_max)/N_c for a head-on impact at `speed` (s); `xp` as in `contact_period`."""
    return contact_period(impact_overlap(speed, c, adhesion_force, xp), c, xp) / steps_per_period


def impact_timestep(config: DEMConfig, material: Material, r_min, speed,
                    wall_material: Material | None = None, xp=jnp):
    """Δt of §7 for head-on impacts at `speed` (m/s) of spheres of radius `r_min` (m), with each
    other and, with walls, with a wall: the shortest T(δ_max)/N_c (s). `xp` = numpy computes
    it on the host, compiling nothing (a run's plan, `jaxbed.cost`)."""
    impacts = [materials.pair_constants(material, r_min, r_min, xp=xp)]
    if config.walls:
        impacts.append(materials.wall_constants(material, r_min, wall_material, xp=xp))
    dt = xp.inf
    for k in impacts:
        f_adh = config.model.adhesion_model.pull_off_force(k)
        dt = xp.minimum(dt, collision_timestep(speed, k, f_adh, config.steps_per_period, xp))
    return dt
