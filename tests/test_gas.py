"""Gas phase (docs/model.md §8, §9): kernels, drag laws, discrete operators, and the projection
step against analytic steady states, conservation laws and published correlations.

The step tests share compilations: every run on the Table 1 grid uses one configuration and
one particle count (the gas is still until t = 1 s, then the inlet ramps to Table 1's U), and
periodic x with Gidaspow drag is the only other compiled step.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import jaxbed  # noqa: F401  (float64)
from jaxbed.gas import (Faces, GasConfig, Inlet, coupling, drag, grid, initial_state,
                        make_gas_step, particle_forces, solver)

TABLE1 = GasConfig()
U = TABLE1.inlet.velocity  # 0.02 m/s
BED = GasConfig(inlet=Inlet(ramp_times=(1.0, 1.1), ramp_velocities=(0.0, U)))
FLOWING = 2.0  # s: BED blows at U from here on
PERIODIC_ERGUN = GasConfig(periodic_x=True, drag="gidaspow")
# cells of three sides over Table 1's box (0.36 × 3.6 × 9 mm): 3 × 24 × 45 cells
SIDES = (0.12e-3, 0.15e-3, 0.2e-3)
ANISOTROPIC = GasConfig(shape=(3, 24, 45), cell_size=SIDES)
BED_EPS = 0.4
BED_CELLS = 30  # the packed bed fills the lowest 30 of 50 cell layers
RHO, MU, G = TABLE1.density, TABLE1.viscosity, 9.81


def lattice_bed(config, layers=BED_CELLS, per_cell=3, eps=BED_EPS):
    """per_cell³ equal spheres on a lattice in each cell of the lowest `layers`: ε = `eps`
    exactly in every full cell (the kernel's weights of a cell-periodic lattice sum evenly)."""
    nx, ny, _ = config.shape
    s = (np.arange(per_cell) + 0.5) / per_cell
    cells = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(layers), indexing="ij"), -1)
    sub = np.stack(np.meshgrid(s, s, s, indexing="ij"), -1)
    pos = ((cells[..., None, None, None, :] + sub) * np.asarray(config.spacing)).reshape(-1, 3)
    vol = np.full(len(pos), (1.0 - eps) * config.cell_volume / per_cell**3)
    diameter = (6.0 * vol / math.pi) ** (1.0 / 3.0)
    return jnp.asarray(pos), jnp.zeros(pos.shape), jnp.asarray(vol), jnp.asarray(diameter)


def random_bed(config, n, seed, height):
    rng = np.random.default_rng(seed)
    lx, ly, _ = config.lengths
    pos = rng.uniform([0.0, 0.0, 0.0], [lx, ly, height], size=(n, 3))
    diameter = np.clip(rng.normal(60e-6, 6e-6, n), 47.6e-6, 72.4e-6)
    return jnp.asarray(pos), jnp.asarray(math.pi / 6.0 * diameter**3), jnp.asarray(diameter)


def run(config, positions, velocities, volumes, diameters, steps, state=None):
    """`steps` gas steps with frozen particles; (final state, list of infos, per-step max change)."""
    step = make_gas_step(config)
    state = initial_state(config, positions, volumes) if state is None else state
    infos, changes = [], []
    for _ in range(steps):
        new, info = step(state, positions, velocities, volumes, diameters)
        changes.append(max(float(jnp.max(jnp.abs(a - b)))
                           for a, b in zip(new.velocity, state.velocity)))
        infos.append(jax.device_get(info))
        state = new
    return state, infos, changes


def wen_yu_textbook(eps, slip, d):
    """§8 as printed: β = (3/4) C_d ε(1−ε) ρ|u−v|/d ε^−2.65, C_d from Re = ρ d |u−v|/μ."""
    re = RHO * d * slip / MU
    cd = 24.0 / (eps * re) * (1.0 + 0.15 * (eps * re) ** 0.687) if eps * re < 1000 else 0.44
    return 0.75 * cd * eps * (1.0 - eps) * RHO * slip / d * eps**-2.65


def ergun_gradient(eps, u_sup, d):
    """Ergun: −dP/dz = 150 μ U (1−ε)²/(ε³ d²) + 1.75 ρ U² (1−ε)/(ε³ d) (Pa/m)."""
    return (150.0 * MU * u_sup * (1 - eps) ** 2 / (eps**3 * d**2)
            + 1.75 * RHO * u_sup**2 * (1 - eps) / (eps**3 * d))


# --- kernels --------------------------------------------------------------------------------

GRIDS = (None, 0, 1, 2)  # cells, x-, y-, z-faces


@pytest.mark.parametrize("sides", [GasConfig.cell_size, SIDES], ids=["cubic", "anisotropic"])
@pytest.mark.parametrize("kernel", ["cic", "tsc"])
def test_deposition_conserves_volume_and_is_adjoint(kernel, sides):
    config = GasConfig(kernel=kernel, cell_size=sides, shape=(2, 20, 50) if sides == 0.18e-3
                       else ANISOTROPIC.shape)
    pos, vol, _ = random_bed(config, 3000, 1, config.lengths[2])
    lx, ly, lz = config.lengths
    edge = jnp.array([[0.0, 0.0, 0.0], [lx * 0.999, ly, lz],
                      [-0.3e-4, 1e-6, 1e-6], [0.5e-3, 3.59e-3, 8.99e-3]])  # corners, x < 0
    pos = jnp.concatenate([pos, edge])
    vol = jnp.concatenate([vol, jnp.full(4, 1e-13)])
    rng = np.random.default_rng(2)
    fields = [jnp.asarray(rng.normal(size=config.shape if g is None else grid.face_shape(config, g)))
              for g in GRIDS]
    q = jnp.asarray(rng.normal(size=len(pos)))

    @jax.jit
    def check(pos, vol, q, fields):
        st = coupling.stencils(config, pos)
        out = []
        for g, s, f in zip(GRIDS, (st.cells, *st.faces), fields):
            out.append((jnp.sum(s.weight, axis=1), jnp.sum(coupling.deposit(config, s, q, g) * f),
                        jnp.sum(q * coupling.interpolate(s, f))))
        return jnp.sum(coupling.solid_volume(config, st, vol)), out

    total, per_grid = check(pos, vol, q, fields)
    assert float(total) == pytest.approx(float(jnp.sum(vol)), rel=1e-14)
    for weights, deposited, interpolated in per_grid:
        np.testing.assert_allclose(weights, 1.0, rtol=1e-14)
        assert float(deposited) == pytest.approx(float(interpolated), rel=1e-12)


@pytest.mark.parametrize("config", [GasConfig(), ANISOTROPIC], ids=["cubic", "anisotropic"])
@pytest.mark.parametrize("kernel", ["cic", "tsc"])
def test_interpolation_of_a_linear_field_is_exact(kernel, config):
    config = GasConfig(kernel=kernel, shape=config.shape, cell_size=config.cell_size)
    h = np.asarray(config.spacing)
    rng = np.random.default_rng(3)
    lx, ly, lz = config.lengths
    # away from the y and z boundaries, where nodes are folded; x within the (unwrapped) x-face
    # grid, along which u_x is linear (the 3-node kernel needs half a cell more)
    x0, x1 = (0.0, lx * 0.9999) if kernel == "cic" else (0.5 * h[0], lx - 0.5001 * h[0])
    pos = jnp.asarray(rng.uniform([x0, 2 * h[1], 2 * h[2]], [x1, ly - 2 * h[1], lz - 2 * h[2]],
                                  (500, 3)))
    a = np.array([0.3, -1.7, 2.9])
    fields, exact = [], []
    for g in GRIDS:
        layout = coupling.node_layout(config, g)
        coords = np.meshgrid(*[(np.arange(n) + off) * hk for (off, n, _), hk in zip(layout, h)],
                             indexing="ij")
        varies = [not wrap for _, _, wrap in layout]  # a wrapped axis cannot carry a linear field
        fields.append(jnp.asarray(1.0 + sum(a[k] * coords[k] / h[k] for k in range(3) if varies[k])))
        exact.append(1.0 + sum(a[k] * pos[:, k] / h[k] for k in range(3) if varies[k]))

    @jax.jit
    def interpolated(pos, fields):
        st = coupling.stencils(config, pos)
        return [coupling.interpolate(s, f) for s, f in zip((st.cells, *st.faces), fields)]

    for got, want in zip(interpolated(pos, fields), exact):
        np.testing.assert_allclose(got, want, rtol=1e-12)


def test_x_periodicity_wraps():
    config = TABLE1
    lx, h = config.lengths[0], config.cell_size
    pos = jnp.array([[0.3e-4, 1.0e-3, 2.0e-3], [2.1e-4, 2.5e-3, 6.0e-3]])
    vol = jnp.array([1e-13, 2e-13])
    volume = jax.jit(lambda p, v: coupling.solid_volume(config, coupling.stencils(config, p), v))
    base = volume(pos, vol)
    for shift in (lx, -lx, 3 * lx):
        moved = volume(pos + jnp.array([shift, 0, 0]), vol)
        np.testing.assert_allclose(moved, base, rtol=0, atol=1e-28)
    # a particle crossing x = 0 moves its volume continuously between cell 0 and cell nx-1
    tiny = 1e-9
    both = volume(jnp.array([[-tiny, 1e-3, 2e-3], [tiny, 1e-3, 2e-3]]), vol[0] * jnp.eye(2))
    left, right = both[..., 0], both[..., 1]
    assert float(jnp.max(jnp.abs(left - right))) < 1e-13 * 4 * tiny / h
    assert float(jnp.sum(left[-1])) == pytest.approx(0.5 * 1e-13, rel=1e-4)  # half in cell nx-1


def test_drag_momentum_is_equal_and_opposite():
    """Σ over the face nodes of V_cell (β̄ u − S) = Σ_k γ_k (u(x_k) − v_k) for any gas field."""
    config = TABLE1
    rng = np.random.default_rng(4)
    pos, vol, d = random_bed(config, 2000, 5, config.lengths[2])
    v = jnp.asarray(rng.normal(size=(2000, 3)) * 0.01)
    u = Faces(*(jnp.asarray(rng.normal(size=grid.face_shape(config, k)) * 0.05) for k in range(3)))

    @jax.jit
    def forces(pos, v, vol, d, u):
        st = coupling.stencils(config, pos)
        u_at = coupling.interpolate_faces(st, u)
        gamma = coupling.drag_coefficients(config, st, u_at, jnp.full(config.shape, 0.6), v, vol, d)
        beta, source = coupling.drag_sources(config, st, gamma, v)
        # the gas feels −β̄ u + S per unit volume
        on_gas = -config.cell_volume * jnp.stack([jnp.sum(b * uk - s)
                                                  for b, uk, s in zip(beta, u, source)])
        return on_gas, jnp.sum(gamma[:, None] * (u_at - v), axis=0)

    on_gas, on_particles = forces(pos, v, vol, d, u)
    assert float(jnp.min(jnp.abs(on_particles))) > 0
    scale = float(jnp.max(jnp.abs(on_particles)))
    np.testing.assert_allclose(on_gas + on_particles, 0.0, atol=1e-13 * scale)


# --- drag laws ------------------------------------------------------------------------------

@pytest.mark.parametrize("eps, slip, d", [
    (0.4, 0.05, 60e-6), (0.7, 0.3, 47.6e-6), (0.95, 2.0, 72.4e-6), (0.5, 60.0, 60e-6),
    (0.9, 600.0, 72.4e-6),  # ε Re = 1111: C_d = 0.44
])
def test_wen_yu_matches_the_formula(eps, slip, d):
    got = float(drag.beta("wen_yu", eps, slip, d, RHO, MU))
    assert got == pytest.approx(wen_yu_textbook(eps, slip, d), rel=1e-13)


def test_wen_yu_reynolds_switch():
    eps, d = 0.6, 60e-6
    slip_at_switch = 1000.0 * MU / (eps * RHO * d)
    below = float(drag.beta("wen_yu", eps, slip_at_switch * (1 - 1e-9), d, RHO, MU))
    above = float(drag.beta("wen_yu", eps, slip_at_switch * (1 + 1e-9), d, RHO, MU))
    cd_low = 24.0 / 1000.0 * (1 + 0.15 * 1000.0**0.687)  # 0.4369: the law jumps to 0.44
    assert above / below == pytest.approx(0.44 / cd_low, rel=1e-7)


def syamlal_obrien_textbook(eps, slip, d):
    """Syamlal & O'Brien as MFiX documents it: β = (3/4) C_D ε(1−ε) ρ|u−v|/(V_r² d),
    C_D = (0.63 + 4.8/√(Re/V_r))², V_r = ½(A − 0.06Re + √((0.06Re)² + 0.12Re(2B − A) + A²))."""
    re = RHO * d * slip / MU
    a = eps**4.14
    b = 0.8 * eps**1.28 if eps <= 0.85 else eps**2.65
    vr = 0.5 * (a - 0.06 * re + math.sqrt((0.06 * re) ** 2 + 0.12 * re * (2 * b - a) + a**2))
    cd = (0.63 + 4.8 / math.sqrt(re / vr)) ** 2
    return 0.75 * cd * eps * (1 - eps) * RHO * slip / (vr**2 * d), vr


@pytest.mark.parametrize("eps, slip, d", [
    (0.4, 0.05, 60e-6), (0.7, 0.3, 47.6e-6), (0.9, 2.0, 72.4e-6), (0.5, 60.0, 60e-6),
    (0.99, 600.0, 1e-3),
])
def test_syamlal_obrien_matches_the_formula(eps, slip, d):
    expected, _ = syamlal_obrien_textbook(eps, slip, d)
    assert float(drag.beta("syamlal_obrien", eps, slip, d, RHO, MU)) == pytest.approx(
        expected, rel=1e-12)


@pytest.mark.parametrize("re", [1e-3, 1.0, 100.0, 1e4])
def test_syamlal_obrien_terminal_velocity_ratio_of_a_lone_sphere_is_one(re):
    """V_r is the ratio of a suspension's terminal velocity to a lone sphere's: 1 at ε = 1, at
    every Re (A = B = 1 make the root (1 + 0.06 Re)), so C_D is Dalla Valle's."""
    d = 60e-6
    slip = re * MU / (RHO * d)
    _, vr = syamlal_obrien_textbook(1.0, slip, d)
    assert vr == pytest.approx(1.0, rel=1e-12)
    k = float(drag.syamlal_obrien(1.0, slip, d, RHO, MU))
    assert k == pytest.approx(0.75 * (0.63 + 4.8 / math.sqrt(re)) ** 2 * RHO * slip / d,
                              rel=1e-10)


def test_terminal_velocity_in_the_stokes_and_newton_limits():
    """Settling speeds of a lone sphere against closed forms: Stokes' (ρ_p − ρ_f) g d²/(18 μ) at
    Re ≪ 1 (C_d(Re) = 24/Re (1 + 0.15 Re^0.687), so 0.15 Re^0.687 off), Newton's
    √(4 g d (ρ_p − ρ_f)/(3 · 0.44 ρ_f)) where Re > 1000 (C_d = 0.44); and, between, the drag
    k V_p v_t equal to the buoyant weight (scipy's root of the same balance)."""
    rho_p, g = 2200.0, 9.81
    d = 5e-6
    stokes = (rho_p - RHO) * g * d**2 / (18.0 * MU)
    re = RHO * d * stokes / MU
    assert drag.terminal_velocity(d, rho_p, RHO, MU, g) == pytest.approx(
        stokes, rel=0.15 * re**0.687 + 1e-6)
    d = 2e-2  # a 2 cm sphere in the hot air: Re ≈ 5e3
    newton = math.sqrt(4.0 * g * d * (rho_p - RHO) / (3.0 * 0.44 * RHO))
    assert RHO * d * newton / MU > 1000
    assert drag.terminal_velocity(d, rho_p, RHO, MU, g) == pytest.approx(newton, rel=1e-12)
    d = 72.4e-6
    balance = lambda v: float(drag.wen_yu(1.0, v, d, RHO, MU)) * v - (rho_p - RHO) * g
    assert drag.terminal_velocity(d, rho_p, RHO, MU, g) == pytest.approx(
        brentq(balance, 1e-6, 10.0, xtol=1e-15), rel=1e-12)


@pytest.mark.parametrize("law", drag.LAWS)
def test_stokes_limit_and_finite_gradient_at_zero_slip(law):
    """A lone sphere (ε = 1) at Re → 0 feels Stokes drag 3πμ d v: k = 18 μ/d² (Syamlal–O'Brien:
    Dalla Valle's C_d → 23.04/Re, so 17.28 μ/d²)."""
    d = 60e-6
    k0 = float(drag.get(law)(1.0, 0.0, d, RHO, MU))
    assert k0 == pytest.approx((17.28 if law == "syamlal_obrien" else 18.0) * MU / d**2,
                               rel=1e-12)
    grad = jax.grad(lambda s: drag.get(law)(0.5, s, d, RHO, MU))(0.0)
    assert np.isfinite(float(grad))


def test_gidaspow_is_ergun_in_dense_beds():
    eps, d, u_sup = 0.45, 60e-6, 0.01
    beta = float(drag.beta("gidaspow", eps, u_sup / eps, d, RHO, MU))
    # steady fixed bed: ε dP/dz balances β (u_sup/ε)
    assert beta * u_sup / eps**2 == pytest.approx(ergun_gradient(eps, u_sup, d), rel=1e-13)


def test_beetstra_low_reynolds_limit():
    """F → 10φ/ε² + ε²(1 + 1.5√φ) as Re → 0 (van der Hoef et al. 2005)."""
    eps, d = 0.5, 60e-6
    phi = 1 - eps
    f = 10 * phi / eps**2 + eps**2 * (1 + 1.5 * math.sqrt(phi))
    assert float(drag.beta("beetstra", eps, 1e-12, d, RHO, MU)) == pytest.approx(
        18 * MU * eps * phi * f / d**2, rel=1e-9)


# --- discrete operators against the continuous ones ------------------------------------------

K = 2 * math.pi
RESOLUTIONS = (16, 32)


def _eps_field(x):
    return 0.7 + 0.1 * jnp.sin(K * x[1] + 0.3) * jnp.cos(K * x[2]) + 0.05 * jnp.cos(K * x[0])


def _velocity_field(x):
    return jnp.stack([jnp.sin(K * x[1]) * jnp.cos(K * x[2] + 0.2),
                      jnp.cos(K * x[0] + 0.5) * jnp.sin(K * x[2]) + 0.3 * x[1] ** 2,
                      jnp.sin(K * x[0] + K * x[1]) + 0.5 * jnp.cos(K * x[2])])


def _stress_divergence_exact(x, mu):
    """∇·(ε τ) of the analytic fields by automatic differentiation."""
    def eps_tau(x):
        j = jax.jacfwd(_velocity_field)(x)  # j[a, b] = ∂u_a/∂x_b
        grad_u = j.T  # (∇u)_ib = ∂_i u_b
        tau = mu * (grad_u + grad_u.T - (2 / 3) * jnp.trace(grad_u) * jnp.eye(3))
        return _eps_field(x) * tau
    d = jax.jacfwd(eps_tau)(x)  # d[i, j, k] = ∂_k (ε τ_ij)
    return jnp.einsum("iji->j", d)


def _advection_exact(x):
    """∇·(ε u u) of the analytic fields: Σ_i ∂_i (ε u_i u_j)."""
    d = jax.jacfwd(lambda x: _eps_field(x) * jnp.outer(_velocity_field(x), _velocity_field(x)))(x)
    return jnp.einsum("iji->j", d)


# the unit cube's cubic cells, and cells of three sides over a box of 1 × 0.6 × 1.5
BOXES = {"cubic": None, "anisotropic": (1.0, 0.6, 1.5)}


@functools.lru_cache(maxsize=None)
def _sample(n, box=None):
    """An n³ grid of the unit cube (cubic cells) or of `box` (cells of sides box/n), the
    analytic ε at its cells and u on its faces, and the face positions of each component."""
    config = GasConfig(shape=(n, n, n), cell_size=1.0 / n if box is None
                       else tuple(length / n for length in box), viscosity=1.0)
    h = np.asarray(config.spacing)

    def nodes(k):  # cell centres (k None) or the faces normal to k
        axes = [(np.arange(n + 1) if a == k else np.arange(n) + 0.5) * h[a] for a in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1)

    sets = [nodes(k) for k in (None, 0, 1, 2)]
    flat = jnp.asarray(np.concatenate([x.reshape(-1, 3) for x in sets]))
    eps_all, u_all = jax.jit(jax.vmap(lambda x: (_eps_field(x), _velocity_field(x))))(flat)
    sizes = np.cumsum([0] + [x.size // 3 for x in sets])
    eps = eps_all[:sizes[1]].reshape(config.shape)
    u = Faces(*(u_all[sizes[k + 1]:sizes[k + 2], k].reshape(sets[k + 1].shape[:3]) for k in range(3)))
    return config, eps, u, sets[1:]


def _interior_error(discrete, exact_fn, faces_at):
    """Max relative error over the faces two cells clear of every boundary."""
    points = [x[2:-2, 2:-2, 2:-2].reshape(-1, 3) for x in faces_at]
    exact = jax.jit(jax.vmap(exact_fn))(jnp.asarray(np.concatenate(points)))
    worst, start = 0.0, 0
    for k, p in enumerate(points):
        want = exact[start:start + len(p), k]
        start += len(p)
        got = discrete[k][2:-2, 2:-2, 2:-2].reshape(-1)
        worst = max(worst, float(jnp.max(jnp.abs(got - want)) / jnp.max(jnp.abs(want))))
    return worst


@pytest.mark.parametrize("cells", BOXES)
def test_viscous_stress_divergence_is_second_order(cells):
    """viscous("laplacian") + viscous("transpose") → ∇·(ε τ) at second order, variable ε."""
    errors = []
    for n in RESOLUTIONS:
        config, eps, u, faces_at = _sample(n, BOXES[cells])

        @jax.jit
        def stress_divergence(u, eps):
            c = solver.viscous_coefficients(config, eps)
            return Faces(*(a + b for a, b in zip(solver.viscous(config, u, c, "laplacian"),
                                                 solver.viscous(config, u, c, "transpose"))))

        total = stress_divergence(u, eps)
        errors.append(_interior_error(total, lambda x: _stress_divergence_exact(x, 1.0), faces_at))
    # cubic 0.0182, 0.0046; anisotropic (its cells up to 1.5× as long) 0.0266, 0.0069: ≈ 4
    assert errors[1] < {"cubic": 0.006, "anisotropic": 0.009}[cells]
    assert errors[0] / errors[1] > 3.7


@pytest.mark.parametrize("cells", BOXES)
def test_advection_is_first_order(cells):
    """advection → ∇·(ε u u) at first order (upwind), variable ε."""
    errors = []
    for n in RESOLUTIONS:
        config, eps, u, faces_at = _sample(n, BOXES[cells])

        @jax.jit
        def advection(u, eps):
            mass = Faces(*(e * v for e, v in zip(solver.face_fractions(config, eps), u)))
            return solver.advection(config, u, mass)

        errors.append(_interior_error(advection(u, eps), _advection_exact, faces_at))
    # cubic 0.268, 0.135; anisotropic 0.311, 0.163: ≈ 2
    assert errors[1] < {"cubic": 0.15, "anisotropic": 0.2}[cells]
    assert 1.8 < errors[0] / errors[1] < 2.2


# --- the gas step ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def table1_bed():
    bed = lattice_bed(BED)
    state = initial_state(BED, bed[0], bed[2], time=FLOWING)
    state, infos, changes = run(BED, *bed, steps=60, state=state)
    return bed, state, infos, changes


def jittered_bed(seed):
    """The lattice bed with every sphere displaced by up to ±0.3 h: non-uniform ε, the same
    particle count (so the same compiled step)."""
    pos, vel, vol, d = lattice_bed(BED)
    shift = np.random.default_rng(seed).uniform(-0.3, 0.3, pos.shape) * BED.cell_size
    return pos + shift * np.array([1.0, 1.0, 1.0]), vel, vol, d


def test_packed_bed_pressure_drop(table1_bed):
    (_, _, _, d), state, infos, _ = table1_bed
    h = BED.cell_size
    assert float(infos[-1].inlet_velocity) == U
    p = np.asarray(state.pressure)
    lo, hi = 5, 20  # well inside the bed (cells 0-29)
    measured = (p[:, :, hi].mean() - p[:, :, lo].mean()) / ((hi - lo) * h)
    d = float(d[0])
    k = float(drag.wen_yu(BED_EPS, U / BED_EPS, d, RHO, MU))
    # steady §9 z-momentum in a fixed bed: 0 = −ε dP/dz − β u + ε ρ g, u = U/ε
    predicted = -((1 - BED_EPS) * k * U / BED_EPS**2 + RHO * G)
    assert measured / predicted == pytest.approx(1.0, abs=2e-4)  # 1.00008: wall friction in y
    # locally, in the central column, with the local interstitial velocity: the discrete balance
    uz = np.asarray(state.velocity.z)
    for z in (8, 15):
        u = uz[0, 10, z]
        local = -((1 - BED_EPS) * float(drag.wen_yu(BED_EPS, u, d, RHO, MU)) * u / BED_EPS + RHO * G)
        assert (p[0, 10, z] - p[0, 10, z - 1]) / h == pytest.approx(local, rel=1e-8)
    ratio = predicted / -(ergun_gradient(BED_EPS, U, d) + RHO * G)
    assert 0.85 < ratio < 1.0  # Wen & Yu gives 0.920 of Ergun at ε = 0.4


def test_continuity_holds_every_step(table1_bed):
    _, _, infos, _ = table1_bed
    assert all(bool(i.converged) for i in infos)
    assert max(float(i.continuity) for i in infos) <= BED.pressure_tol
    assert max(float(i.pressure.iterations) for i in infos) < BED.max_iterations


def test_packed_bed_is_stable_and_steady(table1_bed):
    _, state, infos, changes = table1_bed
    u_bed = U / BED_EPS
    assert all(np.isfinite(np.asarray(leaf)).all() for leaf in jax.tree_util.tree_leaves(state))
    assert max(float(i.courant) for i in infos) < 0.1
    assert max(float(jnp.max(jnp.abs(c))) for c in state.velocity) < 1.5 * u_bed
    # the bed settles within a few steps; the freeboard's Poiseuille profile keeps developing
    # on its viscous time Ly²/ν ≈ 0.4 s, slowly and monotonically
    assert changes[-1] < 1e-3 * u_bed and changes[-1] < changes[10] < changes[1]


@pytest.fixture(scope="module")
def still_run():
    pos, vel, vol, d = jittered_bed(6)
    return run(BED, pos, vel, vol, d, steps=5)


def test_still_gas_stays_still(still_run):
    """Zero inlet, frozen jittered bed (non-uniform ε, freeboard above): u stays at rounding
    level and P stays hydrostatic."""
    state, infos, _ = still_run
    assert float(infos[-1].inlet_velocity) == 0.0
    assert max(float(jnp.max(jnp.abs(c))) for c in state.velocity) < 1e-12
    np.testing.assert_allclose(state.pressure, solver.hydrostatic_pressure(BED), rtol=1e-12)
    assert all(float(i.continuity) <= BED.pressure_tol for i in infos)
    assert float(jnp.max(state.eps) - jnp.min(state.eps[:, :, :BED_CELLS - 1])) > 0.6


def test_moving_particles_satisfy_continuity():
    """Particles rising through still gas: ∂ε/∂t ≠ 0, the gas is displaced, and
    ∇·(εu) + ∂ε/∂t = 0 holds to tolerance in every cell, every step."""
    pos, _, vol, d = jittered_bed(7)
    step = make_gas_step(BED)
    state = initial_state(BED, pos, vol)
    speed = jnp.array([0.0, 0.0, 0.05])  # 10 µm per gas step
    vel = jnp.broadcast_to(speed, pos.shape)
    for n in range(6):
        pos = pos + BED.dt * speed
        eps_old = state.eps
        state, info = step(state, pos, vel, vol, d)
        assert float(info.continuity) <= BED.pressure_tol and bool(info.converged)
        assert float(jnp.max(jnp.abs(state.eps - eps_old))) > 1e-3
    # the outlet carries the displaced gas out: ∫ ε u_z over the top = −d/dt ∫ ε dV
    outflow = float(jnp.sum(state.eps[:, :, -1] * state.velocity.z[:, :, -1])) * BED.cell_size**2
    displaced = -float(jnp.sum(state.eps - eps_old)) * BED.cell_volume / BED.dt
    assert outflow == pytest.approx(displaced, rel=1e-6)


def test_single_particle_reaches_terminal_velocity(still_run):
    """In still gas at ε = 1 (the freeboard), v → v_t solving (m − ρ_f V) g = (π d²/8) C_d ρ_f v²
    with Schiller–Naumann C_d = 24/Re (1 + 0.15 Re^0.687): Wen & Yu at ε = 1."""
    state = still_run[0]
    x = jnp.array([[1e-4, 1.8e-3, 7.5e-3]])
    diameter, rho_p = 60e-6, 2200.0
    v_p = math.pi / 6 * diameter**3
    mass = rho_p * v_p
    eps_at = coupling.interpolate(coupling.stencils(BED, x).cells, state.eps)
    assert float(eps_at[0]) == pytest.approx(1.0, abs=1e-15)

    def force(v):
        f = particle_forces(BED, state, x, v, jnp.array([v_p]), jnp.array([diameter]))
        return f.total[0]

    dt = 1e-4  # relaxation time ρ_p d²/(18 μ) ≈ 0.018 s

    def kick(v, _):
        return v + dt * (jnp.array([0.0, 0.0, -G]) + force(v) / mass)[None], None

    v, _ = jax.lax.scan(jax.jit(kick), jnp.zeros((1, 3)), None, length=4000)

    def balance(s):
        re = RHO * diameter * s / MU
        cd = 24 / re * (1 + 0.15 * re**0.687)
        return (mass - RHO * v_p) * G - math.pi * diameter**2 / 8 * cd * RHO * s**2

    terminal = brentq(balance, 1e-3, 1.0)
    assert float(-v[0, 2]) == pytest.approx(terminal, rel=1e-6)
    assert abs(float(v[0, 0])) < 1e-12 and abs(float(v[0, 1])) < 1e-12


@pytest.mark.parametrize("config", [PERIODIC_ERGUN, GasConfig(
    periodic_x=True, drag="gidaspow", shape=ANISOTROPIC.shape, cell_size=SIDES)],
    ids=["cubic", "anisotropic"])
def test_periodic_gas_packed_bed_matches_ergun(config):
    """Periodic x and Gidaspow drag (Ergun at ε < 0.8): the steady pressure gradient is Ergun's,
    on cubic cells and on cells of three sides."""
    bed = lattice_bed(config, per_cell=3 if config is PERIODIC_ERGUN else 2)
    state, infos, _ = run(config, *bed, steps=20)
    hz, u_sup, d = config.spacing[2], config.inlet.velocity, float(bed[3][0])
    p = np.asarray(state.pressure)
    measured = (p[:, :, 20].mean() - p[:, :, 5].mean()) / (15 * hz)
    assert measured / -(ergun_gradient(BED_EPS, u_sup, d) + RHO * G) == pytest.approx(1.0, abs=2e-4)
    assert state.velocity.x.shape == config.shape  # nx faces: face nx is face 0
    assert max(float(i.continuity) for i in infos) <= config.pressure_tol


def test_packed_bed_on_cells_of_three_sides():
    """The packed bed of `test_packed_bed_pressure_drop` on cells of three sides, walls in y,
    free-slip x faces: the §9 z-momentum balance with Wen & Yu drag, in the mean and locally,
    continuity every step, and a steady bed."""
    bed = lattice_bed(ANISOTROPIC, per_cell=2)
    state, infos, changes = run(ANISOTROPIC, *bed, steps=60)
    hz, d = ANISOTROPIC.spacing[2], float(bed[3][0])
    p, uz = np.asarray(state.pressure), np.asarray(state.velocity.z)
    measured = (p[:, :, 20].mean() - p[:, :, 5].mean()) / (15 * hz)
    k = float(drag.wen_yu(BED_EPS, U / BED_EPS, d, RHO, MU))
    predicted = -((1 - BED_EPS) * k * U / BED_EPS**2 + RHO * G)
    assert measured / predicted == pytest.approx(1.0, abs=2e-4)
    for z in (8, 15):
        u = uz[1, 12, z]
        local = -((1 - BED_EPS) * float(drag.wen_yu(BED_EPS, u, d, RHO, MU)) * u / BED_EPS + RHO * G)
        assert (p[1, 12, z] - p[1, 12, z - 1]) / hz == pytest.approx(local, rel=1e-8)
    assert all(bool(i.converged) for i in infos)
    assert max(float(i.continuity) for i in infos) <= ANISOTROPIC.pressure_tol
    assert changes[-1] < 1e-3 * U / BED_EPS and changes[-1] < changes[10] < changes[1]


# --- inlet and configuration ---------------------------------------------------------------

def test_inlet_jet_and_ramp():
    jet = GasConfig(inlet=Inlet(velocity=0.004, jet_velocity=0.05, jet_width=0.9e-3))
    lx, ly, _ = jet.lengths
    area = jet.cell_size**2
    u = grid.inlet_superficial_velocity(jet, jet.inlet.background(0.0))
    flux = lx * (0.05 * 0.9e-3 + 0.004 * (ly - 0.9e-3))
    assert float(jnp.sum(u)) * area == pytest.approx(flux, rel=1e-12)
    y = grid.cell_centres(jet, 1)
    np.testing.assert_allclose(u[0, np.abs(y - ly / 2) < 0.3e-3], 0.05)
    np.testing.assert_allclose(u[0, np.abs(y - ly / 2) > 0.6e-3], 0.004)
    ramp = GasConfig(inlet=Inlet(ramp_times=(0.0, 1.0), ramp_velocities=(0.0, 0.03)))
    assert float(ramp.inlet.background(0.25)) == pytest.approx(0.0075)
    assert float(ramp.inlet.background(2.0)) == pytest.approx(0.03)
    eps = jnp.full(jet.shape, 0.5)
    np.testing.assert_allclose(grid.boundary_velocity(jet, eps, 0.004).z[:, :, 0], u / 0.5)


@pytest.mark.parametrize("kwargs, name", [
    ({"drag": "stokes"}, "GasConfig.drag"), ({"eps_min": 0.0}, "GasConfig.eps_min"),
    ({"cell_size": -1.0}, "GasConfig.cell_size"), ({"shape": (2, 20)}, "GasConfig.shape"),
    ({"cell_size": (1e-4, 1e-4)}, "GasConfig.cell_size"),
    ({"cell_size": (1e-4, 0.0, 1e-4)}, "GasConfig.cell_size"),
    ({"cell_size": (1e-4, float("nan"), 1e-4)}, "GasConfig.cell_size"),
    ({"kernel": "ngp"}, "GasConfig.kernel"),
    ({"inlet": Inlet(jet_velocity=0.05, jet_width=1.0)}, "Inlet.jet_width"),
])
def test_bad_configuration_is_refused(kwargs, name):
    with pytest.raises(ValueError, match=name):
        GasConfig(**kwargs)
    with pytest.raises(ValueError, match="Inlet.ramp_times"):
        Inlet(ramp_times=(1.0, 0.0), ramp_velocities=(0.0, 1.0))


# --- differentiability ----------------------------------------------------------------------

def test_linear_solve_gradient_matches_finite_differences():
    """solve_spd is differentiated implicitly (custom_linear_solve): d/dθ of a loss through an
    SPD solve whose matrix and right side depend on θ, against central differences."""
    n = 40
    rng = np.random.default_rng(9)
    q = jnp.asarray(rng.normal(size=(n, n)))
    base = q @ q.T / n + jnp.eye(n)
    b0 = jnp.asarray(rng.normal(size=n))

    def loss(theta):
        a = base + theta * jnp.diag(jnp.arange(n) / n)
        x, info = solver.solve_spd(lambda v: a @ v, theta * b0, lambda r: r / jnp.diag(a),
                                   lambda _: 1e-13, 1e-13, 500)
        return jnp.sum(x**2)

    theta, eps = 0.7, 1e-5
    loss = jax.jit(loss)
    fd = (loss(theta + eps) - loss(theta - eps)) / (2 * eps)
    assert float(jax.grad(loss)(theta)) == pytest.approx(float(fd), rel=1e-7)


def test_a_solve_whose_right_side_depends_on_the_parameter_in_one_leaf_differentiates():
    """A pytree right side with one leaf in θ and a matrix without θ, under jit: the case of
    d/dU (JAX issue 11213 makes custom_linear_solve fail on it; `solve_spd` works around it).
    Diagonal blocks, so x = b / d exactly."""
    d = (jnp.array([2.0, 3.0]), jnp.array([4.0, 5.0, 6.0]))
    b_fixed = jnp.array([1.0, -1.0])

    def loss(theta):
        b = (b_fixed, theta * jnp.array([1.0, 2.0, 3.0]))
        x, _ = solver.solve_spd(lambda v: (d[0] * v[0], d[1] * v[1]), b,
                                lambda r: (r[0] / d[0], r[1] / d[1]), lambda _: 1e-14, 1e-14, 10)
        return jnp.sum(x[0]) + jnp.sum(x[1] ** 2)

    theta = 0.7  # loss = Σ b_fixed/d0 + θ² Σ (k/d1_k)², so dloss/dθ = 2θ Σ (k/d1_k)²
    exact = 2 * theta * float(jnp.sum((jnp.array([1.0, 2.0, 3.0]) / d[1]) ** 2))
    assert float(jax.jit(jax.grad(loss))(theta)) == pytest.approx(exact, rel=1e-12)


def test_gas_step_gradient_matches_finite_differences(table1_bed):
    """jax.grad through one gas step (deposition, drag, both solves) of the inlet pressure with
    respect to a particle-volume scale and a common particle velocity, against central
    differences."""
    (pos, vel, vol, d), state, _, _ = table1_bed
    step = make_gas_step(BED)

    def inlet_pressure(scale, vz):
        new, _ = step(state, pos, vel + jnp.array([0.0, 0.0, 1.0]) * vz, vol * scale, d)
        return jnp.mean(new.pressure[:, :, 0])

    grad = jax.jit(jax.grad(inlet_pressure, argnums=(0, 1)))(1.0, 0.0)
    f = inlet_pressure  # eager: reuses the compiled step
    fd_scale = (f(1.0 + 1e-5, 0.0) - f(1.0 - 1e-5, 0.0)) / 2e-5
    fd_speed = (f(1.0, 1e-7) - f(1.0, -1e-7)) / 2e-7
    assert float(grad[0]) == pytest.approx(float(fd_scale), rel=1e-6)
    assert float(grad[1]) == pytest.approx(float(fd_speed), rel=1e-6)


def test_a_dynamic_inlet_velocity_is_the_static_one_and_differentiates(table1_bed):
    """U given to the step as a dynamic value (`Materials.inlet_velocity`) advances the gas as
    the configuration's own U does (BED's ramp holds Table 1's U after 1.1 s: the compiled step
    of the other tests is the reference); d(inlet pressure)/dU by AD is the central difference
    (and positive: more gas through the bed, more drag to push). A ramped inlet refuses a
    dynamic U. (Batched over U, the step runs in notebook 05's windows.)"""
    (pos, vel, vol, d), state, _, _ = table1_bed
    step = make_gas_step(TABLE1)  # constant U: takes a dynamic one
    static, _ = make_gas_step(BED)(state, pos, vel, vol, d)
    dynamic, info = step(state, pos, vel, vol, d, U)
    assert float(info.inlet_velocity) == U
    for x, a in zip(jax.tree.leaves(dynamic), jax.tree.leaves(static)):
        x, a = np.asarray(x), np.asarray(a)
        scale = 1e-12 * max(np.max(np.abs(a)), U)  # round-off (the x velocities are only that)
        np.testing.assert_allclose(x, a, rtol=0, atol=scale)
    faster, _ = step(state, pos, vel, vol, d, 1.5 * U)
    np.testing.assert_allclose(np.asarray(faster.velocity.z[:, :, 0]),
                               1.5 * U / np.asarray(faster.eps[:, :, 0]), rtol=1e-12)

    def inlet_pressure(speed):
        return jnp.mean(step(state, pos, vel, vol, d, speed)[0].pressure[:, :, 0])

    grad = float(jax.jit(jax.grad(inlet_pressure))(U))
    h = 1e-6 * U
    fd = float(inlet_pressure(U + h) - inlet_pressure(U - h)) / (2 * h)
    assert grad > 0 and grad == pytest.approx(fd, rel=1e-6)
    with pytest.raises(ValueError, match="ramp"):
        make_gas_step(BED)(state, pos, vel, vol, d, U)
