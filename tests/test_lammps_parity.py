"""LAMMPS (the CPU peer of `benchmarks/`) runs jaxbed's model (docs/model.md §2–§6): its static
forces, restitution and impacts equal jaxbed's point law (`ContactModel(swept=False)`). Skipped where LAMMPS is not installed
(`pip install "lammps[mpi]"`, the `bench` extra)."""

import math

import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import collision, materials
from jaxbed.contact import ContactModel
from jaxbed.materials import Material

lammps_peer = pytest.importorskip("benchmarks.lammps_peer")
try:
    lammps_peer._mpirun_command(1)
except RuntimeError as err:
    pytest.skip(str(err), allow_module_level=True)

MATERIAL = Material()
BOX, C = (1e-3, 1e-3, 1e-3), 0.5e-3  # m: a box around the bodies, and its centre
R1, R2, DELTA = 30e-6, 25e-6, 2e-7  # m: unequal radii, a static overlap of 0.2 µm
RADII = np.array([R1, R2])
V, DT, STEPS = 0.2, 1e-9, 20000  # impacts at 0.2 m/s, resolved by 1 ns steps
# LAMMPS applies the point law at the half-step velocities: jaxbed's `swept=False`, from touching
POINT = dict(lead=0.0, dt=DT, n_steps=STEPS)


def _atoms(positions, fields, material=MATERIAL, radii=RADII, **options):
    return lammps_peer.final_atoms(material, np.asarray(positions), radii[:len(positions)], BOX,
                                   fields, **options)


@pytest.mark.parametrize("adhesion", [False, True])
def test_static_pair_force(adhesion):
    """F on 1 = −(K_n δ^{3/2} − F_a) x̂ along the line of centres, −F on 2 (§3, §4)."""
    pc = materials.pair_constants(MATERIAL, R1, R2)
    want = -(float(pc.k_n) * DELTA**1.5 - (float(materials.pull_off_force(pc)) if adhesion
                                           else 0.0))
    f = _atoms([[C, C, C], [C + R1 + R2 - DELTA, C, C]], ("fx", "fy", "fz"), adhesion=adhesion)
    assert f[0, 0] == pytest.approx(want, rel=1e-9)
    assert f[1, 0] == pytest.approx(-want, rel=1e-9)


def test_no_adhesion_out_of_contact():
    f = _atoms([[C, C, C], [C + R1 + R2 + 1e-7, C, C]], ("fx", "fy", "fz"), adhesion=True)
    assert np.all(f == 0.0)


@pytest.mark.parametrize("adhesion", [False, True])
def test_static_wall_force(adhesion):
    """A sphere on the floor: F_z = K_n δ^{3/2} − F_a with r* = r_i (§2, §6)."""
    wc = materials.wall_constants(MATERIAL, R1)
    want = float(wc.k_n) * DELTA**1.5 - (float(materials.pull_off_force(wc)) if adhesion else 0.0)
    f = _atoms([[C, C, R1 - DELTA]], ("fz",), adhesion=adhesion)
    assert f[0, 0] == pytest.approx(want, rel=1e-9)


def _pair_impact(adhesion):
    """Head-on at V in the centre-of-mass frame, starting 1e-12 (relative) apart: touching to
    round-off could switch the constant adhesion on a step early."""
    share = RADII[::-1] ** 3 / np.sum(RADII**3)
    out = _atoms([[C, C, C], [C + (R1 + R2) * (1 + 1e-12), C, C]], ("vx",), steps=STEPS, dt=DT,
                 velocities=np.array([[share[0] * V, 0, 0], [-share[1] * V, 0, 0]]),
                 adhesion=adhesion)
    return out[1, 0] - out[0, 0]


def test_pair_restitution_without_adhesion_is_e():
    assert _pair_impact(False) / V == pytest.approx(float(MATERIAL.restitution), rel=1e-5)


def test_adhesive_impacts_rebound_as_jaxbed():
    pair = collision.head_on(MATERIAL, 2 * R1, 2 * R2, V, model=ContactModel(swept=False), **POINT)
    assert _pair_impact(True) == pytest.approx(float(pair.rebound), rel=1e-9)
    out = _atoms([[C, C, R1]], ("vz",), velocities=np.array([[0, 0, -V]]), steps=STEPS, dt=DT,
                 adhesion=True)
    wall = collision.head_on(MATERIAL, 2 * R1, None, V, model=ContactModel(swept=False), **POINT)
    assert out[0, 0] == pytest.approx(float(wall.rebound), rel=1e-9)


# Sphere–wall impacts against jaxbed's two-body collision at the same Δt: normal rebound,
# tangential velocity and spin. Exact where §5's slip rule and LAMMPS's reset differ in nothing:
# no damping (e = 1), or no slip (μ_f = 100, 5°); the Table 1 case at 40° shows the reset.
@pytest.mark.parametrize("material, degrees, exact", [
    (MATERIAL, 0.0, True), (MATERIAL.replace(restitution=1.0), 40.0, True),
    (MATERIAL.replace(friction=100.0), 5.0, True), (MATERIAL, 40.0, False)],
    ids=["table1-head-on", "elastic-40deg-slips", "mu100-5deg-sticks", "table1-40deg-reset"])
def test_wall_impacts_match_jaxbed(material, degrees, exact):
    angle = math.radians(degrees)
    vx, vz, spin_y = _atoms([[C, C, R1]], ("vx", "vz", "omegay"), material=material,
                            velocities=np.array([[V * math.tan(angle), 0.0, -V]]), steps=STEPS,
                            dt=DT)[0]
    ref = collision.oblique(material, 2 * R1, None, V, angle,
                            model=ContactModel(adhesion="none", swept=False), **POINT)
    assert vz == pytest.approx(float(ref.rebound), rel=1e-9)
    if degrees == 0.0:
        assert vz / V == pytest.approx(float(material.restitution), rel=1e-5)
    elif exact:  # the contact point moves at v + ω × (−r ẑ) = v − r ω_y x̂
        assert vx == pytest.approx(float(ref.tangential), rel=1e-9)
        assert vx - R1 * spin_y == pytest.approx(float(ref.tangential_contact), rel=1e-9)
    else:  # LAMMPS's slip reset stores the dashpot: 1.2 % less tangential speed here
        assert vx == pytest.approx(float(ref.tangential), rel=0.03)
        assert vx != pytest.approx(float(ref.tangential), rel=1e-3)


# --- JKR (§4): LAMMPS `jkr`, undamped and frictionless (it refuses Tsuji-form damping with it) ---

SOFT = MATERIAL.replace(youngs_modulus=3.16e6, restitution=1.0)


@pytest.mark.parametrize("overlap", [2e-8, 1e-9])
def test_jkr_static_pair_force(overlap):
    """F = 4E*a³/(3r*) − √(8πΔγE*a³) at a(δ): LAMMPS' γ is Δγ/2."""
    from jaxbed.contact import jkr
    pc = materials.pair_constants(SOFT, R1, R2)
    repulsion, adhesion = (float(x) for x in jkr.elastic_forces(jkr.contact_radius(overlap, pc),
                                                                pc))
    f = _atoms([[C, C, C], [C + R1 + R2 - overlap, C, C]], ("fx",), material=SOFT, jkr=True)
    assert f[0, 0] == pytest.approx(-(repulsion - adhesion), rel=1e-9)


def test_jkr_impacts_rebound_as_jaxbed_with_lammps_break():
    """LAMMPS holds a JKR contact until the overlap of the pull-off force, jaxbed's
    `jkr_pull_off` (its default `jkr` holds it to −δ_c): head-on pair impacts agree to 1e-7 at
    the same Δt, the point law, and both lose the energy of that hysteresis."""
    from jaxbed.contact import jkr
    pc = materials.pair_constants(SOFT, R1, R2)
    loss = float(jkr.hysteresis_energy(pc, jkr.LOAD_CONTROLLED))
    speed = 3.0 * math.sqrt(2 * loss / float(pc.m_eff))
    share = RADII[::-1] ** 3 / np.sum(RADII**3)
    dt, steps = 2e-9, 20000
    out = _atoms([[C, C, C], [C + (R1 + R2) * (1 + 1e-12), C, C]], ("vx",), material=SOFT,
                 steps=steps, dt=dt, jkr=True,
                 velocities=np.array([[share[0] * speed, 0, 0], [-share[1] * speed, 0, 0]]))
    rebound = out[1, 0] - out[0, 0]
    model = ContactModel(adhesion="jkr_pull_off", friction=False, swept=False)
    pair = collision.head_on(SOFT, 2 * R1, 2 * R2, speed, model=model, lead=0.0, dt=dt,
                             n_steps=steps)
    assert rebound == pytest.approx(float(pair.rebound), rel=1e-7)
    assert rebound == pytest.approx(math.sqrt(speed**2 - 2 * loss / float(pc.m_eff)), rel=1e-4)


# --- the linear law (§3): LAMMPS `hooke` with coeff_restitution and `linear_history` ---

LINEAR_MATERIAL = MATERIAL.replace(stiffness=50.0, restitution=0.7)


def test_linear_impacts_rebound_as_jaxbed():
    """Head-on, pair and wall, at the same Δt with the point law: the same rebound to 1e-9,
    and that rebound is e (LAMMPS' coeff_restitution and jaxbed's α = 2ζ(e) agree)."""
    model = ContactModel(normal="linear", adhesion="none", swept=False)
    share = RADII[::-1] ** 3 / np.sum(RADII**3)
    out = _atoms([[C, C, C], [C + (R1 + R2) * (1 + 1e-12), C, C]], ("vx",),
                 material=LINEAR_MATERIAL, steps=STEPS, dt=DT, linear=True,
                 velocities=np.array([[share[0] * V, 0, 0], [-share[1] * V, 0, 0]]))
    pair = collision.head_on(LINEAR_MATERIAL, 2 * R1, 2 * R2, V, model=model, **POINT)
    assert out[1, 0] - out[0, 0] == pytest.approx(float(pair.rebound), rel=1e-9)
    assert float(pair.rebound) / V == pytest.approx(0.7, rel=2e-3)
    wall = _atoms([[C, C, R1]], ("vz",), material=LINEAR_MATERIAL, steps=STEPS, dt=DT,
                  velocities=np.array([[0, 0, -V]]), linear=True)
    ref = collision.head_on(LINEAR_MATERIAL, 2 * R1, None, V, model=model, **POINT)
    assert wall[0, 0] == pytest.approx(float(ref.rebound), rel=1e-9)


@pytest.mark.parametrize("material, degrees", [
    (LINEAR_MATERIAL.replace(restitution=1.0), 40.0),
    (LINEAR_MATERIAL.replace(restitution=1.0, friction=100.0), 5.0)],
    ids=["elastic-40deg-slips", "elastic-mu100-5deg-sticks"])
def test_linear_oblique_wall_impacts_match_jaxbed(material, degrees):
    """Normal rebound, tangential velocity and spin equal jaxbed's point law at the same Δt to
    1e-9 where their slip rules agree (no damping: e = 1)."""
    angle = math.radians(degrees)
    vx, vz, spin_y = _atoms([[C, C, R1]], ("vx", "vz", "omegay"), material=material,
                            velocities=np.array([[V * math.tan(angle), 0.0, -V]]), steps=STEPS,
                            dt=DT, linear=True)[0]
    ref = collision.oblique(material, 2 * R1, None, V, angle,
                            model=ContactModel(normal="linear", adhesion="none", swept=False),
                            **POINT)
    assert vz == pytest.approx(float(ref.rebound), rel=1e-9)
    assert vx == pytest.approx(float(ref.tangential), rel=1e-9)
    assert vx - R1 * spin_y == pytest.approx(float(ref.tangential_contact), rel=1e-9)
