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

    def run_scene(scene, out_dir, t_end=None, **options):  # stands in for the engine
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
    lines = capsys.readouterr().out.splitlines()  # a line of size and cost, one of description
    assert [line.split()[0] for line in lines[::2]] == list(BUILTINS)
    wilson = lines[2 * BUILTINS.index("wilson2016")]
    assert "34952 particles" in wilson and "gas 2 × 20 × 50 cells" in wilson and "hours" in wilson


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


def _fails(capsys, argv, code=2, usage=False):
    """The error message of `jaxbed argv`: exit `code`, no traceback, one line (after the usage
    line of a malformed argument, `usage`)."""
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    out, err = capsys.readouterr()
    assert exit_.value.code == code and out == "" and "Traceback" not in err, err
    message = err.splitlines()[-1]
    assert message.startswith("jaxbed") and (usage or err.count("\n") == 1), err
    return message


def test_cli_refuses_bad_outputs_and_settings_with_one_line(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert "is a file; name a directory" in _fails(capsys, ["run", "--out", str(a_file)])
    (tmp_path / "demo.h5").write_text("")
    assert "exists: --resume to continue" in _fails(capsys, ["run", "--out", str(tmp_path)])
    assert "--set: [material] Material.friction = -1.0: must be >= 0" in _fails(
        capsys, ["run", "--set", "material.friction=-1", "--out", str(tmp_path / "new")])
    assert "unknown key gas.inlet.speed" in _fails(
        capsys, ["run", "--set", "gas.inlet.speed=0.1", "--out", str(tmp_path / "new")])
    assert "write KEY=VALUE" in _fails(capsys, ["run", "--set", "friction"], usage=True)
    assert "not allowed with argument --resume" in _fails(capsys, ["run", "--resume",
                                                                   "--overwrite"], usage=True)


def test_cli_set_changes_any_scene_key(monkeypatch, tmp_path):
    seen = []
    monkeypatch.setattr(cli, "_run_scene_and_plots", lambda scene, args: seen.append(scene) or 0)
    assert cli.main(["run", "demo", "--out", str(tmp_path), "--set", "material.friction=0.1",
                     "--set", "gas.inlet.velocity=3e-2", "--set", "contact.adhesion=none",
                     "--set", "run.record_contacts=true"]) == 0
    (scene,) = seen
    assert scene.material.friction == 0.1 and scene.gas.inlet.velocity == 0.03
    assert scene.dem.model.adhesion == "none" and scene.run.record_contacts


def test_a_failed_run_is_one_line_with_what_to_change(monkeypatch, tmp_path, capsys):
    from jaxbed.guard import StabilityError

    def unstable(scene, args):
        raise StabilityError("Δt = 1e-6 s resolves the contact period with 3 steps")

    monkeypatch.setattr(cli, "_run_scene_and_plots", unstable)
    err = _fails(capsys, ["run", "demo", "--out", str(tmp_path)], code=3)
    assert "resolves the contact period" in err and "to change: lower run.dt" in err


def test_cli_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.startswith("jaxbed ")



def test_cli_lists_the_builtin_studies(capsys):
    assert cli.main(["studies"]) == 0
    out = capsys.readouterr().out
    for name in ("elastic_modulus", "friction", "jet", "pressure_ramp", "restitution"):
        assert f"{name}: " in out
    assert "members of bubbling" in out and "here" in out
    assert "pressure_ramp_narrow_slow: 1 member of bubbling" in out


def _run_python(program: str) -> str:
    done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1], timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_listing_scenes_and_studies_imports_no_jax():
    """`jaxbed scenes` and `jaxbed studies` check every scene and plan its Δt and cost on the
    host without importing JAX or jax-md (a fresh process), and so do `--help` and
    `--version`."""
    out = _run_python(
        "import contextlib, io, sys\n"
        "from jaxbed import cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert cli.main(['scenes']) == 0 and cli.main(['studies']) == 0\n"
        "    for argv in (['--help'], ['--version']):\n"
        "        try:\n"
        "            cli.main(argv)\n"
        "        except SystemExit as done:\n"
        "            assert done.code in (0, None)\n"
        "print('IMPORTED', sorted(m for m in ('jax', 'jaxlib', 'jax_md') if m in sys.modules))\n")
    assert "IMPORTED []" in out, out[-500:]


def test_listing_after_jax_is_imported_compiles_nothing():
    """With JAX already imported (a notebook's case), the listings still plan on the host: no
    XLA compilation (counted through `jax.monitoring`)."""
    out = _run_python(
        "import jax.monitoring, contextlib, io\n"
        "compiled = []\n"
        "jax.monitoring.register_event_duration_secs_listener(\n"
        "    lambda name, secs, **kw: compiled.append(name) if 'backend_compile' in name else None)\n"
        "from jaxbed import cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    assert cli.main(['scenes']) == 0 and cli.main(['studies']) == 0\n"
        "print('COMPILED', len(compiled))\n")
    assert "COMPILED 0" in out, out[-500:]


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_goes_before_or_after_the_subcommand(where):
    argv = ["run", "--set", "gas.inlet.velocity=1e9"]
    argv = ["--debug", *argv] if where == "before" else [*argv, "--debug"]
    with pytest.raises(ValueError, match="gas.inlet.velocity = 1000000000.0: must be <= 4.6 m/s"):
        cli.main(argv)  # --debug: the error itself, its traceback kept


def test_cli_study_report_prints_each_drifting_member_on_one_line(monkeypatch, tmp_path,
                                                                  capsys):
    """`jaxbed study report` prints the report's `DriftWarning`s as one line each on stderr."""
    import warnings

    from jaxbed.report import DriftWarning

    def study_report(out):
        warnings.warn("x-01: bed_height still moving", DriftWarning, stacklevel=2)
        return [out / "report.json"]

    monkeypatch.setattr("jaxbed.report.study_report", study_report)
    assert cli.main(["study", "report", str(tmp_path)]) == 0
    assert "jaxbed: warning: x-01: bed_height still moving\n" in capsys.readouterr().err


def test_cli_study_runs_the_study_then_reports(monkeypatch, tmp_path, capsys):
    """`jaxbed study run` hands the loaded study to run_study (and the report with --report);
    `jaxbed study report DIR` writes the report of a folder, `jaxbed study export DIR --to
    DEST` exports it."""
    calls = []
    monkeypatch.setattr("jaxbed.study.run_study",
                        lambda study, out, members, batched, restarts: calls.append(
                            ("run", study.name, out, members, batched, restarts))
                        or [out / "a.h5"])
    monkeypatch.setattr("jaxbed.report.study_report",
                        lambda out: calls.append(("report", out)) or [out / "report.json"])
    monkeypatch.setattr("jaxbed.report.export_study",
                        lambda out, to: calls.append(("export", out, to)) or [to / "study.json"])
    assert cli.main(["study", "run", "restitution", "--out", str(tmp_path), "--report"]) == 0
    assert cli.main(["study", "report", str(tmp_path)]) == 0
    assert cli.main(["study", "export", str(tmp_path), "--to", str(tmp_path / "kept")]) == 0
    assert cli.main(["study", "run", "restitution", "--out", str(tmp_path),
                     "--members", "1,restitution-03"]) == 0
    assert cli.main(["study", "run", "restitution", "--out", str(tmp_path), "--batched"]) == 0
    assert cli.main(["study", "run", "restitution", "--out", str(tmp_path), "--restarts",
                     str(tmp_path / "packed")]) == 0
    packed = Path("benchmarks") / "restarts"  # the repository's folder, from its root
    assert calls == [("run", "restitution", tmp_path, None, False, packed), ("report", tmp_path),
                     ("report", tmp_path), ("export", tmp_path, tmp_path / "kept"),
                     ("run", "restitution", tmp_path, [1, "restitution-03"], False, packed),
                     ("run", "restitution", tmp_path, None, True, packed),
                     ("run", "restitution", tmp_path, None, False, tmp_path / "packed")]
    err = capsys.readouterr().err
    assert "study restitution: 4 members of scene bubbling, 4 to run" in err
    assert "study restitution: 4 members of scene bubbling, 2 to run" in err
    assert "  restitution-01 (material.restitution = 0.7): 7600 particles" in err
    assert err.count("restitution-00 (") == 3  # in the three runs of all members only


def test_cli_study_run_prints_each_members_timestep(tmp_path, monkeypatch, capsys):
    """Members that vary the modulus differ in Δt (∝ E^-2/5), and `study run` says so."""
    monkeypatch.setattr("jaxbed.study.run_study", lambda *args, **kwargs: [])
    assert cli.main(["study", "run", "elastic_modulus", "--out", str(tmp_path),
                     "--members", "0,1,elastic_modulus-04"]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 4 and lines[0].endswith("3 to run")
    dts = [float(line.split("Δt ≈ ")[1].split(" s")[0]) for line in lines[1:]]
    assert dts[0] == dts[1] and dts[2] < 0.5 * dts[0]  # 3.16e7, 3.16e7 and 3.16e8 Pa


def test_cli_bad_study_is_one_line_and_nonzero(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["study", "run", "nosuch", "--out", str(tmp_path)])
    assert exit_.value.code == cli.EXIT_USAGE
    assert capsys.readouterr().err.strip().startswith("jaxbed: error: unknown study 'nosuch'")
    with pytest.raises(SystemExit) as exit_:
        cli.main(["study", "report", str(tmp_path)])
    assert exit_.value.code == cli.EXIT_USAGE
    assert "no study.json" in capsys.readouterr().err


def test_an_interrupted_command_names_the_one_that_goes_on(monkeypatch, capsys):
    """Ctrl-C (KeyboardInterrupt, or a run's `driver.Interrupted`) exits 130 with the command
    that continues: a study's own run with its members, a run with --resume."""
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("jaxbed.study.run_study", interrupted)
    monkeypatch.setattr("jaxbed.report.study_report", interrupted)
    with pytest.raises(SystemExit) as exit_:
        cli.main(["study", "run", "restitution", "--out", "x", "--members", "1,restitution-03"])
    assert exit_.value.code == 130
    assert capsys.readouterr().err.endswith(
        "to go on: jaxbed study run restitution --out x --members 1,restitution-03\n")
    with pytest.raises(SystemExit):
        cli.main(["study", "report", "x"])
    assert capsys.readouterr().err.endswith("to go on: run the command again\n")


def test_cli_calibrate_soft_prints_the_fit_as_a_material_table(monkeypatch, tmp_path, capsys):
    """`jaxbed calibrate soft`: the fit and its rules with their residuals, the fit as a scene's
    [material] table that loads back, and JSON. The fit itself is tested in
    tests/test_reduced_stiffness.py; here it is a stand-in, so the test is quick."""
    import json
    import tomllib

    from jaxbed import Material
    from jaxbed.calibrate import reduced

    seen = {}

    def fake_fit(target, modulus, d, *, sample, model, cohesion_weight):
        seen.update(target=target, modulus=modulus, d=d, impacts=sample.speeds.size,
                    adhesion=model.adhesion)
        soft = target.replace(youngs_modulus=modulus, work_of_adhesion=1e-5, friction=0.36)
        rules = {"unscaled": (target.replace(youngs_modulus=modulus), 0.28, 1.0),
                 "velocity_scale": (soft, 4.7e-3, 0.158)}
        return reduced.ReducedStiffnessFit(soft, 3.5e-3, 0.158, rules, critical_velocity={},
                                           loss_history=[1.0], iterations=7, converged=True)

    monkeypatch.setattr(reduced, "reduced_stiffness", fake_fit)
    out_json = tmp_path / "soft.json"
    assert cli.main(["calibrate", "soft", "--modulus", "3.162e6", "--speeds", "2", "--set",
                     "material.youngs_modulus=3.162e8", "--set", "contact.adhesion='jkr'",
                     "--json", str(out_json)]) == 0
    assert seen["modulus"] == 3.162e6 and seen["adhesion"] == "jkr" and seen["impacts"] == 8
    assert seen["target"].youngs_modulus == 3.162e8 and seen["d"] == pytest.approx(60e-6)
    out = capsys.readouterr().out
    assert "velocity_scale  rms mismatch 4.70e-03, pull-off force 0.158" in out
    table = tomllib.loads(out[out.index("[material]"):out.index("wrote")])["material"]
    material = Material(**table)
    assert material.youngs_modulus == 3.162e6 and material.work_of_adhesion == 1e-5
    assert material.restitution == pytest.approx(0.85, rel=1e-5)
    written = json.loads(out_json.read_text())
    assert written["candidates"]["fit"]["residual"] == 3.5e-3 and written["adhesion"] == "jkr"


def test_cli_calibrate_soft_refuses_bad_input_with_one_line(capsys):
    assert "must be below the target's 3.162e+07 Pa" in _fails(
        capsys, ["calibrate", "soft", "--modulus", "1e9"])
    assert "must be > 0 Pa" in _fails(capsys, ["calibrate", "soft", "--modulus", "-1"],
                                      usage=True)
    assert "without adhesion a softer particle collides" in _fails(
        capsys, ["calibrate", "soft", "--modulus", "1e6", "--set", "contact.adhesion='none'"])
