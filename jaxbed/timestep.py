"""The particle timestep from the equivalent linear spring (docs/model.md §7)."""

from __future__ import annotations

import math

from jaxbed import materials
from jaxbed.config import DEFAULT_STEPS_PER_PERIOD, DEMConfig
from jaxbed.contact.constants import PairConstants
from jaxbed.contact.normal import HERTZ, NormalLaw
from jaxbed.lazy import jnp
from jaxbed.materials import Material


def contact_period(overlap, c: PairConstants, xp=jnp, law: NormalLaw = HERTZ):
    """T = 2π √(m*/k_eq), k_eq the linear spring storing the same energy at `overlap`:
    (4/5) K_n δ^{1/2} for Hertz, k_n for the linear law (`xp` = numpy: on the host)."""
    return 2.0 * math.pi * xp.sqrt(c.m_eff / law.spring(overlap, c, xp))


def impact_overlap(speed, c: PairConstants, adhesion_force=0.0, xp=jnp, law: NormalLaw = HERTZ):
    """Largest overlap of a head-on impact at relative `speed` (m/s), damping neglected:
    k δ^{p+1}/(p+1) − F_adh δ = ½ m* v². Hertz without adhesion: δ = (15 m* v²/(16 E* √r*))^{2/5}
    (by Newton's method; `xp` = numpy runs its steps on the host); linear: in closed form."""
    return law.impact_overlap(speed, c, adhesion_force, xp)


def collision_timestep(speed, c: PairConstants, adhesion_force=0.0,
                       steps_per_period=DEFAULT_STEPS_PER_PERIOD, xp=jnp, law: NormalLaw = HERTZ):
    """Δt = T(δ_max)/N_c for a head-on impact at `speed` (s); `xp` as in `contact_period`."""
    delta = impact_overlap(speed, c, adhesion_force, xp, law)
    return contact_period(delta, c, xp, law) / steps_per_period


def impact_timestep(config: DEMConfig, material: Material, r_min, speed,
                    wall_material: Material | None = None, xp=jnp):
    """Δt of §7 for head-on impacts at `speed` (m/s) of spheres of radius `r_min` (m), with each
    other and, with walls, with a wall: the shortest T(δ_max)/N_c (s). `xp` = numpy computes
    it on the host, compiling nothing (a run's plan, `jaxbed.cost`)."""
    law = config.model.normal_law
    impacts = [materials.pair_constants(material, r_min, r_min, xp=xp, law=law)]
    if config.walls:
        impacts.append(materials.wall_constants(material, r_min, wall_material, xp=xp, law=law))
    dt = xp.inf
    for k in impacts:
        f_adh = config.model.adhesion_model.pull_off_force(k)
        dt = xp.minimum(dt, collision_timestep(speed, k, f_adh, config.steps_per_period, xp, law))
    return dt
