"""A scene run end to end through the real engine: records and checkpoints."""

import dataclasses
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxbed
from jaxbed import io, simulate
from jaxbed.driver import Checkpoints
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


def test_a_monodisperse_bed_runs(tmp_path):
    """sd_diameter = 0: one diameter, a random start, and a run like any other."""
    scene = _tiny()
    scene = dataclasses.replace(scene, particles=dataclasses.replace(scene.particles,
                                                                     sd_diameter=0.0))
    h5, _, _ = simulate.run_scene(scene, tmp_path, progress=False)
    last = io.read_frame(h5, -1)
    assert np.all(last["radius"] == 0.5 * scene.particles.mean_diameter)
    assert np.all(np.isfinite(last["position"])) and io.read_series(h5)["time"][-1] > 9e-4


def _series_without_wall_time(path):
    return {k: v for k, v in io.read_series(path).items()
            if k not in ("wall_seconds", "particle_steps_per_second")}


def test_a_killed_run_resumes_as_if_it_never_stopped(tmp_path):
    """SIGKILL after the third of six chunks, the newest checkpoint from the second: the record
    opens (XDMF valid), `resume` cuts it back to the checkpoint and continues, and series,
    frames and final state equal those of a run that was never stopped."""
    scene = _tiny(t_end=1.2e-3, frame_interval=2e-4)
    straight = simulate.run_scene(scene, tmp_path / "straight", progress=False)
    out = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import dataclasses, os, signal
        from jaxbed import simulate
        from jaxbed.scenes import load_scene

        s = load_scene("settle")
        scene = dataclasses.replace(s, particles=dataclasses.replace(s.particles, count=60),
                                    run=dataclasses.replace(s.run, t_end=1.2e-3,
                                                            frame_interval=2e-4))

        def kill_at_third(model, state, stats):
            if stats.counters.chunks == 3:
                os.kill(os.getpid(), signal.SIGKILL)

        simulate.run_scene(scene, {str(out)!r}, progress=False, checkpoint_chunks=2,
                           checkpoint_seconds=None, observers=(kill_at_third,))
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=Path(jaxbed.__file__).parents[1],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    h5 = out / f"{scene.name}.h5"
    assert len(io.frame_times(h5)) == 3 and (out / f"{scene.name}.xdmf").exists()
    assert [p.name for p in Checkpoints.paths(out, scene.name)] == [  # the first chunk's too
        f"{scene.name}.checkpoint-00000001.h5", f"{scene.name}.checkpoint-00000002.h5"]
    with pytest.raises(FileExistsError, match="exists: resume it or overwrite it"):
        simulate.run_scene(scene, out, progress=False)
    other = dataclasses.replace(scene, material=scene.material.replace(friction=0.1))
    with pytest.raises(ValueError, match="another set-up"):
        simulate.run_scene(other, out, progress=False, resume=True)
    resumed = simulate.run_scene(scene, out, progress=False, resume=True)
    a, b = _series_without_wall_time(straight[0]), _series_without_wall_time(resumed[0])
    assert a.keys() == b.keys() and len(a["time"]) == 6
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    for k in range(6):
        for name, value in io.read_frame(straight[0], k).items():
            np.testing.assert_array_equal(value, io.read_frame(resumed[0], k)[name])
    for x, y in zip(jax.tree_util.tree_leaves(load_state(straight[2])),
                    jax.tree_util.tree_leaves(load_state(resumed[2]))):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
