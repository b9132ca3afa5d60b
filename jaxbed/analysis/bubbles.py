"""Bubble statistics of a gas-fluidized bed (docs/model.md §10): find the bubbles of a void-fraction
field, keep the central ones, track their centroids between frames, and sample their rise
velocity where they cross a height (the jet case's z = 3.5 mm, Fig. 14).

Conventions (docs/model.md §1): ε is indexed (x, y, z) on cells of sides h = (h_x, h_y, h_z)
(one number for cubes) with the origin at (0, 0, 0); x is the thin periodic axis, y the width
between two solid walls, z up. Pure numpy on the host: pass `np.asarray(state.eps)` or a jax
array, it is copied to the host.

Decisions:

* A bubble cell has ε strictly greater than the threshold (ε == threshold is dense).
* Bubbles are face-connected (6-connectivity): a bubble that only touches another along an edge or
  a corner is a different bubble.
* Labelling is cc3d's (connected-components-3d), without its `periodic_boundary`: that option
  wraps every axis at once, and it mislabels fields with an axis of one cell (cc3d 3.13 for every
  dtype, 4.1 for non-bool input: found by comparing with a plain union-find). The labels facing
  each other across each periodic face (index 0 and n − 1) are merged by a union-find instead.
  On a periodic axis of 2 cells (the paper's bed is 2 cells thick in x) the two cells of a pair
  are neighbours through both faces: they are already one label, the merge adds nothing and no
  cell is counted twice; on an axis of 1 cell the periodic neighbour is the cell itself.
* Along a periodic axis a bubble's cells are unwrapped by cutting its ring of occupied indices at
  the largest empty gap; centroid and extent are measured on the unwrapped cells and the centroid
  is wrapped back into [0, L). A bubble that occupies every index of the ring (the usual case on
  a 2-cell slab) is not unwrapped: extent L, centroid the plain mean.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Sequence

import cc3d
import numpy as np

__all__ = ["Bubbles", "Event", "HeightSample", "TrackPoint", "Tracks", "central", "find",
           "sample_at_height", "select", "track"]


@dataclass(frozen=True, eq=False)
class Bubbles:
    """The bubbles of one ε field, one row per bubble (len() = their number).

    label: (n,) the bubble's value in `labels`; cells: (n,) cell count; volume: (n,) m³, cells
    × the cell volume;
    centroid: (n, 3) m from the origin, wrapped into [0, L) along periodic axes; extent: (n, 3) m,
    the bounding size along each axis (unwrapped along periodic axes); touches_wall: (n,) a cell
    at y index 0 or ny − 1 (False when y is periodic: no walls); labels: (nx, ny, nz) int field,
    0 outside the listed bubbles; cell_size: (3,) the cells' sides (m); box: (3,) lengths (m);
    periodic: per axis.
    """

    label: np.ndarray
    cells: np.ndarray
    volume: np.ndarray
    centroid: np.ndarray
    extent: np.ndarray
    touches_wall: np.ndarray
    labels: np.ndarray
    cell_size: np.ndarray
    box: np.ndarray
    periodic: tuple[bool, bool, bool]

    def __len__(self) -> int:
        return int(self.label.shape[0])


class TrackPoint(NamedTuple):
    """One bubble of one frame on a track: `bubble` is its row in that frame's Bubbles."""
    frame: int
    bubble: int
    time: float
    centroid: np.ndarray
    volume: float


class Event(NamedTuple):
    """A merge (several bubbles of `frame` → one of frame + 1) or a split (one → several)."""
    kind: str
    frame: int
    sources: tuple[int, ...]
    targets: tuple[int, ...]


class Tracks(NamedTuple):
    """Tracks and their links. Link m joins points link_point[m] and link_point[m] + 1 of track
    link_track[m], from frame link_frame[m] to the next; velocity[m] (m/s) is its centroid
    displacement (minimum image along periodic axes) over the time between the two frames, and
    rise_velocity[m] its z component."""
    tracks: list[list[TrackPoint]]
    events: list[Event]
    velocity: np.ndarray
    rise_velocity: np.ndarray
    link_track: np.ndarray
    link_point: np.ndarray
    link_frame: np.ndarray
    box: np.ndarray
    periodic: tuple[bool, bool, bool]


class HeightSample(NamedTuple):
    """Upward crossings of a height, one row per crossing: velocity (k, 3) m/s of the crossing
    link, rise_velocity (k,), time (k,) s and position (k, 3) m interpolated linearly to the
    crossing (position wrapped into [0, L) along periodic axes), volume (k,) m³ interpolated
    likewise, track (k,) the track's index."""
    velocity: np.ndarray
    rise_velocity: np.ndarray
    time: np.ndarray
    position: np.ndarray
    volume: np.ndarray
    track: np.ndarray


def _checked(eps, cell_size, threshold, periodic) -> tuple[np.ndarray, np.ndarray, float, tuple]:
    """The field, the cells' sides (3,), the cell volume (h³ for one side) and the periodic
    flags, checked."""
    e = np.asarray(eps, dtype=float)
    if e.ndim != 3 or 0 in e.shape:
        raise ValueError(f"eps: shape {e.shape}, expected a non-empty 3-D field indexed (x, y, z)")
    if not np.all(np.isfinite(e)):
        raise ValueError("eps: not all finite")
    h = np.asarray(cell_size, dtype=float)
    if not (h.shape in ((), (3,)) and np.all(np.isfinite(h)) and np.all(h > 0)):
        raise ValueError(f"cell_size = {cell_size!r}: h > 0 or (h_x, h_y, h_z) > 0 (m)")
    if not (np.ndim(threshold) == 0 and 0 < threshold < 1):
        raise ValueError(f"threshold = {threshold!r}: a void fraction in (0, 1)")
    per = tuple(bool(p) for p in np.atleast_1d(periodic))
    if len(per) != 3:
        raise ValueError(f"periodic = {periodic!r}: one flag per axis (x, y, z)")
    volume = float(h) ** 3 if h.ndim == 0 else float(np.prod(h))
    return e, np.broadcast_to(h, (3,)).copy(), volume, per


def _label(mask: np.ndarray, periodic: tuple) -> tuple[np.ndarray, int]:
    """6-connected labels 1..n, joined across the periodic faces (module docstring)."""
    labels, n = cc3d.connected_components(mask, connectivity=6, return_N=True)
    labels = np.ascontiguousarray(labels, dtype=np.int64)
    pairs = [np.stack([np.take(labels, 0, axis).ravel(), np.take(labels, -1, axis).ravel()], 1)
             for axis in range(3) if periodic[axis] and mask.shape[axis] > 1]
    pairs = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    pairs = np.unique(pairs[(pairs > 0).all(axis=1) & (pairs[:, 0] != pairs[:, 1])], axis=0)
    if pairs.size == 0:
        return labels, int(n)
    lut = _union(int(n), pairs)
    return lut[labels], int(lut.max())


def _union(n: int, pairs: np.ndarray) -> np.ndarray:
    """Look-up table label -> merged label 1..m (0 stays 0); each merged bubble takes the rank of
    its smallest label, so the order stays cc3d's."""
    parent = np.arange(n + 1)

    def root(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in pairs:
        ra, rb = root(int(a)), root(int(b))
        parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([root(a) for a in range(n + 1)])
    _, rank = np.unique(roots, return_inverse=True)
    return rank.astype(np.int64)  # roots[0] = 0 is the smallest: rank 0


def _ring_shift(lab: np.ndarray, x: np.ndarray, n: int, size: int) -> np.ndarray:
    """Per bubble along a periodic axis: the first occupied index after the largest empty
    circular gap, 0 where the bubble occupies the whole ring. lab, x: label − 1 and index of
    every bubble cell."""
    key = np.unique(lab * size + x)  # occupied (bubble, index), sorted by bubble then index
    owner, at = key // size, key % size
    first = np.searchsorted(owner, np.arange(n))
    last = np.append(first[1:], owner.size) - 1
    following = np.roll(at, -1)
    following[last] = at[first]
    gap = (following - at - 1) % size  # empty cells after each occupied index
    widest = np.lexsort((-gap, owner))[first]  # per bubble, its entry with the largest gap
    return np.where(gap[widest] > 0, following[widest], 0)


def _moments(labels: np.ndarray, n: int, periodic: tuple):
    """Per bubble: cell count, and in cells the mean cell-centre position and the bounding
    size along each axis, unwrapped along the periodic ones (module docstring)."""
    where = np.nonzero(labels)
    lab = labels[where] - 1
    order = np.argsort(lab, kind="stable")
    lab = lab[order]
    starts = np.searchsorted(lab, np.arange(n))
    cells = np.bincount(lab, minlength=n)
    mean, extent = np.zeros((n, 3)), np.zeros((n, 3))
    for axis in range(3 if n else 0):
        x, size = where[axis][order], labels.shape[axis]
        shift = (_ring_shift(lab, x, n, size) if periodic[axis]
                 else np.zeros(n, dtype=np.int64))
        u = (x - shift[lab]) % size  # unwrapped index, in [0, size)
        mean[:, axis] = np.bincount(lab, weights=u + 0.5, minlength=n) / cells + shift
        if periodic[axis]:
            mean[:, axis] %= size
        extent[:, axis] = np.maximum.reduceat(u, starts) - np.minimum.reduceat(u, starts) + 1
    return cells, mean, extent


def find(eps, cell_size, threshold: float = 0.8, periodic=(True, False, False),
         central_only: bool = False) -> Bubbles:
    """The bubbles of `eps`: face-connected regions of cells with ε > `threshold`.

    `eps` (nx, ny, nz) on cells of side `cell_size` (m; or sides (h_x, h_y, h_z)); `periodic`
    one flag per axis (default: x periodic, the walls at y = 0, Ly and the bottom/top closed).
    With `central_only` the bubbles touching a y wall are dropped, as `central` does. Raises
    ValueError for a field that is not 3-D or not finite, a side <= 0, a threshold outside
    (0, 1).
    """
    e, h, cell_volume, per = _checked(eps, cell_size, threshold, periodic)
    labels, n = _label(e > threshold, per)
    cells, centroid, extent = _moments(labels, n, per)
    ny = e.shape[1]
    wall = np.zeros(n + 1, dtype=bool)
    if not per[1]:
        wall[np.unique(labels[:, [0, ny - 1], :])] = True
    result = Bubbles(label=np.arange(1, n + 1), cells=cells.astype(np.int64),
                     volume=cells * cell_volume, centroid=centroid * h, extent=extent * h,
                     touches_wall=wall[1:], labels=labels, cell_size=h,
                     box=np.array(e.shape, dtype=float) * h, periodic=per)
    return central(result) if central_only else result


def select(bubbles: Bubbles, keep) -> Bubbles:
    """The bubbles where the (n,) mask `keep` is True. Labels keep their values; the label field
    is zeroed on the dropped bubbles."""
    keep = np.asarray(keep, dtype=bool)
    lut = np.zeros(int(bubbles.labels.max(initial=0)) + 1, dtype=np.int64)
    lut[bubbles.label[keep]] = bubbles.label[keep]
    return Bubbles(label=bubbles.label[keep], cells=bubbles.cells[keep],
                   volume=bubbles.volume[keep], centroid=bubbles.centroid[keep],
                   extent=bubbles.extent[keep], touches_wall=bubbles.touches_wall[keep],
                   labels=lut[bubbles.labels], cell_size=bubbles.cell_size, box=bubbles.box,
                   periodic=bubbles.periodic)


def central(bubbles: Bubbles) -> Bubbles:
    """The bubbles not touching a y wall (the paper's "central" bubbles), as `select` keeps them."""
    return select(bubbles, ~bubbles.touches_wall)


def _displacement(a: np.ndarray, b: np.ndarray, box: np.ndarray, periodic) -> np.ndarray:
    """b − a, the minimum image along periodic axes (broadcasts)."""
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    per = np.asarray(periodic, dtype=bool)
    return np.where(per, d - box * np.round(d / box), d)


def _nearest(a: Bubbles, b: Bubbles, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """For each bubble of a its nearest of b within `gate`, and for each of b its nearest of a
    (−1 where none is within the gate). Blocks of a sorted by z against the b within `gate` of
    the block's z range (when z is not periodic): memory stays bounded for thousands of specks."""
    fwd, bwd = np.full(len(a), -1), np.full(len(b), -1)
    if len(a) == 0 or len(b) == 0:
        return fwd, bwd
    best = np.full(len(b), np.inf)
    za, zb = a.centroid[:, 2], b.centroid[:, 2]
    order_a, order_b = np.argsort(za, kind="stable"), np.argsort(zb, kind="stable")
    step = max(1, 2**20 // len(b))
    for start in range(0, len(a), step):
        ia = order_a[start:start + step]
        jb = order_b if a.periodic[2] else order_b[
            np.searchsorted(zb[order_b], za[ia[0]] - gate, "left"):
            np.searchsorted(zb[order_b], za[ia[-1]] + gate, "right")]
        if jb.size == 0:
            continue
        d = np.linalg.norm(_displacement(a.centroid[ia, None], b.centroid[None, jb], a.box,
                                         a.periodic), axis=-1)
        near = d.argmin(axis=1)
        fwd[ia] = np.where(d[np.arange(ia.size), near] <= gate, jb[near], -1)
        near = d.argmin(axis=0)
        closer = d[near, np.arange(jb.size)] < best[jb]
        best[jb[closer]] = d[near, np.arange(jb.size)][closer]
        bwd[jb[closer]] = ia[near[closer]]
    bwd[best > gate] = -1
    return fwd, bwd


def _events(frame: int, fwd: np.ndarray, bwd: np.ndarray) -> list[Event]:
    """Merges: ≥ 2 bubbles whose nearest is the same next bubble; splits: ≥ 2 next bubbles whose
    nearest is the same bubble."""
    out = []
    shared = np.flatnonzero(np.bincount(fwd[fwd >= 0], minlength=bwd.size) > 1)
    for j in shared:
        sources = tuple(int(i) for i in np.flatnonzero(fwd == j))
        out.append(Event("merge", frame, sources, (int(j),)))
    shared = np.flatnonzero(np.bincount(bwd[bwd >= 0], minlength=fwd.size) > 1)
    for i in shared:
        targets = tuple(int(j) for j in np.flatnonzero(bwd == i))
        out.append(Event("split", frame, (int(i),), targets))
    return out


def _check_frames(frames, times, gate) -> np.ndarray:
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size != len(frames):
        raise ValueError(f"times: shape {t.shape}, expected one time per frame ({len(frames)})")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("times: finite and strictly increasing (s)")
    if not (np.ndim(gate) == 0 and np.isfinite(gate) and gate > 0):
        raise ValueError(f"gate = {gate!r}: a distance > 0 (m)")
    for f in frames:
        if not isinstance(f, Bubbles):
            raise ValueError(f"frames: find() results expected, got {type(f).__name__}")
        if f.periodic != frames[0].periodic or not np.allclose(f.box, frames[0].box):
            raise ValueError("frames: all from the same domain (box and periodic flags)")
    return t


def track(frames: Sequence[Bubbles], times, gate: float) -> Tracks:
    """Link the bubbles of consecutive frames into tracks.

    `frames`: `find` (or `central`) results of the same domain, one per time of `times` (s,
    strictly increasing); for ε fields, pass `[find(e, h) for e in fields]`. Each bubble's nearest
    centroid in the next frame within `gate` (m, minimum image along periodic axes) is its
    candidate, and each next bubble's nearest in this frame likewise; a track goes on where the two
    agree. Otherwise the next bubble starts a track. Several bubbles with the same nearest next
    bubble are a merge (the nearest of them goes on, the others end), several next bubbles with the
    same nearest bubble a split (the nearest goes on, the others start tracks); both are recorded
    in `events`.
    """
    frames = list(frames)
    t = _check_frames(frames, times, gate)
    box = frames[0].box if frames else np.ones(3)
    periodic = frames[0].periodic if frames else (True, False, False)
    tracks, events, links = [], [], []
    active = np.zeros(0, dtype=np.int64)  # track of each bubble of the previous frame
    for k, f in enumerate(frames):
        go_on, velocity = np.zeros(len(f), dtype=bool), np.zeros((len(f), 3))
        if k:
            fwd, bwd = _nearest(frames[k - 1], f, gate)
            events += _events(k - 1, fwd, bwd)
            found = np.flatnonzero(bwd >= 0)
            go_on[found] = fwd[bwd[found]] == found  # the two nearest agree
            velocity[go_on] = _displacement(frames[k - 1].centroid[bwd[go_on]],
                                            f.centroid[go_on], box, periodic) / (t[k] - t[k - 1])
        now = np.empty(len(f), dtype=np.int64)
        for j in range(len(f)):
            point = TrackPoint(k, j, float(t[k]), f.centroid[j].copy(), float(f.volume[j]))
            if go_on[j]:
                now[j] = active[bwd[j]]
                links.append((now[j], len(tracks[now[j]]) - 1, k - 1, velocity[j]))
                tracks[now[j]].append(point)
            else:
                now[j] = len(tracks)
                tracks.append([point])
        active = now
    return _assemble(tracks, events, links, box, periodic)


def _assemble(tracks, events, links, box, periodic) -> Tracks:
    velocity = np.array([v for *_, v in links], dtype=float).reshape(-1, 3)
    ints = np.array([link[:3] for link in links], dtype=np.int64).reshape(-1, 3)
    return Tracks(tracks=tracks, events=events, velocity=velocity, rise_velocity=velocity[:, 2],
                  link_track=ints[:, 0], link_point=ints[:, 1], link_frame=ints[:, 2],
                  box=np.asarray(box, dtype=float), periodic=tuple(periodic))


def sample_at_height(tracks: Tracks, height: float) -> HeightSample:
    """The links of `tracks` whose centroid goes up through `height` (m): z0 < height <= z1, z1 the
    next frame's centroid z. Each crossing gives the link's velocity (the Fig. 14 statistic) and
    the crossing time, position and volume interpolated linearly along the link."""
    if not (np.ndim(height) == 0 and np.isfinite(height)):
        raise ValueError(f"height = {height!r}: a finite scalar (m)")
    rows = []
    for m in range(tracks.velocity.shape[0]):
        p0, p1 = tracks.tracks[tracks.link_track[m]][tracks.link_point[m]:][:2]
        v = tracks.velocity[m]
        dt = p1.time - p0.time
        z0, z1 = p0.centroid[2], p0.centroid[2] + v[2] * dt
        if z0 < height <= z1:
            s = (height - z0) / (z1 - z0)
            pos = p0.centroid + s * v * dt
            pos = np.where(tracks.periodic, pos % tracks.box, pos)
            rows.append((v, p0.time + s * dt, pos, p0.volume + s * (p1.volume - p0.volume),
                         tracks.link_track[m]))
    velocity = np.array([r[0] for r in rows], dtype=float).reshape(-1, 3)
    return HeightSample(velocity=velocity, rise_velocity=velocity[:, 2],
                        time=np.array([r[1] for r in rows], dtype=float),
                        position=np.array([r[2] for r in rows], dtype=float).reshape(-1, 3),
                        volume=np.array([r[3] for r in rows], dtype=float),
                        track=np.array([r[4] for r in rows], dtype=np.int64))
