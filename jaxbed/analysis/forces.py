"""Tangential force ratio |f_t|/(μ_f F_pull-off) per contact (docs/model.md §10, Fig. 13)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxbed.materials import PairConstants, pull_off_force


def tangential_force_ratio(tangential_force, constants: PairConstants):
    """|f_t| / (μ_f F_pull-off), F_pull-off = 2π r* Δγ (§4), per contact (dimensionless).

    `tangential_force`: magnitudes |f_t| (N); `constants` broadcast against them. At 1 a
    contact held only by adhesion is at the Coulomb limit (the paper's reading of Fig. 13).
    """
    return jnp.asarray(tangential_force) / (constants.friction * pull_off_force(constants))


def contact_force_ratios(contacts: dict, friction: float) -> np.ndarray:
    """|f_t| / (μ_f F_pull-off) of the particle–particle rows of a recorded contact list
    (`dem.contact_list`: j >= 0; Fig. 13). Raises ValueError without adhesion (no pull-off
    force) or friction."""
    pairs = np.asarray(contacts["j"]) >= 0
    pull_off = np.asarray(contacts["pull_off_force"])[pairs]
    if np.any(pull_off <= 0) or not friction > 0:
        raise ValueError("force ratios: need adhesion (a pull-off force) and friction > 0")
    return np.linalg.norm(np.asarray(contacts["tangential_force"])[pairs], axis=-1) / (
        friction * pull_off)


def force_ratio_pdf(ratios, bins: int = 50, value_range: tuple[float, float] | None = None,
                    touching=None) -> tuple[np.ndarray, np.ndarray]:
    """Histogram density of force ratios (Fig. 13): (bin centres, PDF integrating to 1).

    `touching` (same shape, bool) selects the contacts that count; default all.
    """
    r = np.asarray(ratios, dtype=float)
    if touching is not None:
        r = r[np.asarray(touching, dtype=bool)]
    r = r.ravel()
    if r.size == 0:
        raise ValueError("ratios: no contacts to build a PDF from")
    if not np.all(np.isfinite(r)):
        raise ValueError("ratios: not all finite (zero friction or zero adhesion has no ratio)")
    density, edges = np.histogram(r, bins=bins, range=value_range, density=True)
    return 0.5 * (edges[:-1] + edges[1:]), density
