"""Models and states (docs/model.md §1, §7): a scene built, checkpointed, and branched into
another scene from its checkpoint (`initial`)."""

from typing import Any, NamedTuple

import jax
import numpy as np
import pytest

import jaxbed  # noqa: F401  (float64)
from jaxbed import io, materials, neighbors
from jaxbed.driver import run
from jaxbed.model import Saved, build, load_state, make_state, save_state
from jaxbed.scenes import scene_from_dict


@pytest.fixture(scope="module")
def settled(tmp_path_factory):
    """A scene and the checkpoint of a bed of it with springs: 48 particles in two compressed
    layers on the floor, moving and spinning, run for 300 steps (sliding, rolling and adhesive
    contacts)."""
    scene = scene_from_dict({"name": "pile", "box": {"lx": 0.36e-3, "ly": 0.6e-3, "lz": 0.9e-3},
                             "particles": {"count": 48}, "run": {"t_end": 1e-3,
                                                                 "frame_interval": 1e-3}})
    lx, ly, _ = scene.dem.box
    ix, iy, iz = np.meshgrid(np.arange(6), np.arange(4), np.arange(2), indexing="ij")
    d = 59.9e-6  # gentle overlaps with diameters of 60 ± 0.1 µm
    position = np.stack([(ix.ravel() + 0.5) * lx / 6, 0.5 * ly + (iy.ravel() - 1.5) * d,
                         30e-6 + iz.ravel() * d - 0.2e-6], -1)
    radius = np.random.default_rng(11).uniform(29.95e-6, 30.05e-6, 48)
    rng = np.random.default_rng(2)
    model, state = make_state(scene.dem, scene.material, position, radius,
                              rng.normal(0, 0.02, (48, 3)), rng.normal(0, 300.0, (48, 3)))
    result = run(model, state, n_steps=300, chunk_steps=300, progress=False)
    path = tmp_path_factory.mktemp("pile") / "pile.h5"
    return scene, save_state(path, result.model, result.state)


def test_a_checkpoint_holds_the_whole_state(settled):
    scene, checkpoint = settled
    state = load_state(checkpoint)
    model, _ = build(scene, resume=Saved(state))
    again = save_state(checkpoint.with_name("again.h5"), model, state)
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(load_state(again))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert state.gas is None and int(state.particles.step) == 300


def _branch(settled, **material):
    """The scene branched from the checkpoint (`initial`), with other material values."""
    scene, checkpoint = settled
    data = scene.as_dict()
    data.pop("particles")
    data["initial"] = checkpoint.name
    data["material"].update(material)
    return scene_from_dict(data, name="branch", folder=checkpoint.parent)


def _springs(s):
    """Tangential springs by pair, walls as j = −1 − wall."""
    nb = s.neighbors
    slots = [*zip(nb.i, nb.j, s.pair_history.spring),
             *zip(nb.wall_particle, -1 - nb.wall, s.wall_history.spring)]
    return {(int(i), int(j)): np.asarray(v) for i, j, v in slots if np.any(np.asarray(v) != 0)}


def test_a_scene_branches_from_a_checkpoint(settled):
    """`initial`: the bed of the checkpoint (positions, velocities, spins, springs) with the
    clock at 0, its lists rebuilt for the scene."""
    saved = load_state(settled[1]).particles
    model, state = build(_branch(settled))
    p = state.particles
    for name in ("position", "velocity", "spin", "mass"):
        np.testing.assert_array_equal(np.asarray(getattr(p.bodies, name)),
                                      np.asarray(getattr(saved.bodies, name)))
    assert float(p.time) == 0.0 and int(p.step) == 0
    assert _springs(p).keys() == _springs(saved).keys() and len(_springs(saved)) > 10
    for key, value in _springs(saved).items():
        np.testing.assert_array_equal(_springs(p)[key], value)
    # its buffers hold the bed and, as a new bed's, a packed bed of its particles
    packed = neighbors.headroom(neighbors.packed_capacities(model.fns.spec, p.bodies.radius),
                                model.config.capacity_factor)
    seen = neighbors.measure(model.fns.spec, p.bodies.position, p.bodies.radius)
    assert all(c >= max(a, b) for c, a, b in zip(model.capacities, packed, seen))


def test_a_branch_takes_the_new_material(settled):
    """Twice as dense and ten times as stiff: the masses, §7's Δt and the forces follow (the
    springs are carried; the new Coulomb limit applies from the first step on)."""
    saved = load_state(settled[1]).particles
    branch = _branch(settled, youngs_modulus=3.162e8, density=4400.0)
    model, state = build(branch)
    p = state.particles
    np.testing.assert_allclose(np.asarray(p.bodies.mass), np.asarray(
        materials.sphere_mass(branch.material, saved.bodies.radius)), rtol=1e-15)
    assert float(p.dt) < float(saved.dt)  # stiffer: a shorter contact period
    primed = model.engine.prime(p, model.materials)
    np.testing.assert_array_equal(np.asarray(primed.bodies.force), np.asarray(p.bodies.force))
    assert _springs(p).keys() == _springs(saved).keys()
    old_model, _ = build(settled[0], resume=Saved(load_state(settled[1])))
    old = old_model.engine.prime(saved, old_model.materials)
    assert not np.allclose(np.asarray(old.bodies.force), np.asarray(p.bodies.force))


def test_a_branch_with_another_particle_count_is_refused(settled):
    scene, checkpoint = settled
    data = scene.as_dict()
    data["initial"] = checkpoint.name
    data["particles"]["count"] = 47
    with pytest.raises(ValueError, match="holds 48 particles"):
        build(scene_from_dict(data, name="branch", folder=checkpoint.parent))


class _OlderHistory(NamedTuple):  # contact memory before it kept the net normal force
    spring: Any
    normal: Any


def test_a_checkpoint_of_another_layout_is_refused_naming_it(settled):
    """A checkpoint whose contact memory lacks the net normal forces (§6; an older jaxbed)
    is refused with one line naming the file, not read half-filled."""
    _, checkpoint = settled
    state = load_state(checkpoint)
    p = state.particles
    older = p._replace(pair_history=_OlderHistory(*p.pair_history[:2]),
                       wall_history=_OlderHistory(*p.wall_history[:2]))
    path = io.save_checkpoint(checkpoint.with_name("older.h5"), state._replace(particles=older),
                              io.read_metadata(checkpoint))
    with pytest.raises(ValueError, match="older.h5") as err:
        load_state(path)
    assert "\n" not in str(err.value)
