"""The command line (`jaxbed run | scenes`): a run records and plots; errors are one line."""

import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import jaxbed
from jaxbed import cli, io
from jaxbed.scenes import list_scenes

BUILTINS = list(list_scenes())

RNG = np.random.default_rng(7)


def test_cli_run_records_and_plots(tmp_path, monkeypatch, capsys):
    """`jaxbed run` loads the scene, hands it to run_scene, then plots the record it wrote."""
    calls = []

    def run_scene(scene, out_dir, t_end=None):  # stands in for the engine: writes a record
        calls.append((scene.name, Path(out_dir), t_end))
        n = scene.particles.count
        h5 = Path(out_dir) / f"{scene.name}.h5"
        with io.Recorder(h5, scene.name, {"config": scene.as_dict()}) as rec:
            for k in range(3):
                pos = RNG.uniform(0, 1, (n, 3)) * np.asarray(scene.dem.box)
                rec.write_frame(t_end * k / 2, {"position": pos, "radius": np.full(n, 3e-5),
                                                "coordination": RNG.integers(0, 7, n)})
                rec.append_series(time=t_end * k / 2, kinetic_energy=10.0**-k, mean_coordination=k)
        return [h5, rec.xdmf_path]

    monkeypatch.setitem(sys.modules, "jaxbed.simulate", types.SimpleNamespace(run_scene=run_scene))
    assert cli.main(["run", "demo", "--out", str(tmp_path), "--t-end", "0.004"]) == 0
    assert calls == [("demo", tmp_path, 0.004)]
    printed = capsys.readouterr().out.split()
    names = sorted(Path(p).name for p in printed)
    assert names == ["demo.h5", "demo.xdmf", "demo_coordination.png", "demo_series.png",
                     "demo_side.png"]
    from matplotlib.image import imread
    for p in printed:
        assert Path(p).exists()
        if p.endswith(".png"):
            assert imread(p).shape[0] > 100


def test_cli_lists_the_builtin_scenes(capsys):
    assert cli.main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(BUILTINS)
    assert "34952" in lines[BUILTINS.index("wilson2016")]


def test_cli_bad_scene_is_one_line_and_nonzero(capsys):
    """Through `python -m jaxbed`, as a user sees it: no traceback. (One subprocess: each spends
    its seconds importing jax; a bad argument is checked in-process, by the same parser.)"""
    root = Path(jaxbed.__file__).parents[1]
    proc = subprocess.run([sys.executable, "-m", "jaxbed", "run", "nosuch"], cwd=root,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and proc.stdout == ""
    assert "jaxbed: error: unknown scene 'nosuch'" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1
    with pytest.raises(SystemExit) as exit_:
        cli.main(["run", "demo", "--t-end", "0"])
    out, err = capsys.readouterr()
    assert exit_.value.code == 2 and out == "" and "must be > 0 s" in err and "Traceback" not in err


def test_cli_help_describes_run(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["run", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--t-end" in out and "--out" in out and "default: demo" in out
