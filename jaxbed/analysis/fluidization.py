"""Fluidization measurements (docs/model.md §10, Fig. 9): bed weight, Ergun's fixed-bed pressure
gradient, minimum fluidization and bubbling onset from a ΔP(U) ramp (and from the bubbles seen
along it), bed height and expansion, and the x–y averaged gas fraction ε(z)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np


def _finite(name: str, value, ndim: int | None = None) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if ndim is not None and a.ndim != ndim:
        raise ValueError(f"{name}: shape {a.shape}, expected {ndim} dimension(s)")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: not all finite")
    return a


def bed_weight_per_area(masses, box, gravity: float = 9.81, gas_density: float = 0.0,
                        volumes=None) -> float:
    """Σ (m − ρ_f V) g / (Lx Ly) (Pa): the pressure drop that carries the bed (§10, Fig. 9).

    `box` = (Lx, Ly, Lz) (m); `gravity` = |g| (m/s²). With the default `gas_density` = 0 this is
    the bare weight per area, the paper's plateau. With ρ_f and the particle `volumes` (m³) it is
    the buoyant weight: the hydrostatic part of −V_p ∇P (§8) lifts each particle by ρ_f V_p g, so
    the drag only carries the rest. A ΔP of the §9 pressure (which includes the gas's own weight,
    the ε ρ_f g term) between heights Δz apart adds the gas head ρ_f g Δz on top of this. For
    Table 1 both corrections are ~0.03 % and ~0.1 % of the weight, below the noise of a ramp.
    """
    m = _finite("masses", masses)
    lengths = _finite("box", box, ndim=1)
    if lengths.shape != (3,) or np.any(lengths <= 0):
        raise ValueError(f"box = {box!r}: three lengths > 0 (m)")
    if not (np.ndim(gravity) == 0 and np.isfinite(gravity) and gravity > 0):
        raise ValueError(f"gravity = {gravity!r}: the magnitude |g| > 0 (m/s²), a scalar")
    if gas_density < 0:
        raise ValueError(f"gas_density = {gas_density!r}: must be >= 0 (kg/m³)")
    displaced = 0.0
    if gas_density > 0:
        if volumes is None:
            raise ValueError("bed_weight_per_area: gas_density > 0 needs the particle volumes")
        displaced = gas_density * float(np.sum(_finite("volumes", volumes)))
    return (float(np.sum(m)) - displaced) * float(gravity) / (lengths[0] * lengths[1])


def ergun_pressure_gradient(U, eps, d, rho_f, mu):
    """Ergun's fixed-bed pressure gradient −dP/dz (Pa/m) at superficial velocity U (m/s):
    150 μ (1−ε)² U/(ε³ d²) + 1.75 ρ_f (1−ε) U|U|/(ε³ d) — the momentum balance −ε∇P = β u of
    §9 with Gidaspow's dense-branch β (§8 option). Odd in U; broadcasts; plain arithmetic, so
    numpy in gives numpy out and jax in (traced or not) gives jax out."""
    viscous = 150.0 * mu * (1.0 - eps) ** 2 * U / (eps**3 * d**2)
    inertial = 1.75 * rho_f * (1.0 - eps) * U * abs(U) / (eps**3 * d)
    return viscous + inertial


class FluidizationFit(NamedTuple):
    """What `minimum_fluidization` read off a ΔP(U) ramp (SI units).

    `fluidized` is False when the ramp never reaches a plateau; then `u_mf`, `plateau` and
    `u_bubbling` are nan. `u_bubbling` is also nan when no fluctuations beyond `u_mf` exceed
    `threshold`."""

    u_mf: float  # minimum fluidization velocity (m/s): fixed-bed line ∩ plateau
    plateau: float  # measured plateau level (Pa), the median ΔP on the plateau
    u_bubbling: float  # first U beyond u_mf where ΔP fluctuations exceed `threshold` (m/s)
    slope: float  # fixed-bed ΔP/U, fitted through the origin (Pa s/m)
    weight_per_area: float  # the expected plateau (Pa) the fit was given
    noise: float  # ΔP scatter about the fixed-bed line (Pa; robust, `minimum_fluidization`)
    threshold: float  # fluctuation level taken as bubbling (Pa)
    fluidized: bool


def _running_scatter(u, dp, window: int) -> np.ndarray:
    """Scatter (Pa) of ΔP about a straight line fitted in each `window` consecutive points (the
    slow ramp trend removed): sqrt(residual² sum/(w − 2)), one value per window start."""
    uw = np.lib.stride_tricks.sliding_window_view(u, window)
    pw = np.lib.stride_tricks.sliding_window_view(dp, window)
    du = uw - uw.mean(axis=1, keepdims=True)
    dpw = pw - pw.mean(axis=1, keepdims=True)
    sxx, sxy, syy = (du * du).sum(1), (du * dpw).sum(1), (dpw * dpw).sum(1)
    trend = np.divide(sxy**2, sxx, out=np.zeros_like(sxy), where=sxx > 0)
    return np.sqrt(np.maximum(syy - trend, 0.0) / (window - 2))


def minimum_fluidization(u, dp, weight_per_area: float, *, fixed_bed_fraction: float = 0.6,
                         plateau_start: float = 1.25, window: int = 9, noise_factor: float = 3.0,
                         threshold_fraction: float = 0.02) -> FluidizationFit:
    """u_mf, plateau and bubbling onset from ΔP (Pa) against superficial U (m/s) under a slow
    ramp (§10, Fig. 9). Points may come in any order; they are sorted by U.

    Fixed bed: the points before ΔP first exceeds `fixed_bed_fraction` × weight, fitted by
    ΔP = slope U through the origin (Ergun's inertial term is < 0.1 % at Table 1 Re_p ≈ 0.03).
    Plateau: the median ΔP of the points with U ≥ `plateau_start` × weight/slope (past where the
    fixed-bed line reaches the weight), so a measured level off the weight (wall friction,
    adhesion) is kept. u_mf = plateau/slope. The ramp counts as fluidized when there are at least
    `window` plateau points and the plateau lies below `plateau_start` × weight (else the data
    still follow the fixed-bed line); otherwise the result has nan fields and fluidized False.
    Bubbling: the centre U of the first `window`-point window wholly beyond u_mf, and beyond an
    overshoot above the plateau, whose ΔP scatter about its own straight line exceeds
    max(`noise_factor` × the fixed-bed scatter, `threshold_fraction` × plateau); its resolution is
    about half a window of U samples. The fixed-bed scatter is robust (1.4826 × the median
    absolute deviation of the residuals, the standard deviation of Gaussian noise): the first
    chunks of a ramp started from gas at rest lie off the line by up to 0.1 of the weight.
    Raises ValueError for bad input or fewer than 2 fixed-bed points with U > 0.
    """
    u, dp = _sorted_ramp(u, dp, weight_per_area)
    if not 0 < fixed_bed_fraction < 1 or plateau_start <= 1 or window < 3:
        raise ValueError(f"need 0 < fixed_bed_fraction < 1, plateau_start > 1, window >= 3 "
                         f"(got {fixed_bed_fraction}, {plateau_start}, {window})")
    above = np.flatnonzero(dp > fixed_bed_fraction * weight_per_area)
    fixed = slice(0, above[0] if above.size else u.size)
    uf, pf = u[fixed], dp[fixed]
    if np.count_nonzero(uf > 0) < 2:
        raise ValueError(f"fewer than 2 points with U > 0 below {fixed_bed_fraction} × the weight "
                         f"({weight_per_area:.4g} Pa): no fixed-bed branch to fit (does the ramp "
                         f"start at U = 0, and is the weight right?)")
    slope = float(np.dot(uf, pf) / np.dot(uf, uf))
    residual = pf - slope * uf
    noise = float(1.4826 * np.median(np.abs(residual - np.median(residual))))
    on_plateau = u >= plateau_start * weight_per_area / slope
    plateau = float(np.median(dp[on_plateau])) if np.count_nonzero(on_plateau) >= window else np.nan
    if not plateau < plateau_start * weight_per_area:  # also catches nan
        return FluidizationFit(np.nan, np.nan, np.nan, slope, float(weight_per_area), noise,
                               np.nan, False)
    u_mf = plateau / slope
    threshold = max(noise_factor * noise, threshold_fraction * plateau)
    return FluidizationFit(u_mf, plateau, _bubbling(u, dp, u_mf, plateau, threshold, window),
                           slope, float(weight_per_area), noise, threshold, True)


def _sorted_ramp(u, dp, weight_per_area):
    """The ramp's (U, ΔP) checked and sorted by U."""
    u, dp = _finite("u", u, ndim=1), _finite("dp", dp, ndim=1)
    if u.shape != dp.shape:
        raise ValueError(f"u {u.shape} and dp {dp.shape}: need one ΔP per velocity")
    if np.any(u < 0):
        raise ValueError("u: superficial velocities must be >= 0 (an upward ramp)")
    if not (np.isfinite(weight_per_area) and weight_per_area > 0):
        raise ValueError(f"weight_per_area = {weight_per_area!r}: must be > 0 (Pa)")
    order = np.argsort(u, kind="stable")
    return u[order], dp[order]


def _bubbling(u, dp, u_mf, plateau, threshold, window):
    """The bubbling onset of `minimum_fluidization`: the centre U of the first window past u_mf
    (and past an overshoot) whose scatter exceeds `threshold`; nan if none."""
    first = int(np.searchsorted(u, u_mf, side="right"))
    # An overshoot past u_mf (a cohesive bed breaking loose) is not bubbling: search from where
    # ΔP has come back down to the plateau.
    back = np.flatnonzero(dp[first:] <= plateau)
    first += int(back[0]) if back.size else u.size - first
    if u.size - first < window:
        return np.nan
    exceed = np.flatnonzero(_running_scatter(u[first:], dp[first:], window) > threshold)
    return float(u[first + exceed[0] + window // 2]) if exceed.size else np.nan


def bubbling_onset(u, bubble_counts, frames: int = 5) -> float:
    """The superficial U (m/s) of the first of `frames` consecutive frames that each hold a
    central bubble (§10, Fig. 9: bubbles forming freely), from frames in time order under an
    upward ramp; nan if no such run. One void seen now and then (a slow, wavelike bubble below
    u_mb, or a gap at a wall) does not count; `frames` sets how steady the bubbling must be."""
    u, counts = _finite("u", u, ndim=1), _finite("bubble_counts", bubble_counts, ndim=1)
    if u.shape != counts.shape:
        raise ValueError(f"u {u.shape} and bubble_counts {counts.shape}: need one count per "
                         "frame")
    if frames < 1:
        raise ValueError(f"frames = {frames!r}: must be >= 1")
    if counts.size < frames:
        return np.nan
    steady = np.lib.stride_tricks.sliding_window_view(counts > 0, frames).all(axis=1)
    found = np.flatnonzero(steady)
    return float(u[found[0]]) if found.size else np.nan


def _volume_below(z, centres, radii) -> float:
    """Particle volume below height z (m³): each sphere's cap π h²(3r − h)/3, h its part below z."""
    h = np.clip(z - (centres - radii), 0.0, 2.0 * radii)
    return float(np.sum(np.pi * h**2 * (3.0 * radii - h) / 3.0))


def bed_height(positions, radii, fraction: float = 0.99, tolerance: float = 1e-9) -> float:
    """Bed surface height (m): the z below which `fraction` of the particle volume lies, each
    sphere split exactly at z (bisection to `tolerance` m). For particles filling 0 < z < H
    uniformly it is fraction × H."""
    pos, r = _finite("positions", positions, ndim=2), _finite("radii", radii, ndim=1)
    if pos.shape != (r.size, 3) or r.size == 0:
        raise ValueError(f"positions {pos.shape} and radii {r.shape}: need (N, 3) and (N,), N >= 1")
    if np.any(r <= 0):
        raise ValueError("radii: must be > 0 (m)")
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction = {fraction!r}: must lie in (0, 1]")
    z = pos[:, 2]
    target = fraction * _volume_below(np.inf, z, r)
    lo, hi = float(np.min(z - r)), float(np.max(z + r))
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _volume_below(mid, z, r) < target else (lo, mid)
    return 0.5 * (lo + hi)


def bed_expansion(h, h0):
    """Relative bed expansion (h − h0)/h0 (0 for the settled bed of height h0)."""
    if not np.all(np.asarray(h0) > 0):
        raise ValueError(f"h0 = {h0!r}: the settled bed height must be > 0 (m)")
    return jnp.asarray(h) / h0 - 1.0


def gas_fraction_profile(gas_fraction):
    """x–y averaged gas fraction ε(z) (§9 cells are equal, so the plain mean is the volume
    average): (…, nx, ny, nz) → (…, nz), e.g. frames × cells → frames × heights. jnp."""
    if np.ndim(gas_fraction) < 3:
        raise ValueError(f"gas_fraction: shape {np.shape(gas_fraction)}, "
                         f"expected (..., nx, ny, nz)")
    return jnp.mean(jnp.asarray(gas_fraction), axis=(-3, -2))


class WidthProfile(NamedTuple):
    """Time-averaged profiles across the width y at one height (§10)."""

    height: float  # z of the layer's centre (m): the gas cells' layer holding the asked height
    y: np.ndarray  # centres of the gas cells' columns (m), (ny,)
    gas_fraction: np.ndarray  # ε averaged over x and the frames, (ny,)
    particle_velocity: np.ndarray  # mean v_z of the particles in the layer's cells (m/s), (ny,);
    # NaN where no particle was
    samples: np.ndarray  # particles counted per column over all frames, (ny,)


def width_profiles(heights, gas_fraction, positions, velocities, cell_size):
    """The `WidthProfile` at each of `heights` (m) from frames of a record: `gas_fraction`
    (frames, nx, ny, nz), `positions` and `velocities` (frames, N, 3), on cells of side
    `cell_size` (m; or sides (h_x, h_y, h_z)). A layer is the row of gas cells whose z span
    holds the height; the particle velocity is the mean of the v_z of the centres inside that
    layer, column by column."""
    eps = np.asarray(gas_fraction, dtype=float)
    pos, vel = np.asarray(positions, dtype=float), np.asarray(velocities, dtype=float)
    if eps.ndim != 4 or pos.ndim != 3 or pos.shape != vel.shape or pos.shape[0] != eps.shape[0]:
        raise ValueError(f"gas_fraction {eps.shape}, positions {pos.shape}, velocities "
                         f"{vel.shape}: need (F, nx, ny, nz) and (F, N, 3) for the same F frames")
    _, hy, hz = np.broadcast_to(np.asarray(cell_size, dtype=float), (3,))
    _, _, ny, nz = eps.shape
    out = []
    for height in heights:
        k = int(height // hz)
        if not 0 <= k < nz:
            raise ValueError(f"height {height} m: outside the gas grid's 0 … {nz * hz} m")
        column = np.clip((pos[..., 1] // hy).astype(int), 0, ny - 1)
        inside = (pos[..., 2] // hz).astype(int) == k
        counts = np.bincount(column[inside], minlength=ny)
        sums = np.bincount(column[inside], vel[..., 2][inside], minlength=ny)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_v = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
        out.append(WidthProfile((k + 0.5) * hz, (np.arange(ny) + 0.5) * hy,
                                eps[:, :, :, k].mean(axis=(0, 1)), mean_v, counts))
    return out
