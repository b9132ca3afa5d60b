"""Compact restarts: a run stopped on one machine goes on from its committed restart in a
fresh folder as if it had never stopped; damaged or foreign files are one-line errors."""

import dataclasses
import json
import shutil
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

from jaxbed import fields, io, restart, simulate
from jaxbed.cli import main
from jaxbed.model import load_state
from jaxbed.scenes import load_scene, with_settings

UNCOMPARED = ("wall_seconds", "particle_steps_per_second")


def _demo():
    """The demo bed (coupled, adhesive, 300 particles), in a third of its column so that it
    packs at once (about 90 contacts and 40 wall contacts at 2 ms), 4 chunks of 1 ms."""
    return with_settings(load_scene("demo"), {"box.lz": 0.72e-3, "run.t_end": 4e-3,
                                              "run.frame_interval": 1e-3})


class _Stopped(Exception):
    pass


def _stop_after(chunks):
    def observer(model, state, stats):
        if stats.counters.chunks == chunks:
            raise _Stopped
    return observer


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The demo run straight through, and the same run stopped after its second chunk (its
    checkpoint of that chunk written) and packed into a restarts folder."""
    root = tmp_path_factory.mktemp("restart")
    scene = _demo()
    straight = simulate.run_scene(scene, root / "straight", progress=False)
    stopped = root / "stopped"
    with pytest.raises(_Stopped):
        simulate.run_scene(scene, stopped, progress=False, checkpoint_seconds=None,
                           checkpoint_chunks=1, observers=(_stop_after(2),))
    assert main(["pack", str(stopped), "--to", str(root / "restarts")]) == 0
    return scene, root, straight


def test_a_run_resumes_in_a_fresh_folder_from_its_restart(runs):
    """Only the restarts folder travels (a fresh clone has no out/): the resumed run's
    measurement fields over the whole run, its own series and its final state equal the
    uninterrupted run's to 1e-12."""
    scene, root, straight = runs
    packed = restart.path_of(root / "restarts", scene.name)
    assert packed.stat().st_size < 200_000
    clone = root / "clone"
    shutil.copytree(root / "restarts", clone / "restarts")
    resumed = simulate.run_scene(scene, clone / "out", progress=False, resume=True,
                                 restarts=clone / "restarts")
    a, b = fields.record_fields(straight[0]), fields.record_fields(resumed[0])
    assert a.keys() == b.keys() and len(b["times"]) == len(a["times"]) == 4
    for name in a:
        if name != "wall_seconds":
            np.testing.assert_allclose(b[name], a[name], rtol=1e-12, atol=0, err_msg=name)
    mine, theirs = io.read_series(resumed[0]), io.read_series(straight[0])
    assert len(mine["time"]) == 2 and len(theirs["time"]) == 4
    for name in set(theirs) - set(UNCOMPARED):
        np.testing.assert_allclose(mine[name], theirs[name][2:], rtol=1e-12, atol=1e-300,
                                   err_msg=name)
    # the final states, as a restart holds them: particles, active contacts by pair, gas
    final = {k: restart.compact_arrays(load_state(path)) for k, path in
             (("straight", straight[2]), ("resumed", resumed[2]))}
    assert final["straight"].keys() == final["resumed"].keys()
    for name in set(final["straight"]) - set(UNCOMPARED):
        np.testing.assert_allclose(final["resumed"][name], final["straight"][name], rtol=1e-12,
                                   atol=1e-300, err_msg=name)


def test_a_restart_holds_only_the_active_contacts(runs):
    scene, root, _ = runs
    packed = restart.read(restart.path_of(root / "restarts", scene.name))
    a = packed.arrays
    assert packed.meta["time"] == pytest.approx(2e-3, rel=1e-6)
    assert a["position"].dtype == np.float64 and a["position"].shape == (300, 3)
    assert 50 < len(a["pair_first"]) < 300 * 12 and len(a["wall_first"]) > 20
    assert np.all(a["pair_first"] > a["pair_second"])  # i the larger index
    assert np.all(np.any(a["pair_spring"] != 0, axis=1) | (a["pair_net_normal"] != 0))
    assert packed.fields["times"].tolist() == pytest.approx([1e-3, 2e-3], abs=1e-9)


def test_a_damaged_or_foreign_restart_is_one_line_error(runs, tmp_path):
    scene, root, _ = runs
    good = restart.path_of(root / "restarts", scene.name)
    data = good.read_bytes()
    cases = {"truncated": (data[: len(data) // 2], "not a readable restart"),
             "empty": (b"", "not a readable restart"),
             "text": (b"position,velocity\n", "not a readable restart"),
             "empty_zip": (b"PK\x05\x06" + bytes(18), r"not a jaxbed restart \(no header\)")}
    for name, (content, message) in cases.items():
        path = tmp_path / f"{name}{restart.SUFFIX}"
        path.write_bytes(content)
        with pytest.raises(restart.RestartError, match=message) as err:
            restart.read(path)
        assert "\n" not in str(err.value)
    other = tmp_path / f"other{restart.SUFFIX}"
    np.savez_compressed(other, position=np.zeros((2, 3)))
    with pytest.raises(restart.RestartError, match="not a jaxbed restart"):
        restart.read(other)
    with np.load(good) as npz:
        entries = dict(npz)
    header = json.loads(bytes(entries["header"]).decode())
    for change, message in (({"version": restart.VERSION + 1}, "format version"),
                            ({"format": "elsewhere"}, "not a jaxbed restart")):
        path = tmp_path / f"changed{restart.SUFFIX}"
        np.savez(path, **{**entries, "header": np.frombuffer(
            json.dumps({**header, **change}).encode(), np.uint8)})
        with pytest.raises(restart.RestartError, match=message):
            restart.read(path)
    path = tmp_path / f"tampered{restart.SUFFIX}"
    np.savez(path, **{**entries, "velocity": entries["velocity"] * 1.5})
    with pytest.raises(restart.RestartError, match="checksum of 'velocity' differs"):
        restart.read(path)
    with pytest.raises(restart.RestartError, match="no such restart"):
        restart.read(tmp_path / "absent.restart.npz")
    assert zipfile.is_zipfile(good)


def test_a_restart_of_another_set_up_is_refused(runs, tmp_path):
    scene, root, _ = runs
    other = dataclasses.replace(scene, material=scene.material.replace(friction=0.1))
    with pytest.raises(ValueError, match="another set-up"):
        simulate.run_scene(other, tmp_path, progress=False, resume=True,
                           restarts=root / "restarts")


def test_packing_a_record_its_run_still_writes_names_the_way_out(runs, tmp_path):
    """HDF5 locks a record its run writes: packing then says to stop the run first."""
    scene, root, _ = runs
    record = root / "stopped" / f"{scene.name}.h5"
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import sys, time, h5py
        f = h5py.File({str(record)!r}, "a")
        print("open", flush=True)
        time.sleep(60)
    """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        with pytest.raises(OSError, match=r"cannot be read while its run writes it .*; stop the "
                                          r"run \(Ctrl-C or SIGTERM: it writes its checkpoint "
                                          r"first\), then pack$"):
            simulate.write_restart(root / "stopped", scene.name, tmp_path)
    finally:
        holder.kill()
        holder.wait()
