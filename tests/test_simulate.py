"""A scene run end to end through the real engine: records and checkpoints."""

import dataclasses

import numpy as np
import pytest

from jaxbed import io, simulate
from jaxbed.model import load_state
from jaxbed.scenes import load_scene


def _tiny(name="settle", **run):
    s = load_scene(name)
    return dataclasses.replace(
        s, particles=dataclasses.replace(s.particles, count=60),
        run=dataclasses.replace(s.run, **{"t_end": 1e-3, "frame_interval": 5e-4, **run}))


def test_run_scene_records_a_falling_bed(tmp_path):
    scene = _tiny()
    h5, xdmf, checkpoint = simulate.run_scene(scene, tmp_path, progress=False)
    assert h5.exists() and xdmf.exists() and checkpoint.exists()
    series = io.read_series(h5)
    for name in ("time", "kinetic_energy", "mean_coordination"):
        assert name in series
    # Released at rest, the particles fall freely at first: the kinetic energy grows as
    # (m g t)²/(2m) summed over particles until they meet the floor.
    t, ke = series["time"], series["kinetic_energy"]
    assert t[-1] == pytest.approx(1e-3, rel=1e-3) and np.all(np.diff(t) > 0)
    assert ke[0] > 0 and ke[1] > ke[0]
    last = io.read_frame(h5, -1)
    box = np.array(scene.dem.box)
    assert np.all(last["position"] >= 0) and np.all(last["position"] <= box)
    assert last["radius"].shape == (60,)
    # the checkpoint is the final state, bit for bit
    state = load_state(checkpoint).particles
    assert io.read_metadata(checkpoint)["scene"] == scene.name
    np.testing.assert_array_equal(np.asarray(state.bodies.position), last["position"])
