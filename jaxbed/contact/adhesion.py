"""Adhesion models: constant (default), DMT (tabulated), JKR, none (docs/model.md §4).

Each but JKR returns the attractive magnitude F_adh (N) that opposes the Hertz force; JKR is a
normal law of its own (`jaxbed.contact.jkr`), which the registry describes here too.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import pathlib
from typing import Callable

import numpy as np

from jaxbed import materials
from jaxbed.contact import jkr
from jaxbed.contact.window import swept_powers
from jaxbed.lazy import jnp
from jaxbed.contact.constants import PairConstants

DMT_RANGE = 50.0  # DMT attraction is cut where the gap exceeds DMT_RANGE ε₀ (Φ < 6e-4 there)
DMT_TABLE_PATH = pathlib.Path(__file__).parents[1] / "data" / "dmt_adhesion.npz"
_DMT_MAX = 2e5  # δ/ε₀ beyond which Φ is held constant (δ > 0.1 mm for ε₀ = 0.5 nm)


def constant(overlap, c: PairConstants, width=0.0):
    """F_a = 2π r* Δγ while δ > 0 (paper eq. 7); with `width` w > 0 F_a times the fraction of
    [δ − w, δ + w] in contact (§6: a ramp over the kick window where the contact starts)."""
    return 2.0 * math.pi * c.r_eff * c.work_of_adhesion * swept_powers(overlap, width).step


def none(overlap, c: PairConstants, width=0.0):
    return jnp.zeros_like(overlap)


def _hertz_gap_shape(rho):
    """Hertz gap outside the contact circle in units of δ/π, g(ρ) with ρ = r/a (§4).

    g = √(ρ²−1) + (ρ²−2) arccos(1/ρ); a series for ρ → 1, where the two terms cancel.
    """
    q = np.sqrt(rho**2 - 1.0)
    exact = q + (rho**2 - 2.0) * np.arctan(q)
    series = (4.0 / 3.0) * q**3 - (8.0 / 15.0) * q**5 + (12.0 / 35.0) * q**7
    return np.where(q < 1e-2, series, exact)


def dmt_profile(d):
    """Φ(δ/ε₀) = F_adh/(2π r* Δγ) of the DMT model by quadrature (host, float64; §4)."""
    d = np.atleast_1d(np.asarray(d, dtype=float))

    def stress(y):  # σ/(8Δγ/3ε₀) at a gap of y ε₀
        return y**-3 - y**-9

    out = np.empty_like(d)
    rigid = d <= 0
    y0 = 1.0 - d[rigid]
    out[rigid] = (8.0 / 3.0) * (0.5 / y0**2 - 0.125 / y0**8)
    w = np.logspace(-12, 7, 40000)
    rho = 1.0 + w
    g = _hertz_gap_shape(rho)
    for k in np.flatnonzero(~rigid):
        integrand = stress(1.0 + d[k] / math.pi * g) * rho * w  # d(ln w) measure
        out[k] = (8.0 / 3.0) * d[k] * np.trapezoid(integrand, np.log(w))
    return out


def build_dmt_table(path: pathlib.Path = DMT_TABLE_PATH, n: int = 8000) -> None:
    """Tabulate Φ on a uniform grid of asinh(δ/ε₀) (maintainers run this once; the file ships)."""
    u = np.linspace(math.asinh(-DMT_RANGE), math.asinh(_DMT_MAX), n)
    np.savez(path, asinh_overlap=u, phi=dmt_profile(np.sinh(u)))


@functools.lru_cache(maxsize=1)
def _dmt_table():
    data = np.load(DMT_TABLE_PATH)
    return np.asarray(data["asinh_overlap"]), np.asarray(data["phi"])


def dmt_phi(scaled_overlap):
    """Interpolated Φ(δ/ε₀) (jit and grad safe); zero below -DMT_RANGE, constant above the table."""
    u_grid, phi = _dmt_table()
    u = jnp.arcsinh(scaled_overlap)
    pos = (u - u_grid[0]) / (u_grid[1] - u_grid[0])
    i = jnp.clip(jnp.floor(pos), 0, len(u_grid) - 2).astype(jnp.int32)
    frac = jnp.clip(pos - i, 0.0, 1.0)
    phi = jnp.asarray(phi)
    value = phi[i] * (1.0 - frac) + phi[i + 1] * frac
    return jnp.where(scaled_overlap > -DMT_RANGE, value, 0.0)


def dmt(overlap, c: PairConstants, width=0.0):
    """DMT (Muller–Derjaguin–Toporov) force 2π r* Δγ Φ(δ/ε₀), attracting before contact too.
    Smooth at δ = 0, so it is evaluated at δ (`width` is not used)."""
    return 2.0 * math.pi * c.r_eff * c.work_of_adhesion * dmt_phi(overlap / c.equilibrium_distance)


@dataclasses.dataclass(frozen=True)
class Adhesion:
    """An adhesion sub-model and what its callers need to know of it (static, hashable)."""

    name: str
    # (overlap, PairConstants, width) -> F_adh (N), opposing the Hertz repulsion; None: the
    # model replaces Hertz as the whole elastic normal force (jkr)
    force: Callable | None
    reach: float = 0.0  # acts from δ = −reach ε₀ (a gap), not only in contact
    adhesive: bool = True  # pulls at all
    pull_off_share: float = 1.0  # its pull-off force over 2π r* Δγ (0.75 for jkr)
    # a contact made at δ = 0 is held until δ = breaks_at δ_c < 0 (jkr); None: not held
    breaks_at: float | None = None
    # its head-on collision depends on α alone in the units of `collision.velocity_scale`, so
    # v_c ∝ Δγ^{5/6} E*^{−1/3} exactly (a step at contact, or jkr's universal law)
    head_on_scales: bool = False

    def interaction_start(self, c: PairConstants):
        """Overlap (m, <= 0) from which a pair approaching acts: −reach ε₀ (dmt), else 0."""
        return -self.reach * c.equilibrium_distance if self.reach else 0.0

    @property
    def held(self) -> bool:
        """A contact, once made, is held to a negative overlap (a pair-history bit, §4)."""
        return self.breaks_at is not None

    def release_gap(self, c: PairConstants):
        """The widest gap (m, >= 0) at which the model still acts: reach ε₀ (dmt), the gap
        where a held contact breaks, −D_b δ_c (jkr), 0 for the others."""
        if self.held:
            return -self.breaks_at * jkr.critical_overlap(c)
        return -self.interaction_start(c)

    def pull_off_force(self, c: PairConstants):
        """The force that separates a pair at rest (N): 2π r* Δγ (constant, dmt), 1.5π r* Δγ
        (jkr), 0 without adhesion."""
        return self.pull_off_share * materials.pull_off_force(c) if self.adhesive else 0.0


_MODELS = {"constant": Adhesion("constant", constant, head_on_scales=True),
           "dmt": Adhesion("dmt", dmt, reach=DMT_RANGE),
           "jkr": Adhesion("jkr", None, pull_off_share=0.75,
                           breaks_at=jkr.DISPLACEMENT_CONTROLLED, head_on_scales=True),
           "jkr_pull_off": Adhesion("jkr_pull_off", None, pull_off_share=0.75,
                                    breaks_at=jkr.LOAD_CONTROLLED, head_on_scales=True),
           "none": Adhesion("none", none, adhesive=False)}
MODELS = tuple(_MODELS)


def get(model: str) -> Adhesion:
    """The adhesion sub-model named `model` (one of `MODELS`)."""
    if model not in _MODELS:
        raise ValueError(f"adhesion model {model!r}: choose one of {MODELS}")
    return _MODELS[model]


if __name__ == "__main__":
    build_dmt_table()
    print(f"wrote {DMT_TABLE_PATH}")
