"""Particle materials and the pair constants derived from them (docs/model.md §1, §2).

`Material` is a pytree whose every field is a leaf, so `jax.vmap` and `jax.grad` act on any field.
It validates concrete values on construction; traced values (inside `jit`/`vmap`) pass through.
The module imports no JAX (`jaxbed.lazy`): a scene's materials are read and checked without it,
and `Material` becomes a pytree once JAX is imported, when the contact law's module is imported
(every compiled path runs through it) or a `Material` is made (`register_pytree`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np

from jaxbed import damping
from jaxbed.contact.constants import PairConstants
from jaxbed.contact.normal import HERTZ, NormalLaw
from jaxbed.lazy import is_tracer, jax_imported, jnp

GRAVITY = 9.81  # m/s², docs/model.md §1


def _check(name: str, value: Any, ok, requirement: str) -> None:
    if value is None or is_tracer(value):
        return
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)) or not np.all(ok(arr)):
        raise ValueError(f"Material.{name} = {value!r}: {requirement}")


@dataclasses.dataclass(frozen=True)
class Material:
    """A particle (or wall) material, SI units. Defaults: the paper's Table 1 (docs/model.md §1).

    `alpha` (the damping constant of the normal law's dashpot, §3) is derived from
    `restitution` unless given explicitly, which is what calibration does. `stiffness` is the
    linear law's k_n (`ContactModel(normal="linear")`); Hertz ignores it.
    """

    youngs_modulus: Any = 3.162e7  # Pa
    poisson_ratio: Any = 0.33
    density: Any = 2200.0  # kg/m³
    restitution: Any = 0.85
    friction: Any = 0.35
    work_of_adhesion: Any = 5e-5  # J/m²
    equilibrium_distance: Any = 5e-10  # m
    alpha: Any = None  # damping constant α of the normal law's dashpot; None: α(restitution)
    stiffness: Any = None  # k_n of the linear normal law (N/m, §3); Hertz takes E and ν

    def __post_init__(self):
        if jax_imported():
            register_pytree()
        _check("youngs_modulus", self.youngs_modulus, lambda v: v > 0, "must be > 0 Pa")
        _check("poisson_ratio", self.poisson_ratio, lambda v: (v > -1) & (v < 0.5),
               "must lie in (-1, 0.5)")
        _check("density", self.density, lambda v: v > 0, "must be > 0 kg/m³")
        _check("restitution", self.restitution, lambda v: (v > 0) & (v <= 1),
               "must lie in (0, 1]")
        _check("restitution", self.restitution, lambda v: v >= damping.MIN_RESTITUTION,
               f"below {damping.MIN_RESTITUTION}, the Tsuji model's α(e) is not tabulated")
        _check("friction", self.friction, lambda v: v >= 0, "must be >= 0")
        _check("work_of_adhesion", self.work_of_adhesion, lambda v: v >= 0, "must be >= 0 J/m²")
        _check("equilibrium_distance", self.equilibrium_distance, lambda v: v > 0,
               "must be > 0 m")
        _check("alpha", self.alpha, lambda v: v >= 0, "must be >= 0")
        _check("stiffness", self.stiffness, lambda v: v > 0, "must be > 0 N/m")

    def tree_flatten(self):
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self)), None

    @classmethod
    def tree_unflatten(cls, _, leaves):
        obj = object.__new__(cls)
        for f, leaf in zip(dataclasses.fields(cls), leaves):
            object.__setattr__(obj, f.name, leaf)
        return obj

    def replace(self, **changes) -> "Material":
        return dataclasses.replace(self, **changes)

    def damping_constant(self, xp=jnp, law: NormalLaw = HERTZ):
        """The damping constant α of the normal `law`'s dashpot (§3): the explicit `alpha`,
        else the α that gives `restitution` (Tsuji's table for Hertz); `xp` = numpy: on the
        host."""
        if self.alpha is not None:
            return self.alpha
        return law.alpha(self.restitution, xp)

    @property
    def shear_modulus(self):
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


@functools.cache
def register_pytree() -> None:
    """Make `Material` a JAX pytree (once; it imports JAX)."""
    from jax import tree_util

    tree_util.register_pytree_node_class(Material)


if jax_imported():
    register_pytree()


def sphere_mass(material: Material, radius):
    return material.density * (4.0 / 3.0) * math.pi * radius**3


def _reduced_moduli(mat_i: Material, mat_j: Material):
    e_i, e_j, nu_i, nu_j = mat_i.youngs_modulus, mat_j.youngs_modulus, mat_i.poisson_ratio, mat_j.poisson_ratio
    e_eff = 1.0 / ((1.0 - nu_i**2) / e_i + (1.0 - nu_j**2) / e_j)
    g_eff = 1.0 / (2.0 * (2.0 - nu_i) * (1.0 + nu_i) / e_i + 2.0 * (2.0 - nu_j) * (1.0 + nu_j) / e_j)
    return e_eff, g_eff


def _constants(mat_i: Material, mat_j: Material, r_eff, m_eff, xp, law) -> PairConstants:
    e_eff, g_eff = _reduced_moduli(mat_i, mat_j)
    return PairConstants(
        r_eff=r_eff,
        m_eff=m_eff,
        e_eff=e_eff,
        g_eff=g_eff,
        k_n=law.stiffness(mat_i, e_eff, r_eff, xp),
        alpha=mat_i.damping_constant(xp, law),
        friction=mat_i.friction,
        work_of_adhesion=mat_i.work_of_adhesion,
        equilibrium_distance=mat_i.equilibrium_distance,
    )


def pair_constants(material: Material, r_i, r_j, other: Material | None = None,
                   xp=jnp, law: NormalLaw = HERTZ) -> PairConstants:
    """Sphere–sphere constants (§2) under the normal `law` (its k and α, §3). Damping,
    friction, adhesion and the linear law's stiffness are taken from `material`; `xp` = numpy
    computes them on the host (a plan's Δt, `jaxbed.cost`)."""
    other = material if other is None else other
    m_i, m_j = sphere_mass(material, r_i), sphere_mass(other, r_j)
    return _constants(material, other, r_i * r_j / (r_i + r_j), m_i * m_j / (m_i + m_j), xp,
                      law)


def wall_constants(material: Material, r_i, wall: Material | None = None,
                   xp=jnp, law: NormalLaw = HERTZ) -> PairConstants:
    """Sphere–wall constants (§2): r* = r_i, m* = m_i, E* and G* of the sphere's and the wall's
    E and ν; the contact's damping, friction, adhesion and linear stiffness (e, μ_f, Δγ, ε₀,
    k_n) are the wall's, the properties of the sphere–wall contact (default: the particle's);
    `xp` and `law` as in `pair_constants`."""
    wall = material if wall is None else wall
    return _constants(wall, material, r_i, sphere_mass(material, r_i), xp, law)


def pull_off_force(c: PairConstants):
    """Constant-adhesion pull-off force F_a = 2π r* Δγ (§4), N."""
    return 2.0 * math.pi * c.r_eff * c.work_of_adhesion


def bond_number(material: Material, diameter, g: float = GRAVITY):
    """B = F_a/(m g) for a pair of equal spheres of `diameter` (§4); ≈ 1.9 for Table 1."""
    r = 0.5 * diameter
    c = pair_constants(material, r, r)
    return pull_off_force(c) / (sphere_mass(material, r) * g)


def tabor_parameter(material: Material, diameter):
    """μ_T = (r* Δγ² / (E*² ε₀³))^{1/3} for a pair of equal spheres (§4, eq. 6 corrected)."""
    r = 0.5 * diameter
    c = pair_constants(material, r, r)
    return (c.r_eff * c.work_of_adhesion**2 / (c.e_eff**2 * c.equilibrium_distance**3)) ** (1.0 / 3.0)
