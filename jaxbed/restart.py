"""Compact restarts (docs/outputs.md 'Compact restarts'): a run's state small enough for the
repository to hold, so that a run longer than one machine's loan goes on from a fresh clone.

A restart is one compressed `.restart.npz` (a zip of arrays) holding the float64 particle
state (positions, velocities, spins, radii, and the forces and torques at those positions that
velocity Verlet's next half kick uses), the neighbour lists as ids and the positions they were
built at, the memory of the active contact slots only (those with a spring or a net normal
force: pair ids, springs, last normals, last net normal forces), the gas fields, the clock
(t, Δt, step), the driver's counters, the run's plan and the measurement fields recorded so
far (`jaxbed.fields.record_fields`). A `header` entry names the format and its version and
holds a SHA-256 of every other entry, so a truncated, damaged or foreign file is refused with
one line.

This module is the file format (numpy only). `model.build(scene, resume=read(path))` puts the
lists back on buffers of the run's sizes (their candidates built again where they were built:
`neighbors.restored_lists`) and the contact memory into their slots, so the run goes on bit
for bit as the uninterrupted one: it rebuilds at the same steps and sums in the same order.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path
from typing import NamedTuple

import numpy as np

FORMAT = "jaxbed-restart"
VERSION = 1
SUFFIX = ".restart.npz"
FOLDER = Path("benchmarks") / "restarts"  # the repository's folder of restarts (from its root)
_FIELDS = "fields."  # prefix of the measurement fields' entries


class RestartError(ValueError):
    """A file that is not a readable restart of this format."""


class Restart(NamedTuple):
    """A restart read back: its arrays (the state), `meta` (plan, counters, scene) and the
    measurement fields recorded before it (`jaxbed.fields.record_fields`; empty without)."""

    arrays: dict
    meta: dict
    fields: dict


def path_of(folder, name: str) -> Path:
    """Where the restart of run `name` lies in `folder`."""
    return Path(folder) / f"{name}{SUFFIX}"


def _active(history) -> np.ndarray:
    """The slots whose memory is not all zeros: a spring, or a last net normal force."""
    spring, net = np.asarray(history.spring), np.asarray(history.net_normal)
    return np.any(spring != 0, axis=-1) | (net != 0)


def compact_arrays(state) -> dict[str, np.ndarray]:
    """The arrays of `state` (`jaxbed.State`) a restart keeps."""
    from jaxbed import neighbors

    p = state.particles
    b, nb = p.bodies, p.neighbors
    out = {name: np.asarray(getattr(b, name), dtype=np.float64)
           for name in ("position", "velocity", "spin", "radius", "force", "torque")}
    out.update(time=np.asarray(p.time, np.float64), dt=np.asarray(p.dt, np.float64),
               step=np.asarray(p.step, np.int64), rebuilds=np.asarray(nb.rebuilds, np.int64),
               cell_list_builds=np.asarray(nb.cell_list_builds, np.int64),
               capacities=np.asarray(neighbors.capacities_of(nb), np.int64),
               list_reference=np.asarray(nb.reference_position, np.float64),
               list_candidate_reference=np.asarray(nb.candidate_reference, np.float64))
    n = out["radius"].shape[0]
    for name, ids, filled in (("list_pair", (nb.i, nb.j), np.asarray(nb.i) < n),
                              ("list_wall", (nb.wall_particle, nb.wall),
                               np.asarray(nb.wall_particle) < n)):
        out[f"{name}_first"], out[f"{name}_second"] = (np.asarray(k)[filled].astype(np.int32)
                                                       for k in ids)
    for kind, ids, history in (("pair", (nb.i, nb.j), p.pair_history),
                               ("wall", (nb.wall_particle, nb.wall), p.wall_history)):
        keep = _active(history)
        out[f"{kind}_first"], out[f"{kind}_second"] = (np.asarray(k)[keep].astype(np.int32)
                                                       for k in ids)
        for name in ("spring", "normal", "net_normal"):
            out[f"{kind}_{name}"] = np.asarray(getattr(history, name), np.float64)[keep]
    if state.gas is not None:
        g = state.gas
        out.update({f"gas_velocity_{k}": np.asarray(u, np.float64)
                    for k, u in enumerate(g.velocity)})
        out.update(gas_pressure=np.asarray(g.pressure, np.float64),
                   gas_eps=np.asarray(g.eps, np.float64), gas_time=np.asarray(g.time, np.float64))
    return out


def _digest(array: np.ndarray) -> str:
    a = np.ascontiguousarray(array)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def write(path, state, meta: dict, fields: dict | None = None) -> Path:
    """Write the restart of `state` to `path` (atomically: a temporary file renamed), with
    `meta` (JSON: the run's plan, counters, ...) and the measurement `fields` so far."""
    import jaxbed

    arrays = compact_arrays(state)
    arrays.update({_FIELDS + k: np.asarray(v) for k, v in (fields or {}).items()})
    header = {"format": FORMAT, "version": VERSION, "jaxbed_version": jaxbed.__version__,
              "meta": meta, "sha256": {k: _digest(v) for k, v in arrays.items()}}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, header=np.frombuffer(json.dumps(header).encode(), np.uint8),
                            **arrays)
    os.replace(tmp, path)
    return path


def read(path) -> Restart:
    """The restart at `path`, every entry checked against its checksum. Raises RestartError
    (one line) for a missing, truncated, damaged or foreign file or another format version."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            if "header" not in data.files:
                raise RestartError(f"{path}: not a jaxbed restart (no header)")
            header = json.loads(bytes(data["header"]).decode())
            if header.get("format") != FORMAT:
                raise RestartError(f"{path}: not a jaxbed restart (format "
                                   f"{header.get('format')!r})")
            if header.get("version") != VERSION:
                raise RestartError(f"{path}: restart format version {header.get('version')!r};"
                                   f" this jaxbed reads version {VERSION}")
            sums = header["sha256"]
            arrays = {k: data[k] for k in data.files if k != "header"}
    except RestartError:
        raise
    except FileNotFoundError:
        raise RestartError(f"{path}: no such restart") from None
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile,
            UnicodeDecodeError) as err:
        raise RestartError(f"{path}: not a readable restart (truncated or damaged: "
                           f"{type(err).__name__}: {err})") from None
    if set(sums) != set(arrays):
        raise RestartError(f"{path}: damaged restart (entries {sorted(set(sums) ^ set(arrays))}"
                           " missing or unexpected)")
    for name, array in arrays.items():
        if _digest(array) != sums[name]:
            raise RestartError(f"{path}: damaged restart (checksum of {name!r} differs)")
    fields = {k[len(_FIELDS):]: v for k, v in arrays.items() if k.startswith(_FIELDS)}
    state = {k: v for k, v in arrays.items() if not k.startswith(_FIELDS)}
    return Restart(state, header["meta"], fields)
