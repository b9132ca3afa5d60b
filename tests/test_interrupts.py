"""Runs a person stops and starts (docs/outputs.md, 'Stopping and resuming'): SIGINT or SIGTERM
end the chunk under way, write its checkpoint and close the record, a second signal aborts at
once, and the run resumed from what is left equals a run that was never stopped."""

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import jaxbed
from jaxbed import io, simulate
from jaxbed.driver import Checkpoints, DamagedCheckpointWarning, Interrupted
from jaxbed.scenes import load_scene

REPO = Path(jaxbed.__file__).parents[1]
CHUNKS = 6
SCENE = textwrap.dedent("""
    name = "tiny"
    [particles]
    count = 60
    [box]
    lx = 0.36e-3
    ly = 0.36e-3
    lz = 1.44e-3
    [run]
    t_end = {t_end}
    frame_interval = 2e-4
""")


def _scene_file(folder: Path, t_end: float) -> Path:
    path = folder / "tiny.toml"
    path.write_text(SCENE.format(t_end=t_end))
    return path


def _series(path):
    return {k: v for k, v in io.read_series(path).items()
            if k not in ("wall_seconds", "particle_steps_per_second")}


def _assert_same_run(a, b):
    a, b = _series(a), _series(b)
    assert a.keys() == b.keys() and len(a["time"]) == CHUNKS
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    folder = tmp_path_factory.mktemp("straight")
    scene = load_scene(_scene_file(folder, CHUNKS * 2e-4))
    return simulate.run_scene(scene, folder / "out", progress=False)[0]


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                    reason="signal handlers are installed from the main thread only")
def test_sigint_ends_the_chunk_writes_its_checkpoint_and_the_run_resumes(straight, tmp_path):
    scene = load_scene(_scene_file(tmp_path, CHUNKS * 2e-4))
    out, before = tmp_path / "out", signal.getsignal(signal.SIGINT)

    def interrupt_in_chunk_2(model, state, stats):
        if stats.counters.chunks == 2:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(Interrupted, match=r"run 'tiny' stopped at t = 0.0004\d* s; checkpoint "):
        simulate.run_scene(scene, out, progress=False, checkpoint_seconds=1e9,
                           observers=(interrupt_in_chunk_2,))
    assert signal.getsignal(signal.SIGINT) is before  # handed back
    assert [p.name for p in Checkpoints.paths(out, "tiny")] == [  # the first chunk's, the stop's
        "tiny.checkpoint-00000001.h5", "tiny.checkpoint-00000002.h5"]
    assert len(io.frame_times(out / "tiny.h5")) == 2 and not (out / "tiny_final.h5").exists()
    resumed = simulate.run_scene(scene, out, progress=False, resume=True)
    _assert_same_run(straight, resumed[0])


def _jaxbed(args, folder: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "jaxbed", *args], cwd=folder,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})


def _wait_for(condition, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    start = time.monotonic()
    while not condition():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - start < timeout
        time.sleep(0.05)


def _stopped(proc: subprocess.Popen, signals, pause: float = 0.0) -> str:
    """Send `signals` (`pause` s apart); the process's stderr once it has ended with 130."""
    for k, kind in enumerate(signals):
        if k:
            time.sleep(pause)
        proc.send_signal(kind)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130 and "Traceback" not in err, err
    return err


def test_a_cli_run_stopped_again_and_again_goes_on_as_the_run_never_stopped(tmp_path):
    """Real processes: `jaxbed run` stopped by SIGINT once it has its first checkpoint, then
    resumed by the command its hint names and stopped by SIGTERM, then resumed to its end: its
    series equals that of a run never stopped."""
    toml = _scene_file(tmp_path, 1.0)  # far longer than the test: only the signals end it
    out = tmp_path / "out"
    proc = _jaxbed(["run", str(toml), "--out", str(out), "--no-plots"], tmp_path)
    _wait_for((out / "tiny.checkpoint-00000001.h5").exists, proc)
    err = _stopped(proc, [signal.SIGINT])
    assert "SIGINT: stopping after this chunk" in err and "run 'tiny' stopped at t = " in err
    go_on = err.strip().splitlines()[-1].split("to go on: ")[1].split()
    assert go_on == ["jaxbed", "run", str(toml), "--out", str(out), "--resume"]
    done = Checkpoints.paths(out, "tiny")
    proc = _jaxbed([*go_on[1:], "--no-plots"], tmp_path)
    _wait_for(lambda: Checkpoints.paths(out, "tiny") != done, proc)
    err = _stopped(proc, [signal.SIGTERM])
    assert "resumed at t = " in err and "SIGTERM: stopping after this chunk" in err
    scene = load_scene(toml)
    t_end = Checkpoints.latest(out, "tiny")[0].time + 2 * 2e-4
    resumed = simulate.run_scene(scene, out, t_end=t_end, progress=False, resume=True)
    straight = simulate.run_scene(scene, tmp_path / "straight", t_end=t_end, progress=False)
    a, b = _series(straight[0]), _series(resumed[0])
    assert a.keys() == b.keys() and len(a["time"]) >= 4
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_a_second_ctrl_c_aborts_at_once(tmp_path):
    """Chunks of 50 000 steps (seconds here): the second SIGINT ends the process within one."""
    toml = _scene_file(tmp_path, 1.0)
    toml.write_text(toml.read_text().replace("frame_interval = 2e-4", "frame_interval = 5e-3"))
    out = tmp_path / "out"
    proc = _jaxbed(["run", str(toml), "--out", str(out), "--no-plots"], tmp_path)
    _wait_for((out / "tiny.checkpoint-00000001.h5").exists, proc)
    start = time.monotonic()
    err = _stopped(proc, [signal.SIGINT, signal.SIGINT], pause=0.3)
    assert "aborted at once" in err and time.monotonic() - start < 5.0, err
    assert [p.name for p in Checkpoints.paths(out, "tiny")] == ["tiny.checkpoint-00000001.h5"]


def test_a_second_ctrl_c_while_a_stopped_run_exits_aborts_quietly(tmp_path):
    """The race CI met: the first SIGINT lands as a chunk ends, the run stops, and the second
    lands in the interpreter's teardown. It must end the process with 130 and one line, not a
    KeyboardInterrupt traceback from an atexit hook."""
    script = tmp_path / "exiting.py"
    script.write_text(textwrap.dedent("""
        import atexit, os, signal, sys, time
        from jaxbed import cli, driver

        def slow_teardown():  # as JAX's backend clean-up, with a Ctrl-C arriving during it
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(2.0)

        def stopped_run(args):
            raise driver.Interrupted("run 'tiny' stopped at t = 0.005 s; checkpoint x.h5")

        atexit.register(slow_teardown)
        cli._run = stopped_run
        sys.exit(cli.main(["run", "tiny.toml"]))
    """))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert proc.returncode == 130 and "Traceback" not in proc.stderr, proc.stderr
    assert "stopped at t = 0.005 s" in proc.stderr and "aborted at once" in proc.stderr


def test_resume_without_a_checkpoint_starts_from_the_beginning_and_says_so(straight, tmp_path,
                                                                          capsys):
    scene = load_scene(_scene_file(tmp_path, CHUNKS * 2e-4))
    paths = simulate.run_scene(scene, tmp_path / "new", resume=True)
    assert "tiny: no checkpoint in " in capsys.readouterr().err
    _assert_same_run(straight, paths[0])


def test_resume_with_a_later_t_end_extends_a_finished_run(straight, tmp_path):
    scene = load_scene(_scene_file(tmp_path, 3 * 2e-4))
    out = tmp_path / "out"
    simulate.run_scene(scene, out, progress=False)
    with pytest.raises(ValueError, match=r"t_end = 0.0003 s, but the run to resume is at t = 0.0006"):
        simulate.run_scene(scene, out, progress=False, resume=True, t_end=3e-4)
    extended = simulate.run_scene(scene, out, progress=False, resume=True, t_end=CHUNKS * 2e-4)
    _assert_same_run(straight, extended[0])


@pytest.fixture(scope="module")
def checkpointed(tmp_path_factory):
    """A finished tiny run with a checkpoint after every chunk (the newest two kept)."""
    folder = tmp_path_factory.mktemp("checkpointed")
    scene = load_scene(_scene_file(folder, CHUNKS * 2e-4))
    simulate.run_scene(scene, folder / "out", progress=False, checkpoint_chunks=1,
                       checkpoint_seconds=None)
    return scene, folder / "out"


@pytest.mark.parametrize("keep", [0, 8, 512, 0.5, -16])  # bytes kept (a fraction: of the file)
def test_a_truncated_newest_checkpoint_falls_back_to_the_older_one(checkpointed, straight,
                                                                   tmp_path, keep):
    scene, out = checkpointed
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    (copy / "tiny_final.h5").unlink()
    older, newest = Checkpoints.paths(copy, "tiny")
    data = newest.read_bytes()
    newest.write_bytes(data[:int(keep * len(data)) if isinstance(keep, float) else keep])
    with pytest.warns(DamagedCheckpointWarning, match=rf"damaged checkpoint {newest.name} \(.*"
                                                      rf"\): resuming from {older.name} instead"):
        resumed = simulate.run_scene(scene, copy, progress=False, resume=True)
    _assert_same_run(straight, resumed[0])


def test_no_intact_checkpoint_and_a_damaged_record_are_named_in_one_line(checkpointed,
                                                                          tmp_path):
    scene, out = checkpointed
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    for path in Checkpoints.paths(copy, "tiny"):
        path.write_bytes(b"")
    with pytest.raises(ValueError, match=r"no intact checkpoint of 'tiny': tiny.checkpoint-"):
        simulate.run_scene(scene, copy, progress=False, resume=True)
    shutil.rmtree(copy)
    shutil.copytree(out, copy)
    record = copy / "tiny.h5"
    record.write_bytes(record.read_bytes()[:1000])
    with pytest.raises(OSError, match=r"tiny.h5: the record cannot be reopened to resume .*; "
                                      r"--overwrite starts the run again$"):
        simulate.run_scene(scene, copy, progress=False, resume=True)
