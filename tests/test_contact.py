"""Contact sub-models on single force evaluations (docs/model.md §2–§5): Hertz–Tsuji, the Coulomb
conventions, the tangential spring, the DMT table, Newton's third law, finite gradients."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

from jaxbed import ContactModel, Material, materials
from jaxbed.contact import (ContactGeometry, ContactHistory, adhesion, make_contact_force, normal,
                            pair_geometry, plane_geometry, tangential, torques, window)

TABLE1 = Material()
R1, R2 = 27e-6, 33e-6
PAIR = materials.PairConstants(*map(float, materials.pair_constants(TABLE1, R1, R2)))  # floats
DT = 1e-8  # s


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- Hertz–Tsuji normal force (§3) -----------------------------------------------------------

def test_hertz_force_is_minus_energy_gradient():
    """The elastic part of f_n is dU/dδ (the force −dU/dx along the separation), U = (2/5)Kδ^{5/2}."""
    overlap = jnp.geomspace(1e-12, 1e-6, 13)
    du = jax.vmap(jax.grad(normal.hertz_energy), (0, None))(overlap, PAIR)
    elastic = normal.hertz_tsuji(overlap, 0.0, PAIR)
    np.testing.assert_allclose(du, elastic, rtol=1e-13)
    np.testing.assert_allclose(elastic, PAIR.k_n * np.asarray(overlap) ** 1.5, rtol=1e-13)
    assert float(PAIR.k_n) == pytest.approx(4 / 3 * PAIR.e_eff * math.sqrt(PAIR.r_eff), rel=1e-15)


def test_tsuji_damping_term():
    """f_n(δ, v) − f_n(δ, 0) = α √(m* K) δ^{1/4} v, linear in v and of either sign (not clipped)."""
    overlap, v = 3e-8, jnp.array([-0.2, 0.1, 0.3])
    f = normal.hertz_tsuji(overlap, v, PAIR) - normal.hertz_tsuji(overlap, 0.0, PAIR)
    expected = PAIR.alpha * math.sqrt(PAIR.m_eff * PAIR.k_n) * overlap**0.25 * np.asarray(v)
    np.testing.assert_allclose(f, expected, rtol=1e-13)
    assert float(normal.hertz_tsuji(overlap, -10.0, PAIR)) < 0  # attractive near exit, as §3 says
    assert float(normal.hertz_tsuji(-1e-9, 1.0, PAIR)) == 0.0


# --- tangential spring and Coulomb limit (§5) ------------------------------------------------

def _touching_geometry(overlap, approach, slide):
    """A contact along n̂ = ẑ with normal approach speed `approach` and tangential `slide` (x̂)."""
    n = jnp.array([0.0, 0.0, 1.0])
    return ContactGeometry(n, jnp.asarray(overlap), jnp.array([slide, 0.0, approach]), jnp.zeros(3))


@pytest.mark.parametrize("coulomb", ["tsuji", "net", "offset"])
def test_slip_caps_tangential_force(coulomb):
    """Sliding fast: |f_t| = μ_f × (f_n, f_n − F_a or f_n + 2F_a), f_t opposes the slip, and the
    spring keeps the whole Coulomb force, ξ = −f_t/k_t. (f_n is the force-time value, §6:
    within 1 % of the point value here, w/δ = 1e-2.)"""
    overlap, approach = 2e-8, 0.05
    point = PAIR.k_n * overlap**1.5 + PAIR.alpha * math.sqrt(PAIR.m_eff * PAIR.k_n) * overlap**0.25 * approach
    fa = 2 * math.pi * PAIR.r_eff * PAIR.work_of_adhesion
    f = make_contact_force(ContactModel(coulomb=coulomb))(
        PAIR, _touching_geometry(overlap, approach, 1.0), ContactHistory.zeros(), DT)
    fn = float(f.normal_force)
    limit = {"tsuji": fn, "net": abs(fn - fa), "offset": fn + 2 * fa}[coulomb]
    assert bool(f.slipping)
    assert fn == pytest.approx(point, rel=1e-2) and fn != point
    assert float(f.adhesion) == pytest.approx(fa, rel=1e-13)
    assert float(jnp.linalg.norm(f.tangential)) == pytest.approx(PAIR.friction * limit, rel=1e-12)
    assert float(f.tangential[0]) < 0 and float(abs(f.tangential[1]) + abs(f.tangential[2])) == 0
    k_t = 8 * PAIR.g_eff * math.sqrt(PAIR.r_eff * overlap)
    np.testing.assert_allclose(f.history.spring, -np.asarray(f.tangential) / k_t, rtol=1e-12)


def test_sticking_spring_is_mindlin_with_dashpot():
    """Below the Coulomb limit: ξ = v_t Δt, f_t = −k_t ξ − η_t v_t, k_t = 8 G* √(r* δ),
    η_t = α √(m* k_t)."""
    overlap, slide = 2e-8, 1e-4
    f = make_contact_force(ContactModel())(PAIR, _touching_geometry(overlap, 0.0, slide),
                                           ContactHistory.zeros(), DT)
    k_t = 8 * PAIR.g_eff * math.sqrt(PAIR.r_eff * overlap)
    eta = PAIR.alpha * math.sqrt(PAIR.m_eff * k_t)
    assert not bool(f.slipping)
    assert float(f.tangential[0]) == pytest.approx(-k_t * slide * DT - eta * slide, rel=1e-12)
    assert float(f.history.spring[0]) == pytest.approx(slide * DT, rel=1e-14)


@pytest.mark.parametrize("model", adhesion.MODELS)
def test_no_spring_and_no_friction_outside_contact(model):
    """A stored ξ is dropped once δ <= 0; DMT still attracts along n̂ there, the others give 0
    (sliding without approach: the kick window sweeps no overlap, §6). For JKR, whose contacts
    are held below δ = 0, a slot not in contact (no stored normal)."""
    contact_force = make_contact_force(ContactModel(adhesion=model))
    held = adhesion.get(model).held
    history = ContactHistory(jnp.array([[1e-9, 2e-9, 0.0]] * 3),
                             jnp.array([[0.0, 0.0, 0.0 if held else 1.0]] * 3), jnp.zeros(3))
    n = jnp.array([[0.0, 0.0, 1.0]] * 3)
    g = ContactGeometry(n, jnp.array([0.0, -1e-9, -1e-6]), jnp.array([[0.1, 0.1, 0.0]] * 3),
                        jnp.ones((3, 3)))
    f = contact_force(PAIR, g, history, DT)
    assert np.all(np.asarray(f.history.spring) == 0) and np.all(np.asarray(f.tangential) == 0)
    assert not np.any(np.asarray(f.touching))
    attraction = (np.zeros(3) if held else adhesion.get(model).force(g.overlap, PAIR))
    expected = attraction[:, None] * np.asarray(n)  # pull toward j
    np.testing.assert_array_equal(f.force, expected)
    if model == "dmt":
        assert float(f.force[1, 2]) > 0 and float(f.force[2, 2]) == 0  # within/after DMT_RANGE ε₀


def test_rotate_spring_keeps_length_and_plane():
    """§5 step 1 on random springs, normals turned by up to 0.1 rad, random spins."""
    rng = np.random.default_rng(4)
    old = _unit(rng.normal(size=(200, 3)))
    new = _unit(old + 0.1 * rng.normal(size=(200, 3)))
    spring = 1e-8 * rng.normal(size=(200, 3))  # not even ⟂ old: the projection must cope
    spin = 1e4 * rng.normal(size=(200, 3))
    out = np.asarray(tangential.rotate_spring(spring, old, new, spin, 1e-6))
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), np.linalg.norm(spring, axis=-1), rtol=1e-13)
    np.testing.assert_allclose(np.sum(out * new, -1) / np.linalg.norm(spring, axis=-1), 0.0, atol=1e-14)


def test_rotate_spring_twist_and_tilt():
    """Twist only (n̂ fixed): ξ ⟂ n̂ turns about n̂ by atan(½ ω·n̂ Δt). Tilt only: a spring ⟂ the
    tilt axis follows the normal, ξ·n̂_old → −|ξ| sin θ."""
    n = np.array([0.0, 0.0, 1.0])
    xi = np.array([2e-9, 0.0, 0.0])
    spin, dt = np.array([0.0, 0.0, 3e5]), 1e-6
    out = np.asarray(tangential.rotate_spring(xi, n, n, spin, dt))
    assert math.atan2(out[1], out[0]) == pytest.approx(math.atan(0.5 * 3e5 * dt), rel=1e-13)
    theta = 0.01
    tilted = np.array([math.sin(theta), 0.0, math.cos(theta)])  # n̂ turned about ŷ toward x̂
    out = np.asarray(tangential.rotate_spring(xi, n, tilted, np.zeros(3), dt))
    np.testing.assert_allclose(out, 2e-9 * np.array([math.cos(theta), 0.0, -math.sin(theta)]),
                               rtol=0, atol=2e-9 * 1e-14)


# --- Newton's third law (§3–§5) ----------------------------------------------------------------

def _random_contacts(rng, n):
    """Contacts near touching (some apart), random motion and stored springs ⟂ the old normal."""
    r_i, r_j = rng.uniform(23.8e-6, 36.2e-6, (2, n))
    direction = _unit(rng.normal(size=(n, 3)))
    distance = (r_i + r_j) * (1 - rng.uniform(-2e-4, 1e-3, n))
    old = _unit(direction + 1e-3 * rng.normal(size=(n, 3)))
    spring = rng.normal(size=(n, 3)) * rng.choice([1e-10, 1e-7], (n, 1))
    spring -= np.sum(spring * old, -1, keepdims=True) * old
    return dict(sep=direction * distance[:, None], v_i=0.1 * rng.normal(size=(n, 3)),
                v_j=0.1 * rng.normal(size=(n, 3)), w_i=1e3 * rng.normal(size=(n, 3)),
                w_j=1e3 * rng.normal(size=(n, 3)), r_i=r_i, r_j=r_j, spring=spring, old=old)


@pytest.mark.parametrize("model", [ContactModel(), ContactModel(adhesion="dmt", coulomb="net"),
                                   ContactModel(adhesion="none", coulomb="offset")])
def test_newtons_third_law(model):
    """The force on j, computed as contact (j, i) with ξ_ji = −ξ_ij, is minus the force on i;
    springs stay opposite; torques agree with T_i = r_i n̂ × f_t, T_j = r_j n̂ × f_t."""
    p = _random_contacts(np.random.default_rng(5), 400)
    c = materials.pair_constants(TABLE1, p["r_i"], p["r_j"])
    contact_force = make_contact_force(model)
    g_ij = pair_geometry(p["sep"], p["v_i"], p["v_j"], p["w_i"], p["w_j"], p["r_i"], p["r_j"])
    g_ji = pair_geometry(-p["sep"], p["v_j"], p["v_i"], p["w_j"], p["w_i"], p["r_j"], p["r_i"])
    last_net = jnp.asarray(1e-7 * np.random.default_rng(6).normal(size=400))  # the same for both
    f_ij = contact_force(c, g_ij, ContactHistory(p["spring"], p["old"], last_net), DT)
    f_ji = contact_force(c, g_ji, ContactHistory(-p["spring"], -p["old"], last_net), DT)
    touching, slipping = np.asarray(f_ij.touching), np.asarray(f_ij.slipping)
    assert touching.any() and (~touching).any() and slipping.any() and (touching & ~slipping).any()
    scale = np.max(np.abs(np.asarray(f_ij.force)))
    np.testing.assert_allclose(f_ji.force, -np.asarray(f_ij.force), rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(f_ji.history.spring, -np.asarray(f_ij.history.spring), rtol=0,
                               atol=1e-12 * np.abs(p["spring"]).max())
    t_i, t_j = torques(f_ij, g_ij, p["r_i"], p["r_j"])
    t_j2, t_i2 = torques(f_ji, g_ji, p["r_j"], p["r_i"])
    np.testing.assert_allclose(np.concatenate([t_i2, t_j2]), np.concatenate([t_i, t_j]), rtol=0,
                               atol=1e-12 * scale * 36e-6)
    arm = np.cross(np.asarray(g_ij.normal), np.asarray(f_ij.tangential))
    np.testing.assert_allclose(t_i, p["r_i"][:, None] * arm, rtol=1e-14, atol=0)


# --- DMT adhesion table (§4) -------------------------------------------------------------------

EPS0, R_DMT = 5e-10, 15e-6  # m; Φ must not depend on them


def _sigma(h):
    """Interaction stress per unit Δγ, σ/Δγ = (8/3ε₀)[(ε₀/h)³ − (ε₀/h)⁹] (1/m)."""
    return 8 / (3 * EPS0) * ((EPS0 / h) ** 3 - (EPS0 / h) ** 9)


def _phi_quadrature(d):
    """Φ = F_adh/(2π r* Δγ) by adaptive quadrature over the surface: the rigid gap
    ε₀ − δ + r²/(2r*) for δ <= 0; for δ > 0 the Hertz gap outside the contact circle
    (Johnson 1985, a = √(r*δ)): h_H = [a√(r²−a²) − (2a² − r²) arccos(a/r)]/(π r*), which with
    q = √(r²−a²)/a reads (a²/π r*)[q − atan q + q² atan q], r dr = a² q dq."""
    if d <= 0:
        # with r dr = r* dh: Φ = ∫_{ε₀−δ}^∞ σ dh / Δγ, integrated over y = h/ε₀
        y0 = 1 - d
        return sum(quad(lambda y: EPS0 * _sigma(EPS0 * y), a, b, epsabs=0, epsrel=1e-13)[0]
                   for a, b in [(y0, 10 * y0), (10 * y0, np.inf)])
    a2 = R_DMT * d * EPS0

    def integrand(q):
        t = math.atan(q)
        q_minus_atan = q**3 / 3 - q**5 / 5 + q**7 / 7 - q**9 / 9 if q < 1e-2 else q - t
        gap = a2 / (math.pi * R_DMT) * (q_minus_atan + q * q * t)
        return _sigma(EPS0 + gap) * a2 * q

    # the gap reaches ε₀ near q ~ D^{-1/3} for D > 1 (gap ≈ (4/3π) δ q³ for small q), D^{-1/2} below
    width = d ** (-1 / 2) if d < 1 else d ** (-1 / 3)
    edges = [0.0] + [width * k for k in 10.0 ** np.arange(-3, 4)] + [np.inf]
    total = sum(quad(integrand, lo, hi, epsabs=1e-13 * R_DMT, epsrel=1e-12, limit=200)[0]
                for lo, hi in zip(edges[:-1], edges[1:]))
    return total / R_DMT


def test_dmt_bradley_limit_and_rigid_branch():
    """Φ(0) = 1 (Bradley, 2π r* Δγ), and for δ < 0 Φ(D) = (8/3)[1/(2(1−D)²) − 1/(8(1−D)⁸)],
    both against quadrature of σ over the rigid gap."""
    d = np.array([0.0, -0.01, -0.5, -3.0, -20.0, -49.0])
    closed = 8 / 3 * (0.5 / (1 - d) ** 2 - 0.125 / (1 - d) ** 8)
    quadrature = np.array([_phi_quadrature(x) for x in d])
    np.testing.assert_allclose(quadrature, closed, rtol=1e-11)
    np.testing.assert_allclose(adhesion.dmt_profile(d), closed, rtol=1e-13)
    assert closed[0] == 1.0


def test_dmt_profile_in_contact_matches_quadrature():
    """δ > 0: the library's log-trapezoid over the Hertz gap against adaptive quadrature in q
    (measured agreement 2e-14 from D = 1e-3 to the table's end), and continuity at contact."""
    d = np.array([1e-3, 0.3, 1.0, 7.0, 60.0, 800.0, 1e4, 1e5, 1.9e5])
    quadrature = np.array([_phi_quadrature(x) for x in d])
    np.testing.assert_allclose(adhesion.dmt_profile(d), quadrature, rtol=1e-12)
    assert _phi_quadrature(1e-9) == pytest.approx(1.0, abs=1e-8)


def test_dmt_table_interpolation_accuracy():
    """Linear interpolation in u = asinh(δ/ε₀) errs by at most Δu²/8 max|Φ_uu|, i.e. 1/8 of the
    largest neighbouring second difference of the table. At D = 0, where Φ − 1 ∝ D^{3/2} has an
    unbounded Φ'', the second difference underestimates Φ'' (by ≤ ~1.5 for a cell there), so we
    allow twice the smooth bound."""
    u, phi = adhesion._dmt_table()
    second = np.abs(np.diff(phi, 2))
    rng = np.random.default_rng(6)
    d = np.concatenate([np.sinh(rng.uniform(u[0], u[-1], 300)), rng.uniform(-0.05, 0.05, 60)])
    cell = np.clip(np.floor((np.arcsinh(d) - u[0]) / (u[1] - u[0])).astype(int), 1, len(u) - 3)
    bound = 2 * np.maximum.reduce([second[cell - 1], second[cell], second[cell + 1]]) / 8
    err = np.abs(np.asarray(adhesion.dmt_phi(d)) - adhesion.dmt_profile(d))
    assert np.all(err <= bound + 1e-14)
    assert err.max() < 4e-5  # the table's accuracy, at worst next to contact
    assert float(adhesion.dmt_phi(-adhesion.DMT_RANGE - 1e-3)) == 0.0


def test_dmt_grows_with_overlap():
    """Φ increases monotonically from the range cut to the table's end (and beyond: held)."""
    u, phi = adhesion._dmt_table()
    assert np.all(np.diff(phi) > 0)
    d = np.sinh(np.linspace(u[0] + 1e-9, u[-1] + 1.0, 5001))
    assert np.all(np.diff(np.asarray(adhesion.dmt_phi(d))) >= 0)
    assert float(adhesion.dmt(1e-8, PAIR)) > float(adhesion.constant(1e-8, PAIR))


# --- finite values and gradients at the edges of contact (§3–§5, docs/facts.md 'Gradients') ------------

MODELS = [ContactModel(adhesion=a, friction=fr) for a in adhesion.MODELS for fr in (True, False)]
RADIUS = 30e-6
EDGE_CASES = np.array([  # overlap, velocity (3), spin (3), spring (3), on n̂ = ẑ
    [0.0, 0.01, 0.0, 0.1, 0.0, 10.0, 0.0, 1e-9, 0.0, 0.0],
    [1e-30, 0.01, 0.0, 0.1, 0.0, 10.0, 0.0, 1e-9, 0.0, 0.0],
    [1e-18, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [2e-8, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # head-on: v_t = 0, ξ = 0
    [2e-8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # at rest
    [-1e-9, 0.01, 0.0, 0.1, 0.0, 10.0, 0.0, 1e-9, 0.0, 0.0],  # inside the DMT range
    [-1e-6, 0.01, 0.0, 0.1, 0.0, 10.0, 0.0, 1e-9, 0.0, 0.0],  # beyond it
])
PAIR_CASES = np.array([  # separation x_j − x_i (3), v_i (3), ω_i (3), valid; j at rest
    [0.0, 0.0, 6e-5, 0.01, 0.0, 0.1, 0.0, 5.0, 0.0, 1],  # exactly touching, δ = 0
    [3.6e-5, 0.0, 4.8e-5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1],  # touching, at rest
    [0.0, 0.0, 0.0, 0.01, 0.0, 0.1, 0.0, 5.0, 0.0, 0],  # padded neighbour slot
    [0.0, 0.0, 5.99e-5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1],  # overlapping, at rest
])


def _everything(model, params, edge, pair, wall):
    """Sum of all that the contact returns over the edge cases, given directly as overlaps,
    through pair_geometry, and through plane_geometry (a sphere exactly touching a wall), in one
    batch of contacts."""
    alpha, e, dgamma = params
    mat = Material(alpha=alpha, youngs_modulus=e, work_of_adhesion=dgamma)
    r_edge, r_pair, r = (jnp.full(len(x), RADIUS) for x in (edge, pair, wall[None]))
    n = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), (len(edge), 3))
    zero = jnp.zeros((len(pair), 3))
    geometries = [
        ContactGeometry(n, edge[:, 0], edge[:, 1:4], edge[:, 4:7]),
        pair_geometry(pair[:, :3], pair[:, 3:6], zero, pair[:, 6:9], zero, r_pair, r_pair, pair[:, 9] > 0),
        plane_geometry(wall[None, :3], wall[None, 3:], jnp.zeros((1, 3)), r, jnp.zeros(3),
                       jnp.array([0.0, 0.0, 1.0])),
    ]
    constants = [materials.pair_constants(mat, r_edge, r_edge), materials.pair_constants(mat, r_pair, r_pair),
                 materials.wall_constants(mat, r)]
    sizes = [len(edge), len(pair), 1]

    def cat(*xs):
        return jnp.concatenate([jnp.broadcast_to(x, (k,) + jnp.shape(x)[1:]) for x, k in zip(xs, sizes)])

    g = jax.tree_util.tree_map(cat, *geometries)
    c = jax.tree_util.tree_map(cat, *constants)
    history = ContactHistory(jnp.concatenate([edge[:, 7:10], jnp.zeros((len(pair) + 1, 3))]),
                             jnp.concatenate([n, g.normal[len(edge):]]),
                             jnp.zeros(len(edge) + len(pair) + 1))
    f = make_contact_force(model)(c, g, history, DT)
    radius = jnp.concatenate([r_edge, r_pair, r])
    t_i, t_j = torques(f, g, radius, radius)
    return (jnp.sum(f.force) + f.normal_force.sum() + f.adhesion.sum() + 1e5 * jnp.sum(t_i + t_j)
            + 1e8 * jnp.sum(f.history.spring))


@pytest.mark.parametrize("model", MODELS, ids=str)
def test_finite_values_and_gradients_at_contact_edge(model):
    """No NaN or inf in values or in gradients (w.r.t. α, E, Δγ and every geometric input) at
    δ exactly 0, tiny positive, negative (inside and beyond the DMT range), zero tangential
    velocity and zero spring (head-on with friction), spheres at rest, zero separation in a
    padded slot (valid=False) and a sphere exactly touching a wall."""
    z = jnp.zeros(3)
    r = jnp.asarray(RADIUS)
    assert float(pair_geometry(jnp.asarray(PAIR_CASES[0, :3]), z, z, z, z, r, r).overlap) == 0.0
    wall = jnp.array([0.0, 0.0, RADIUS, 0.0, 0.0, -0.1])
    assert float(plane_geometry(wall[:3], wall[3:], z, r, z, jnp.array([0.0, 0.0, 1.0])).overlap) == 0.0
    # eager: compiling the gradient of six models costs more than dispatching it op by op
    fn = jax.value_and_grad(lambda *a: _everything(model, *a), argnums=(0, 1, 2, 3))
    value, grads = fn(jnp.array([0.1155, 3.162e7, 5e-5]), jnp.asarray(EDGE_CASES),
                      jnp.asarray(PAIR_CASES), wall)
    assert np.isfinite(float(value))
    for g in grads:
        assert np.all(np.isfinite(np.asarray(g)))


# --- forces swept over the kick window (§6) ------------------------------------------------------

POWERS = {"step": 0.0, "quarter": 0.25, "three_halves": 1.5}


def test_swept_powers_are_the_means_over_the_window():
    """mean of δ₊^p over [δ − w, δ + w] by quadrature, across the contact start, deep in it and
    for windows from 1e-12 δ to 1e3 δ (no cancellation); w = 0 gives δ₊^p."""
    w = 1e-9
    overlaps = np.array([-2.0, -1.0, -0.4, 0.0, 1e-9, 0.3, 1.0, 1.7, 40.0, 1e3, 1e12]) * w
    swept = window.swept_powers(jnp.asarray(overlaps), w)
    point = window.swept_powers(jnp.asarray(overlaps), 0.0)
    for name, p in POWERS.items():
        for d, value in zip(overlaps, np.asarray(getattr(swept, name))):
            lo, hi = max(d - w, 0.0), max(d + w, 0.0)
            exact = (hi ** (p + 1) - lo ** (p + 1)) / ((p + 1) * 2 * w) if hi > lo else 0.0
            if lo > 0 and w < 1e-3 * d:  # the closed form cancels there: its series, to (w/δ)⁴
                exact = d**p * (1 + p * (p - 1) / 6 * (w / d) ** 2)
            assert value == pytest.approx(exact, rel=1e-12, abs=1e-300), (name, d)
        np.testing.assert_allclose(np.asarray(getattr(point, name)),
                                   np.where(overlaps > 0, np.maximum(overlaps, 0) ** p, 0.0),
                                   rtol=1e-14)


def test_swept_powers_are_continuous_and_differentiable():
    """Continuous where the window's lower edge crosses δ = 0, finite gradients at δ = 0, at the
    window's edges and at w = 0."""
    w = 1e-9
    for name in POWERS:
        edge = [float(getattr(window.swept_powers(w * (1 + f), w), name)) for f in (-1e-12, 1e-12)]
        assert edge[0] == pytest.approx(edge[1], rel=1e-9), name
        grad = jax.grad(lambda d, width: getattr(window.swept_powers(d, width), name),
                        argnums=(0, 1))
        for overlap, width in [(0.0, w), (-w, w), (w, w), (0.0, 0.0), (1e-8, 0.0)]:
            assert np.all(np.isfinite(np.asarray(grad(overlap, width)))), (name, overlap, width)


def test_constant_adhesion_ramps_over_the_window():
    """A slot within w of touching feels F_a times the window's fraction in contact,
    (δ + w)/(2w); the whole F_a once δ >= w; nothing below −w (§6)."""
    fa = 2 * math.pi * PAIR.r_eff * PAIR.work_of_adhesion
    w = 2e-10
    overlap = jnp.array([-3e-10, -2e-10, -1e-10, 0.0, 1e-10, 2e-10, 5e-10])
    got = np.asarray(adhesion.constant(overlap, PAIR, w))
    np.testing.assert_allclose(got, fa * np.clip((np.asarray(overlap) + w) / (2 * w), 0, 1),
                               rtol=1e-12)


def test_point_law_is_the_swept_law_without_a_step():
    """Δt = 0 (the priming evaluation): the swept law is the point law of §3–§5."""
    g = _touching_geometry(2e-8, 0.05, 0.3)
    swept = make_contact_force(ContactModel())(PAIR, g, ContactHistory.zeros(), 0.0)
    point = make_contact_force(ContactModel(swept=False))(PAIR, g, ContactHistory.zeros(), 0.0)
    for a, b in zip(jax.tree_util.tree_leaves(swept), jax.tree_util.tree_leaves(point)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-14)


def test_the_dashpot_solve_is_the_implicit_half_kick_of_a_lone_pair():
    """A lone pair's prediction holds its own last net normal force F_old (the slot's memory):
    v̂ = v_drift − ½Δt F_old/m*. The force returned, F = f_n − F_adh, is the one whose
    dashpot sees v_drift − ½Δt F/m*, the velocity the second half kick will give (§6), deep in
    contact, where the window straddles its start, and for any F_old."""
    dt = 1e-7
    overlap = jnp.array([2e-8, 5e-9, 1e-10, -1e-10, 2e-8, 5e-9])
    drift = jnp.array([0.05, -0.03, 0.01, 0.02, -0.2, 0.1])
    last_net = jnp.array([3e-7, -1e-7, 0.0, 5e-8, 1e-6, 2e-7])
    h = 0.5 * dt / PAIR.m_eff
    predicted = drift - h * last_net
    f_n, f_adh, _ = normal.at_force_time(overlap, predicted, last_net, PAIR, dt,
                                         adhesion.constant, normal.HERTZ)
    net = f_n - f_adh
    powers = window.swept_powers(overlap, window.half_width(predicted, dt))
    static = PAIR.k_n * powers.three_halves - f_adh
    eta = PAIR.alpha * math.sqrt(PAIR.m_eff * PAIR.k_n) * powers.quarter
    np.testing.assert_allclose(net - static, eta * (drift - h * net), rtol=1e-12, atol=1e-22)
    assert np.all(np.asarray(eta)[:3] > 0)  # the dashpot acts: the check is not 0 = 0
