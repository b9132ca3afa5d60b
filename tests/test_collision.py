"""Two-body collisions through the library's contact force and integrator (docs/model.md §2–§7):
restitution, conservation laws, the sticking velocity and its scaling, gradients, vmap.

Compiled functions are built once at module level and shared; each study batches its speeds,
angles and materials into one array call.
"""


import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import beta

from benchmarks import tangential_reference
from jaxbed import ContactModel, Material, collision, damping, materials, timestep
from jaxbed.integrate import inertia, kinetic_energy

TABLE1 = Material()
NO_ADHESION = ContactModel(adhesion="none")


# --- restitution without adhesion (§3) ---------------------------------------------------------

FINE_STEPS = 2000  # N_c for the restitution tests: see test_restitution_is_e_at_every_scale
FINE_PERIODS = 0.6  # the contact lasts < 0.48 equivalent periods for e >= 0.85

_fine_pair = jax.jit(jax.vmap(lambda e_mod, e, d1, d2, v: collision.head_on(
    Material(youngs_modulus=e_mod, restitution=e), d1, d2, v, model=NO_ADHESION,
    steps_per_period=FINE_STEPS, periods=FINE_PERIODS)))
_fine_wall = jax.jit(jax.vmap(lambda e_mod, e, d1, v: collision.head_on(
    Material(youngs_modulus=e_mod, restitution=e), d1, None, v, model=NO_ADHESION,
    steps_per_period=FINE_STEPS, periods=FINE_PERIODS)))


def _scales(seed):
    """Speeds 1e-3..1 m/s, moduli 3e6..3e8 Pa, diameters 47.6..72.4 µm: the two extreme corners,
    then two log-uniform random draws (for each of the two restitutions)."""
    rng = np.random.default_rng(seed)
    corners = np.array([[3e6, 47.6e-6, 72.4e-6, 1e-3], [3e8, 72.4e-6, 47.6e-6, 1.0]])
    draws = np.stack([10 ** rng.uniform(np.log10(3e6), np.log10(3e8), 2),
                      rng.uniform(47.6e-6, 72.4e-6, 2), rng.uniform(47.6e-6, 72.4e-6, 2),
                      10 ** rng.uniform(-3, 0, 2)], axis=1)
    return tuple(np.tile(np.concatenate([corners, draws]), (2, 1)).T)


@pytest.fixture(scope="module")
def fine_runs():
    """Head-on runs at N_c = FINE_STEPS, e = 0.85 and e = 1 (α = α(1) = 0), pairs and walls."""
    e_mod, d1, d2, v = _scales(7)
    e = np.repeat([0.85, 1.0], len(v) // 2)
    return dict(e=e, e_mod=e_mod, d1=d1, d2=d2, v=v, pair=_fine_pair(e_mod, e, d1, d2, v),
                wall=_fine_wall(e_mod, e, d1, v))


def test_restitution_is_e_at_every_scale(fine_runs):
    """Without adhesion rebound/speed = e at every speed, modulus and size (§3), pairs (unequal)
    and sphere–wall.

    Scaling δ by (m* v²/K_n)^{2/5} and time by (m*²/(K_n² v))^{1/5} maps every such impact, and
    the §7 timestep with it, onto one dimensionless discrete problem, so the ratio is the same
    for all samples to rounding (checked to 1e-9). Its distance from e is second order,
    ≈ 0.15/N_c² for e = 0.85 with the swept law (docs/model.md §6; the point law's was irregular
    in N_c, within 0.4–0.5 N_c^{-1.25}, and needed N_c = 40 000 for §3's 1e-6), so N_c = 2000
    meets 1e-6 wherever the contact starts and ends (measured 3.5e-8; e = 1: 5e-12).
    """
    for runs in (fine_runs["pair"], fine_runs["wall"]):
        ratio = np.asarray(runs.rebound) / fine_runs["v"]
        assert not np.any(np.asarray(runs.stuck))
        for e in (0.85, 1.0):
            r = ratio[fine_runs["e"] == e]
            np.testing.assert_allclose(r, e, rtol=0, atol=1e-6)
            assert np.ptp(r) < 1e-9


def _hertz_duration():
    """Dimensionless α = 0 contact duration of x'' = −x^{3/2}, x(0) = 0, x'(0) = 1: in closed
    form 2 x_m ∫₀¹ du/√(1−u^{5/2}) = (4/5) x_m B(2/5, 1/2), x_m = (5/4)^{2/5}, and by DOP853."""
    closed = 0.8 * 1.25**0.4 * beta(0.4, 0.5)
    exit_ = lambda _, y: y[0]
    exit_.terminal, exit_.direction = True, -1
    sol = solve_ivp(lambda _, y: [y[1], -max(y[0], 0.0) ** 1.5], (0, 10), [0.0, 1.0],
                    method="DOP853", rtol=1e-12, atol=1e-12, events=exit_)
    return closed, float(sol.t_events[0][0])


def test_hertz_collision_regression(fine_runs):
    """CPU-miscompilation guard (docs/facts.md: jax 0.10.2): α = 0 head-on impacts against the DOP853
    reference (restitution 1), the Hertz contact time t_c = 3.2180654597 (m*²/(K_n² v))^{1/5}
    (to one step: contact starts on a step and ends inside one) and the largest overlap
    δ_max = (15 m* v²/(16 E* √r*))^{2/5} (§7; sampled on steps, so to O(Δt²))."""
    closed, numeric = _hertz_duration()
    assert closed == pytest.approx(3.2180654597, abs=1e-10)
    assert numeric == pytest.approx(closed, rel=1e-10)
    hertz = fine_runs["e"] == 1.0
    assert damping.restitution_reference(0.0) == pytest.approx(1.0, abs=1e-10)
    for runs, d2 in ((fine_runs["pair"], fine_runs["d2"]), (fine_runs["wall"], None)):
        e_mod, d1, v = fine_runs["e_mod"][hertz], fine_runs["d1"][hertz], fine_runs["v"][hertz]
        mat = Material(youngs_modulus=e_mod)
        c = (materials.wall_constants(mat, d1 / 2) if d2 is None
             else materials.pair_constants(mat, d1 / 2, d2[hertz] / 2))
        k_n = 4 / 3 * np.asarray(c.e_eff) * np.sqrt(c.r_eff)
        t_c = closed * (np.asarray(c.m_eff) ** 2 / (k_n**2 * v)) ** 0.2
        d_max = (15 * c.m_eff * v**2 / (16 * c.e_eff * np.sqrt(c.r_eff))) ** 0.4
        dt = np.asarray(runs.dt)[hertz]
        np.testing.assert_allclose(np.asarray(runs.rebound)[hertz] / v,
                                   damping.restitution_reference(0.0), rtol=1e-8)
        assert np.all(np.abs(np.asarray(runs.contact_time)[hertz] - t_c) <= dt * (1 + 1e-9))
        np.testing.assert_allclose(np.asarray(runs.max_overlap)[hertz], d_max, rtol=1e-7)


# --- energy without damping or friction (§3, §6) -----------------------------------------------

def test_energy_conserved_without_damping_converges():
    """α = 0, μ = 0, no adhesion: kinetic energy after = before, head-on and oblique, the
    error shrinking at second order (Verlet; measured ~N_c^{-2}, irregular: 4e-4 of the
    normal energy at N_c = 50, 1e-6..4e-6 at N_c = 400). One compiled function: Δt is passed
    as T(δ_max)/N_c and the number of steps covers the finest run."""
    mat = Material(alpha=0.0, friction=0.0)
    d1, d2 = 55e-6, 68e-6
    speed = np.array([0.05, 0.5, 0.05, 0.5])
    angle = np.array([0.0, 0.0, 0.7, 1.2])
    c = materials.pair_constants(mat, d1 / 2, d2 / 2)
    period = np.asarray(timestep.collision_timestep(speed, c, 0.0, 1))
    refinements = np.array([50, 100, 200, 400])
    run = jax.jit(jax.vmap(jax.vmap(
        lambda v, th, dt: collision.oblique(mat, d1, d2, v, th, model=NO_ADHESION, dt=dt,
                                            n_steps=int(0.7 * refinements[-1])),
        (0, 0, 0)), (None, None, 0)))
    out = run(speed, angle, period[None, :] / refinements[:, None])
    m1, m2 = (float(materials.sphere_mass(mat, d / 2)) for d in (d1, d2))
    m_eff = m1 * m2 / (m1 + m2)
    # relative velocity speed·(tan θ, 0, −1), plus whatever the centre of mass carries
    momentum = np.sum(np.asarray(out.final.mass)[..., None] * np.asarray(out.final.velocity), -2)
    before = (0.5 * m_eff * speed**2 * (1 + np.tan(angle) ** 2)
              + np.sum(momentum**2, -1) / (2 * (m1 + m2)))
    after = np.asarray(jax.vmap(jax.vmap(kinetic_energy))(out.final))
    assert not np.any(np.asarray(out.stuck))
    error = np.abs(after - before) / (0.5 * m_eff * speed**2)
    assert np.all(np.diff(np.log(error), axis=0) < 0)  # shrinks at every refinement
    assert np.all(error[-1] < error[0] / 30)  # 8× finer: 64× for order 2, 8× for order 1
    assert np.all(error[-1] < 1e-5)


# --- momentum, angular momentum, third law in oblique impacts (§5, §6) --------------------------

D1, D2, SPEED = 50e-6, 70e-6, 0.05
ANGLES = jnp.array([0.3, 0.9])  # rad; away from the stick/slip angles §5 warns about


def _oblique_history(mat):
    return collision.oblique(mat, D1, D2, SPEED, ANGLES, history=True)


@pytest.fixture(scope="module")
def oblique_runs():
    return _oblique_history(TABLE1)


def test_linear_momentum_and_spin_impulse(oblique_runs):
    """Total momentum stays zero (it starts so); the equal and opposite contact torques per
    unit radius (T_i/r_i = T_j/r_j = n̂ × f_t) give I₁Δω₁/r₁ = I₂Δω₂/r₂, equal to the discrete
    impulse Δt Σ n̂ × f_t (Verlet sums each force at the trapezoid weights, which for a contact
    that starts and ends at zero is every step at weight Δt)."""
    b = oblique_runs.final
    momentum = np.sum(np.asarray(b.mass)[..., None] * np.asarray(b.velocity), axis=1)
    m1, m2 = np.asarray(b.mass[0])
    scale = m1 * m2 / (m1 + m2) * SPEED / np.cos(np.asarray(ANGLES))
    assert np.all(np.abs(momentum) < 1e-13 * scale[:, None])
    spin_impulse = np.asarray(inertia(b))[..., None] * np.asarray(b.spin) / np.asarray(b.radius)[..., None]
    np.testing.assert_allclose(spin_impulse[:, 0], spin_impulse[:, 1], rtol=1e-12, atol=0)
    time, overlap, f_n, f_t = (np.asarray(x) for x in oblique_runs.history)
    lever = _normal_cross_tangential(f_t)
    dt = np.asarray(oblique_runs.dt)
    np.testing.assert_allclose(spin_impulse[:, 0, 1], dt * lever.sum(-1), rtol=1e-12)
    assert np.all(np.abs(spin_impulse[:, :, 1]) > 0)
    np.testing.assert_array_equal(spin_impulse[:, :, [0, 2]], 0.0)


def _normal_cross_tangential(f_t):
    """(n̂ × f_t)·ŷ per step: the motion stays in the x–z plane and f_t ⟂ n̂, so n̂ × f_t =
    ±|f_t| ŷ, with n̂ ≈ −ẑ (target below) giving the sign −sign(f_t·x̂)."""
    return -np.sign(f_t[..., 0]) * np.linalg.norm(f_t, axis=-1)


def test_angular_momentum_balance(oblique_runs):
    """About a fixed point the contact exerts Σ x×F + T = (x₁ − x₂)×F + (r₁ + r₂) n̂×f_t =
    δ n̂ × f_t, since x₂ − x₁ = (r₁ + r₂ − δ) n̂ and the torque lever arms are r_i (§5), not
    r_i − δ/2. So L changes by Δt Σ δ n̂ × f_t over the steps (exactly, for Verlet), which is
    not zero, and a lever arm r_i − δ/2 would conserve L instead."""
    b = oblique_runs.final
    mass, radius = np.asarray(b.mass), np.asarray(b.radius)
    x, v, w = np.asarray(b.position), np.asarray(b.velocity), np.asarray(b.spin)
    final = np.sum(mass[..., None] * np.cross(x, v) + np.asarray(inertia(b))[..., None] * w, axis=1)
    # start: 1 at `lead` steps of approach above touching 2, zero total momentum:
    # L = m*(x₁ − x₂)×v_rel
    time, overlap, f_n, f_t = (np.asarray(x) for x in oblique_runs.history)
    dt = np.asarray(oblique_runs.dt)
    np.testing.assert_allclose(time[:, 0], dt)
    contact = radius[:, 0] + radius[:, 1]
    m_eff = mass[:, 0] * mass[:, 1] / mass.sum(1)
    lead = collision.DEFAULT_LEAD * SPEED * dt
    initial_y = m_eff * (contact + lead) * SPEED * np.tan(np.asarray(ANGLES))
    # the first free drift takes it (1 − lead) steps into the contact
    drifted = np.hypot(contact + lead - SPEED * dt, SPEED * np.tan(np.asarray(ANGLES)) * dt)
    np.testing.assert_allclose(overlap[:, 0], contact - drifted, rtol=1e-6)
    predicted = dt * np.sum(np.where(overlap > 0, overlap, 0.0) * _normal_cross_tangential(f_t), -1)
    change = final[:, 1] - initial_y
    # measured 2e-9 of the change, 6e-14 of L itself: the rounding of initial_y
    np.testing.assert_allclose(change, predicted, rtol=1e-8, atol=1e-12 * np.abs(initial_y).max())
    assert np.all(np.abs(predicted) > 1e-5 * np.abs(initial_y))  # 3.5e-5, 5e-4: far above rounding
    assert np.all(np.abs(final[:, [0, 2]]) <= 1e-12 * np.abs(initial_y)[:, None])


def test_vmap_over_material_equals_loop():
    """vmap over youngs_modulus gives what separate calls give, every output of the run."""
    moduli = np.array([3.3e6, 3.1e7, 2.9e8])
    batched = jax.vmap(lambda e: _oblique_history(TABLE1.replace(youngs_modulus=e)))(moduli)
    for k, e in enumerate(moduli):
        single = _oblique_history(TABLE1.replace(youngs_modulus=float(e)))
        for a, b in zip(jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(batched)):
            a, b = np.asarray(a), np.asarray(b)[k]
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.abs(a).max())


# --- sticking velocity v_c (§4, §10) -----------------------------------------------------------

VC_STEPS = (25, 50, 100, 200)
VC_D1, VC_D2 = 56e-6, 64e-6
# rows: Table 1; E × 8; Δγ × 10; ρ × 4; both diameters × 1.2
VC_E = np.array([1, 8, 1, 1, 1]) * 3.162e7
VC_DGAMMA = np.array([1, 1, 10, 1, 1]) * 5e-5
VC_RHO = np.array([1, 1, 1, 4, 1]) * 2200.0
VC_SIZE = np.array([1, 1, 1, 1, 1.2])
VC_PREDICTED = np.array([1, 8 ** (-1 / 3), 10 ** (5 / 6), 4 ** (-1 / 2), 1.2 ** (-5 / 6)])


def _critical(model, steps):
    return jax.jit(jax.vmap(lambda e, g, rho, s: collision.critical_velocity(
        Material(youngs_modulus=e, work_of_adhesion=g, density=rho), s * VC_D1, s * VC_D2,
        model=model, steps_per_period=steps)))


@pytest.fixture(scope="module")
def critical():
    """critical_velocity of the five materials/sizes at each N_c, one compiled batch per N_c."""
    return {n: _critical(ContactModel(), n)(VC_E, VC_DGAMMA, VC_RHO, VC_SIZE) for n in VC_STEPS}


def _dimensionless_critical_velocity(alpha):
    """V_c of x'' = −x^{3/2} − α x^{1/4} x' + 1 (in contact; no force once x < 0), x(0) = 0,
    x'(0) = V (see test_critical_velocity_scaling), by bisection on DOP853 solutions. The energy
    ½x'² + (2/5)x^{5/2} − x only falls (damping), and is 0 − U(0) = 0 at exit, so a run
    separates if it returns to x = 0 before its energy drops below 0, and sticks otherwise."""
    def separates(v):
        def rhs(_, y):
            x = max(y[0], 0.0)
            return [y[1], -x**1.5 - alpha * x**0.25 * y[1] + 1.0]

        def exit_(_, y):
            return y[0]

        def bound(_, y):
            x = max(y[0], 0.0)
            return 0.5 * y[1] ** 2 + 0.4 * x**2.5 - x

        exit_.terminal, exit_.direction, bound.terminal, bound.direction = True, -1, True, -1
        sol = solve_ivp(rhs, (0, 1e3), [0.0, v], method="DOP853", rtol=1e-12, atol=1e-12,
                        events=[exit_, bound])
        assert sol.t_events[0].size + sol.t_events[1].size == 1
        return sol.t_events[0].size == 1

    lo, hi = 0.1, 10.0
    assert separates(hi) and not separates(lo)
    while hi - lo > 1e-10:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if separates(mid) else (mid, hi)
    return 0.5 * (lo + hi)


def test_critical_velocity_converges(critical):
    """Under Δt refinement v_c converges to the continuous problem's V_c(α) × velocity_scale
    (V_c by DOP853, independent of the library's integrator) at second order: the forces are
    swept over each kick window and the dashpot solved at the force time (§6), so the constant
    adhesion's switch inside a step no longer leaves a first-order error (before that: ratios
    ≈ 2, 1.6 % left at N_c = 200). V_c(α(0.85)) = 0.9452248, v_c = 0.2163 mm/s for the Table 1
    pair."""
    for r in critical.values():
        assert np.all(np.asarray(r.bracketed))
        assert np.all(np.asarray(r.upper / r.lower) < 1 + 1e-6)  # bisection resolution
    limit = _dimensionless_critical_velocity(float(TABLE1.damping_constant()))
    scale = np.asarray(jax.vmap(lambda e, g, rho, s: collision.velocity_scale(
        Material(youngs_modulus=e, work_of_adhesion=g, density=rho), s * VC_D1, s * VC_D2))(
        VC_E, VC_DGAMMA, VC_RHO, VC_SIZE))
    v = np.array([np.asarray(critical[n].velocity) for n in VC_STEPS]) / scale  # (N_c, rows)
    error = v / limit - 1.0
    ratio = error[:-1] / error[1:]
    assert np.all((ratio > 3.0) & (ratio < 5.5)), (error, ratio)
    assert np.all(np.abs(error[VC_STEPS.index(50)]) < 0.005), error
    richardson = (4 * v[-1] - v[-2]) / 3  # removes the second-order term
    np.testing.assert_allclose(richardson, limit, rtol=1e-4)  # measured 3.8e-5; raw 2e-4 at 200


def test_critical_velocity_scaling(critical):
    """v_c ∝ E*^{-1/3} Δγ^{5/6} r*^{2/3} m*^{-1/2} at every N_c (§4).

    Head-on, in contact: m* δ'' = −K_n δ^{3/2} − α √(m* K_n) δ^{1/4} δ' + F_a. With δ = L x,
    L = (F_a/K_n)^{2/3}, and t = τ s, τ = √(m*/K_n) L^{-1/4}, every term divides by K_n L^{3/2}
    = F_a: x'' = −x^{3/2} − α x^{1/4} x' + 1, x'(0) = V = v τ/L = v √(m*/K_n) (K_n/F_a)^{5/6}.
    So sticking depends on α and V only, and v_c = V_c(α) √(K_n/m*) (F_a/K_n)^{5/6}
    ∝ K_n^{-1/3} F_a^{5/6} m*^{-1/2}, with K_n ∝ E* √r*, F_a ∝ r* Δγ. The §7 timestep is
    T(δ_max)/N_c, δ_max from (2/5) K_n δ^{5/2} − F_a δ = ½ m* v², which in these units reads
    (2/5) x^{5/2} − x = V²/2 and T ∝ τ: the discrete map scales too, so the ratios hold at any
    N_c, to the bisection resolution (5.5e-7). Rows: E × 8 → 1/2; Δγ × 10 → 10^{5/6};
    ρ × 4 → 1/2; d × 1.2 → 1.2^{-5/6}."""
    for n in VC_STEPS:
        v = np.asarray(critical[n].velocity)
        np.testing.assert_allclose(v / v[0], VC_PREDICTED, rtol=2e-6)
    scale = np.asarray(jax.vmap(lambda e, g, rho, s: collision.velocity_scale(
        Material(youngs_modulus=e, work_of_adhesion=g, density=rho), s * VC_D1, s * VC_D2))(
        VC_E, VC_DGAMMA, VC_RHO, VC_SIZE))
    np.testing.assert_allclose(scale / scale[0], VC_PREDICTED, rtol=1e-13)


def test_dmt_sticks_more_than_constant(critical):
    """DMT adhesion attracts before contact and grows with overlap (Φ >= 1), so a DMT pair
    sticks at speeds where the constant model's separates: v_c(dmt) > v_c(constant) > 0
    (measured 0.78 vs 0.23 mm/s at N_c = 50)."""
    r = _critical(ContactModel(adhesion="dmt"), 50)(VC_E[:1], VC_DGAMMA[:1], VC_RHO[:1], VC_SIZE[:1])
    assert bool(r.bracketed[0])
    assert float(r.velocity[0]) > 1.5 * float(critical[50].velocity[0]) > 0


# --- gradients against finite differences of the same discrete map (§3–§5) -------------------

GRAD_SPEED = 1e-3  # m/s, ~4 v_c: adhesion changes the rebound by a few %
GRAD_ANGLES = (0.0, 0.4)  # head-on and oblique


def _grad_problem(model: ContactModel = ContactModel()):
    """rebound and tangential velocity as functions of relative changes of (α, E, Δγ), at fixed
    Δt and step count so that AD and FD see the same discrete map of `model`."""
    a0, e0, g0 = float(TABLE1.damping_constant()), TABLE1.youngs_modulus, TABLE1.work_of_adhesion
    c = materials.pair_constants(TABLE1, D1 / 2, D2 / 2)
    dt = float(timestep.collision_timestep(GRAD_SPEED, c, materials.pull_off_force(c)))

    def out(p, angle):
        mat = Material(alpha=a0 * p[0], youngs_modulus=e0 * p[1], work_of_adhesion=g0 * p[2])
        r = collision.oblique(mat, D1, D2, GRAD_SPEED, angle, model=model, dt=dt, n_steps=150)
        return jnp.stack([r.rebound, r.tangential])

    return out


@pytest.mark.parametrize("stick_slip", ["step", "located"])
def test_gradients_match_finite_differences(stick_slip):
    """d(rebound, tangential)/d(α, E, Δγ) by forward AD against central differences, head-on
    and oblique, with adhesion (Δγ = Table 1) and without (Δγ = 0, where the Δγ derivative is
    that of switching adhesion on), with either stick/slip treatment. h: FD truncation error ∝ h² was 5e-4 relative at h = 1e-3,
    and the map's rounding noise (~1e-12 relative) reaches 1e-5 at h = 1e-6; at h = 1e-4 and
    h/2 the differences agree with each other and with AD to < 3e-7 of the largest derivative
    of each output, so both are compared at 2e-6. One compiled program: jvp, whose primal part
    also gives the FD values."""
    out = _grad_problem(ContactModel(stick_slip=stick_slip))
    base = np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 0.0]])
    h = np.array([1e-4, 5e-5])
    steps = np.concatenate([np.eye(3) * hk for hk in h])  # (6, 3): (h, axis)
    # per (base, angle): 3 tangents at the base point, then primal values at base ± steps
    points = np.concatenate([np.repeat(base[:, None], 3, 1), base[:, None] + steps, base[:, None] - steps], 1)
    tangents = np.concatenate([np.broadcast_to(np.eye(3), (2, 3, 3)), np.zeros((2, 12, 3))], 1)
    grid = lambda x: np.broadcast_to(x[:, None], (2, len(GRAD_ANGLES)) + x.shape[1:])
    angles = np.broadcast_to(np.array(GRAD_ANGLES)[None, :, None], (2, len(GRAD_ANGLES), 15))
    jvp = jax.jit(jax.vmap(lambda p, t, a: jax.jvp(lambda q: out(q, a), (p,), (t,))))
    value, deriv = jvp(grid(points).reshape(-1, 3), grid(tangents).reshape(-1, 3), angles.reshape(-1))
    value, deriv = (np.asarray(x).reshape(2, len(GRAD_ANGLES), 15, 2) for x in (value, deriv))
    jac = np.moveaxis(deriv[:, :, :3], -1, -2)  # (base, angle, output, axis)
    fd = (value[:, :, 3:9] - value[:, :, 9:]) / (2 * np.repeat(h, 3)[:, None])
    fd = np.moveaxis(fd.reshape(2, len(GRAD_ANGLES), 2, 3, 2), -1, -2)  # (base, angle, h, output, axis)
    scale = np.abs(jac).max(axis=-1, keepdims=True) + 1e-300  # per output
    assert np.all(np.abs(fd[:, :, 0] - fd[:, :, 1]) <= 2e-6 * scale)
    assert np.all(np.abs(fd[:, :, 0] - jac) <= 2e-6 * scale)
    assert np.all(np.isfinite(jac))
    assert np.all(np.abs(jac[:, :, 0]) > 0)  # the rebound depends on every parameter
    assert np.all(jac[:, 0, 1] == 0)  # head-on: no tangential velocity at all


# --- contact events inside a step (§6) ---------------------------------------------------------

def test_mixed_precision_collisions_match_float64():
    """precision="mixed" (§6, the law in float32 after float64 geometry) at the default N_c:
    restitution without adhesion and adhesive rebounds (1.2 and 2 v_c) agree with float64 to
    float32 rounding accumulated over the contact, far below the N_c = 50 discretisation error
    (6e-5 in restitution, docs/facts.md)."""
    speeds = jnp.array([1e-3, 1e-2, 0.1, 1.0])
    adhesive_speeds = jnp.array([1.2, 2.0]) * 0.2163e-3  # × v_c of the Table 1 pair

    def rebounds(model, v, adhesion):
        model = dataclasses.replace(model, adhesion=adhesion)
        return jax.jit(jax.vmap(lambda s: collision.head_on(TABLE1, 60e-6, 60e-6, s,
                                                            model=model).rebound))(v)

    for v, adhesion in ((speeds, "none"), (adhesive_speeds, "constant")):
        exact = rebounds(ContactModel(), v, adhesion)
        mixed = rebounds(ContactModel(precision="mixed"), v, adhesion)
        error = np.max(np.abs(np.asarray(mixed / exact - 1.0)))
        assert 1e-10 < error < 1e-6, (adhesion, error)  # measured: 5e-8 and 6e-8


def test_rebound_is_smooth_in_the_phase_of_contact_start():
    """Where inside a step the contact starts (`lead`, in steps) must not matter, and AD must
    see what finite differences see as the start moves across step boundaries. Adhesive
    head-on at 2 v_c, N_c = 50: the swept law's rebound varies by 0.094 % over the phases and
    AD matches central differences to 1.3e-4; the point law (`swept=False`) varies by 7.8 %
    and jumps where a step boundary passes (there FD −3.7e-2 m/s per step against AD 3.4e-5)."""
    leads = np.linspace(0.55, 1.45, 7)
    h = 1e-4

    def rebound(swept):
        model = ContactModel(swept=swept)
        return jax.jit(jax.vmap(jax.value_and_grad(lambda k: collision.head_on(
            TABLE1, 60e-6, 60e-6, 2 * 2.1635e-4, steps_per_period=50, lead=k,
            model=model).rebound)))

    swept = rebound(True)
    value, ad = (np.asarray(x) for x in swept(leads))
    upper, _ = swept(leads + h)
    lower, _ = swept(leads - h)
    fd = (np.asarray(upper) - np.asarray(lower)) / (2 * h)
    assert np.ptp(value) < 2e-3 * value.mean()
    np.testing.assert_allclose(ad, fd, rtol=0, atol=1e-3 * np.abs(fd).max())
    point, _ = rebound(False)(leads)
    assert np.ptp(np.asarray(point)) > 3e-2 * np.mean(point)


# --- walls of their own material (§2) ------------------------------------------------------------

def test_a_wall_material_sets_the_sphere_wall_contact():
    """The wall's e, μ and Δγ are those of the sphere–wall contact: a Table 1 sphere against a
    wall of softer damping, lower friction and no adhesion collides exactly as a sphere of that
    wall's material against a wall of its own; with Δγ = 0 on the wall only, a sphere below the
    critical velocity bounces off (and sticks to a wall of Table 1)."""
    wall = dataclasses.replace(TABLE1, work_of_adhesion=0.0, restitution=0.6, friction=0.1)
    speed, angle = jnp.array([0.05, 1e-4]), jnp.array([0.5, 0.0])
    mixed = collision.oblique(TABLE1, 60e-6, None, speed, angle, wall_material=wall)
    alone = collision.oblique(wall, 60e-6, None, speed, angle)
    for name in ("rebound", "tangential", "tangential_contact", "contact_time", "max_overlap"):
        np.testing.assert_array_equal(getattr(mixed, name), getattr(alone, name), err_msg=name)
    slow = collision.head_on(TABLE1, 60e-6, None, 1e-4)  # v_c ≈ 0.2 mm/s at E = 3.16e7 Pa
    assert bool(slow.stuck) and not bool(mixed.stuck[1])
    assert float(mixed.rebound[1]) / 1e-4 == pytest.approx(0.6, rel=1e-3)  # the wall's e


# --- the tangential law against its documented algorithm (§5) -----------------------------------

def _documented_wall_impact(theta):
    """e_t of a Table 1 sphere (60 µm) hitting a wall at 0.1 m/s normal speed, `theta` from the
    normal, by the continuous-time solution of docs/model.md §5 written apart from jaxbed
    (`benchmarks.tangential_reference`)."""
    return tangential_reference.event_located_wall_impact(TABLE1, 30e-6, theta)[0]


@pytest.mark.parametrize("degrees", [17, 45])
def test_oblique_wall_impacts_converge_to_the_documented_tangential_model(degrees):
    """Near the stick–slip threshold (17°: stick, then slip) and sliding (45°)."""
    theta = np.radians(degrees)
    got = collision.oblique(TABLE1, 60e-6, None, 0.1, theta, model=NO_ADHESION,
                            steps_per_period=800)
    e_t = float(got.tangential) / (0.1 * np.tan(theta))
    assert e_t == pytest.approx(_documented_wall_impact(theta), rel=3e-3)


@pytest.mark.parametrize("degrees", [10, 15, 17])
@pytest.mark.parametrize("steps_per_period, tolerance", [(50, 2e-2), (200, 1e-2)])
def test_sticking_oblique_impacts_are_accurate_at_the_beds_resolution(degrees, steps_per_period,
                                                                       tolerance):
    """At N_c = 50 (the bed's) and 200 the stick-then-slip impacts keep e_t within 2 % and 1 % of
    the documented model at every contact phase: the spring grows over the part of the drift in
    contact, not of the kick window, which runs half a step ahead (doubling the spring at a
    contact's first step made these contacts slip at once: +8 % at 15°, +6 % at 17°, at N_c = 50
    and 200). What remains is first order: the stick–slip switches inside a step."""
    theta = np.radians(degrees)
    got = collision.oblique(TABLE1, 60e-6, None, 0.1, theta, model=NO_ADHESION,
                            steps_per_period=steps_per_period,
                            lead=0.5 + np.linspace(0, 1, 4, endpoint=False))
    e_t = np.asarray(got.tangential) / (0.1 * np.tan(theta))
    np.testing.assert_allclose(e_t, _documented_wall_impact(theta), rtol=tolerance)


@pytest.mark.parametrize("degrees", [1, 10, 18, 25, 45])
def test_the_two_references_of_the_tangential_model_agree(degrees):
    """The event-located continuous-time solution (scipy) and the fixed-step run at t_c/80000,
    two independent solutions of docs/model.md §5, give the same e_t and spin: near-normal (1°,
    where the force meets the limit as f_n falls to zero), stick then slip (10°), slip, stick,
    slip (18°), resets accumulating as sliding stops (25°) and sliding (45°)."""
    theta = np.radians(degrees)
    located = tangential_reference.event_located_wall_impact(TABLE1, 30e-6, theta)
    stepped = tangential_reference.wall_impact(TABLE1, 30e-6, theta, 80000)
    np.testing.assert_allclose(located, stepped, rtol=5e-4)


def test_oblique_impacts_converge_to_the_event_located_reference():
    """jaxbed's e_t and |ω| at N_c = 50, 200 and 800 against the continuous-time solution, the
    worst of four contact phases: at the unique angles they converge (the order from N_c = 200
    to 800 is printed) and are within 0.1 % (e_t) and 0.5 % (|ω|) at N_c = 800. At 1° they are not (about +11 % at
    every N_c): the force meets the Coulomb limit within the last 0.2 % of the contact, an event
    the fixed step does not locate, and this test fails when that is fixed."""
    lead = 0.5 + np.linspace(0, 1, 4, endpoint=False)
    errors = {}
    for degrees in (1, 10, 17, 45):
        theta = np.radians(degrees)
        v_in = 0.1 * np.tan(theta)
        truth = np.array(tangential_reference.event_located_wall_impact(TABLE1, 30e-6, theta))
        for n_c in (50, 200, 800):
            out = collision.oblique(TABLE1, 60e-6, None, 0.1, theta, model=NO_ADHESION,
                                    steps_per_period=n_c, lead=lead)
            got = np.stack([np.asarray(out.tangential) / v_in,
                            np.linalg.norm(np.asarray(out.final.spin)[:, 0], axis=-1) * 30e-6
                            / v_in], axis=-1)
            errors[degrees, n_c] = np.max(np.abs(got / truth - 1), axis=0)
        order = np.log(errors[degrees, 200] / errors[degrees, 800]) / np.log(4)
        print(f"{degrees:>2}°: |error| of (e_t, |ω|) at N_c = 50, 200, 800: "
              + ", ".join(f"({e[0]:.2e}, {e[1]:.2e})" for e in
                          (errors[degrees, n] for n in (50, 200, 800)))
              + f"; order 200→800: ({order[0]:.2f}, {order[1]:.2f})")
    for degrees in (10, 17, 45):
        assert np.all(errors[degrees, 800] < errors[degrees, 50]), degrees
        assert np.all(errors[degrees, 800] < [1e-3, 5e-3]), (degrees, errors[degrees, 800])
    assert errors[1, 800][0] > 0.05  # the known end-of-contact event: see the docstring


# --- stick/slip events located inside the step (§6 'Contact events inside a step', item 3) -----

LOCATED = ContactModel(adhesion="none", stick_slip="located")
STIFF = TABLE1.replace(youngs_modulus=1e4 * TABLE1.youngs_modulus)  # a pair whose line of
# centres barely turns in the contact, as the reference's reduced sphere on a wall (see
# benchmarks/oblique_accuracy.py)


def _oblique_errors(model, material, target, degrees, steps):
    """|relative error| of (e_t, |ω| r/v_t,in) against the event-located reference, the worst of
    four contact phases, per N_c in `steps`."""
    theta = np.radians(degrees)
    v_in = 0.1 * np.tan(theta)
    truth = np.array(tangential_reference.event_located_wall_impact(material, 30e-6, theta,
                                                                    pair=target == "pair"))
    errors = []
    for n_c in steps:
        out = collision.oblique(material, 60e-6, None if target == "wall" else 60e-6, 0.1,
                                theta, model=model, steps_per_period=n_c,
                                lead=0.5 + np.linspace(0, 1, 4, endpoint=False))
        got = np.stack([np.asarray(out.tangential) / v_in,
                        np.linalg.norm(np.asarray(out.final.spin)[:, 0], axis=-1) * 30e-6 / v_in],
                       axis=-1)
        errors.append(np.max(np.abs(got / truth - 1), axis=0))
    return np.array(errors)


@pytest.mark.parametrize("target, material", [("wall", TABLE1), ("pair", STIFF)])
def test_located_stick_slip_converges_to_the_event_located_reference(target, material):
    """With the stick/slip events located (`ContactModel.stick_slip = "located"`), e_t and |ω|
    at N_c = 50, 200 and 800 against the continuous-time solution: stick with resets near the
    end, then slip (10°), slip, stick, slip (18°, 45°). At the bed's N_c = 50 e_t is within
    0.5 % and |ω| within 2 % (the step law's: 1.3 % and 7 % at 10°), within 0.1 % and 0.3 % at
    N_c = 800 (0.04 % and 0.21 % at 10°, where the error changes sign between N_c = 200 and
    800); the orders from 200 to 800 are printed."""
    steps = (50, 200, 800)
    for degrees in (10, 18, 45):
        errors = _oblique_errors(LOCATED, material, target, degrees, steps)
        order = np.log(errors[1] / errors[2]) / np.log(4)
        print(f"{target} {degrees:>2}°: |error| of (e_t, |ω|) at N_c = 50, 200, 800: "
              + ", ".join(f"({e[0]:.2e}, {e[1]:.2e})" for e in errors)
              + f"; order 200→800: ({order[0]:.2f}, {order[1]:.2f})")
        assert np.all(errors[0] < [5e-3, 2e-2]), (degrees, errors[0])
        assert np.all(errors[2] < [1e-3, 3e-3]), (degrees, errors[2])
        assert np.all(errors[2] < errors[0]), degrees


def test_located_stick_slip_beats_the_step_law_where_a_contact_ends_slipping():
    """Near-normal impacts end with the force at a Coulomb limit that falls to zero (5°:
    stick, then slip in the last 10 % of the contact): the step law keeps its 2.4 % (e_t) and
    12 % (|ω|) at every N_c; the located events converge (0.5 % and 3 % at N_c = 50, 0.1 %
    and 0.7 % at N_c = 200)."""
    step = _oblique_errors(NO_ADHESION, TABLE1, "wall", 5, (200,))[0]
    located = _oblique_errors(LOCATED, TABLE1, "wall", 5, (50, 200))
    print(f"5°: step law at N_c = 200 {step}; located at N_c = 50, 200 {located}")
    assert np.all(step > [1e-2, 5e-2])
    assert np.all(located[0] < [1e-2, 4e-2]) and np.all(located[1] < [2e-3, 1e-2])


def test_the_stick_slip_switch_is_static_and_checked():
    """The default is the step law's Coulomb test, bit for bit what it was; an unknown
    treatment, or located events with JKR (its contact radius is not rebuilt from δ), are
    refused with one line."""
    assert ContactModel().stick_slip == "step"
    with pytest.raises(ValueError, match="stick_slip='exact': choose one of"):
        ContactModel(stick_slip="exact")
    with pytest.raises(ValueError, match="needs an elastic normal law"):
        ContactModel(adhesion="jkr", stick_slip="located")
