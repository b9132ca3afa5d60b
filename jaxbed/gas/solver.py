"""One gas step: implicit momentum predictor, variable-coefficient pressure equation, correction
(docs/model.md §9).

With face gas fractions ε (new) and ε⁰ (old), β̄ the deposited drag coefficient and S = Σ_k W
γ_k v_k / V_cell the particles' side of the drag (`coupling.drag_sources`), the predictor solves

    (ρ ε/Δt + β̄) u* − ∇·(ε μ ∇u*) = ρ ε⁰ uⁿ/Δt − ρ ∇·(ε⁰uⁿuⁿ) − ε ∇Pⁿ + ε ρ g + R(uⁿ) + S,

with g = (0, 0, −|g|) (the step's `gravity`, the particles' `DEMConfig.gravity` in a coupled
model), drag and the Laplacian part of ∇·(ε τ) implicit (the viscous number μΔt/(ρh²) ≈ 0.2 and
the drag relaxation time ≈ 10⁻⁶ s ≪ Δt), the rest of ∇·(ε τ), R = ∇·(ε μ ∇uᵀ) −
(2/3) ∇(ε μ ∇·u), and the advection (first-order upwind, conservative) explicit. Then the
pressure increment δP solves

    ∇·( ε² Δt/(ε ρ + β̄ Δt) ∇δP ) = ∇·(ε u*) + (ε − ε⁰)/Δt,

and u = u* − ε Δt/(ε ρ + β̄ Δt) ∇δP, P = Pⁿ + δP (incremental projection: at steady state
δP = 0 and u solves the discrete momentum equation exactly). The continuity residual after the
correction equals the residual of the pressure solve, so ∇·(εu) + ∂ε/∂t = 0 holds to
`pressure_tol` in every cell.

Both linear systems are symmetric positive definite and solved by a Jacobi-preconditioned
conjugate gradient (a `lax.while_loop`) wrapped in `jax.lax.custom_linear_solve`: derivatives
come from implicit differentiation (one more solve of the same operator), never from
differentiating the iterations.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxbed.gas import coupling, grid
from jaxbed.config import GasConfig
from jaxbed.gas.grid import Faces, GasState
from jaxbed.materials import GRAVITY

_tree_map = jax.tree_util.tree_map


def _dot(a, b):
    return sum(jnp.vdot(x, y) for x, y in zip(jax.tree_util.tree_leaves(a),
                                              jax.tree_util.tree_leaves(b)))


def _max_abs(a):
    return jnp.max(jnp.stack([jnp.max(jnp.abs(x)) for x in jax.tree_util.tree_leaves(a)]))


class SolveInfo(NamedTuple):
    iterations: Any  # CG iterations taken
    residual: Any  # max |b − A x| at exit


def conjugate_gradient(matvec: Callable, b, precondition: Callable, tolerance, max_iterations: int):
    """Preconditioned CG for SPD `matvec` on a pytree `b`, from x = 0, until max |b − A x| ≤
    `tolerance` or `max_iterations`. Returns (x, SolveInfo)."""
    x0 = _tree_map(jnp.zeros_like, b)
    z0 = precondition(b)
    init = (x0, b, z0, _dot(b, z0), jnp.asarray(0), _max_abs(b))

    def cond(carry):
        *_, k, res = carry
        return (k < max_iterations) & (res > tolerance)

    def body(carry):
        x, r, p, rz, k, _ = carry
        ap = matvec(p)
        alpha = rz / _dot(p, ap)
        x = _tree_map(lambda x, p: x + alpha * p, x, p)
        r = _tree_map(lambda r, ap: r - alpha * ap, r, ap)
        z = precondition(r)
        rz_new = _dot(r, z)
        p = _tree_map(lambda z, p: z + (rz_new / rz) * p, z, p)
        return x, r, p, rz_new, k + 1, _max_abs(r)

    x, _, _, _, k, res = jax.lax.while_loop(cond, body, init)
    return x, SolveInfo(k, res)


@jax.custom_jvp
def _dense_tangents(tree):
    """The identity, whose tangent leaves are never symbolic zeros while any one is not:
    `custom_linear_solve` fails on a right side whose leaves are partly symbolic zeros when the
    operator's constants carry no tangent (JAX issue 11213) — e.g. d/dU of the inlet velocity,
    which enters the right side of the momentum solve on the z faces only. Each tangent leaf
    gets 0 × the sum of all of them (returning the rule's instantiated zeros is not enough:
    they become symbolic again). The forward value is untouched."""
    return tree


@_dense_tangents.defjvp
def _dense_tangents_jvp(primals, tangents):
    coupling = 0.0 * sum(jnp.sum(t) for t in jax.tree.leaves(tangents[0]))
    return primals[0], jax.tree.map(lambda t: t + coupling, tangents[0])


def solve_spd(matvec: Callable, b, precondition: Callable, tolerance: Callable, rtol: float,
              max_iterations: int):
    """x = A⁻¹ b by `conjugate_gradient`, differentiable as a linear solve
    (`jax.lax.custom_linear_solve`, symmetric): reverse mode solves Aᵀ λ = x̄ with the same CG,
    stopping at `rtol` relative to its right side. `tolerance(b)` sets the stopping residual of
    the forward solve; forward mode (jvp) reuses it for the tangent system, so an absolute
    tolerance there is absolute for tangents too. Returns (x, SolveInfo)."""

    def forward(mv, rhs):
        return conjugate_gradient(mv, rhs, precondition, tolerance(rhs), max_iterations)

    def transpose(mv, rhs):
        return conjugate_gradient(mv, rhs, precondition, rtol * _max_abs(rhs), max_iterations)

    return jax.lax.custom_linear_solve(matvec, _dense_tangents(b), forward, transpose,
                                       symmetric=True, has_aux=True)


# --- discrete operators (all at the velocity's faces, per unit volume) ----------------------

def _periodic(config, axis):
    return grid.is_periodic(config, axis)


class ViscousCoefficients(NamedTuple):
    """μ ε at the cell centres and at the edges between the i- and j-faces, (i, j) = (0, 1),
    (0, 2), (1, 2) (mean of the four cells around), Pa s."""

    cells: Any
    edges: tuple


def viscous_coefficients(config: GasConfig, eps) -> ViscousCoefficients:
    def edge(i, j):
        e = grid.cells_to_faces_mean(eps, i, grid.scalar_ghosts(config, i))
        return config.viscosity * grid.cells_to_faces_mean(e, j, grid.scalar_ghosts(config, j))

    return ViscousCoefficients(config.viscosity * eps, (edge(0, 1), edge(0, 2), edge(1, 2)))


def viscous(config: GasConfig, u: Faces, coefficients: ViscousCoefficients, part: str) -> Faces:
    """A part of ∇·(ε τ), τ = μ(∇u + ∇uᵀ − (2/3)(∇·u) I) (§9), N/m³: "laplacian"
    ∇·(ε μ ∇u), or "transpose" ∇·(ε μ ∇uᵀ) − (2/3)∇(ε μ ∇·u); their sum is the whole."""
    h = config.spacing
    div_u = grid.divergence(config, u) if part == "transpose" else None
    out = []
    for j in range(3):
        total = 0.0
        for i in range(3):
            if i == j:  # normal stress at the cell centres
                g = grid.faces_to_cells_diff(u[j], j, _periodic(config, j)) / h[j]
                s = coefficients.cells * (g if part == "laplacian" else g - (2.0 / 3.0) * div_u)
                total = total + grid.cells_to_faces_diff(s, j, grid.stress_ghosts(config, j)) / h[j]
            else:  # shear stress at the edges: ∂u_j/∂x_i (laplacian) or ∂u_i/∂x_j (transpose)
                if part == "laplacian":
                    g = grid.cells_to_faces_diff(u[j], i, grid.velocity_ghosts(config, j, i))
                else:
                    g = grid.cells_to_faces_diff(u[i], j, grid.velocity_ghosts(config, i, j))
                s = coefficients.edges[i + j - 1] * g / h[i if part == "laplacian" else j]
                total = total + grid.faces_to_cells_diff(s, i, _periodic(config, i)) / h[i]
        out.append(total)
    return Faces(*out)


def _upwind(m, lo, hi):
    return m * jnp.where(m > 0, lo, hi)


def advection(config: GasConfig, u: Faces, mass: Faces) -> Faces:
    """∇·(ε u u) by first-order upwind in conservative form (§9), m/s²; `mass` = ε u on the faces."""
    r = grid.relative_spacing(config)
    out = []
    for j in range(3):
        total = 0.0
        for i in range(3):
            if i == j:  # flux through the cell centres
                m = grid.faces_to_cells_mean(mass[j], j, _periodic(config, j))
                if _periodic(config, j):
                    lo, hi = u[j], jnp.roll(u[j], -1, axis=j)
                else:
                    n = u[j].shape[j]
                    lo = jax.lax.slice_in_dim(u[j], 0, n - 1, axis=j)
                    hi = jax.lax.slice_in_dim(u[j], 1, n, axis=j)
                flux = _upwind(m, lo, hi)
                total = total + grid.cells_to_faces_diff(flux, j, grid.scalar_ghosts(config, j)) * r[j]
            else:  # flux through the edges
                m = grid.cells_to_faces_mean(mass[i], j, grid.velocity_ghosts(config, i, j))
                modes = grid.velocity_ghosts(config, j, i)
                p = grid.pad(u[j], i, modes)
                n = p.shape[i]
                lo = jax.lax.slice_in_dim(p, 0, n - 1, axis=i)
                hi = jax.lax.slice_in_dim(p, 1, n, axis=i)
                if modes[0] == "wrap":
                    lo = jax.lax.slice_in_dim(lo, 0, n - 2, axis=i)
                    hi = jax.lax.slice_in_dim(hi, 0, n - 2, axis=i)
                flux = _upwind(m, lo, hi)
                total = total + grid.faces_to_cells_diff(flux, i, _periodic(config, i)) * r[i]
        out.append(total / config.spacing[0])
    return Faces(*out)


def face_fractions(config: GasConfig, eps) -> Faces:
    return Faces(*(grid.face_values(config, eps, k) for k in range(3)))


def continuity_residual(config: GasConfig, u: Faces, eps, eps_old):
    """∇·(ε u) + ∂ε/∂t at the cell centres (1/s) (§9)."""
    flux = Faces(*(e * v for e, v in zip(face_fractions(config, eps), u)))
    return grid.divergence(config, flux) + (eps - eps_old) / config.dt


def pressure_operator(config: GasConfig, coefficient: Faces):
    """δP ↦ −∇·(c ∇δP) (SPD, P = 0 on the outlet) and its diagonal, for face coefficients c."""

    def matvec(p):
        g = grid.gradient(config, p)
        return -grid.divergence(config, Faces(*(c * gk for c, gk in zip(coefficient, g))))

    r = grid.relative_spacing(config)
    diag = 0.0
    for k, c in enumerate(coefficient):
        if _periodic(config, k):
            diag = diag + c * r[k]**2 + jnp.roll(c, -1, axis=k) * r[k]**2
        else:
            n = c.shape[k]
            lo = jax.lax.slice_in_dim(c, 0, n - 1, axis=k)
            hi = jax.lax.slice_in_dim(c, 1, n, axis=k)
            if grid.pressure_ghosts(config, k)[1] == "odd":  # −2P/h at the outlet face
                top = (jnp.arange(n - 1) == n - 2).reshape([-1 if a == k else 1 for a in range(3)])
                hi = hi * jnp.where(top, 2.0, 1.0)
            diag = diag + lo * r[k]**2 + hi * r[k]**2
    return matvec, diag / config.spacing[0]**2


def _keep_fixed(config: GasConfig, values: Faces, u: Faces) -> Faces:
    """`u` with the fixed faces (walls, inlet) taken from `values`."""
    return Faces(*(jnp.where(m, v, x) for m, v, x in zip(grid.fixed_faces(config), values, u)))


def momentum_operator(config: GasConfig, a: Faces, coefficients: ViscousCoefficients,
                      eps_f: Faces):
    """u ↦ a u − ∇·(ε μ ∇u) on the free faces, identity on the fixed ones (SPD), and an
    approximate diagonal for the preconditioner; `a` = ρ ε/Δt + β̄ on the faces."""
    zero = grid.zeros_faces(config)
    mean_square_ratio = sum(r**2 for r in grid.relative_spacing(config)) / 3.0  # 1 for cubes
    h = config.spacing[0]

    def matvec(x):
        lap = viscous(config, _keep_fixed(config, zero, x), coefficients, "laplacian")
        return _keep_fixed(config, x, Faces(*(ak * xk - lk for ak, xk, lk in zip(a, x, lap))))

    diag = Faces(*(ak + 6.0 * config.viscosity * e * mean_square_ratio / h**2
                   for ak, e in zip(a, eps_f)))
    return matvec, _keep_fixed(config, Faces(*(jnp.ones_like(d) for d in diag)), diag)


class GasInfo(NamedTuple):
    """Diagnostics of one gas step."""

    pressure: SolveInfo  # the pressure solve; its residual is the max continuity residual (1/s)
    momentum: SolveInfo  # the implicit predictor (residual in N/m³)
    continuity: Any  # max |∇·(εu) + ∂ε/∂t| recomputed from the corrected field (1/s)
    converged: Any  # both solves reached their tolerances
    courant: Any  # max over the components k of |u_k| Δt / h_k
    inlet_velocity: Any  # background superficial inlet velocity U(t) (m/s)


def hydrostatic_pressure(config: GasConfig, gravity: float = GRAVITY):
    """P = ρ_f g (Lz − z) at the cell centres (Pa), g = `gravity` along −z (m/s²): gas at rest,
    P = 0 on the outlet; discretely exact, ∇P = −ρ_f g on every free z-face."""
    z = jnp.asarray(grid.cell_centres(config, 2))
    p = config.density * -gravity * (z - config.lengths[2])
    return jnp.broadcast_to(p, config.shape)


@functools.partial(jax.jit, static_argnames=("config", "gravity"))
def initial_state(config: GasConfig, positions, volumes, time=0.0,
                  gravity: float = GRAVITY) -> GasState:
    """Gas at rest with the hydrostatic pressure under `gravity` (m/s² along −z, the particles'
    `DEMConfig.gravity` in a coupled model) and ε from the particles (§9): the first step's ε⁰.
    (Starting from P = 0 instead leaves a transient the first projection cannot remove where
    viscosity acts.)"""
    st = coupling.stencils(config, positions)
    return GasState(grid.zeros_faces(config), hydrostatic_pressure(config, gravity),
                    coupling.gas_fraction(config, st, jnp.asarray(volumes)),
                    jnp.asarray(time, dtype=float))


def _divide(r: Faces, d: Faces) -> Faces:
    return Faces(*(rk / dk for rk, dk in zip(r, d)))


def predict(config: GasConfig, state: GasState, eps, beta: Faces, source: Faces, background,
            gravity: float):
    """The momentum predictor (§9): (u*, a = ρε/Δt + β̄, SolveInfo, max |right side|), with
    implicit drag and Laplacian viscosity, under `gravity` (m/s² along −z); u* takes the
    boundary's values on the fixed faces (the inlet's for the background superficial velocity
    `background`, m/s)."""
    rho, dt = config.density, config.dt
    eps_f, eps0_f = face_fractions(config, eps), face_fractions(config, state.eps)
    u0 = state.velocity
    mass0 = Faces(*(e * v for e, v in zip(eps0_f, u0)))
    adv = advection(config, u0, mass0)
    coefficients = viscous_coefficients(config, eps)
    rest = viscous(config, u0, coefficients, "transpose")
    grad_p = grid.gradient(config, state.pressure)
    a = Faces(*(rho * e / dt + b for e, b in zip(eps_f, beta)))
    rhs = Faces(*(rho * m / dt - rho * ad - e * gp + e * rho * g + r + s
                  for m, ad, e, gp, g, r, s in zip(mass0, adv, eps_f, grad_p,
                                                   (0.0, 0.0, -gravity), rest, source)))
    boundary = grid.boundary_velocity(config, eps, background)
    lift = viscous(config, boundary, coefficients, "laplacian")  # the inlet's set values, moved right
    rhs = _keep_fixed(config, boundary, Faces(*(r + l for r, l in zip(rhs, lift))))
    matvec, diag = momentum_operator(config, a, coefficients, eps_f)
    u_star, info = solve_spd(matvec, rhs, lambda r: _divide(r, diag),
                             lambda b: config.momentum_rtol * _max_abs(b), config.momentum_rtol,
                             config.max_iterations)
    return _keep_fixed(config, boundary, u_star), a, info, _max_abs(rhs)


def project(config: GasConfig, u_star: Faces, a: Faces, eps, eps_old):
    """Solve ∇·(ε²/a ∇δP) = ∇·(ε u*) + ∂ε/∂t and correct u = u* − (ε/a) ∇δP (§9)."""
    eps_f = face_fractions(config, eps)
    zero = grid.zeros_faces(config)
    mobility = _keep_fixed(config, zero, Faces(*(e / ak for e, ak in zip(eps_f, a))))
    matvec, diag = pressure_operator(config, Faces(*(e * m for e, m in zip(eps_f, mobility))))
    b = continuity_residual(config, u_star, eps, eps_old)
    dp, info = solve_spd(matvec, -b, lambda r: r / diag, lambda _: config.pressure_tol,
                         config.momentum_rtol, config.max_iterations)
    g = grid.gradient(config, dp)
    return Faces(*(us - m * gk for us, m, gk in zip(u_star, mobility, g))), dp, info


def courant_number(config: GasConfig, u: Faces):
    """max_k max |u_k| Δt_f / h_k, the gas's Courant number (§9)."""
    return jnp.max(jnp.stack([jnp.max(jnp.abs(uk)) * config.dt / h
                              for uk, h in zip(u, config.spacing)]))


def background_velocity(config: GasConfig, time, inlet_velocity=None):
    """U at `time` (m/s, §9): the configuration's `Inlet.background`, or `inlet_velocity` (a
    dynamic value) in place of its constant `Inlet.velocity` (refused for a ramp,
    `Inlet.check_dynamic`)."""
    if inlet_velocity is None:
        return config.inlet.background(time)
    config.inlet.check_dynamic()
    return jnp.asarray(inlet_velocity, dtype=float) + jnp.zeros(jnp.shape(time))


def make_gas_step(config: GasConfig, gravity: float = GRAVITY):
    """step(state, positions, velocities, volumes, diameters, inlet_velocity=None) ->
    (state, GasInfo): advance the gas by Δt_f with the particles at `positions` (N, 3) (m)
    moving at `velocities` (N, 3) (m/s), of `volumes` (N,) (m³) and `diameters` (N,) (m) (§9).
    `gravity`: g along −z (m/s²), static; a coupled model passes its particles'
    `DEMConfig.gravity`. `inlet_velocity`: the background superficial inlet velocity U (m/s) as
    a dynamic value (it may be traced, batched or differentiated), in place of the
    configuration's constant `Inlet.velocity`; None: the configuration's U(t). Jitted, and built
    once per configuration and gravity. The drag coefficients use the gas velocity of `state`
    (lagged one step) and the new ε."""
    return _gas_step(config, float(gravity))


@functools.lru_cache(maxsize=None)
def _gas_step(config: GasConfig, gravity: float):
    """`make_gas_step`'s step, built once per configuration and |g| (a float)."""

    @jax.jit
    def step(state: GasState, positions, velocities, volumes, diameters, inlet_velocity=None):
        velocities, volumes = jnp.asarray(velocities), jnp.asarray(volumes)
        time = state.time + config.dt
        background = background_velocity(config, time, inlet_velocity)
        st = coupling.stencils(config, positions)
        eps = coupling.gas_fraction(config, st, volumes)
        u_at = coupling.interpolate_faces(st, state.velocity)
        gamma = coupling.drag_coefficients(config, st, u_at, eps, velocities, volumes,
                                           jnp.asarray(diameters))
        beta, source = coupling.drag_sources(config, st, gamma, velocities)
        u_star, a, momentum_info, rhs_size = predict(config, state, eps, beta, source, background,
                                                     gravity)
        u, dp, pressure_info = project(config, u_star, a, eps, state.eps)
        residual = jnp.max(jnp.abs(continuity_residual(config, u, eps, state.eps)))
        converged = ((pressure_info.residual <= config.pressure_tol)
                     & (momentum_info.residual <= config.momentum_rtol * rhs_size))
        info = GasInfo(pressure_info, momentum_info, residual, converged,
                       courant_number(config, u), background)
        return GasState(u, state.pressure + dp, eps, time), info

    return step
