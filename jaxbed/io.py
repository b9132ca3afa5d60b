"""Output: HDF5 frames and time series with an XDMF index for ParaView, and checkpoints.

Layout of a record file (`Recorder`):
    /            attributes: format, scene, versions, units (JSON), the run's metadata
    /frames/NNNNNN/<field>          per-particle arrays, (N,) or (N, k); attribute `time` (s)
    /frames/NNNNNN/grid/<field>     gas fields on cells, stored (nz, ny, nx[, 3]) for XDMF;
                                    attributes origin (lower corner, m) and spacing (m), x y z
    /frames/NNNNNN/contacts/<field> per-contact arrays of any length (not in the XDMF)
    /series/<name>                  one growing 1-D dataset per scalar time series
`read_frame` returns grid fields as (nx, ny, nz[, 3]) again. Every frame and series append is
flushed and the XDMF is rewritten with every frame, so a run that is killed leaves a readable
record that opens in ParaView; `Recorder(..., resume=(frames, samples))` reopens one, cut back to
a checkpoint's length, to append to it.
"""

from __future__ import annotations

import datetime
import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from jaxbed.lazy import jax  # the checkpoints' pytrees; records and leaves are read with h5py

RECORD_FORMAT = "jaxbed-record/1"
CHECKPOINT_FORMAT = "jaxbed-checkpoint/1"
UNITS = {
    "time": "s", "position": "m", "velocity": "m/s", "spin": "rad/s", "radius": "m",
    "mass": "kg", "force": "N", "torque": "N m", "coordination": "1", "kinetic_energy": "J",
    "mean_coordination": "1", "dt": "s", "gas_velocity": "m/s", "pressure": "Pa",
    "gas_fraction": "1", "pressure_drop": "Pa", "inlet_velocity": "m/s", "overlap": "m",
    "normal_force": "N", "adhesive_force": "N", "pull_off_force": "N", "tangential_force": "N",
}
_GROUPS = ("grid", "contacts")


def _versions() -> dict[str, str]:
    import jaxbed
    return {"jaxbed_version": jaxbed.__version__, "jax_version": jax.__version__,
            "numpy_version": np.__version__, "h5py_version": h5py.__version__,
            "hdf5_version": h5py.version.hdf5_version}


def _json_default(obj):
    if isinstance(obj, (np.ndarray, np.generic, jax.Array)):
        return np.asarray(obj).tolist()
    raise TypeError(f"metadata value {obj!r} is not JSON-serialisable")


def _write_attrs(attrs, metadata: dict) -> None:
    """Plain scalars and strings as attributes; anything else as JSON, listed in `json_attributes`."""
    as_json = []
    for key, value in metadata.items():
        if isinstance(value, (str, bool, int, float, np.generic)):
            attrs[key] = value
        else:
            attrs[key] = json.dumps(value, default=_json_default)
            as_json.append(key)
    attrs["json_attributes"] = json.dumps(as_json)


def _read_attrs(attrs) -> dict:
    as_json = set(json.loads(attrs.get("json_attributes", "[]")))
    out = {}
    for key, value in attrs.items():
        if key == "json_attributes":
            continue
        if isinstance(value, bytes):
            value = value.decode()
        if key in as_json:
            value = json.loads(value)
        out[key] = value.item() if isinstance(value, np.generic) else value
    return out


def _host(name: str, value) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype == bool:
        arr = arr.astype(np.uint8)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"field {name!r}: dtype {arr.dtype} is not a number type")
    return arr


class Recorder:
    """Writes one run to `path_h5` (frames, series, metadata) and `<scene>.xdmf` beside it.

    Use as a context manager; `write_frame` per output frame, `append_series` per sample.
    `metadata` (e.g. {"config": scene.as_dict()}) is stored as root attributes next to the
    format, scene name, versions and units the Recorder writes itself. An existing file is
    never replaced silently: pass `overwrite=True`, or `resume=(frames, samples)` to reopen it
    with its first `frames` frames and `samples` series samples (a checkpoint's) and append.
    """

    def __init__(self, path_h5: str | os.PathLike, scene_name: str, metadata: dict | None = None,
                 *, overwrite: bool = False, resume: tuple[int, int] | None = None):
        reserved = sorted(set(metadata or {}) & {"format", "scene", "units", "created_utc",
                                                   "json_attributes", *_versions()})
        if reserved:
            raise ValueError(f"Recorder metadata: {', '.join(reserved)} is set by the Recorder; "
                             "use another key (e.g. 'config' for the scene's settings)")
        self.path = Path(path_h5)
        self.xdmf_path = self.path.with_name(f"{scene_name}.xdmf")
        if resume is not None:
            self._reopen(*resume)
            return
        if self.path.exists() and not overwrite:
            raise FileExistsError(f"{self.path} exists: resume it or pass overwrite=True")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = h5py.File(self.path, "w")
        attrs = {"format": RECORD_FORMAT, "scene": scene_name, **_versions(),
                 "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(),
                 "units": UNITS, **(metadata or {})}
        _write_attrs(self._file.attrs, attrs)
        self._frames = self._file.create_group("frames")
        self._series = self._file.create_group("series")
        self._series_keys: tuple[str, ...] | None = None
        self._file.flush()

    def _reopen(self, frames: int, samples: int) -> None:
        """The existing record cut back to `frames` frames and `samples` series samples."""
        self._file = h5py.File(self.path, "r+")
        if self._file.attrs.get("format") != RECORD_FORMAT:
            raise ValueError(f"{self.path}: not a jaxbed record")
        self._frames, self._series = self._file["frames"], self._file["series"]
        if len(self._frames) < frames or any(ds.shape[0] < samples for ds in self._series.values()):
            raise ValueError(f"{self.path} holds fewer than {frames} frames or {samples} series "
                             "samples: it is not the record of this checkpoint")
        for key in sorted(self._frames)[frames:]:
            del self._frames[key]
        for ds in self._series.values():
            ds.resize((samples,))
        self._series_keys = tuple(sorted(self._series)) or None
        self._file.flush()
        write_xdmf(self._file, self.xdmf_path)

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def frame_count(self) -> int:
        return len(self._frames)

    @property
    def sample_count(self) -> int:
        """Samples in each series."""
        return next((ds.shape[0] for ds in self._series.values()), 0)

    def write_frame(self, time: float, fields: dict[str, Any]) -> int:
        """Store one frame; returns its index.

        `fields`: per-particle arrays with N rows, `position` (N, 3) required; optional
        `grid` = {"origin": (3,), "spacing": scalar or (3,), <name>: (nx, ny, nz) or
        (nx, ny, nz, 3) cell fields}; optional `contacts` = {<name>: array} of any length.
        """
        if "position" not in fields:
            raise ValueError("write_frame: fields must include 'position' (N, 3)")
        position = _host("position", fields["position"])
        if position.ndim != 2 or position.shape[1] != 3:
            raise ValueError(f"field 'position': shape {position.shape}, expected (N, 3)")
        n = position.shape[0]
        particle = {}
        for name, value in fields.items():
            if name in _GROUPS:
                continue
            arr = _host(name, value)
            if arr.ndim == 0 or arr.shape[0] != n:
                raise ValueError(f"field {name!r}: shape {arr.shape}, expected N = {n} rows like "
                                 "'position' (per-contact arrays go under 'contacts')")
            particle[name] = arr
        grid = _grid_arrays(fields["grid"]) if "grid" in fields else None

        index = len(self._frames)
        group = self._frames.create_group(f"{index:06d}")
        group.attrs["time"] = float(time)
        for name, arr in particle.items():
            self._dataset(group, name, arr)
        if grid is not None:
            fields_zyx, origin, spacing = grid
            g = group.create_group("grid")
            g.attrs["origin"] = origin
            g.attrs["spacing"] = spacing
            g.attrs["layout"] = "z, y, x[, component]"
            for name, arr in fields_zyx.items():
                self._dataset(g, name, arr)
        if "contacts" in fields:
            c = group.create_group("contacts")
            for name, value in fields["contacts"].items():
                self._dataset(c, name, _host(name, value))
        self._file.flush()
        write_xdmf(self._file, self.xdmf_path)
        return index

    @staticmethod
    def _dataset(group, name: str, arr: np.ndarray) -> None:
        ds = group.create_dataset(name, data=arr)
        if name in UNITS:
            ds.attrs["units"] = UNITS[name]

    def append_series(self, **scalars) -> None:
        """Append one sample to each scalar time series; every call must give the same names."""
        keys = tuple(sorted(scalars))
        if self._series_keys is None:
            for key, value in scalars.items():
                arr = np.asarray(value)
                ds = self._series.create_dataset(key, shape=(0,), maxshape=(None,), dtype=arr.dtype,
                                                 chunks=(1024,))
                if key in UNITS:
                    ds.attrs["units"] = UNITS[key]
            self._series_keys = keys
        elif keys != self._series_keys:
            raise ValueError(f"append_series: got {list(keys)}, but the series are "
                             f"{list(self._series_keys)}")
        for key, value in scalars.items():
            if np.ndim(value) != 0:
                raise ValueError(f"append_series: {key} has shape {np.shape(value)}, expected a scalar")
            ds = self._series[key]
            ds.resize((ds.shape[0] + 1,))
            ds[-1] = np.asarray(value)
        self._file.flush()

    def close(self) -> None:
        """Write the XDMF index and close the file (idempotent)."""
        if not self._file:
            return
        write_xdmf(self._file, self.xdmf_path)
        self._file.close()


def _grid_arrays(grid: dict) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Validate a grid dict; returns the fields transposed to (nz, ny, nx[, 3]), origin, spacing."""
    if "origin" not in grid or "spacing" not in grid:
        raise ValueError("grid: needs 'origin' (3,) and 'spacing' (scalar or (3,)), in m")
    origin = np.asarray(grid["origin"], dtype=float)
    spacing = np.broadcast_to(np.asarray(grid["spacing"], dtype=float), (3,)).copy()
    if origin.shape != (3,) or not np.all(spacing > 0):
        raise ValueError(f"grid: origin {origin.shape} must be (3,) and spacing {spacing} > 0")
    out, cells = {}, None
    for name, value in grid.items():
        if name in ("origin", "spacing"):
            continue
        arr = _host(f"grid/{name}", value)
        if arr.ndim not in (3, 4) or (arr.ndim == 4 and arr.shape[3] != 3):
            raise ValueError(f"grid field {name!r}: shape {arr.shape}, expected (nx, ny, nz) or "
                             "(nx, ny, nz, 3)")
        if cells is not None and arr.shape[:3] != cells:
            raise ValueError(f"grid field {name!r}: {arr.shape[:3]} cells, others have {cells}")
        cells = arr.shape[:3]
        out[name] = np.ascontiguousarray(np.swapaxes(arr, 0, 2))
    return out, origin, spacing


# --- XDMF ----------------------------------------------------------------------------------------

def _number_type(dtype: np.dtype) -> dict[str, str]:
    kind = {"f": "Float", "i": "Int", "u": "UChar" if dtype.itemsize == 1 else "UInt"}[dtype.kind]
    return {"NumberType": kind, "Precision": str(dtype.itemsize)}


def _data_item(parent, ds: h5py.Dataset, h5_name: str) -> None:
    item = ET.SubElement(parent, "DataItem", Dimensions=" ".join(map(str, ds.shape)), Format="HDF",
                         **_number_type(ds.dtype))
    item.text = f"{h5_name}:{ds.name}"


def _attribute(grid_el, name: str, ds: h5py.Dataset, h5_name: str, center: str, rank: int) -> None:
    """One XDMF Attribute for a scalar or 3-vector dataset; other shapes are left out."""
    extra = ds.shape[rank:]
    kind = {(): "Scalar", (3,): "Vector"}.get(tuple(extra))
    if kind is None:
        return
    attr = ET.SubElement(grid_el, "Attribute", Name=name, AttributeType=kind, Center=center)
    _data_item(attr, ds, h5_name)


def _particle_grid(parent, frame: h5py.Group, h5_name: str, name: str):
    pos = frame["position"]
    grid = ET.SubElement(parent, "Grid", Name=name, GridType="Uniform")
    ET.SubElement(grid, "Topology", TopologyType="Polyvertex", NumberOfElements=str(pos.shape[0]),
                  NodesPerElement="1")
    geometry = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
    _data_item(geometry, pos, h5_name)
    for field, ds in frame.items():
        if field != "position" and isinstance(ds, h5py.Dataset):
            _attribute(grid, field, ds, h5_name, "Node", 1)
    return grid


def _gas_grid(parent, g: h5py.Group, h5_name: str) -> None:
    """Cell fields on a 3DCoRectMesh; XDMF lists dimensions, origin and spacing as z, y, x."""
    fields = {n: ds for n, ds in g.items() if isinstance(ds, h5py.Dataset)}
    if not fields:
        return
    nz, ny, nx = next(iter(fields.values())).shape[:3]
    grid = ET.SubElement(parent, "Grid", Name="gas", GridType="Uniform")
    ET.SubElement(grid, "Topology", TopologyType="3DCoRectMesh", Dimensions=f"{nz + 1} {ny + 1} {nx + 1}")
    geometry = ET.SubElement(grid, "Geometry", GeometryType="ORIGIN_DXDYDZ")
    for label, values in (("Origin", g.attrs["origin"]), ("Spacing", g.attrs["spacing"])):
        item = ET.SubElement(geometry, "DataItem", Name=label, Dimensions="3", Format="XML",
                             NumberType="Float", Precision="8")
        item.text = " ".join(repr(float(v)) for v in values[::-1])
    for name, ds in fields.items():
        _attribute(grid, name, ds, h5_name, "Cell", 3)


def xdmf_text(h5: h5py.File, h5_name: str) -> str:
    """The XDMF 3 document indexing a record file: a temporal collection of frames, each the
    particles as a Polyvertex grid (plus the gas cells as a 3DCoRectMesh when present)."""
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    series = ET.SubElement(domain, "Grid", Name=str(h5.attrs.get("scene", "run")),
                           GridType="Collection", CollectionType="Temporal")
    frames = [h5["frames"][key] for key in sorted(h5["frames"])]
    with_gas = any("grid" in frame for frame in frames)  # every step must give the same data type
    for frame in frames:
        key = frame.name.rsplit("/", 1)[-1]
        if with_gas:
            step = ET.SubElement(series, "Grid", Name=f"frame_{key}", GridType="Collection",
                                 CollectionType="Spatial")
            _particle_grid(step, frame, h5_name, "particles")
            if "grid" in frame:
                _gas_grid(step, frame["grid"], h5_name)
        else:
            step = _particle_grid(series, frame, h5_name, f"frame_{key}")
        step.insert(0, ET.Element("Time", Value=repr(float(frame.attrs["time"]))))
    ET.indent(root)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_xdmf(h5: h5py.File | str | os.PathLike, xdmf_path: str | os.PathLike | None = None) -> Path:
    """Write the XDMF index of a record file (an open h5py.File or a path) beside it; returns
    its path (default: `<scene>.xdmf` in the HDF5 file's folder)."""
    if not isinstance(h5, h5py.File):
        with h5py.File(h5, "r") as f:
            return write_xdmf(f, xdmf_path)
    h5_path = Path(h5.filename)
    scene = h5.attrs.get("scene", h5_path.stem)
    out = Path(xdmf_path) if xdmf_path is not None else h5_path.with_name(f"{scene}.xdmf")
    if out.parent.resolve() != h5_path.parent.resolve():
        raise ValueError(f"xdmf_path {out} must lie beside {h5_path} (the XDMF names it relatively)")
    tmp = out.with_name(out.name + ".tmp")  # replaced whole: a killed run leaves a valid index
    tmp.write_text(xdmf_text(h5, h5_path.name), encoding="utf-8")
    os.replace(tmp, out)
    return out


# --- reading ---------------------------------------------------------------------------------

def read_metadata(path: str | os.PathLike) -> dict:
    """The root attributes of a record or checkpoint file, JSON values decoded."""
    with h5py.File(path, "r") as f:
        return _read_attrs(f.attrs)


def read_series(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Every scalar time series of a record file."""
    with h5py.File(path, "r") as f:
        return {name: ds[()] for name, ds in f["series"].items()}


def frame_times(path: str | os.PathLike) -> np.ndarray:
    """The times of all frames (s), in order."""
    with h5py.File(path, "r") as f:
        return np.array([f["frames"][k].attrs["time"] for k in sorted(f["frames"])], dtype=float)


def read_frame(path: str | os.PathLike, k: int) -> dict[str, Any]:
    """Frame k (negative counts from the end): {'time', per-particle fields, 'grid', 'contacts'};
    grid fields come back as (nx, ny, nz[, 3])."""
    with h5py.File(path, "r") as f:
        keys = sorted(f["frames"])
        if not -len(keys) <= k < len(keys):
            raise IndexError(f"frame {k}: {path} has {len(keys)} frames")
        frame = f["frames"][keys[k]]
        out: dict[str, Any] = {"time": float(frame.attrs["time"])}
        for name, item in frame.items():
            if isinstance(item, h5py.Dataset):
                out[name] = item[()]
        if "grid" in frame:
            g = frame["grid"]
            out["grid"] = {"origin": g.attrs["origin"][()], "spacing": g.attrs["spacing"][()],
                           **{n: np.swapaxes(ds[()], 0, 2) for n, ds in g.items()}}
        if "contacts" in frame:
            out["contacts"] = {n: ds[()] for n, ds in frame["contacts"].items()}
        return out


# --- checkpoints -------------------------------------------------------------------------------

def _is_key(leaf) -> bool:
    dtype = getattr(leaf, "dtype", None)
    return dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key)


def save_checkpoint(path: str | os.PathLike, state, meta: dict | None = None) -> Path:
    """Write any pytree of arrays (and scalars) to HDF5, bit for bit; `meta` as attributes.

    Written to a temporary file and renamed, so a crash never leaves a half checkpoint.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    leaves, _ = jax.tree_util.tree_flatten_with_path(state)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        _write_attrs(f.attrs, {"format": CHECKPOINT_FORMAT, **_versions(), **(meta or {})})
        group = f.create_group("leaves")
        for i, (key_path, leaf) in enumerate(leaves):
            data = np.asarray(jax.random.key_data(leaf)) if _is_key(leaf) else np.asarray(leaf)
            ds = group.create_dataset(f"{i:06d}", data=data)
            ds.attrs["path"] = jax.tree_util.keystr(key_path)
            if _is_key(leaf):
                ds.attrs["prng_impl"] = str(jax.random.key_impl(leaf))
    os.replace(tmp, path)
    return path


def _restore(data: np.ndarray, like, ds: h5py.Dataset):
    if _is_key(like):
        return jax.random.wrap_key_data(data, impl=ds.attrs["prng_impl"])
    if isinstance(like, (bool, int, float, complex)):
        return type(like)(data[()])
    if isinstance(like, np.generic):
        return like.dtype.type(data[()])
    if isinstance(like, np.ndarray):
        return np.asarray(data, dtype=like.dtype)
    return jax.numpy.asarray(data)


def read_leaf(path: str | os.PathLike, leaf: str) -> np.ndarray:
    """One leaf of a checkpoint by its path (e.g. ".particles.bodies.radius"), without
    reading the rest; raises ValueError naming the file if it has no such leaf."""
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not a jaxbed checkpoint (format {f.attrs.get('format')!r})")
        for ds in f["leaves"].values():
            if ds.attrs.get("path") == leaf:
                return ds[()]
    raise ValueError(f"{path}: the checkpoint has no leaf {leaf}")


def load_checkpoint(path: str | os.PathLike, like) -> tuple[Any, dict]:
    """Read a checkpoint into the tree structure of `like` (arrays, scalars or
    jax.ShapeDtypeStruct leaves); returns (state, meta). Raises ValueError naming the first leaf
    whose path, shape or dtype differs."""
    like_leaves, treedef = jax.tree_util.tree_flatten_with_path(like)
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not a jaxbed checkpoint (format {f.attrs.get('format')!r})")
        stored = [f["leaves"][k] for k in sorted(f["leaves"])]
        like_paths = [jax.tree_util.keystr(p) for p, _ in like_leaves]
        stored_paths = [ds.attrs["path"] for ds in stored]
        if like_paths != stored_paths:
            extra = sorted(set(stored_paths) - set(like_paths))
            missing = sorted(set(like_paths) - set(stored_paths))
            detail = (f"only in the checkpoint: {', '.join(extra[:5]) or 'none'}; "
                      f"only in `like`: {', '.join(missing[:5]) or 'none'}"
                      if extra or missing else "the same leaves in another order")
            raise ValueError(f"checkpoint {path} does not match the structure of `like` "
                             f"({len(stored_paths)} stored leaves, {len(like_paths)} expected): {detail}")
        out = []
        for (key_path, like_leaf), ds in zip(like_leaves, stored):
            name = jax.tree_util.keystr(key_path)
            if _is_key(like_leaf) != ("prng_impl" in ds.attrs):
                raise ValueError(f"checkpoint {path}: leaf {name} is "
                                 f"{'a' if 'prng_impl' in ds.attrs else 'not a'} PRNG key in the file")
            data = ds[()]
            want = jax.eval_shape(jax.random.key_data, like_leaf) if _is_key(like_leaf) else like_leaf
            shape = tuple(np.shape(want))
            dtype = want.dtype if hasattr(want, "dtype") else np.asarray(want).dtype
            if data.shape != shape or data.dtype != dtype:
                raise ValueError(f"checkpoint {path}: leaf {name} is {data.dtype}{list(data.shape)}, "
                                 f"`like` has {np.dtype(dtype)}{list(shape)}")
            out.append(_restore(data, like_leaf, ds))
        meta = _read_attrs(f.attrs)
    return jax.tree_util.tree_unflatten(treedef, out), meta
