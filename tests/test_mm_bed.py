"""The built-in Geldart-B bed (`mm_bubbling`): 1 mm glass beads of one size in a box walled on
all six faces, the linear spring–dashpot, air. Quick mode: its first 4 ms, checked against
what the scene states and against the bed's weight computed here. The whole second is a
recorded run (docs/scenes.md 'A millimetre bed')."""

import math

import numpy as np
import pytest

from jaxbed import io, simulate
from jaxbed.analysis import records
from jaxbed.contact import normal
from jaxbed.scenes import load_scene, with_settings


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    scene = with_settings(load_scene("mm_bubbling"), {"run.t_end": 4e-3,
                                                       "run.frame_interval": 1e-3})
    out = tmp_path_factory.mktemp("mm")
    h5, _, _ = simulate.run_scene(scene, out, progress=False)[:3]
    return scene, h5


def test_the_scene_is_walled_monodisperse_and_linear(record):
    scene, h5 = record
    assert scene.dem.periodic == (False, False, False) and scene.dem.walls
    assert scene.dem.model.normal_law is normal.LINEAR
    frame = io.read_frame(h5, -1)
    assert np.all(frame["radius"] == 0.5e-3)
    lengths, r = np.asarray(scene.dem.box), frame["radius"][:, None]
    assert np.all(frame["position"] > 0.5 * r) and np.all(frame["position"] < lengths - 0.5 * r)


def test_the_bed_state_reads_the_weight_and_the_packed_height(record):
    scene, h5 = record
    state = records.bed_state(h5)
    lx, ly, _ = scene.dem.box
    volume = 4000 * math.pi / 6 * 1e-9
    weight = volume * (2500.0 - 1.2) * 9.81 / (lx * ly)
    assert state.weight_per_area == pytest.approx(weight, rel=1e-12)
    assert state.packed_height == pytest.approx(volume / (lx * ly * 0.6), rel=1e-12)
    assert state.pressure_drop > 0 and state.height > 0
    low, high = records.width_profiles(h5, [5e-3, 25e-3])
    assert low.y.shape == (15,) and np.all((low.gas_fraction > 0) & (low.gas_fraction <= 1))
    assert high.height == pytest.approx(25e-3) and np.all(high.samples >= 0)


def test_a_scene_from_the_saved_bed_plans_with_its_beads(record, tmp_path):
    """The plan of a scene that starts from a saved bed (no [particles]) takes the bed's count
    and smallest size (4000 beads of 1 mm, not Table 1's 47.6 µm): the Δt the run starts from."""
    import jaxbed
    from jaxbed import cost
    from jaxbed.scenes import scene_from_dict

    scene, h5 = record
    data = scene.as_dict()
    del data["particles"]
    data["initial"] = str(h5.with_name("mm_bubbling_final.h5"))
    branch = scene_from_dict(data)
    plan = cost.estimate(branch)
    assert plan.particles == 4000 and plan.dt == cost.estimate(scene).dt
    _, state = jaxbed.build(branch)
    assert float(state.particles.dt) == pytest.approx(plan.dt, rel=1e-12)
