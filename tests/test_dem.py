"""The particle phase against independent truths: brute-force forces and Newton's third law,
momentum conservation, the Hertz static overlap, energy conservation without damping, and the
stress cases (docs/model.md §2–§7).

Two scenes, each compiled once: CLUSTER (x-periodic, no walls, no gravity, full contact model)
and FLOOR (walls, gravity, frictionless, no adhesion).
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import dem, materials, particles, timestep
from jaxbed.driver import run
from jaxbed.guard import DomainError, NonFiniteError, StabilityError
from jaxbed.model import make_state
from jaxbed.contact import ContactHistory, ContactModel, make_contact_force, pair_geometry

MATERIAL = materials.Material()
ELASTIC = MATERIAL.replace(restitution=1.0)  # α = 0
CLUSTER = dem.DEMConfig(box=(0.36e-3, 0.8e-3, 0.8e-3), walls=False, gravity=0.0)
FLOOR = dem.DEMConfig(box=(0.36e-3, 0.72e-3, 0.72e-3), model=ContactModel(adhesion="none",
                                                                         friction=False))
N_CLUSTER = 96
N_FLOOR = 30


def _radii(n, seed):
    return 0.5 * particles.truncated_gaussian_diameters(jax.random.PRNGKey(seed), n)


R_CLUSTER = _radii(N_CLUSTER, 1)
R_FLOOR = _radii(N_FLOOR, 2)


def _cluster_positions(spacing=0.985):
    """A compressed simple-cubic block (6 × 4 × 4) in the middle of the box: many overlaps,
    some across the periodic x face (6 sites of 60 µm over Lx)."""
    a = CLUSTER.box[0] / 6
    ix, iy, iz = np.meshgrid(np.arange(6), np.arange(4), np.arange(4), indexing="ij")
    grid = np.stack([ix, iy, iz], -1).reshape(-1, 3).astype(float)
    d = spacing * 2 * float(np.mean(R_CLUSTER))
    centre = np.array([0.5 * a, 0.5 * CLUSTER.box[1] - 1.5 * d, 0.5 * CLUSTER.box[2] - 1.5 * d])
    rng = np.random.default_rng(0)
    return jnp.asarray(centre + grid * np.array([a, d, d]) + rng.normal(0, 0.3e-6, grid.shape))


@pytest.fixture(scope="module")
def cluster():
    rng = np.random.default_rng(1)
    velocity = rng.normal(0, 0.05, (N_CLUSTER, 3))
    spin = rng.normal(0, 500.0, (N_CLUSTER, 3))
    return make_state(CLUSTER, MATERIAL, _cluster_positions(), R_CLUSTER, velocity, spin)


def _floor_positions(height=0.0):
    """Spheres on a 3 × 10 grid in x–y, far apart, their bottoms `height` above the floor."""
    ix, iy = np.meshgrid(np.arange(3), np.arange(10), indexing="ij")
    x = (ix.reshape(-1) + 0.5) * FLOOR.box[0] / 3
    y = (iy.reshape(-1) + 0.5) * FLOOR.box[1] / 10
    r = np.asarray(R_FLOOR)
    return jnp.asarray(np.stack([x, y, r + height], -1))


def _brute_force(state):
    """Forces from all N²/2 pairs with the contact function itself (zero springs, Δt = 0)."""
    b = state.bodies
    n = b.position.shape[0]
    i, j = np.tril_indices(n, -1)
    sep = b.position[j] - b.position[i]
    wraps = jnp.round(sep[:, 0] / CLUSTER.box[0])
    sep = sep.at[:, 0].add(-CLUSTER.box[0] * wraps)
    g = pair_geometry(sep, b.velocity[i], b.velocity[j], b.spin[i], b.spin[j], b.radius[i],
                      b.radius[j])
    c = materials.pair_constants(MATERIAL, b.radius[i], b.radius[j])
    f = make_contact_force(CLUSTER.model)(c, g, ContactHistory.zeros(i.shape), 0.0)
    force = np.zeros((n, 3))
    np.add.at(force, i, np.asarray(f.force))
    np.add.at(force, j, -np.asarray(f.force))
    touching = np.asarray(g.overlap) > 0
    return force, int(np.sum(touching)), int(np.sum(touching & (np.asarray(wraps) != 0)))


def _momentum(state):
    b = state.bodies
    return np.sum(np.asarray(b.mass)[:, None] * np.asarray(b.velocity), 0)


def test_forces_match_brute_force_and_obey_newtons_third_law(cluster):
    model, state = cluster
    cluster = state.particles
    force, touching, across = _brute_force(cluster)
    assert touching > N_CLUSTER and across >= 8  # dense, and touching across x = 0
    scale = np.max(np.abs(force))
    np.testing.assert_allclose(cluster.bodies.force, force, rtol=0, atol=1e-12 * scale)
    assert np.all(np.abs(np.sum(np.asarray(cluster.bodies.force), 0)) < 1e-13 * scale * N_CLUSTER)
    m = jax.device_get(model.engine.measure(cluster, model.materials))
    assert int(m["contacts"]) == touching
    assert float(m["mean_coordination"]) == pytest.approx(2 * touching / N_CLUSTER)


def test_momentum_is_conserved_with_friction_adhesion_and_the_periodic_face(cluster):
    out = run(*cluster, n_steps=400, chunk_steps=200, progress=False).state.particles
    cluster = cluster[1].particles
    p0, p1 = _momentum(cluster), _momentum(out)
    speed = np.linalg.norm(np.asarray(out.bodies.velocity), axis=1)
    scale = np.sum(np.asarray(out.bodies.mass) * speed)
    assert np.all(np.abs(p1 - p0) < 1e-12 * scale)
    assert np.any(np.abs(np.asarray(out.pair_history.spring)) > 0)  # springs were active
    assert not np.allclose(out.bodies.velocity, cluster.bodies.velocity)  # things happened


def test_located_stick_slip_runs_on_the_slots_and_keeps_momentum():
    """`ContactModel(stick_slip="located")` in the bed: through the neighbour slots and their
    rebuilds (the step's start rebuilt from the carried history, §6 item 3) the cluster keeps
    its momentum, its springs and finite velocities."""
    config = dataclasses.replace(CLUSTER, model=ContactModel(stick_slip="located"))
    rng = np.random.default_rng(1)
    start = make_state(config, MATERIAL, _cluster_positions(), R_CLUSTER,
                       rng.normal(0, 0.05, (N_CLUSTER, 3)), rng.normal(0, 500.0, (N_CLUSTER, 3)))
    out = run(*start, n_steps=400, chunk_steps=200, progress=False).state.particles
    p0, p1 = _momentum(start[1].particles), _momentum(out)
    speed = np.linalg.norm(np.asarray(out.bodies.velocity), axis=1)
    assert np.all(np.abs(p1 - p0) < 1e-12 * np.sum(np.asarray(out.bodies.mass) * speed))
    assert np.any(np.abs(np.asarray(out.pair_history.spring)) > 0)
    assert np.all(np.isfinite(np.asarray(out.bodies.spin)))


def test_mixed_precision_forces_match_float64_to_float32_rounding(cluster):
    """precision="mixed" (§6): δ and n̂ from float64 positions, the law in float32. The forces
    agree with float64's to float32 rounding of the largest, and Newton's third law holds to the
    rounding of the per-particle sums."""
    mixed = dataclasses.replace(CLUSTER, model=ContactModel(precision="mixed"))
    reference = cluster[1].particles.bodies
    b = cluster[1].particles.bodies
    _, state = make_state(mixed, MATERIAL, b.position, b.radius, b.velocity, b.spin)
    force, torque = state.particles.bodies.force, state.particles.bodies.torque
    assert force.dtype == jnp.float64  # the state stays float64
    scale, torque_scale = np.max(np.abs(reference.force)), np.max(np.abs(reference.torque))
    error = np.max(np.abs(np.asarray(force - reference.force))) / scale
    assert 1e-9 < error < 1e-5, error  # float32's, not float64's, and no more
    assert np.max(np.abs(np.asarray(torque - reference.torque))) < 1e-5 * torque_scale
    assert np.all(np.abs(np.sum(np.asarray(force), 0)) < 1e-6 * scale * N_CLUSTER)


def _all_and_near_forces(state, batch=False):
    """make_forces on every slot and on the near slots only (small passes, so several run)."""
    b, nb = state.bodies, state.neighbors
    args = (state.pair_history, state.wall_history, MATERIAL, None, 1e-7)
    forces = [dem.make_forces(CLUSTER, near_only) for near_only in (False, True)]
    if batch:
        forces = [jax.vmap(f, in_axes=(0, 0, 0, 0, None, None, None)) for f in forces]
    return [jax.jit(f)(b, nb, *args) for f in forces]


def test_the_law_on_the_near_slots_only_gives_every_slot_s_forces_and_springs(cluster,
                                                                              monkeypatch):
    """`make_pair_sums(near_only=True)`: the slots outside `near_pairs` get the law's exact zero,
    so forces, torques, springs and limits are those of every slot, to the rounding of the sums'
    order — for a loosened cluster too (half its slots apart), for fast particles (the margin of
    the kick window), for both in one vmapped batch, and their jvp."""
    monkeypatch.setattr(dem, "NEAR_SLOT_BLOCK", 64)  # several passes of the loop
    monkeypatch.setattr(dem, "NEAR_SLOTS_FROM", 0)
    state = run(*cluster, n_steps=20, chunk_steps=20, progress=False).state.particles
    assert np.any(np.abs(np.asarray(state.pair_history.spring)) > 0)
    b, nb = state.bodies, state.neighbors
    loose = state._replace(bodies=b._replace(position=b.position.at[:, 1:].multiply(1.03)))
    fast = loose._replace(bodies=loose.bodies._replace(velocity=20.0 * b.velocity))
    for s in (state, loose, fast):
        near = np.asarray(dem.near_pairs(CLUSTER, s.bodies, nb, MATERIAL, 1e-7))
        valid = np.asarray(nb.j) < N_CLUSTER
        every, only_near = _all_and_near_forces(s)
        touching = np.asarray(dem.contacts(CLUSTER, s, MATERIAL).pair_overlap) > 0
        assert np.all(near[touching]) and 64 < near.sum() < valid.sum()  # skips slots, in passes
        _assert_same(every, only_near)
    states = jax.tree.map(lambda *x: jnp.stack(x), state, loose)
    _assert_same(*_all_and_near_forces(states, batch=True))
    tangent = jax.random.normal(jax.random.PRNGKey(0), b.position.shape) * 1e-9
    jvps = [jax.jit(lambda x, f=dem.make_forces(CLUSTER, near_only): jax.jvp(
        lambda y: f(b._replace(position=y), nb, state.pair_history, state.wall_history,
                    MATERIAL, None, 1e-7)[0], (x,), (tangent,)))(b.position)
            for near_only in (False, True)]  # forward mode goes through the loop
    _assert_same(*jvps)


def test_near_slots_reach_as_far_as_the_dmt_attraction(monkeypatch):
    """With the DMT model pairs attract across a gap (up to 50 ε₀ = 25 nm): a row of spheres at
    rest 10 nm apart (attracting) and 1 µm apart (within the slots' skin, beyond the reach)
    gets the same forces on its near slots as on every slot, and only the 10 nm gaps are near."""
    monkeypatch.setattr(dem, "NEAR_SLOTS_FROM", 0)
    config = dataclasses.replace(CLUSTER, model=ContactModel(adhesion="dmt"))
    r, gaps = 30e-6, np.array([10e-9, 1e-6] * 3 + [10e-9])
    y = 0.1e-3 + r + np.concatenate([[0.0], np.cumsum(2 * r + gaps)])
    position = np.stack([np.full_like(y, 0.18e-3), y, np.full_like(y, 0.4e-3)], -1)
    _, state = make_state(config, MATERIAL, position, np.full(y.shape, r))
    p = state.particles
    near = np.asarray(dem.near_pairs(config, p.bodies, p.neighbors, MATERIAL, 1e-7))
    gap = dem.contacts(config, p, MATERIAL).pair_overlap
    valid = np.asarray(p.neighbors.j) < y.size
    assert valid.sum() == gaps.size and near.sum() == 4  # the 10 nm gaps only
    assert np.all(np.asarray(gap)[near] > -20e-9)
    every, only_near = (jax.jit(dem.make_forces(config, near_only))(
        p.bodies, p.neighbors, p.pair_history, p.wall_history, MATERIAL, None, 1e-7)
        for near_only in (False, True))
    assert float(np.max(np.abs(np.asarray(every[0])))) > 0  # they attract
    _assert_same(every, only_near)


def _assert_same(tree, other):
    for a, c in zip(jax.tree.leaves(tree), jax.tree.leaves(other)):
        if a.size:
            scale = float(np.max(np.abs(np.asarray(a))))
            np.testing.assert_allclose(c, a, rtol=0, atol=1e-14 * scale)


@pytest.mark.parametrize("law", ["hertz", "linear"])
def test_static_overlap_on_the_floor(law):
    """Spheres released touching the floor settle where the spring carries their weight, each
    with its own radius (§3; the dashpot at rest is zero): δ = (m g / K_n)^{2/3} for Hertz,
    m g / k_n for the linear law."""
    config = dataclasses.replace(FLOOR, model=dataclasses.replace(FLOOR.model, normal=law))
    material = MATERIAL.replace(stiffness=50.0)
    bed = make_state(config, material, _floor_positions(), R_FLOOR)
    out = run(*bed, t_end=3e-3, dt=5e-7, chunk_steps=1000, progress=False).state.particles
    r = np.asarray(R_FLOOR)
    c = materials.wall_constants(material, R_FLOOR, law=config.model.normal_law)
    weight = np.asarray(out.bodies.mass) * FLOOR.gravity / np.asarray(c.k_n)
    expected = weight ** (2.0 / 3.0) if law == "hertz" else weight
    overlap = r - np.asarray(out.bodies.position[:, 2])
    np.testing.assert_allclose(overlap, expected, rtol=2e-3)
    assert np.max(np.abs(np.asarray(out.bodies.velocity))) < 1e-7


BOXED = dataclasses.replace(FLOOR, gravity=0.0, periodic=(False, False, False))


def test_a_box_walled_on_every_face_keeps_its_spheres_and_their_energy():
    """Elastic, frictionless spheres thrown around a box with walls on all six faces (§1, §2):
    the energy is kept, no sphere leaves or wraps, and the x walls reverse x momentum that the
    periodic box would keep."""
    key = jax.random.PRNGKey(3)
    position = particles.lattice_packing(key, R_FLOOR, BOXED.box, gap=0.3)
    velocity = jax.random.normal(key, (N_FLOOR, 3)) * 0.2
    model, state = make_state(BOXED, ELASTIC, position, R_FLOOR, velocity)
    energy = jax.jit(lambda s: dem.energy(BOXED, s, ELASTIC))
    result = run(model, state, n_steps=6000, chunk_steps=2000, progress=False)
    start, end = state.particles, result.state.particles
    e0, e1 = jax.device_get(energy(start)), jax.device_get(energy(end))
    assert abs(sum(e1.values()) - sum(e0.values())) < 1e-4 * e0["kinetic"]
    x = np.asarray(end.bodies.position[:, 0])
    r = np.asarray(R_FLOOR)
    assert np.all(x > 0.5 * r) and np.all(x < BOXED.box[0] - 0.5 * r)
    p0, p1 = _momentum(start), _momentum(end)
    scale = np.sum(np.asarray(start.bodies.mass)
                   * np.linalg.norm(np.asarray(start.bodies.velocity), axis=1))
    assert abs(p1[0] - p0[0]) > 1e-3 * scale


def test_a_sphere_thrown_at_an_x_wall_rebounds_at_e():
    """Head-on into the wall x = Lx of a box walled in x: rebound e·v (§3), as on the floor."""
    k = 21  # in the grid's last column: nothing between it and the wall
    position = _floor_positions(height=20e-6).at[k, 0].set(BOXED.box[0] - R_FLOOR[k] - 2e-6)
    velocity = jnp.zeros((N_FLOOR, 3)).at[k, 0].set(1.0)
    model, state = make_state(BOXED, MATERIAL, position, R_FLOOR, velocity)
    out = run(model, state, t_end=30e-6, chunk_steps=200, progress=False).state.particles
    assert float(out.bodies.velocity[k, 0]) == pytest.approx(-0.85, rel=2e-3)


def test_the_linear_law_at_too_coarse_a_fixed_dt_is_an_error():
    """The guard measures the linear law's own stiffness k_n/m* (§7): spheres resting on the
    floor at Δt = T/5 of their wall contact stop the run (≥ 10 steps per period)."""
    config = dataclasses.replace(FLOOR, model=dataclasses.replace(FLOOR.model, normal="linear"))
    material = MATERIAL.replace(stiffness=50.0)
    c = materials.wall_constants(material, R_FLOOR, law=config.model.normal_law)
    period = float(np.min(2 * np.pi * np.sqrt(np.asarray(c.m_eff) / np.asarray(c.k_n))))
    bed = make_state(config, material, _floor_positions(), R_FLOOR)
    with pytest.raises(StabilityError, match="stability limit"):
        run(*bed, n_steps=200, dt=period / 5, chunk_steps=200, progress=False)


@pytest.fixture(scope="module")
def bouncing():
    """Loose spheres thrown around the FLOOR box, elastic (e = 1), frictionless."""
    key = jax.random.PRNGKey(3)
    position = particles.lattice_packing(key, R_FLOOR, FLOOR.box, gap=0.3)
    velocity = jax.random.normal(key, (N_FLOOR, 3)) * 0.2
    return make_state(FLOOR, ELASTIC, position, R_FLOOR, velocity)


_energy = jax.jit(lambda s: dem.energy(FLOOR, s, ELASTIC))


def test_energy_is_conserved_without_damping(bouncing):
    """…and, the walls being frictionless here, the momentum along the periodic x axis."""
    result = run(*bouncing, n_steps=6000, chunk_steps=2000, progress=False)
    bouncing, end = bouncing[1].particles, result.state.particles
    e0, e1 = jax.device_get(_energy(bouncing)), jax.device_get(_energy(end))
    print("relative energy change", (sum(e1.values()) - sum(e0.values())) / e0["kinetic"])
    p0, p1 = _momentum(bouncing), _momentum(end)
    scale = np.sum(np.asarray(bouncing.bodies.mass)
                   * np.linalg.norm(np.asarray(bouncing.bodies.velocity), axis=1))
    assert abs(p1[0] - p0[0]) < 1e-12 * scale and abs(p1[2] - p0[2]) > 1e-3 * scale
    total0, total1 = sum(e0.values()), sum(e1.values())
    assert result.series["contacts"].max() + result.series["wall_contacts"].max() > 0
    assert abs(total1 - total0) < 1e-4 * e0["kinetic"]


def test_ten_metres_per_second_into_the_floor_rebounds_at_e():
    """A 10 m/s head-on wall impact under the adaptive Δt: rebound speed e·v (§3). Released
    5 µm above the floor, within the skin: the lists are those of the Hertz test, and so is
    the compiled engine."""
    position = _floor_positions().at[4, 2].add(5e-6)
    velocity = jnp.zeros((N_FLOOR, 3)).at[4, 2].set(-10.0)
    model, state = make_state(FLOOR, MATERIAL, position, R_FLOOR, velocity)
    assert float(state.particles.dt) <= float(timestep.collision_timestep(
        20.0, materials.wall_constants(MATERIAL, jnp.min(R_FLOOR)))) * 1.0001
    out = run(model, state, t_end=12e-6, chunk_steps=200, progress=False).state.particles
    assert float(out.bodies.velocity[4, 2]) == pytest.approx(0.85 * 10.0, rel=2e-3)


def test_an_impact_the_rule_did_not_foresee_reruns_the_chunk_with_a_smaller_dt():
    """A sphere dropped 0.5 mm within one long chunk whose Δt was set for 0.1 mm/s impacts: the
    driver sees the under-resolved contact, reruns the chunk with Δt from it, and the bounce is
    right: v = e √(2 g h) − g (t − t_hit) after it (§3, §7)."""
    config = dataclasses.replace(FLOOR, impact_speed=1e-4)
    h = 5e-4
    bed = make_state(config, MATERIAL, _floor_positions().at[4, 2].add(h), R_FLOOR)
    result = run(*bed, t_end=12e-3, chunk_steps=20000, progress=False)
    assert result.series["retries"][-1] >= 1
    t_hit = math.sqrt(2 * h / config.gravity)
    expected = 0.85 * config.gravity * t_hit - config.gravity * (result.state.time - t_hit)
    assert float(result.state.particles.bodies.velocity[4, 2]) == pytest.approx(expected,
                                                                                  rel=3e-3)


def test_a_timestep_above_the_stability_limit_is_an_error(bouncing):
    with pytest.raises(StabilityError, match="stability limit|interpenetrate"):
        run(*bouncing, n_steps=2000, dt=30 * float(bouncing[1].particles.dt), chunk_steps=2000,
            progress=False)


def test_nan_stops_the_run_naming_step_and_particle(bouncing):
    model, state = bouncing
    b = state.particles.bodies

    def with_bodies(bodies):
        return state._replace(particles=state.particles._replace(bodies=bodies))

    bad = with_bodies(b._replace(mass=b.mass.at[7].set(jnp.nan)))  # v: NaN at step 1
    with pytest.raises(NonFiniteError, match=r"step 1 .*particle 7"):  # the chunk (and the
        # probe that locates the failure) of the stability test: one compiled probe
        run(model, bad, n_steps=2000, chunk_steps=2000, progress=False)
    bad = with_bodies(b._replace(velocity=b.velocity.at[7, 1].set(jnp.nan)))
    with pytest.raises(NonFiniteError, match="initial state.*particle 7"):
        run(model, bad, n_steps=10, progress=False)


def test_a_particle_leaving_the_box_is_an_error(cluster):
    model, state = cluster
    b = state.particles.bodies
    k = int(np.argmax(np.asarray(b.position[:, 2])))
    gone = state._replace(particles=state.particles._replace(
        bodies=b._replace(velocity=b.velocity.at[k].set([0.0, 0.0, 300.0]))))
    with pytest.raises(DomainError, match=f"particle {k} left the box"):
        run(model, gone, n_steps=400, chunk_steps=200, progress=False)


def test_an_interpenetrating_initial_packing_is_refused():
    position = _cluster_positions()
    position = position.at[1].set(position[0] + jnp.array([0.0, 0.0, 0.3 * float(R_CLUSTER[0])]))
    with pytest.raises(ValueError, match="particles 1 and 0 overlap"):
        make_state(CLUSTER, MATERIAL, position, R_CLUSTER)


@pytest.mark.slow
def test_long_elastic_run_energy_drift(bouncing):
    model, state = bouncing
    e0 = jax.device_get(_energy(state.particles))
    drift = []
    for _ in range(10):
        model, state, *_ = run(model, state, n_steps=20000, chunk_steps=2000, progress=False)
        e = jax.device_get(_energy(state.particles))
        drift.append((sum(e.values()) - sum(e0.values())) / e0["kinetic"])
    print("relative energy drift per 20 000 steps:", np.round(drift, 7))
    assert max(abs(d) for d in drift) < 1e-3


def test_a_jkr_pair_settles_at_its_zero_load_overlap_and_holds_below_contact(monkeypatch):
    """JKR in the bed's engine (§4): two spheres released just touching pull together and, damped,
    come to rest where the JKR force is zero, δ₀ = a₀²/r* − √(2πΔγa₀/E*) with
    a₀ = (9πΔγr*²/(2E*))^{1/3} (the held bit carried step to step in the slot's normal). Pulled
    apart to a gap of δ_c/2 the held contact still attracts, on the near slots as on every slot;
    a pair never in contact at that gap feels nothing."""
    monkeypatch.setattr(dem, "NEAR_SLOTS_FROM", 0)
    soft = MATERIAL.replace(youngs_modulus=3.16e6, restitution=0.5)
    config = dataclasses.replace(CLUSTER, model=ContactModel(adhesion="jkr", friction=False))
    r = 30e-6
    position = np.array([[0.18e-3, 0.4e-3 - r, 0.4e-3], [0.18e-3, 0.4e-3 + r - 1e-12, 0.4e-3]])
    bed = make_state(config, soft, position, np.full(2, r))
    out = run(*bed, t_end=8e-4, chunk_steps=2100, progress=False).state.particles
    from jaxbed.contact import jkr
    c = materials.pair_constants(soft, r, r)
    a0 = (9 * math.pi * c.work_of_adhesion * c.r_eff**2 / (2 * c.e_eff)) ** (1 / 3)
    zero_load = a0**2 / c.r_eff - math.sqrt(2 * math.pi * c.work_of_adhesion * a0 / c.e_eff)
    overlap = 2 * r - float(np.linalg.norm(np.diff(np.asarray(out.bodies.position), axis=0)))
    assert overlap == pytest.approx(float(zero_load), rel=1e-6)
    assert np.max(np.abs(np.asarray(out.bodies.velocity))) < 1e-9
    shift = float(zero_load) + 0.5 * float(jkr.critical_overlap(c))
    apart = out._replace(bodies=out.bodies._replace(
        position=out.bodies.position.at[1, 1].add(shift)))
    args = (apart.pair_history, apart.wall_history, soft, None, 1e-8)
    every, only_near = (jax.jit(dem.make_forces(config, near_only))(
        apart.bodies, apart.neighbors, *args) for near_only in (False, True))
    _assert_same(every, only_near)
    pull = float(every[0][0, 1])
    assert pull > 0.5 * float(config.model.adhesion_model.pull_off_force(c))  # held: i pulled to j
    fresh = jax.tree.map(jnp.zeros_like, apart.pair_history)
    never = jax.jit(dem.make_forces(config))(apart.bodies, apart.neighbors, fresh,
                                             apart.wall_history, soft, None, 1e-8)
    assert float(np.max(np.abs(np.asarray(never[0])))) == 0.0
