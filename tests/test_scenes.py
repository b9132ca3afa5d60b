"""Scenes: the built-ins match the paper (docs/model.md §1), and bad TOML gets one clear error."""

import dataclasses
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from scipy.stats import truncnorm

import jaxbed
from jaxbed import cli, materials, neighbors
from jaxbed.scenes import Particles, SceneError, list_scenes, load_scene, scene_from_dict

BUILTINS = ("demo", "jet", "jet_small", "pressure_ramp", "pressure_ramp_small", "settle",
            "settle_4400", "wilson2016")


def scene_toml(**tables):
    """A valid minimal scene, with tables replaced or extended: table=dict(...) or table=None."""
    base = {"particles": {"count": 100},
            "box": {"lx": 0.36e-3, "ly": 1.8e-3, "lz": 3.6e-3},  # whole gas cells
            "run": {"t_end": 0.01, "frame_interval": 1e-3}}
    for name, value in tables.items():
        base[name] = value if name in ("name", "description") else {**base.get(name, {}), **value}
    return base


def test_builtins_load_and_are_listed():
    scenes = list_scenes()
    assert tuple(scenes) == BUILTINS
    assert all(len(d) > 10 for d in scenes.values())
    for name in BUILTINS:
        scene = load_scene(name)
        assert scene.name == name
        assert scene_from_dict(scene.as_dict()) == scene  # the dict layout is the TOML layout
        hash(scene)  # static configuration: hashable


def test_wilson2016_is_table_1():
    s = load_scene("wilson2016")
    assert s.particles.count == 34952
    assert (s.particles.mean_diameter, s.particles.sd_diameter) == (60e-6, 6e-6)
    assert (s.particles.min_diameter, s.particles.max_diameter) == (47.6e-6, 72.4e-6)
    assert (s.box.lx, s.box.ly, s.box.lz) == (0.36e-3, 3.6e-3, 9e-3)
    m = s.material
    assert (m.youngs_modulus, m.poisson_ratio, m.density, m.restitution, m.friction,
            m.work_of_adhesion, m.equilibrium_distance) == (3.162e7, 0.33, 2200.0, 0.85, 0.35, 5e-5, 5e-10)
    assert abs(float(materials.bond_number(m, 60e-6)) - 1.9) < 0.1  # the text's B ≈ 1.9 (§1)
    assert s.physics.gas and s.physics.adhesion == "constant" and s.physics.friction
    g = s.gas
    assert (g.density, g.viscosity, g.dt, g.inlet_velocity) == (0.7118, 25.04e-6, 2e-4, 0.02)
    cells = [round(length / g.cell_size) for length in (s.box.lx, s.box.ly, s.box.lz)]
    assert cells == [2, 20, 50]


def test_gas_scenes_of_the_paper():
    ramp = load_scene("pressure_ramp")
    assert ramp.particles.count == 19244 and ramp.gas.inlet_velocity == 0.025
    assert ramp.gas.ramp_time > 0 and ramp.run.t_end >= ramp.gas.ramp_time
    jet = load_scene("jet")
    assert (jet.gas.jet_velocity, jet.gas.jet_width) == (0.05, 0.9e-3)
    assert jet.particles.count == 34952


@pytest.mark.parametrize("name", BUILTINS)
def test_builtins_keep_the_jax_md_cell_list(name):
    """docs/facts.md: jax-md uses its cell list only with >= 3 cells of cutoff + skin on every axis."""
    s = load_scene(name)
    cell = s.particles.max_diameter + neighbors.candidate_skin(s.run.skin, s.run.list_skin)
    assert min(math.floor(length / cell) for length in (s.box.lx, s.box.ly, s.box.lz)) >= 3


def test_demo_is_a_small_fluidized_bed_and_settle_a_small_bed_without_gas():
    demo = load_scene("demo")
    assert demo.particles.count <= 500 and demo.physics.gas and demo.physics.gravity
    assert demo.gas.inlet_velocity > 0 and demo.material.youngs_modulus == 3.162e6
    settle = load_scene("settle")
    assert 400 <= settle.particles.count <= 1000 and not settle.physics.gas
    assert settle.material == jaxbed.Material()  # Table 1


def test_mean_volume_of_the_truncated_gaussian():
    p = Particles(count=1)
    a = (p.min_diameter - p.mean_diameter) / p.sd_diameter
    b = (p.max_diameter - p.mean_diameter) / p.sd_diameter
    d3 = truncnorm(a, b, loc=p.mean_diameter, scale=p.sd_diameter).moment(3)
    assert p.mean_volume() == pytest.approx(math.pi / 6 * d3, rel=1e-7)
    mono = Particles(count=1, sd_diameter=0.0)
    assert mono.mean_volume() == pytest.approx(math.pi / 6 * 60e-6**3, rel=1e-12)


def test_a_scene_file_loads_by_path_with_its_stem_as_name(tmp_path):
    path = tmp_path / "my_bed.toml"
    path.write_text(textwrap.dedent("""
        description = "mine"
        [particles]
        count = 100
        [box]
        lx = 0.36e-3
        ly = 1.8e-3
        lz = 3e-3
        [run]
        t_end = 1     # integers are fine for floats
        frame_interval = 1e-3
        dt = 1e-7
        [material]
        youngs_modulus = 3.16e8
    """))
    s = load_scene(path)
    assert s.name == "my_bed" and s.run.t_end == 1.0 and isinstance(s.run.t_end, float)
    assert s.run.dt == 1e-7 and s.run.steps_per_period is None
    assert s.material.youngs_modulus == 3.16e8 and s.material.restitution == 0.85
    assert load_scene("demo").run.steps_per_period == 50  # the §7 default when no dt


@pytest.mark.parametrize("tables, message", [
    ({"particles": {"cout": 5}}, r"unknown key particles.cout; \[particles\] allows: count, mean_diameter"),
    ({"boxes": {}}, r"unknown key 'boxes'; a scene allows: name, description, particles"),
    ({"particles": {"count": 1.5}}, r"particles.count = 1.5: must be an integer"),
    ({"physics": {"friction": "yes"}}, r"physics.friction = 'yes': must be true or false"),
    ({"run": {"t_end": "1"}}, r"run.t_end = '1': must be a number"),
    ({"box": {"lx": True}}, r"box.lx = True: must be a number"),
    ({"run": {"t_end": -1.0}}, r"run.t_end = -1.0: must be > 0 s"),
    ({"run": {"frame_interval": 0.1}}, r"run.frame_interval = 0.1: must lie in \(0, t_end"),
    ({"run": {"dt": 1e-7, "steps_per_period": 50}}, r"either dt .* or steps_per_period"),
    ({"run": {"t_end": math.inf}}, r"run.t_end = inf: must be finite"),
    ({"material": {"restitution": 1.5}}, r"\[material\] Material.restitution = 1.5: must lie in \(0, 1\]"),
    ({"material": {"stiffness": 1.0}},
     r"unknown key material.stiffness; \[material\] allows: youngs_modulus"),
    ({"physics": {"adhesion": "jkr"}}, r"physics.adhesion = 'jkr': choose one of constant, dmt, none"),
    ({"physics": {"coulomb": "x"}}, r"physics.coulomb = 'x': choose one of tsuji, net, offset"),
    ({"particles": {"min_diameter": 70e-6, "max_diameter": 50e-6}}, r"max_diameter = 5e-05: must be >= min"),
    ({"particles": {"count": 20000}}, r"particles.count = 20000: the particles would fill .* random close"),
    ({"box": {"lx": 0.1e-3}}, r"box.lx = 0.0001: must be >= 2 × \(max_diameter \+ list skin\)"),
    ({"physics": {"gas": True}, "box": {"ly": 1.7e-3}},
     r"box.ly = 0.0017: must be a whole number of gas cells"),
    ({"physics": {"gas": True}, "gas": {"jet_velocity": 0.05}}, r"gas.jet_width = 0.0: must be > 0 when jet"),
    ({"name": "../evil"}, r"name = '../evil': must be a file-name-safe word"),
])
def test_invalid_scenes_name_the_key_and_the_rule(tables, message):
    with pytest.raises(SceneError, match=message):
        scene_from_dict(scene_toml(**tables), name="t")


def test_missing_required_keys():
    data = scene_toml()
    del data["run"]["t_end"]
    with pytest.raises(SceneError, match=r"missing key run.t_end"):
        scene_from_dict(data, name="t")
    with pytest.raises(SceneError, match=r"missing table \[box\]"):
        scene_from_dict({k: v for k, v in scene_toml().items() if k != "box"}, name="t")


def test_a_large_skin_warns_about_the_all_pairs_fallback():
    with pytest.warns(UserWarning, match="fewer than 3 neighbour cells"):
        scene_from_dict(scene_toml(run={"skin": 50e-6}), name="t")
    with pytest.warns(UserWarning, match="fewer than 3 neighbour cells"):
        scene_from_dict(scene_toml(run={"skin": 2e-6, "list_skin": 50e-6}), name="t")


def test_the_list_skin_may_not_be_below_the_skin():
    with pytest.raises(SceneError, match=r"run.list_skin = 1e-06: must be >= run.skin"):
        scene_from_dict(scene_toml(run={"skin": 2e-6, "list_skin": 1e-6}), name="t")


def test_file_errors_say_which_file(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("[particles\ncount = 1\n")
    with pytest.raises(SceneError, match=r"broken.toml: not valid TOML"):
        load_scene(bad)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[particles]\ncount = 100\nsize = 3\n"
                     "[box]\nlx = 1\nly = 1\nlz = 1\n[run]\nt_end = 1\nframe_interval = 1\n")
    with pytest.raises(SceneError, match=r"wrong.toml: unknown key particles.size"):
        load_scene(wrong)
    with pytest.raises(SceneError,
                       match=r"unknown scene 'nosuch': no such file, and not a built-in \(demo, jet"):
        load_scene("nosuch")


def test_scenes_are_frozen():
    s = load_scene("demo")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.run.t_end = 1.0


# --- command line ---------------------------------------------------------------------------

def test_cli_lists_the_builtin_scenes(capsys):
    assert cli.main(["scenes"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == list(BUILTINS)
    assert "34952" in lines[BUILTINS.index("wilson2016")]


def test_cli_bad_scene_is_one_line_and_nonzero():
    """Through `python -m jaxbed`, as a user sees it: no traceback."""
    root = Path(jaxbed.__file__).parents[1]
    for args, expected in ((["run", "nosuch"], "jaxbed: error: unknown scene 'nosuch'"),
                           (["run", "demo", "--t-end", "0"], "must be > 0 s")):
        proc = subprocess.run([sys.executable, "-m", "jaxbed", *args], cwd=root, capture_output=True,
                              text=True)
        assert proc.returncode == 2 and proc.stdout == ""
        assert expected in proc.stderr and "Traceback" not in proc.stderr
        if args[1] == "nosuch":
            assert proc.stderr.count("\n") == 1


def test_cli_help_describes_run(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["run", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--t-end" in out and "--out" in out and "default: demo" in out
