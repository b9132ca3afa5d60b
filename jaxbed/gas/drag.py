"""Gas–particle drag laws (docs/model.md §8).

The drag on a particle of volume V_p is F_d = β V_p/(1 − ε) (u − v_p). Every law here returns
the per-particle-volume coefficient k = β/(1 − ε) (kg m⁻³ s⁻¹), finite as ε → 1 (a lone sphere),
so F_d = k V_p (u − v_p). Arguments: gas fraction ε, slip speed |u − v_p| (m/s), particle
diameter d (m), gas density ρ_f (kg/m³) and viscosity μ_g (Pa s); all broadcast. Gradients are
finite at zero slip.
"""

from __future__ import annotations

import functools

import numpy as np

from jaxbed.lazy import jnp

LAWS = ("wen_yu", "gidaspow", "beetstra", "syamlal_obrien")
WEN_YU_SWITCH = 1000.0  # ε Re where C_d becomes 0.44 (§8)
GIDASPOW_SWITCH = 0.8  # ε below which Gidaspow uses Ergun
SYAMLAL_OBRIEN_C1, SYAMLAL_OBRIEN_D1 = 0.8, 2.65  # MFiX's defaults of B (u_mf not fitted)


def _power(x, p, xp=jnp):
    """x**p for x >= 0, zero at x = 0 with a finite gradient (double where)."""
    positive = x > 0
    return xp.where(positive, xp.where(positive, x, 1.0) ** p, 0.0)


def reynolds(slip, diameter, density, viscosity):
    """Particle Reynolds number Re = ρ_f d |u − v_p| / μ_g (§8)."""
    return density * diameter * slip / viscosity


def wen_yu(eps, slip, diameter, density, viscosity, xp=jnp):
    """Wen & Yu (§8): β = (3/4) C_d ε(1 − ε) ρ_f |u − v_p|/d ε^−2.65, returned as β/(1 − ε).

    C_d |u − v_p| is formed without dividing by Re, so zero slip is regular."""
    ere = eps * reynolds(slip, diameter, density, viscosity)
    stokes = 24.0 * viscosity / (eps * density * diameter)
    cd_slip = xp.where(ere < WEN_YU_SWITCH, stokes * (1.0 + 0.15 * _power(ere, 0.687, xp)),
                       0.44 * slip)
    return 0.75 * density * cd_slip / diameter * eps**-1.65


def gidaspow(eps, slip, diameter, density, viscosity, xp=jnp):
    """Gidaspow (§8 option): Ergun below ε = 0.8, β = 150 (1−ε)² μ_g/(ε d²) + 1.75 (1−ε) ρ_f
    |u − v_p|/d, Wen & Yu above; returned as β/(1 − ε)."""
    ergun = 150.0 * (1.0 - eps) * viscosity / (eps * diameter**2) + 1.75 * density * slip / diameter
    return xp.where(eps < GIDASPOW_SWITCH, ergun,
                    wen_yu(eps, slip, diameter, density, viscosity, xp))


def beetstra(eps, slip, diameter, density, viscosity, xp=jnp):
    """Beetstra, van der Hoef & Kuipers (2007) (§8 option): β = 18 μ_g ε(1 − ε) F/d² with
    F = 10φ/ε² + ε²(1 + 1.5√φ) + 0.413 Re_s/(24 ε²) (1/ε + 3εφ + 8.4 Re_s^−0.343)
    / (1 + 10^{3φ} Re_s^{−(1+4φ)/2}), φ = 1 − ε, Re_s = ε Re; returned as β/(1 − ε)."""
    phi = 1.0 - eps
    res = eps * reynolds(slip, diameter, density, viscosity)
    q = 0.5 * (1.0 + 4.0 * phi)  # numerator and denominator multiplied by Re_s^q: regular at 0
    numerator = (_power(res, 1.0 + q, xp) * (1.0 / eps + 3.0 * eps * phi)
                 + 8.4 * _power(res, q + 0.657, xp))
    inertial = 0.413 / (24.0 * eps**2) * numerator / (_power(res, q, xp) + 10.0 ** (3.0 * phi))
    f = 10.0 * phi / eps**2 + eps**2 * (1.0 + 1.5 * _power(phi, 0.5, xp)) + inertial
    return 18.0 * viscosity * eps * f / diameter**2


def syamlal_obrien(eps, slip, diameter, density, viscosity, xp=jnp):
    """Syamlal & O'Brien (1988; MFiX's default, §8 option): β = (3/4) C_d ε(1 − ε) ρ_f
    |u − v_p|/(V_r² d) with Dalla Valle's C_d = (0.63 + 4.8 √(V_r/Re))² and the terminal-
    velocity ratio V_r = ½ (A − 0.06 Re + √((0.06 Re)² + 0.12 Re (2B − A) + A²)), A = ε^4.14,
    B = 0.8 ε^1.28 for ε <= 0.85, else ε^2.65; returned as β/(1 − ε).

    C_d |u − v_p| = (0.63 √|u − v_p| + 4.8 √(V_r μ_g/(ρ_f d)))², without dividing by Re, so zero
    slip is regular (its Stokes limit is 17.28 μ_g/(V_r² d²) at ε = 1: Dalla Valle's 23.04/Re,
    not Stokes' 24/Re)."""
    re = reynolds(slip, diameter, density, viscosity)
    a = eps**4.14
    b = xp.where(eps <= 0.85, SYAMLAL_OBRIEN_C1 * eps**1.28, eps**SYAMLAL_OBRIEN_D1)
    vr = 0.5 * (a - 0.06 * re + xp.sqrt((0.06 * re) ** 2 + 0.12 * re * (2.0 * b - a) + a**2))
    cd_slip = (0.63 * _power(slip, 0.5, xp)
               + 4.8 * xp.sqrt(vr * viscosity / (density * diameter)))**2
    return 0.75 * cd_slip * eps * density / (vr**2 * diameter)


def get(law: str):
    """The coefficient function of a law named in `LAWS`."""
    if law not in LAWS:
        raise ValueError(f"drag law {law!r}: choose one of {LAWS}")
    return {"wen_yu": wen_yu, "gidaspow": gidaspow, "beetstra": beetstra,
            "syamlal_obrien": syamlal_obrien}[law]


def beta(law: str, eps, slip, diameter, density, viscosity):
    """The interphase momentum-transfer coefficient β of §8 (kg m⁻³ s⁻¹)."""
    return (1.0 - eps) * get(law)(eps, slip, diameter, density, viscosity)


@functools.lru_cache(maxsize=256)  # a pure function of numbers: each scene's check asks again
def terminal_velocity(diameter: float, particle_density: float, density: float, viscosity: float,
                      gravity: float, law=wen_yu) -> float:
    """The settling speed (m/s) of a lone sphere under `law` at ε = 1, where its drag
    k V_p v carries its buoyant weight (ρ_p − ρ_f) V_p g; by bisection below Stokes' speed,
    which bounds it (C_d >= 24/Re). Host arithmetic (numpy): a scene's check compiles
    nothing."""
    diameter, particle_density, density, viscosity, gravity = (np.float64(x) for x in (
        diameter, particle_density, density, viscosity, gravity))  # IEEE: inf, not an error
    with np.errstate(all="ignore"):  # extreme inputs give inf or nan, as in the solver
        weight = (particle_density - density) * gravity
        lo, hi = np.float64(0.0), weight * diameter**2 / (18.0 * viscosity)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if law(1.0, mid, diameter, density, viscosity, np) * mid < weight:
                lo = mid
            else:
                hi = mid
        return float(0.5 * (lo + hi))
