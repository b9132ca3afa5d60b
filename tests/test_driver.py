"""The driver: history across rebuilds, overflow recovery, bit-identical restarts, the adaptive
timestep of §7, observers, gradients through a fixed-Δt rollout, settling."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import dem, materials, neighbors, particles, simulate
from jaxbed.driver import make_rollout, run
from jaxbed.model import make_state

MATERIAL = materials.Material()
BED = dem.DEMConfig(box=(0.36e-3, 0.6e-3, 0.9e-3), skin=40e-6)  # full model, walls, gravity
N = 48
RADIUS = jax.random.uniform(jax.random.PRNGKey(11), (N,), minval=29.95e-6, maxval=30.05e-6)


def _pile():
    """Two compressed layers (6 × 4 × 2) on the floor, moving and spinning: sliding, rolling
    and adhesive contacts from the first step, some across the periodic face."""
    ix, iy, iz = np.meshgrid(np.arange(6), np.arange(4), np.arange(2), indexing="ij")
    d = 59.9e-6  # gentle overlaps, up to 0.2 µm, with the 60 ± 0.1 µm diameters
    position = np.stack([(ix.reshape(-1) + 0.5) * BED.box[0] / 6,
                         0.5 * BED.box[1] + (iy.reshape(-1) - 1.5) * d,
                         30e-6 + iz.reshape(-1) * d - 0.2e-6], -1)
    rng = np.random.default_rng(2)
    return position, rng.normal(0, 0.02, (N, 3)), rng.normal(0, 300.0, (N, 3))


@pytest.fixture(scope="module")
def pile():
    """(model, state) of the pile."""
    position, velocity, spin = _pile()
    return make_state(BED, MATERIAL, position, RADIUS, velocity, spin)


def _same(a, b):
    """Equal up to rounding: different compiled programs may fuse (and round) differently, and
    the pile's collisions amplify it (6e-9 relative after 1 ms, compiled without LLVM
    optimisation); a dropped or duplicated contact shows at the 1e-3 level."""
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-7 * np.max(np.abs(b)))


def _springs(state):
    """Tangential springs by pair (i, j) of a particle state."""
    nb = state.neighbors
    i, j, s = np.asarray(nb.i), np.asarray(nb.j), np.asarray(state.pair_history.spring)
    return {(a, b): v for a, b, v in zip(i, j, s) if b < N and np.any(v != 0)}


def test_history_survives_rebuilding_every_step(pile):
    """skin = 0 rebuilds the pair slots at every step (from candidates of a 10 µm list skin,
    rebuilt far less often); a 40 µm skin never needs to: same run."""
    never = run(*pile, n_steps=400, chunk_steps=200, progress=False).state.particles
    every_cfg = dataclasses.replace(BED, skin=0.0)
    position, velocity, spin = _pile()
    start = make_state(every_cfg, MATERIAL, position, RADIUS, velocity, spin)
    every = run(*start, n_steps=400, chunk_steps=200, progress=False).state.particles
    assert int(never.neighbors.rebuilds) == 0 and int(every.neighbors.rebuilds) == 400
    assert 0 < int(every.neighbors.cell_list_builds) < 400
    springs_never, springs_every = _springs(never), _springs(every)
    assert len(springs_never) > 20  # many contacts carried springs throughout
    assert springs_never.keys() == springs_every.keys()
    for k, v in springs_never.items():
        _same(springs_every[k], v)
    for a, b in zip(jax.tree_util.tree_leaves(never.bodies),
                    jax.tree_util.tree_leaves(every.bodies)):
        _same(a, b)


def test_restart_from_numpy_arrays_or_a_checkpoint_is_bit_identical(pile, tmp_path):
    from jaxbed.model import load_state, save_state, state_from_arrays, state_to_arrays

    model, _ = pile
    whole = run(*pile, n_steps=600, chunk_steps=300, progress=False).state
    half = run(*pile, n_steps=300, chunk_steps=300, progress=False)
    arrays = state_to_arrays(half.state.particles)
    assert all(isinstance(v, np.ndarray) for v in arrays.values())
    save_state(tmp_path / "half.h5", half.model, half.state)
    restored = half.state._replace(particles=state_from_arrays(arrays))
    for start in (restored, load_state(tmp_path / "half.h5")):
        bodies, lists = start.particles.bodies, start.particles.neighbors
        resumed, _ = make_state(BED, MATERIAL, bodies.position, bodies.radius,
                                capacities=neighbors.capacities_of(lists))  # read off the arrays
        assert resumed.capacities == half.model.capacities
        rest = run(resumed, start, n_steps=300, chunk_steps=300, progress=False).state
        for a, b in zip(jax.tree_util.tree_leaves(whole), jax.tree_util.tree_leaves(rest)):
            np.testing.assert_array_equal(a, b)


def _falling():
    """A very loose lattice (no pairs within the cutoff) thrown at the floor."""
    key = jax.random.PRNGKey(5)
    position = particles.lattice_packing(key, RADIUS, BED.box, gap=0.8)
    return position, 0.2 * jax.random.normal(key, (N, 3)) + jnp.array([0.0, 0.0, -0.5])


def test_overflow_reallocates_and_reruns_without_dropping_contacts():
    """Buffers sized to a very loose packing overflow as it piles onto the floor; the driver grows
    them and reruns the chunk: the trajectory equals one with ample buffers from the start.

    The first chunk is long enough for the pair slots, candidates and cells to overflow in it, so
    there is a single re-allocation, onto the packed-bed sizes of `ample` (the partner rows,
    `neighbors.MIN_PARTNERS` wide, hold this pile's busiest particle from the start)."""
    position, velocity = _falling()
    small = make_state(BED, MATERIAL, position, RADIUS, velocity, expect_packed=False)
    ample = make_state(BED, MATERIAL, position, RADIUS, velocity)
    assert small[0].capacities.pairs < ample[0].capacities.pairs / 10
    got = run(*small, t_end=1e-3, chunk_steps=3500, progress=False)
    ref = run(*ample, t_end=1e-3, chunk_steps=3500, progress=False)
    assert got.series["reallocations"][-1] >= 1 and ref.series["reallocations"][-1] == 0
    before, after = small[0].capacities, got.model.capacities
    assert after.pairs == got.state.particles.neighbors.i.shape[0]
    assert (after.pairs > before.pairs and after.candidates > before.candidates
            and after.cells > before.cells)
    # the pile met the floor and itself: particles rebound (mean v_z up, thrown at −0.5 m/s)
    # and pairs sit in the slots (the chunks' ends may fall between contacts)
    assert float(got.state.particles.bodies.velocity[:, 2].mean()) > 0
    assert int((got.state.particles.neighbors.i < N).sum()) > 0
    for name in ("contacts", "wall_contacts", "rebuilds"):
        np.testing.assert_array_equal(got.series[name], ref.series[name])
    _same(got.series["kinetic_energy"], ref.series["kinetic_energy"])
    for a, b in zip(jax.tree_util.tree_leaves(got.state.particles.bodies),
                    jax.tree_util.tree_leaves(ref.state.particles.bodies)):
        _same(a, b)


_stable_timestep = jax.jit(dem.stable_timestep, static_argnums=0)


def test_adaptive_timestep_follows_section_7(pile):
    """Δt = T/N_c, T = 2π √(m*/(0.8 K_n √δ)) (§7), minimised over the contacts and over head-on
    impacts of the smallest particles at max(impact_speed, 2 max|v|)."""
    pile = pile[1].particles
    b = pile.bodies
    p, r = np.asarray(b.position), np.asarray(b.radius)
    e_eff = 0.5 * MATERIAL.youngs_modulus / (1 - MATERIAL.poisson_ratio**2)  # E* of a pair
    mass = MATERIAL.density * 4 / 3 * np.pi * r**3

    def period(delta, r_eff, m_eff, e_eff):
        return 2 * np.pi * np.sqrt(m_eff / (0.8 * 4 / 3 * e_eff * np.sqrt(r_eff) * np.sqrt(delta)))

    i, j = np.tril_indices(N, -1)
    sep = p[j] - p[i]
    sep[:, 0] -= BED.box[0] * np.round(sep[:, 0] / BED.box[0])
    overlap = r[i] + r[j] - np.linalg.norm(sep, axis=1)
    t = overlap > 0
    wall = r - p[:, 2] > 0
    contacts = min(period(overlap[t], (r[i] * r[j] / (r[i] + r[j]))[t],
                          (mass[i] * mass[j] / (mass[i] + mass[j]))[t], e_eff).min(),
                   period((r - p[:, 2])[wall], r[wall], mass[wall], e_eff).min())
    still = pile._replace(bodies=b._replace(velocity=jnp.zeros_like(b.velocity)))
    gentle = dataclasses.replace(BED, impact_speed=1e-3)  # impacts resolved by far: contacts rule
    assert float(_stable_timestep(gentle, still, MATERIAL)) == pytest.approx(
        contacts / BED.steps_per_period, rel=1e-12)

    r0, m0 = r.min(), mass.min()
    no_adhesion = dataclasses.replace(BED, model=dataclasses.replace(BED.model, adhesion="none"))
    free = still._replace(bodies=still.bodies._replace(position=b.position.at[:, 2].add(1e-4)))
    for speed, state in ((BED.impact_speed, free), (20.0, free._replace(
            bodies=free.bodies._replace(velocity=b.velocity.at[3, 1].set(10.0))))):
        pair = (15 * (m0 / 2) * speed**2 / (16 * e_eff * np.sqrt(r0 / 2))) ** 0.4
        wall = (15 * m0 * speed**2 / (16 * e_eff * np.sqrt(r0))) ** 0.4
        expected = min(period(pair, r0 / 2, m0 / 2, e_eff), period(wall, r0, m0, e_eff))
        dt = float(_stable_timestep(no_adhesion, state, MATERIAL))
        assert dt == pytest.approx(expected / BED.steps_per_period, rel=1e-9)
        assert float(_stable_timestep(BED, state, MATERIAL)) < dt  # adhesion deepens impacts


class FakeRecorder:
    """The io helper's Recorder interface."""

    def __init__(self):
        self.frames, self.series = [], []

    def write_frame(self, time, fields):
        self.frames.append((time, fields))

    def append_series(self, **scalars):
        self.series.append(scalars)


def test_callbacks_recorder_and_early_stop(pile):
    recorder, seen = FakeRecorder(), []

    def second_chunk(model, state, stats):
        seen.append(stats)
        return len(seen) == 2

    result = run(*pile, n_steps=1500, chunk_steps=300, recorder=recorder,
                 observers=(second_chunk,), frame_every=2, progress=True)
    assert len(seen) == 2 and int(result.state.particles.step) == 600
    assert [s["step"] for s in recorder.series] == [300, 600]
    assert len(recorder.frames) == 1 and recorder.frames[0][0] == pytest.approx(seen[1].time)
    fields = recorder.frames[0][1]
    assert fields["position"].shape == (N, 3) and fields["coordination"].shape == (N,)
    assert isinstance(fields["velocity"], np.ndarray)
    assert np.sum(fields["coordination"]) == 2 * seen[1].contacts
    assert seen[1].mean_coordination == pytest.approx(2 * seen[1].contacts / N)
    b = result.state.particles.bodies
    kinetic = 0.5 * np.sum(np.asarray(b.mass)[:, None] * np.asarray(b.velocity) ** 2)
    assert seen[1].kinetic_energy > kinetic  # rotational energy included
    np.testing.assert_array_equal(result.series["step"], [300, 600])


def test_gradient_through_a_fixed_dt_rollout_matches_finite_differences(pile):
    """d(height of the pile's centre of mass after 40 steps)/d(log E) by AD and by central
    differences of the same discrete map."""
    model, state = pile
    particles_at = state.particles._replace(dt=jnp.asarray(5e-8))
    rollout = make_rollout(model, 40)

    def height(log_e):
        out = rollout(particles_at, model.materials._replace(
            particle=MATERIAL.replace(youngs_modulus=jnp.exp(log_e))))
        return jnp.mean(out.bodies.position[:, 2])

    f = jax.jit(jax.value_and_grad(height))
    x = math.log(MATERIAL.youngs_modulus)
    value, g = f(x)
    driven = run(model, state, n_steps=40, dt=5e-8, progress=False).state.particles
    assert float(value) == pytest.approx(float(jnp.mean(driven.bodies.position[:, 2])), rel=1e-13)
    h = 1e-4
    fd = (f(x + h)[0] - f(x - h)[0]) / (2 * h)
    assert np.isfinite(float(g)) and abs(float(g)) > 0
    assert float(g) == pytest.approx(float(fd), rel=1e-4)


@pytest.mark.slow
def test_settle_a_loose_packing_into_a_bed():
    """300 Table 1 particles poured into a 0.36 × 0.36 mm column come to rest as a bed."""
    config = dataclasses.replace(BED, box=(0.36e-3, 0.36e-3, 2e-3))
    radius = 0.5 * particles.truncated_gaussian_diameters(jax.random.PRNGKey(7), 300)
    position = particles.lattice_packing(jax.random.PRNGKey(6), radius, config.box, gap=0.1)
    model, state = make_state(config, MATERIAL, position, radius)
    model, bed = simulate.settle(model, state, duration=0.03, kinetic_energy_per_particle=1e-15,
                                 chunk_steps=2000, progress=False)
    bed = bed.particles
    m = jax.device_get(dem.measurements(config, bed, MATERIAL))
    top = float(jnp.max(bed.bodies.position[:, 2] + bed.bodies.radius))
    solid = float(jnp.sum(4 / 3 * jnp.pi * radius**3))
    fraction = solid / (config.box[0] * config.box[1] * top)
    print(f"settled after {float(bed.time):.4g} s; "
          f"coordination {float(m['mean_coordination']):.3g}; "
          f"solid fraction below the top {fraction:.3g}")
    assert float(m["kinetic_energy"]) < 1e-15 * 300 and float(bed.time) < 0.03
    assert float(m["mean_coordination"]) > 2.0 and fraction > 0.4


def test_frames_record_every_touching_contact_and_analysis_reads_them(pile, tmp_path):
    """`record_contacts` writes each frame's contacts (§10, Fig. 13); they agree with the
    frame's coordination numbers and obey the Coulomb limit |f_t| <= μ_f |f_n| (§5)."""
    from jaxbed import io
    from jaxbed.analysis import records

    path = tmp_path / "pile.h5"
    with io.Recorder(path, "pile", {"config": {"material": {"friction": MATERIAL.friction}}}) as rec:
        result = run(*pile, n_steps=300, chunk_steps=300, recorder=rec, record_contacts=True,
                     progress=False)
    c = io.read_frame(path, -1)["contacts"]
    pairs = c["j"] >= 0
    assert np.all(c["overlap"] > 0) and pairs.sum() == result.series["contacts"][-1] > 20
    assert (~pairs).sum() == result.series["wall_contacts"][-1]
    counts = np.bincount(np.concatenate([c["i"][pairs], c["j"][pairs]]), minlength=N)
    times, coordination = records.coordination(path)
    np.testing.assert_array_equal(coordination[-1], counts)
    f_t = np.linalg.norm(c["tangential_force"], axis=-1)
    assert np.all(f_t <= MATERIAL.friction * np.abs(c["normal_force"]) * (1 + 1e-12))
    ratios = records.force_ratios(path)
    np.testing.assert_allclose(ratios, f_t[pairs] / (MATERIAL.friction * c["pull_off_force"][pairs]))
    assert ratios.max() > 0
