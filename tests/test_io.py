"""Record files (HDF5 frames/series + XDMF) and checkpoints."""

import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbed
from jaxbed import io
from jaxbed.contact import ContactHistory

RNG = np.random.default_rng(7)
N = 40
CELLS = (2, 3, 5)  # nx, ny, nz: all different, so a swapped axis shows
ORIGIN, SPACING = np.array([0.0, 1e-3, 2e-3]), np.array([1.8e-4, 2e-4, 3e-4])


def particle_fields(k):
    return {
        "position": RNG.uniform(0, 1e-3, (N, 3)),
        "velocity": RNG.normal(size=(N, 3)),
        "radius": RNG.uniform(2.4e-5, 3.6e-5, N),
        "coordination": RNG.integers(0, 9, N).astype(np.int32),
        "slipping": RNG.integers(0, 2, N).astype(bool),
        "time_offset": np.full(N, float(k)),
    }


def grid_fields():
    nx, ny, nz = CELLS
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    gas_fraction = 100.0 * i + 10.0 * j + k  # the value names its cell
    return {"origin": ORIGIN, "spacing": SPACING, "gas_fraction": gas_fraction,
            "gas_velocity": np.stack([gas_fraction, -gas_fraction, 2 * gas_fraction], axis=-1)}


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """Three frames (the last with gas cells and contacts) and three series samples."""
    path = tmp_path_factory.mktemp("rec") / "demo.h5"
    frames = []
    with io.Recorder(path, "demo", {"settings": {"n": N, "dt": 1e-7}, "note": "a test"}) as rec:
        for k in range(3):
            fields = particle_fields(k)
            if k == 2:
                fields["grid"] = grid_fields()
                fields["contacts"] = {"tangential_force": RNG.uniform(0, 1e-8, 17)}
            rec.write_frame(0.01 * k, fields)
            rec.append_series(time=0.01 * k, kinetic_energy=1e-9 / (k + 1), mean_coordination=2.0 + k,
                              step=np.int64(100 * k))
            frames.append(fields)
    return path, frames


def test_frames_and_series_round_trip(record):
    path, frames = record
    assert list(io.frame_times(path)) == [0.0, 0.01, 0.02]
    for k, written in enumerate(frames):
        got = io.read_frame(path, k)
        assert got["time"] == 0.01 * k
        for name in ("position", "velocity", "radius", "coordination", "time_offset"):
            assert got[name].dtype == written[name].dtype and np.array_equal(got[name], written[name])
        assert np.array_equal(got["slipping"].astype(bool), written["slipping"])
    last = io.read_frame(path, -1)
    for name in ("gas_fraction", "gas_velocity"):
        assert np.array_equal(last["grid"][name], frames[2]["grid"][name])  # back as (nx, ny, nz[, 3])
    assert np.array_equal(last["grid"]["origin"], ORIGIN)
    assert np.array_equal(last["contacts"]["tangential_force"], frames[2]["contacts"]["tangential_force"])
    series = io.read_series(path)
    assert np.array_equal(series["mean_coordination"], [2.0, 3.0, 4.0])
    assert series["step"].dtype == np.int64 and list(series["step"]) == [0, 100, 200]
    meta = io.read_metadata(path)
    assert meta["scene"] == "demo" and meta["settings"] == {"n": N, "dt": 1e-7}
    assert meta["note"] == "a test" and meta["format"] == io.RECORD_FORMAT
    assert meta["jax_version"] == jax.__version__ and meta["jaxbed_version"] == jaxbed.__version__
    assert meta["units"]["position"] == "m" and meta["units"]["kinetic_energy"] == "J"
    with h5py.File(path) as f:
        assert f["frames/000000/velocity"].attrs["units"] == "m/s"


def test_xdmf_is_valid_and_points_at_real_datasets(record):
    path, frames = record
    xdmf = path.with_name("demo.xdmf")
    root = ET.parse(xdmf).getroot()  # well-formed XML
    assert root.tag == "Xdmf" and root.get("Version") == "3.0"
    (series,) = root.find("Domain").findall("Grid")
    assert (series.get("GridType"), series.get("CollectionType")) == ("Collection", "Temporal")
    steps = series.findall("Grid")
    assert [float(s.find("Time").get("Value")) for s in steps] == [0.0, 0.01, 0.02]
    item_count = 0
    with h5py.File(path) as f:
        for item in root.iter("DataItem"):
            if item.get("Format") != "HDF":
                continue
            item_count += 1
            file_name, dataset = item.text.split(":")
            assert file_name == path.name
            ds = f[dataset]
            assert tuple(int(d) for d in item.get("Dimensions").split()) == ds.shape
            assert int(item.get("Precision")) == ds.dtype.itemsize
            assert item.get("NumberType") == {"f": "Float", "i": "Int", "u": "UChar"}[ds.dtype.kind]
    assert item_count == 3 * 6 + 2  # per frame: geometry + 5 attributes; two gas fields
    for step, written in zip(steps, frames):  # a gas frame exists, so every step is a collection
        particles = step.find("Grid[@Name='particles']")
        topo = particles.find("Topology")
        assert topo.get("TopologyType") == "Polyvertex" and int(topo.get("NumberOfElements")) == N
        kinds = {a.get("Name"): a.get("AttributeType") for a in particles.findall("Attribute")}
        assert kinds == {"velocity": "Vector", "radius": "Scalar", "coordination": "Scalar",
                         "slipping": "Scalar", "time_offset": "Scalar"}
    gas = steps[2].find("Grid[@Name='gas']")
    nx, ny, nz = CELLS
    assert gas.find("Topology").get("TopologyType") == "3DCoRectMesh"
    assert gas.find("Topology").get("Dimensions") == f"{nz + 1} {ny + 1} {nx + 1}"  # z y x, nodes
    origin, spacing = gas.find("Geometry").findall("DataItem")
    assert np.allclose([float(v) for v in origin.text.split()], ORIGIN[::-1])
    assert np.allclose([float(v) for v in spacing.text.split()], SPACING[::-1])
    assert {a.get("Center") for a in gas.findall("Attribute")} == {"Cell"}
    with h5py.File(path) as f:  # XDMF reads C order, x fastest: element [k, j, i] is cell (i, j, k)
        stored = f["frames/000002/grid/gas_fraction"][()]
    assert stored[4, 2, 1] == 100 * 1 + 10 * 2 + 4


def test_particle_only_xdmf_uses_plain_grids(tmp_path):
    with io.Recorder(tmp_path / "p.h5", "p") as rec:
        rec.write_frame(0.5, {"position": np.zeros((3, 3)), "radius": np.ones(3)})
    (step,) = ET.parse(tmp_path / "p.xdmf").getroot().find("Domain/Grid").findall("Grid")
    assert step.get("GridType") == "Uniform" and step.find("Time").get("Value") == "0.5"


def test_bad_fields_are_rejected_by_name(tmp_path):
    with pytest.raises(ValueError, match="scene is set by the Recorder"):
        io.Recorder(tmp_path / "m.h5", "m", {"scene": {"name": "m"}})
    with io.Recorder(tmp_path / "bad.h5", "bad") as rec:
        with pytest.raises(ValueError, match="position"):
            rec.write_frame(0.0, {"radius": np.ones(3)})
        with pytest.raises(ValueError, match="'radius'.*N = 3"):
            rec.write_frame(0.0, {"position": np.zeros((3, 3)), "radius": np.ones(4)})
        with pytest.raises(ValueError, match="grid field 'p'"):
            rec.write_frame(0.0, {"position": np.zeros((3, 3)),
                                  "grid": {"origin": np.zeros(3), "spacing": 1.0, "p": np.ones((2, 2))}})
        rec.append_series(time=0.0, kinetic_energy=1.0)
        with pytest.raises(ValueError, match="kinetic_energy"):
            rec.append_series(time=1.0)


def test_crashed_run_leaves_a_readable_file(tmp_path):
    path = tmp_path / "crash.h5"
    script = textwrap.dedent(f"""
        import os, numpy as np
        from jaxbed import io
        rec = io.Recorder({str(path)!r}, "crash")
        for k in range(2):
            rec.write_frame(0.1 * k, {{"position": np.full((5, 3), float(k)), "radius": np.ones(5)}})
            rec.append_series(time=0.1 * k, kinetic_energy=float(k))
        os._exit(3)  # no close(), no XDMF, no HDF5 shutdown
    """)
    run = subprocess.run([sys.executable, "-c", script], cwd=Path(jaxbed.__file__).parents[1])
    assert run.returncode == 3
    assert np.array_equal(io.read_frame(path, 1)["position"], np.ones((5, 3)))
    assert list(io.read_series(path)["kinetic_energy"]) == [0.0, 1.0]
    xdmf = path.with_name("crash.xdmf")  # rewritten with every frame: it indexes both
    assert len(ET.parse(xdmf).getroot().find("Domain/Grid").findall("Grid")) == 2


def test_a_record_is_never_replaced_silently_and_resumes_cut_back(tmp_path):
    path = tmp_path / "r.h5"
    with io.Recorder(path, "r") as rec:
        for k in range(3):
            rec.write_frame(0.1 * k, {"position": np.full((5, 3), float(k))})
            rec.append_series(time=0.1 * k, kinetic_energy=float(k))
    with pytest.raises(FileExistsError, match="r.h5 exists"):
        io.Recorder(path, "r")
    with io.Recorder(path, "r", resume=(2, 1)) as rec:  # a checkpoint after 2 frames, 1 sample
        assert (rec.frame_count, rec.sample_count) == (2, 1)
        rec.append_series(time=0.5, kinetic_energy=5.0)
    assert list(io.read_series(path)["kinetic_energy"]) == [0.0, 5.0]
    assert len(io.frame_times(path)) == 2
    with pytest.raises(ValueError, match="fewer than 9 frames"):
        io.Recorder(path, "r", resume=(9, 0))
    with io.Recorder(path, "r", overwrite=True) as rec:
        assert rec.frame_count == 0


# --- checkpoints --------------------------------------------------------------------------------

def odd_floats(n):
    """float64 values whose bits are easy to lose: subnormals, -0, nan, ±inf, 1 + ulp."""
    special = np.array([5e-324, -0.0, np.nan, np.inf, -np.inf, np.nextafter(1.0, 2.0), np.pi])
    return np.concatenate([special, RNG.normal(size=n)])


def make_state():
    return {
        "bodies": (jnp.asarray(odd_floats(30).reshape(-1, 1)), jnp.arange(5, dtype=jnp.int32)),
        "history": ContactHistory(jnp.asarray(RNG.normal(size=(4, 6, 3))), jnp.zeros((4, 6, 3)),
                                  jnp.asarray(RNG.normal(size=(4, 6)))),
        "material": jaxbed.Material(youngs_modulus=jnp.asarray(3.162e7)),
        "flags": jnp.array([True, False]),
        "key": jax.random.key(42),
        "time": 0.125,
        "host": np.arange(3.0),
        "host_scalar": np.float32(0.1),
    }


def bits(x):
    """The raw bytes of an array (a PRNG key: of its data), so nan and -0.0 compare exactly."""
    if jnp.issubdtype(jnp.result_type(x), jax.dtypes.prng_key):
        x = jax.random.key_data(x)
    x = np.asarray(x)
    return x.dtype.str, x.shape, x.tobytes()


def test_checkpoint_round_trip_is_bit_identical(tmp_path):
    state = make_state()
    path = io.save_checkpoint(tmp_path / "ck.h5", state, {"step": 1234, "scene": "demo"})
    loaded, meta = io.load_checkpoint(path, state)
    assert jax.tree_util.tree_structure(loaded) == jax.tree_util.tree_structure(state)
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(loaded)):
        assert type(a) is type(b)
        if isinstance(a, float):
            assert a == b
        else:
            assert bits(a) == bits(b)
    assert meta["step"] == 1234 and meta["scene"] == "demo"
    # an abstract `like` (jax.ShapeDtypeStruct leaves) gives the same bits, as jax arrays
    abstract, _ = io.load_checkpoint(path, jax.eval_shape(lambda: state))
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(abstract)):
        assert isinstance(b, jax.Array) and bits(a) == bits(b)


def test_checkpoint_structure_mismatch_is_a_clear_error(tmp_path):
    state = make_state()
    path = io.save_checkpoint(tmp_path / "ck.h5", state)
    with pytest.raises(ValueError, match=r"only in the checkpoint: none; only in `like`: \['extra'\]"):
        io.load_checkpoint(path, {**state, "extra": jnp.zeros(2)})
    with pytest.raises(ValueError, match=r"\['flags'\] is bool\[2\], `like` has bool\[3\]"):
        io.load_checkpoint(path, {**state, "flags": jnp.array([True, False, True])})
    with pytest.raises(ValueError, match=r"\['host'\] is float64\[3\], `like` has int64\[3\]"):
        io.load_checkpoint(path, {**state, "host": np.arange(3)})
    with pytest.raises(ValueError, match="not a jaxbed checkpoint"):
        io.load_checkpoint(_record_file(tmp_path), state)


def _record_file(tmp_path):
    with io.Recorder(tmp_path / "r.h5", "r") as rec:
        rec.write_frame(0.0, {"position": np.zeros((1, 3))})
    return tmp_path / "r.h5"
