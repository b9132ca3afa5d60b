"""Scenes: the built-ins match the paper (docs/model.md §1), and bad TOML gets one clear error."""

import dataclasses
import math
import textwrap
import tomllib
from importlib import resources
from pathlib import Path

import jax
import numpy as np
import pytest
from scipy.stats import truncnorm

import jaxbed
from jaxbed import config, materials, particles, space
from jaxbed.gas import grid
from jaxbed.contact import ContactModel
from jaxbed.dem import DEMConfig
from jaxbed.gas import GasConfig, Inlet
from jaxbed.scenes import (Particles, Scene, SceneError, list_scenes, load_scene, scene_from_dict,
                           with_settings)

BUILTINS = ("bubbling", "demo", "jet", "jet_small", "mm_bubbling", "pressure_ramp",
            "pressure_ramp_small", "settle", "settle_4400", "wilson2016")
BOX = (0.36e-3, 1.8e-3, 3.6e-3)  # whole gas cells of 0.18 mm: 2 x 10 x 20


def scene_toml(**tables):
    """A valid minimal scene (no gas), with tables extended (table=dict(...)) or set to any other
    value, and top-level keys (name, description, initial) given."""
    base = {"particles": {"count": 100},
            "box": dict(zip(("lx", "ly", "lz"), BOX)),
            "run": {"t_end": 0.01, "frame_interval": 1e-3}}
    for name, value in tables.items():
        base[name] = {**base.get(name, {}), **value} if isinstance(value, dict) else value
    return base


def parsed(name):
    return tomllib.loads(resources.files("jaxbed.scenes").joinpath(f"{name}.toml").read_text())


def test_builtins_load_and_are_listed():
    scenes = list_scenes()
    assert tuple(scenes) == BUILTINS
    assert all(len(d) > 10 for d in scenes.values())
    for name in BUILTINS:
        scene = load_scene(name)
        assert scene.name == name and scene.initial is None
        hash(scene)  # static configuration: hashable


def _same_layout(written, given, where=""):
    """Every key of the TOML file `given` is in `written` (as_dict) with the same value."""
    for key, value in given.items():
        assert key in written, f"{where}{key} missing from as_dict"
        if isinstance(value, dict):
            _same_layout(written[key], value, f"{where}{key}.")
        else:
            assert written[key] == value and type(written[key]) is not tuple, f"{where}{key}"


@pytest.mark.parametrize("name", BUILTINS)
def test_as_dict_is_the_toml_layout_and_round_trips(name):
    scene = load_scene(name)
    data = scene.as_dict()
    assert scene_from_dict(data) == scene  # every table rebuilds the same configuration
    assert set(data) <= {"name", "description", "initial", "material", "particles", "box",
                         "contact", "dem", "run", "gas"}
    assert ("gas" in data) == (scene.gas is not None)
    _same_layout(data, parsed(name))  # the file's own keys and values, in the file's layout
    # derived fields stay out of the tables: the box and the contact model have their own
    assert not {"box", "model"} & set(data["dem"])
    if scene.gas is not None:
        assert not {"shape", "gravity"} & set(data["gas"]) and isinstance(data["gas"]["inlet"], dict)
    assert scene_from_dict(scene_from_dict(data).as_dict()).as_dict() == data  # a fixed point


def test_wilson2016_is_table_1():
    s = load_scene("wilson2016")
    assert s.particles.count == 34952
    assert (s.particles.mean_diameter, s.particles.sd_diameter) == (60e-6, 6e-6)
    assert (s.particles.min_diameter, s.particles.max_diameter) == (47.6e-6, 72.4e-6)
    assert s.dem.box == (0.36e-3, 3.6e-3, 9e-3)
    m = s.material
    assert (m.youngs_modulus, m.poisson_ratio, m.density, m.restitution, m.friction,
            m.work_of_adhesion, m.equilibrium_distance) == (3.162e7, 0.33, 2200.0, 0.85, 0.35, 5e-5, 5e-10)
    assert abs(float(materials.bond_number(m, 60e-6)) - 1.9) < 0.1  # the text's B ≈ 1.9 (§1)
    assert s.dem.model == ContactModel(adhesion="constant", friction=True, coulomb="tsuji")
    assert s.dem.walls and s.dem.gravity == 9.81 and s.dem.steps_per_period == 50
    g = s.gas
    assert (g.density, g.viscosity, g.dt, g.inlet.velocity) == (0.7118, 25.04e-6, 2e-4, 0.02)
    assert g.inlet.jet_velocity is None and g.inlet.ramp_times == ()
    assert g.cell_size == 0.18e-3 and g.shape == (2, 20, 50)
    assert g.lengths == pytest.approx(s.dem.box, rel=1e-12)  # the cells tile the box
    # 'Fluid phase': free-slip x faces (u_x = 0, du_y/dx = du_z/dx = 0), no-slip y walls,
    # inlet U/ε with no tangential flow, zero-gradient outlet at P = 0
    assert not g.periodic_x
    assert [grid.velocity_ghosts(g, c, 0) for c in range(3)] == [("even", "even")] * 3
    assert [grid.velocity_ghosts(g, c, 1) for c in (0, 2)] == [("odd", "odd")] * 2
    assert [grid.velocity_ghosts(g, c, 2) for c in (0, 1)] == [("odd", "even")] * 2
    assert grid.pressure_ghosts(g, 2) == ("even", "odd")
    assert all(bool(np.all(m[(slice(None),) * k + (0,)])) for k, m in enumerate(grid.fixed_faces(g)))
    # particles: walls at the y and z faces, periodic along x
    _, normals = space.wall_planes(s.dem.box)
    assert np.all(normals[:, 0] == 0)


@pytest.mark.parametrize("name", ["pressure_ramp", "jet"])
def test_the_papers_other_beds_have_its_gas_faces(name):
    s = load_scene(name)
    assert not s.gas.periodic_x and s.gas.cell_size == 0.18e-3 and s.gas.dt == 2e-4
    assert s.gas.lengths == pytest.approx(s.dem.box, rel=1e-12)


def test_the_paper_sized_bed_can_start():
    """The paper's 34 952 particles do not fit the loose lattice in its 9 mm box; they start
    from the random packing, inside the box and below half of it filled."""
    s = load_scene("wilson2016")
    p = s.particles
    radius = 0.5 * particles.truncated_gaussian_diameters(
        jax.random.PRNGKey(0), p.count, p.mean_diameter, p.sd_diameter,
        (p.min_diameter, p.max_diameter))
    position = np.asarray(particles.initial_packing(jax.random.PRNGKey(1), radius, s.dem.box))
    assert position.shape == (34952, 3)
    assert np.all((position >= 0) & (position <= np.asarray(s.dem.box)))
    assert position[:, 2].max() < 0.75 * s.dem.box[2]


def test_gas_scenes_of_the_paper():
    ramp = load_scene("pressure_ramp")
    assert ramp.particles.count == 19244
    assert ramp.gas.inlet.ramp_times == (0.0, 2.5) and ramp.gas.inlet.ramp_velocities == (0.0, 0.025)
    assert ramp.run.t_end >= ramp.gas.inlet.ramp_times[-1]
    assert float(ramp.gas.inlet.background(1.25)) == pytest.approx(0.0125)  # linear in between
    jet = load_scene("jet")
    assert (jet.gas.inlet.jet_velocity, jet.gas.inlet.jet_width) == (0.05, 0.9e-3)
    assert jet.gas.inlet.velocity == 0.0 and jet.particles.count == 34952


@pytest.mark.parametrize("name", BUILTINS)
def test_builtins_keep_the_jax_md_cell_list(name):
    """docs/facts.md: jax-md uses its cell list only with >= 3 cells of cutoff + skin on every axis."""
    s = load_scene(name)
    cell = s.particles.max_diameter + config.candidate_skin(s.dem.skin, s.dem.list_skin)
    assert min(math.floor(length / cell) for length in s.dem.box) >= 3


def test_demo_is_a_small_fluidized_bed_and_settle_a_small_bed_without_gas():
    demo = load_scene("demo")
    assert demo.particles.count <= 500 and demo.gas is not None and demo.dem.gravity > 0
    assert demo.gas.inlet.velocity > 0 and demo.material.youngs_modulus == 3.162e6
    settle = load_scene("settle")
    assert 400 <= settle.particles.count <= 1000 and settle.gas is None
    assert settle.material == jaxbed.Material()  # Table 1
    assert settle.dem.gravity == materials.GRAVITY and settle.dem.walls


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
        record_contacts = true
        [material]
        youngs_modulus = 3.16e8
    """))
    s = load_scene(path)
    assert s.name == "my_bed" and s.run.t_end == 1.0 and isinstance(s.run.t_end, float)
    assert s.run.dt == 1e-7 and s.run.record_contacts and s.gas is None
    assert s.material.youngs_modulus == 3.16e8 and s.material.restitution == 0.85
    # one set of defaults: those of the library's own configuration
    assert s.dem == DEMConfig(box=(0.36e-3, 1.8e-3, 3e-3), model=ContactModel())
    assert load_scene("settle").dem.steps_per_period == DEMConfig().steps_per_period == 50
    assert not load_scene("demo").run.record_contacts  # the default


def test_the_tables_fill_the_library_configuration():
    s = scene_from_dict(scene_toml(
        contact={"adhesion": "dmt", "friction": False, "coulomb": "net"},
        dem={"walls": False, "gravity": 0, "skin": 1e-6, "list_skin": 8e-6, "capacity_factor": 1.5,
             "steps_per_period": 80, "impact_speed": 2.0, "min_steps_per_period": 12,
             "max_overlap_ratio": 0.5, "all_pairs": True}), name="t")
    assert s.dem == DEMConfig(box=BOX, model=ContactModel("dmt", False, "net"), walls=False,
                              gravity=0.0, skin=1e-6, list_skin=8e-6, capacity_factor=1.5,
                              steps_per_period=80, impact_speed=2.0, min_steps_per_period=12.0,
                              max_overlap_ratio=0.5, all_pairs=True)
    assert isinstance(s.dem.gravity, float) and isinstance(s.dem.min_steps_per_period, float)
    assert scene_from_dict(s.as_dict()) == s


def test_a_wall_material_takes_the_particles_values_it_does_not_give():
    s = scene_from_dict(scene_toml(material={"youngs_modulus": 1e7},
                                   wall_material={"work_of_adhesion": 0.0}), name="t")
    assert s.wall_material == dataclasses.replace(s.material, work_of_adhesion=0.0)
    assert scene_from_dict(scene_toml(), name="t").wall_material is None
    assert scene_from_dict(s.as_dict()) == s
    dry_walls = with_settings(scene_from_dict(scene_toml(), name="t"),
                              {"wall_material.work_of_adhesion": 0.0, "material.friction": 0.1})
    assert dry_walls.wall_material == dataclasses.replace(dry_walls.material, work_of_adhesion=0.0)
    model, _ = jaxbed.build(dataclasses.replace(dry_walls, particles=Particles(count=20)))
    assert model.materials.wall == dry_walls.wall_material


# --- the gas phase: [gas] and [gas.inlet] -----------------------------------------------------

def test_a_gas_table_switches_the_gas_on():
    assert scene_from_dict(scene_toml(), name="t").gas is None
    s = scene_from_dict(scene_toml(gas={}), name="t")  # an empty [gas]: all defaults
    assert s.gas == GasConfig(shape=(2, 10, 20))
    assert not s.gas.periodic_x and s.gas.inlet == Inlet()  # free-slip x faces, as the paper
    assert scene_from_dict(scene_toml(gas={"inlet": {"velocity": 0.01}}), name="t").gas.inlet == \
        Inlet(velocity=0.01)  # a [gas.inlet] alone is a gas table too
    coarse = scene_from_dict(scene_toml(gas={"cell_size": 0.36e-3}), name="t")
    assert coarse.gas.shape == (1, 5, 10)


def test_gas_cells_of_three_sides_tile_any_box():
    """`cells` = [nx, ny, nz] gives sides L/n for a box that is no multiple of a cubic cell;
    `cell_size` = [h_x, h_y, h_z] the same sides; both record and reload as `cell_size`, and
    `--set gas.cells` replaces a scene's cell size."""
    box = {"lx": 0.36e-3, "ly": 1.7e-3, "lz": 3.6e-3}  # ly: 9.44 cells of 0.18 mm
    s = scene_from_dict(scene_toml(box=box, gas={"cells": [2, 9, 20]}), name="t")
    assert s.gas.shape == (2, 9, 20)
    assert s.gas.spacing == pytest.approx((0.18e-3, 1.7e-3 / 9, 0.18e-3), rel=1e-15)
    assert s.gas.lengths == pytest.approx((0.36e-3, 1.7e-3, 3.6e-3), rel=1e-15)
    assert s.gas.cell_volume == pytest.approx(0.18e-3**2 * 1.7e-3 / 9, rel=1e-15)
    assert scene_from_dict(s.as_dict()) == s
    given = scene_from_dict(scene_toml(box=box, gas={"cell_size": list(s.gas.spacing)}), name="t")
    assert given.gas == s.gas
    cubic = scene_from_dict(scene_toml(gas={}), name="t")
    finer = with_settings(cubic, {"gas.cells": [4, 20, 40]})
    assert finer.gas.shape == (4, 20, 40) and finer.gas.spacing == pytest.approx((0.09e-3,) * 3)


def test_an_empty_gas_table_in_a_file_switches_the_gas_on(tmp_path):
    path = tmp_path / "bed.toml"
    text = ("[particles]\ncount = 100\n[box]\nlx = 0.36e-3\nly = 1.8e-3\nlz = 3.6e-3\n"
            "[run]\nt_end = 0.01\nframe_interval = 1e-3\n")
    path.write_text(text)
    assert load_scene(path).gas is None
    path.write_text(text + "[gas]\n")
    assert load_scene(path).gas.shape == (2, 10, 20)
    path.write_text(text + "[gas.inlet]\nvelocity = 0.03\n")
    assert load_scene(path).gas.inlet.velocity == 0.03


def test_gas_tables_fill_gas_config_and_inlet():
    s = scene_from_dict(scene_toml(gas={
        "cell_size": 0.09e-3, "density": 1.2, "viscosity": 1.8e-5, "dt": 1e-4, "periodic_x": True,
        "eps_min": 0.3, "drag": "gidaspow", "kernel": "tsc", "pressure_tol": 1e-7,
        "momentum_rtol": 1e-10, "max_iterations": 500,
        "inlet": {"velocity": 0.01, "jet_velocity": 0.04, "jet_width": 0.36e-3}}), name="t")
    assert s.gas == GasConfig(shape=(4, 20, 40), cell_size=0.09e-3, density=1.2, viscosity=1.8e-5,
                              dt=1e-4, periodic_x=True, eps_min=0.3, drag="gidaspow", kernel="tsc",
                              pressure_tol=1e-7, momentum_rtol=1e-10, max_iterations=500,
                              inlet=Inlet(velocity=0.01, jet_velocity=0.04, jet_width=0.36e-3))
    assert scene_from_dict(s.as_dict()) == s


def test_ramp_arrays():
    s = scene_from_dict(scene_toml(gas={"inlet": {"ramp_times": [0, 0.5, 1.0],
                                                  "ramp_velocities": [0.0, 0.02, 0.01]}}), name="t")
    assert s.gas.inlet.ramp_times == (0.0, 0.5, 1.0) and s.gas.inlet.ramp_velocities == (0.0, 0.02, 0.01)
    assert all(isinstance(t, float) for t in s.gas.inlet.ramp_times)  # integers are fine for floats
    assert scene_from_dict(s.as_dict()) == s
    for times, velocities, message in (
            ([0.0, 0.0], [0.0, 1.0], r"\[gas.inlet\] Inlet.ramp_times = \(0.0, 0.0\): must increase"),
            ([1.0, 0.5], [0.0, 1.0], r"Inlet.ramp_times = \(1.0, 0.5\): must increase strictly"),
            ([0.0, 1.0], [0.0], r"Inlet.ramp_velocities = \(0.0,\): needs one velocity per ramp time"),
            ([0.0], [0.0, 1.0], r"Inlet.ramp_velocities = \(0.0, 1.0\): needs one velocity per"),
            ([0.0, 1.0], [0.0, math.nan], r"gas.inlet.ramp_velocities\[1\] = nan: must be finite"),
            ([0.0, "1"], [0.0, 1.0], r"gas.inlet.ramp_times\[1\] = '1': must be a number"),
            ([0.0, [1.0]], [0.0, 1.0], r"gas.inlet.ramp_times\[1\] = \[1.0\]: must be a number"),
            (0.5, [0.0], r"gas.inlet.ramp_times = 0.5: must be an array of numbers"),
            ([0.0, 1.0], "fast", r"gas.inlet.ramp_velocities = 'fast': must be an array of numbers")):
        with pytest.raises(SceneError, match=message):
            scene_from_dict(scene_toml(gas={"inlet": {"ramp_times": times,
                                                      "ramp_velocities": velocities}}), name="t")


# --- a bed from a checkpoint: `initial` --------------------------------------------------------

def test_initial_is_relative_to_the_scene_file(tmp_path, monkeypatch):
    folder = tmp_path / "beds"
    (folder / "saved").mkdir(parents=True)
    (folder / "saved" / "settled.h5").write_bytes(b"a dummy: the loader only checks it exists")
    path = folder / "branch.toml"
    path.write_text(textwrap.dedent("""
        initial = "saved/settled.h5"    # no [particles]: the bed is the checkpoint's
        [box]
        lx = 0.36e-3
        ly = 1.8e-3
        lz = 3.6e-3
        [run]
        t_end = 0.01
        frame_interval = 1e-3
        [gas]
    """))
    monkeypatch.chdir(tmp_path)  # not the scene's folder
    s = load_scene(path)
    assert s.initial == str(folder / "saved" / "settled.h5") and Path(s.initial).is_absolute()
    assert s.particles is None and s.gas is not None
    assert scene_from_dict(s.as_dict()) == s  # as_dict holds the resolved path
    assert "particles" not in s.as_dict()
    monkeypatch.chdir(folder / "saved")  # a relative path in a dict is relative to the cwd
    assert scene_from_dict(scene_toml(initial="settled.h5"), name="t").initial == s.initial
    assert scene_from_dict(scene_toml(initial="settled.h5"), name="t", folder=folder / "saved"
                           ).particles == Particles(count=100)  # [particles] may still be given


def test_a_missing_initial_file_is_named(tmp_path):
    (tmp_path / "here.h5").write_bytes(b"x")
    for initial in ("nosuch.h5", "", ".", "here.h5/x"):
        with pytest.raises(SceneError, match=r"^initial = .*: no such checkpoint file"):
            scene_from_dict(scene_toml(initial=initial), name="t", folder=tmp_path)
    path = tmp_path / "b.toml"  # through a file: relative to its folder, not the cwd
    path.write_text('initial = "nosuch.h5"\n[box]\nlx = 0.36e-3\nly = 1.8e-3\nlz = 3.6e-3\n'
                    "[run]\nt_end = 0.01\nframe_interval = 1e-3\n")
    with pytest.raises(SceneError, match=rf"b.toml: initial = '{tmp_path / 'nosuch.h5'}': no such"):
        load_scene(path)


def test_an_initial_path_too_long_for_the_file_system_is_named(tmp_path):
    with pytest.raises(SceneError, match=r"^initial = .*: no such checkpoint file"):
        scene_from_dict(scene_toml(initial="x" * 300), name="t", folder=tmp_path)


def test_particles_are_required_without_initial():
    data = scene_toml()
    del data["particles"]
    with pytest.raises(SceneError, match=r"missing table \[particles\] \(required without `initial`\)"):
        scene_from_dict(data, name="t")


# --- errors -------------------------------------------------------------------------------------

@pytest.mark.parametrize("tables, message", [
    ({"particles": {"cout": 5}}, r"unknown key particles.cout; \[particles\] allows: count, mean_diameter"),
    ({"boxes": {}}, (r"unknown key 'boxes'; a scene allows: name, description, initial, material, "
                     r"wall_material, particles, box, contact, dem, run, gas$")),
    ({"wall_material": {"friction": -1.0}},
     r"\[wall_material\] Material.friction = -1.0: must be >= 0"),
    ({"wall_material": {"hardness": 1.0}}, r"unknown key wall_material.hardness"),
    ({"wall_material": 0.0}, r"\[wall_material\] must be a table, got 0.0"),
    ({"wall_material": {}, "dem": {"walls": False}},
     r"^\[wall_material\] is given, but dem.walls = false"),
    ({"particles": {"count": 1.5}}, r"particles.count = 1.5: must be an integer"),
    ({"contact": {"friction": "yes"}}, r"contact.friction = 'yes': must be true or false"),
    ({"run": {"t_end": "1"}}, r"run.t_end = '1': must be a number"),
    ({"run": {"record_contacts": 1}}, r"run.record_contacts = 1: must be true or false"),
    ({"box": {"lx": True}}, r"box.lx = True: must be a number"),
    ({"run": {"t_end": -1.0}}, r"run.t_end = -1.0: must be > 0 s"),
    ({"run": {"frame_interval": 0.1}}, r"run.frame_interval = 0.1: must lie in \(0, t_end"),
    ({"run": {"dt": 1e-7}, "dem": {"steps_per_period": 50}},
     r"^run.dt and dem.steps_per_period: give either a fixed timestep \(run.dt\) or"),
    ({"run": {"t_end": math.inf}}, r"run.t_end = inf: must be finite"),
    ({"material": {"restitution": 1.5}}, r"\[material\] Material.restitution = 1.5: must lie in \(0, 1\]"),
    ({"material": {"hardness": 1.0}},
     r"unknown key material.hardness; \[material\] allows: youngs_modulus"),
    ({"contact": {"adhesion": "jkr2"}},
     r"\[contact\] adhesion model 'jkr2': choose one of \('constant', 'dmt', 'jkr', "
     r"'jkr_pull_off', 'none'\)"),
    ({"contact": {"coulomb": "x"}}, r"\[contact\] coulomb='x': choose one of \('tsuji', 'net', 'offset'\)"),
    ({"contact": {"precision": "float16"}},
     r"\[contact\] precision='float16': choose one of \('float64', 'mixed'\)"),
    ({"contact": {"walls": True}}, r"unknown key contact.walls; \[contact\] allows: adhesion, friction, coulomb, swept, "
     r"precision, normal, stick_slip$"),
    ({"dem": {"gravity": True}}, r"dem.gravity = True: must be a number"),
    ({"dem": {"gravity": -9.81}}, r"\[dem\] DEMConfig.gravity = -9.81: must be >= 0 m/s²"),
    ({"dem": {"skin": -1e-6}}, r"\[dem\] DEMConfig.skin = -1e-06: must be >= 0 m"),
    ({"dem": {"capacity_factor": 0.5}}, r"\[dem\] DEMConfig.capacity_factor = 0.5: must be >= 1"),
    ({"dem": {"steps_per_period": 0}}, r"\[dem\] DEMConfig.steps_per_period = 0: must be > 0"),
    ({"dem": {"steps_per_period": 50.0}}, r"dem.steps_per_period = 50.0: must be an integer"),
    ({"dem": {"max_overlap_ratio": 0}}, r"\[dem\] DEMConfig.max_overlap_ratio = 0.0: must be > 0"),
    ({"dem": {"box": [1, 1, 1]}}, r"unknown key dem.box; \[dem\] allows: walls, gravity, skin, list_skin"),
    ({"dem": {"model": "x"}}, r"unknown key dem.model; \[dem\] allows: walls"),
    ({"particles": {"min_diameter": 70e-6, "max_diameter": 50e-6}}, r"max_diameter = 5e-05: must be >= min"),
    ({"particles": {"count": 20000}}, r"particles.count = 20000: the particles would fill .* a new bed starts from"),
    ({"box": {"lx": 0.1e-3}}, r"box.lx = 0.0001: must be >= 2 × \(max_diameter \+ list skin\)"),
    ({"dem": {"list_skin": 200e-6}}, r"box.lx = 0.00036: must be >= 2 × \(max_diameter \+ list skin\)"),
    ({"gas": {}, "box": {"ly": 1.7e-3}},
     r"box.ly = 0.0017: must be a whole number of gas cells \(gas.cell_size = 0.00018 m\)"),
    ({"gas": {"cell_size": 0.25e-3}}, r"box.lx = 0.00036: must be a whole number of gas cells"),
    ({"gas": {"cell_size": 0}}, r"gas.cell_size = 0.0: must be > 0 m"),
    ({"gas": {"cell_size": "big"}}, r"gas.cell_size = 'big': must be a number"),
    ({"gas": {"cell_size": [0.18e-3, 0.18e-3]}}, r"gas.cell_size = \[.*\]: must be an array of 3 × a number"),
    ({"gas": {"cell_size": [0.18e-3, -1, 0.18e-3]}}, r"gas.cell_size = \[0.00018, -1.0, 0.00018\]: must be > 0 m"),
    ({"gas": {"cell_size": [0.18e-3, 0.25e-3, 0.18e-3]}},
     r"box.ly = 0.0018: must be a whole number of gas cells \(gas.cell_size = \[0.00018, 0.00025, "
     r"0.00018\] m\), at least 1; or give gas.cells = \[nx, ny, nz\]"),
    ({"gas": {"cells": [2, 10, 20], "cell_size": 0.18e-3}}, r"gas.cells and gas.cell_size: give "),
    ({"gas": {"cells": [2, 10, 1]}}, r"gas.cells = \[2, 10, 1\]: must be at least \[1, 1, 2\]"),
    ({"gas": {"cells": [2, 10]}}, r"gas.cells = \[2, 10\]: must be an array of 3 × an integer"),
    ({"gas": {"cells": [2, 10.5, 20]}}, r"gas.cells\[1\] = 10.5: must be an integer"),
    ({"gas": {"density": -1}}, r"\[gas\] GasConfig.density = -1.0: must be > 0"),
    ({"gas": {"eps_min": 1.5}}, r"\[gas\] GasConfig.eps_min = 1.5: must lie in \(0, 1\)"),
    ({"gas": {"drag": "stokes"}}, r"\[gas\] GasConfig.drag = 'stokes': choose one of"),
    ({"gas": {"kernel": "ngp"}}, r"\[gas\] GasConfig.kernel = 'ngp': choose one of"),
    ({"gas": {"max_iterations": 0}}, r"\[gas\] GasConfig.max_iterations = 0: must be >= 1"),
    ({"gas": {"periodic_x": 1}}, r"gas.periodic_x = 1: must be true or false"),
    ({"gas": {"shape": [2, 10, 20]}}, r"unknown key gas.shape; \[gas\] allows: cell_size, cells, density"),
    ({"gas": {"gravity": 9.81}}, r"unknown key gas.gravity; \[gas\] allows: cell_size, cells"),
    ({"gas": {"inlet": 0.02}}, r"\[gas.inlet\] must be a table, got 0.02"),
    ({"gas": [{"density": 1.0}]}, r"\[gas\] must be a table"),
    ({"gas": {"inlet": {"speed": 1.0}}},
     (r"unknown key gas.inlet.speed; \[gas.inlet\] allows: velocity, jet_velocity, jet_width, "
      r"ramp_times, ramp_velocities$")),
    ({"gas": {"inlet": {"velocity": math.nan}}}, r"gas.inlet.velocity = nan: must be finite"),
    ({"gas": {"inlet": {"jet_velocity": 0.05, "jet_width": 0.0}}},
     r"\[gas.inlet\] Inlet.jet_width = 0.0: must be > 0 m"),
    ({"gas": {"inlet": {"jet_velocity": 0.05, "jet_width": 2e-3}}},  # box.ly = 1.8 mm
     r"\[gas\] Inlet.jet_width = 0.002: must not exceed Ly = 0.0018\d* m"),
    ({"gas": {"inlet": {"velocity": 1e9}}},
     r"gas.inlet.velocity = 1000000000.0: must be <= 4.6 m/s, 20 × the terminal velocity of "
     r"the largest particle, v_t = 0.23 m/s"),
    ({"gas": {"inlet": {"jet_velocity": 5.0, "jet_width": 1e-3}}}, r"gas.inlet.jet_velocity = 5.0"),
    ({"gas": {"inlet": {"ramp_times": [0, 1], "ramp_velocities": [0, 6]}}},
     r"gas.inlet.ramp_velocities = 6.0: must be <= 4.6 m/s"),
    ({"gas": {"inlet": {"velocity": 40.0}}, "dem": {"gravity": 0.0}},
     r"gas.inlet.velocity = 40.0: must be <= 34 m/s, the gas is incompressible"),
    ({"initial": 3}, r"initial = 3: must be a string"),
    ({"name": "../evil"}, r"name = '../evil': must be a file-name-safe word"),
])
def test_invalid_scenes_name_the_key_and_the_rule(tables, message):
    with pytest.raises(SceneError, match=message):
        scene_from_dict(scene_toml(**tables), name="t")


@pytest.mark.parametrize("tables, message", [
    ({"physics": {"gas": True}}, r"unknown key 'physics'; a scene allows: name"),
    ({"run": {"skin": 2e-6}},
     r"unknown key run.skin; \[run\] allows: t_end, frame_interval, dt, seed, record_contacts$"),
    ({"run": {"list_skin": 12e-6}}, r"unknown key run.list_skin; \[run\] allows"),
    ({"run": {"steps_per_period": 50}}, r"unknown key run.steps_per_period; \[run\] allows"),
    ({"gas": {"inlet_velocity": 0.02}}, r"unknown key gas.inlet_velocity; \[gas\] allows: cell_size, cells"),
    ({"gas": {"ramp_time": 1.0}}, r"unknown key gas.ramp_time; \[gas\] allows"),
    ({"gas": {"jet_velocity": 0.05}}, r"unknown key gas.jet_velocity; \[gas\] allows"),
    ({"gas": {"jet_width": 0.9e-3}}, r"unknown key gas.jet_width; \[gas\] allows"),
    ({"dem": {"gravity": True}}, r"dem.gravity = True: must be a number"),  # now m/s², not a switch
])
def test_the_keys_of_the_old_layout_are_named(tables, message):
    """[physics], run.skin/list_skin/steps_per_period and the flat gas inlet keys have moved."""
    with pytest.raises(SceneError, match=message):
        scene_from_dict(scene_toml(**tables), name="t")


def test_a_box_one_gas_cell_high_is_named():
    with pytest.raises(SceneError, match=r"box.lz = 0.00018: must be a whole number of gas cells.*at least 2"):
        scene_from_dict(scene_toml(box={"lx": 0.18e-3, "ly": 0.18e-3, "lz": 0.18e-3},
                                   particles={"count": 1, "sd_diameter": 0.0, "min_diameter": 40e-6,
                                              "mean_diameter": 40e-6, "max_diameter": 40e-6},
                                   dem={"list_skin": 2e-6}, gas={}), name="t")


def test_missing_required_keys():
    data = scene_toml()
    del data["run"]["t_end"]
    with pytest.raises(SceneError, match=r"missing key run.t_end"):
        scene_from_dict(data, name="t")
    with pytest.raises(SceneError, match=r"missing table \[box\]"):
        scene_from_dict({k: v for k, v in scene_toml().items() if k != "box"}, name="t")
    with pytest.raises(SceneError, match=r"missing table \[run\]"):
        scene_from_dict({k: v for k, v in scene_toml().items() if k != "run"}, name="t")


def test_a_large_skin_warns_about_the_all_pairs_fallback():
    with pytest.warns(UserWarning, match="fewer than 3 neighbour cells.*reduce dem.list_skin"):
        scene_from_dict(scene_toml(dem={"skin": 50e-6}), name="t")
    with pytest.warns(UserWarning, match="fewer than 3 neighbour cells"):
        scene_from_dict(scene_toml(dem={"skin": 2e-6, "list_skin": 50e-6}), name="t")


def test_the_list_skin_may_not_be_below_the_skin():
    with pytest.raises(SceneError, match=r"\[dem\] DEMConfig.list_skin = 1e-06: must be >= skin"):
        scene_from_dict(scene_toml(dem={"skin": 2e-6, "list_skin": 1e-6}), name="t")


def test_a_scene_with_a_fixed_dt_round_trips():
    s = scene_from_dict(scene_toml(run={"dt": 1e-7}), name="t")
    assert scene_from_dict(s.as_dict()) == s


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
                       match=r"unknown scene 'nosuch': no such file, and not a built-in \(bubbling, demo, jet"):
        load_scene("nosuch")


def test_scenes_are_frozen():
    s = load_scene("demo")
    for table, key in ((s.run, "t_end"), (s.dem, "gravity"), (s.dem.model, "friction"),
                       (s.gas, "density"), (s.gas.inlet, "velocity"), (s, "initial")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(table, key, 1.0)
    assert isinstance(s, Scene)


# --- command line ---------------------------------------------------------------------------


def test_a_recorded_scene_is_compared_with_the_keys_added_since_at_the_values_it_ran_with():
    """A checkpoint's scene written before `contact.precision` existed ran in float64, one
    written before `contact.swept` existed ran the point law, and one written before
    `contact.stick_slip` the step law's Coulomb test (`scenes.ADDED_LATER`)."""
    from jaxbed.scenes import same_setup

    scene = load_scene("demo")
    recorded = scene.as_dict()
    assert same_setup(recorded, scene)
    del recorded["contact"]["precision"]
    assert same_setup(recorded, scene)
    assert not same_setup(recorded, with_settings(scene, {"contact.precision": "mixed"}))
    del recorded["contact"]["swept"]
    assert not same_setup(recorded, scene)
    assert same_setup(recorded, with_settings(scene, {"contact.swept": False}))
    del recorded["contact"]["stick_slip"]  # before it existed: the step law's Coulomb test
    assert same_setup(recorded, with_settings(scene, {"contact.swept": False}))
    assert not same_setup(recorded, with_settings(scene, {"contact.swept": False,
                                                          "contact.stick_slip": "located"}))
    moved = with_settings(scene, {"material.friction": 0.2})
    assert not same_setup(scene.as_dict(), moved)
    assert same_setup({**scene.as_dict(), "initial": "elsewhere.h5"}, scene, bed=False)
    assert not same_setup({**scene.as_dict(), "initial": "elsewhere.h5"}, scene)


def test_each_axis_of_a_scene_is_periodic_or_walled():
    """[dem] periodic = [x, y, z]: a box walled on every face loads (no minimum-image rule on
    its x length), a malformed value names the key, and a gas needs z bounded."""
    demo = load_scene("demo")
    boxed = with_settings(demo, {"dem.periodic": [False, False, False]})
    assert boxed.dem.periodic == (False, False, False)
    assert scene_from_dict(boxed.as_dict()) == boxed
    with pytest.raises(SceneError, match=r"dem.periodic = \[True\]: must be an array of 3 × true "
                                         r"or false"):
        with_settings(demo, {"dem.periodic": [True]})
    with pytest.raises(SceneError, match=r"dem.periodic\[1\] = 1: must be true or false"):
        with_settings(demo, {"dem.periodic": [True, 1, False]})
    with pytest.raises(SceneError, match="z must be bounded with a gas"):
        with_settings(demo, {"dem.periodic": [True, False, True]})
    settle = load_scene("settle")  # no gas: any box
    with pytest.raises(SceneError, match="box.lx = 0.00015: must be >= 2 ×"):
        with_settings(settle, {"box.lx": 0.15e-3})
    narrow = with_settings(settle, {"box.lx": 0.15e-3, "dem.periodic": [False, False, False]})
    assert narrow.dem.box[0] == 0.15e-3  # below 2 × (d_max + list skin): fine without an image


def test_a_scene_without_skins_takes_them_from_its_particle_size():
    """dem.skin defaults to mean_diameter / 30 (exactly 2 µm for 60 µm), list_skin to five
    skins where that beats the library's max(skin, 10 µm); a change of size derives them
    again, a given skin is kept."""
    mm = load_scene("mm_bubbling")
    assert mm.dem.skin == pytest.approx(1e-3 / 30, rel=1e-12)
    assert mm.dem.list_skin == pytest.approx(5e-3 / 30, rel=1e-12)
    assert mm.derived == ("dem.skin", "dem.list_skin")
    demo_like = with_settings(load_scene("settle"), {"particles.count": 100})
    assert demo_like.dem.skin == 2e-6 and demo_like.derived == ("dem.skin",)
    assert load_scene("jet").dem.skin == 2e-6  # no skin given: Table 1's 60 µm
    bigger = with_settings(mm, {"particles.mean_diameter": 2e-3, "particles.min_diameter": 2e-3,
                                "particles.max_diameter": 2e-3, "particles.count": 500})
    assert bigger.dem.skin == pytest.approx(2e-3 / 30, rel=1e-12)
    assert bigger.dem.list_skin == pytest.approx(1e-2 / 30, rel=1e-12)
    kept = with_settings(mm, {"dem.skin": 50e-6, "dem.list_skin": 200e-6, "particles.count": 500})
    assert kept.dem.skin == 50e-6 and kept.derived == ()
    assert with_settings(kept, {"particles.count": 400}).dem.skin == 50e-6
    assert scene_from_dict(mm.as_dict()) == mm  # the record holds the skins it ran with
