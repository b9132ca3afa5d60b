"""Bubble finding, tracking and height sampling (jaxbed.analysis.bubbles, docs/model.md §10) on
synthetic ε fields with known answers: no simulation, no JAX compilation."""

import numpy as np
import pytest

from jaxbed.analysis import bubbles

H = 0.5e-3  # cell size (m)
DENSE, VOID = 0.4, 0.95


def _field(shape, *blobs, background=DENSE, wrap_x=False):
    """ε on `shape` cells with VOID inside each blob: (centre in cells, semi-axes in cells); the
    cell (i, j, k) has its centre at (i + ½, j + ½, k + ½) cells. With `wrap_x` the distance
    along x is the periodic one (minimum image)."""
    eps = np.full(shape, background)
    centres = np.stack(np.meshgrid(*[np.arange(n) + 0.5 for n in shape], indexing="ij"), -1)
    for centre, axes in blobs:
        d = centres - np.asarray(centre, dtype=float)
        if wrap_x:
            d[..., 0] -= shape[0] * np.round(d[..., 0] / shape[0])
        eps[((d / np.asarray(axes)) ** 2).sum(-1) <= 1] = VOID
    return eps


def _union_find(mask, periodic):
    """Reference: a component id per bubble cell (in np.argwhere order), by a plain union-find
    over the cell faces, wrapping the periodic axes."""
    index = -np.ones(mask.shape, dtype=int)
    cells = np.argwhere(mask)
    index[tuple(cells.T)] = np.arange(len(cells))
    parent = list(range(len(cells)))

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for k, c in enumerate(cells):
        for axis in range(3):
            q = c.copy()
            q[axis] += 1
            if q[axis] == mask.shape[axis]:
                if not periodic[axis]:
                    continue
                q[axis] = 0
            if index[tuple(q)] >= 0:
                parent[root(k)] = root(index[tuple(q)])
    return np.array([root(k) for k in range(len(cells))], dtype=int)


def test_sphere_volume_centroid_extent():
    eps = _field((24, 30, 40), ((12.5, 15.5, 20.5), (5, 5, 5)))
    b = bubbles.find(eps, H)
    assert len(b) == 1
    n = int((eps > 0.8).sum())
    assert b.cells[0] == n and b.volume[0] == pytest.approx(n * H**3)
    assert np.allclose(b.centroid[0], np.array([12.5, 15.5, 20.5]) * H, atol=H / 2)
    assert np.allclose(b.extent[0], 11 * H)
    assert not b.touches_wall[0]
    assert (b.labels > 0).sum() == n and set(np.unique(b.labels)) == {0, b.label[0]}
    assert np.allclose(b.box, np.array([24, 30, 40]) * H)


def test_ellipsoid_extent_per_axis():
    eps = _field((20, 30, 40), ((10.0, 14.0, 18.0), (3.2, 6.2, 9.2)))
    b = bubbles.find(eps, H)
    assert len(b) == 1
    assert b.volume[0] == pytest.approx((eps > 0.8).sum() * H**3)
    assert np.allclose(b.centroid[0], np.array([10.0, 14.0, 18.0]) * H, atol=H / 2)
    assert np.allclose(b.extent[0], np.array([6, 12, 18]) * H)


def test_cells_of_three_sides_scale_each_axis():
    """On cells of sides (h_x, h_y, h_z) the volume is cells × h_x h_y h_z and the centroid,
    extent and box scale per axis; a periodic bubble's centroid wraps with L_x = n_x h_x."""
    sides = np.array([0.3e-3, 0.5e-3, 0.8e-3])
    eps = _field((20, 30, 40), ((10.0, 14.0, 18.0), (3.2, 6.2, 9.2)))
    b = bubbles.find(eps, sides)
    assert len(b) == 1
    assert b.volume[0] == pytest.approx((eps > 0.8).sum() * np.prod(sides), rel=1e-15)
    assert np.allclose(b.centroid[0], np.array([10.0, 14.0, 18.0]) * sides, atol=sides / 2)
    assert np.allclose(b.extent[0], np.array([6, 12, 18]) * sides)
    assert np.allclose(b.box, np.array([20, 30, 40]) * sides) and np.all(b.cell_size == sides)
    wrapped = bubbles.find(_field((16, 20, 20), ((0.0, 10.0, 10.0), (2.6, 3, 3)), wrap_x=True),
                           sides)
    assert len(wrapped) == 1 and 0 <= wrapped.centroid[0, 0] < 16 * sides[0]
    assert wrapped.extent[0, 0] == pytest.approx(6 * sides[0])


@pytest.mark.parametrize("cx, cells_x", [(0.0, 6), (0.5, 5), (15.5, 5)])
def test_bubble_across_the_periodic_x_face_is_counted_once(cx, cells_x):
    eps = _field((16, 20, 20), ((cx, 10.0, 10.0), (2.6, 3, 3)), wrap_x=True)
    b = bubbles.find(eps, H)
    assert len(b) == 1 and b.cells[0] == (eps > 0.8).sum()
    x = b.centroid[0, 0]
    assert 0 <= x < 16 * H
    assert abs((x - cx * H + 8 * H) % (16 * H) - 8 * H) < H / 2  # periodic distance
    assert np.allclose(b.centroid[0, 1:], 10 * H, atol=H / 2)
    assert b.extent[0, 0] == pytest.approx(cells_x * H)
    # without the periodic x the two halves of the blob are two bubbles
    assert len(bubbles.find(eps, H, periodic=(False, False, False))) == 2


def test_wall_bubble_is_flagged_and_not_central():
    eps = _field((10, 30, 30), ((5, 1.5, 10), (3, 3, 3)), ((5, 15, 20), (3, 3, 3)),
                 ((5, 28.5, 10), (3, 3, 3)))
    b = bubbles.find(eps, H)
    assert len(b) == 3
    order = np.argsort(b.centroid[:, 1])
    assert list(b.touches_wall[order]) == [True, False, True]
    c = bubbles.central(b)
    assert len(c) == 1 and np.allclose(c.centroid[0], np.array([5, 15, 20]) * H, atol=H / 2)
    assert set(np.unique(c.labels)) == {0, c.label[0]}
    assert (c.labels > 0).sum() == c.cells[0]
    only = bubbles.find(eps, H, central_only=True)
    assert len(only) == 1 and np.allclose(only.centroid, c.centroid)


def test_threshold_is_strict():
    eps = np.full((4, 10, 10), DENSE)
    eps[:, 4:6, 4:6] = 0.8
    assert len(bubbles.find(eps, H)) == 0  # ε == threshold is not a bubble
    eps[:, 4:6, 4:6] = 0.8 + 1e-12
    assert len(bubbles.find(eps, H)) == 1
    assert len(bubbles.find(eps, H, threshold=0.9)) == 0


def test_empty_field_gives_no_bubbles():
    b = bubbles.find(np.full((2, 8, 8), DENSE), H)
    assert len(b) == 0
    assert b.centroid.shape == (0, 3) and b.extent.shape == (0, 3) and b.volume.shape == (0,)
    assert not b.labels.any()
    assert len(bubbles.central(b)) == 0
    t = bubbles.track([b, b], [0.0, 1.0], gate=H)
    assert t.tracks == [] and t.velocity.shape == (0, 3)
    assert bubbles.sample_at_height(t, 1e-3).velocity.shape == (0, 3)


def test_thin_periodic_slab():
    eps = np.full((2, 12, 12), DENSE)
    eps[:, 3:6, 3:6] = VOID  # a bubble through both layers: one bubble, each cell once
    eps[0, 8, 8] = VOID  # one cell in layer 0 ...
    eps[1, 8, 9] = VOID  # ... and an edge neighbour in layer 1: not face-connected
    eps[0, 2, 9] = eps[1, 2, 9] = VOID  # joined through both x faces, still 2 cells
    b = bubbles.find(eps, H)
    assert len(b) == 4
    assert sorted(b.cells) == [1, 1, 2, 18]
    big = int(np.argmax(b.cells))
    assert b.extent[big, 0] == pytest.approx(2 * H) and b.centroid[big, 0] == pytest.approx(H)
    single = [i for i in range(4) if b.cells[i] == 1]
    assert sorted(b.centroid[single, 0] / H) == pytest.approx([0.5, 1.5])
    assert np.allclose(b.extent[single, 0], H)
    # nx = 1: each cell is its own x neighbour
    one = bubbles.find(eps[:1], H)
    assert len(one) == 3 and sorted(one.cells) == [1, 1, 9]


@pytest.mark.parametrize("periodic", [(True, False, False), (False, False, False),
                                      (True, True, True), (False, True, True)])
def test_labels_match_a_union_find(periodic):
    """Random fields, axes of 1 to 7 cells (an axis of one cell is where cc3d's own
    periodic_boundary goes wrong): the same partition of the cells as the reference."""
    rng = np.random.default_rng(sum(periodic))
    for _ in range(60):
        shape = tuple(int(n) for n in rng.integers(1, 8, 3))
        mask = rng.random(shape) < rng.uniform(0.2, 0.7)
        b = bubbles.find(np.where(mask, VOID, DENSE), H, periodic=periodic)
        ref = _union_find(mask, periodic)
        got = b.labels[mask]  # np.argwhere order = C order, as boolean indexing
        assert len(b) == len(np.unique(ref)) and b.cells.sum() == mask.sum()
        assert len(set(zip(got, ref))) == len(b)  # one label per reference component
        assert sorted(np.unique(got)) == list(b.label)
        assert np.array_equal(np.bincount(got, minlength=len(b) + 1)[1:], b.cells)


def _rising(times, z0, speed, x0=10.0, vx=0.0, shape=(16, 30, 60)):
    """Frames of one sphere (radius 4 cells) at z = z0 + speed t (cells, cells/s), x periodic."""
    frames = []
    for t in times:
        x = (x0 + vx * t) % shape[0]
        eps = _field(shape, ((x, 15, z0 + speed * t), (4, 4, 4)), wrap_x=True)
        frames.append(bubbles.find(eps, H))
    return frames


def test_rise_velocity_and_height_sample():
    dt, n = 2e-3, 8
    times = np.arange(n) * dt
    speed = 0.7 / dt  # 0.7 cells per frame, cells/s
    x_speed = 0.6 / dt  # and across the periodic x face
    frames = _rising(times, 12.0, speed, x0=13.0, vx=x_speed)
    t = bubbles.track(frames, times, gate=3 * H)
    assert len(t.tracks) == 1 and len(t.tracks[0]) == n and t.events == []
    u = speed * H  # m/s
    assert np.allclose(t.rise_velocity, u, atol=H / dt)
    assert np.allclose(t.velocity[:, 0], x_speed * H, atol=H / dt)  # minimum image across x
    first, last = t.tracks[0][0], t.tracks[0][-1]
    duration = last.time - first.time
    assert (last.centroid[2] - first.centroid[2]) / duration == pytest.approx(u, abs=H / duration)
    assert [p.frame for p in t.tracks[0]] == list(range(n))
    height = (12.0 + speed * 3.5 * dt) * H  # crossed between frames 3 and 4
    s = bubbles.sample_at_height(t, height)
    assert s.rise_velocity.shape == (1,)
    assert s.rise_velocity[0] == pytest.approx(u, abs=H / dt)
    assert s.time[0] == pytest.approx(3.5 * dt, abs=dt / 2)
    assert s.position[0, 2] == pytest.approx(height)
    assert 0 <= s.position[0, 0] < 16 * H and s.track[0] == 0
    assert len(bubbles.sample_at_height(t, 100 * H).time) == 0  # never reached
    falling = bubbles.track(frames[::-1], times, gate=3 * H)
    assert len(bubbles.sample_at_height(falling, height).time) == 0  # going down: not counted


def test_merge_is_recorded():
    shape = (6, 40, 30)
    two = _field(shape, ((3, 12, 15), (3, 4, 4)), ((3, 28, 15), (3, 4, 4)))
    one = _field(shape, ((3, 19, 15), (3, 12, 5)))
    frames = [bubbles.find(e, H) for e in (two, one, one)]
    assert [len(f) for f in frames] == [2, 1, 1]
    t = bubbles.track(frames, [0.0, 1e-3, 2e-3], gate=12 * H)
    merges = [e for e in t.events if e.kind == "merge"]
    assert len(merges) == 1 and merges[0].frame == 0
    assert sorted(merges[0].sources) == [0, 1] and merges[0].targets == (0,)
    assert len(t.tracks) == 2 and sorted(len(tr) for tr in t.tracks) == [1, 3]


def test_split_is_recorded():
    shape = (6, 40, 30)
    one = _field(shape, ((3, 19, 15), (3, 12, 5)))
    two = _field(shape, ((3, 11, 15), (3, 4, 4)), ((3, 28, 15), (3, 4, 4)))
    frames = [bubbles.find(e, H) for e in (one, two)]
    t = bubbles.track(frames, [0.0, 1e-3], gate=12 * H)
    splits = [e for e in t.events if e.kind == "split"]
    assert len(splits) == 1 and splits[0].sources == (0,) and sorted(splits[0].targets) == [0, 1]
    assert sorted(len(tr) for tr in t.tracks) == [1, 2]
    go_on = next(tr for tr in t.tracks if len(tr) == 2)
    assert go_on[1].centroid[1] == pytest.approx(11 * H, abs=H)  # the nearer piece goes on


def test_frames_without_bubbles_end_and_start_tracks():
    dt = 1e-3
    rising = _rising([0.0, dt, 2 * dt, 3 * dt], 12.0, 0.5 / dt)
    empty = bubbles.find(np.full((16, 30, 60), DENSE), H)
    frames = [empty, rising[1], empty, rising[3]]
    t = bubbles.track(frames, np.arange(4) * dt, gate=3 * H)
    assert [[p.frame for p in tr] for tr in t.tracks] == [[1], [3]]
    assert t.velocity.shape == (0, 3) and t.events == []


def test_gate_breaks_a_track():
    dt = 1e-3
    frames = _rising([0.0, dt], 12.0, 5 / dt)  # 5 cells in one frame
    assert len(bubbles.track(frames, [0.0, dt], gate=3 * H).tracks) == 2
    assert len(bubbles.track(frames, [0.0, dt], gate=6 * H).tracks) == 1


@pytest.mark.parametrize("kwargs, match", [
    (dict(eps=np.zeros((4, 4))), "3-D"),
    (dict(eps=np.zeros((2, 4, 4, 1))), "3-D"),
    (dict(eps=np.full((2, 4, 4), np.nan)), "finite"),
    (dict(cell_size=0.0), "cell_size"),
    (dict(cell_size=-1e-3), "cell_size"),
    (dict(cell_size=np.nan), "cell_size"),
    (dict(cell_size=(H, H)), "cell_size"),
    (dict(cell_size=(H, 0.0, H)), "cell_size"),
    (dict(threshold=0.0), "threshold"),
    (dict(threshold=1.0), "threshold"),
    (dict(threshold=1.5), "threshold"),
    (dict(periodic=(True, False)), "periodic"),
])
def test_find_refuses_bad_input(kwargs, match):
    args = dict(eps=np.full((2, 4, 4), DENSE), cell_size=H) | kwargs
    with pytest.raises(ValueError, match=match):
        bubbles.find(**args)


def test_track_refuses_bad_input():
    f = bubbles.find(np.full((2, 4, 4), DENSE), H)
    with pytest.raises(ValueError, match="times"):
        bubbles.track([f, f], [0.0], gate=H)
    with pytest.raises(ValueError, match="times"):
        bubbles.track([f, f], [1.0, 1.0], gate=H)
    with pytest.raises(ValueError, match="gate"):
        bubbles.track([f, f], [0.0, 1.0], gate=0.0)
    with pytest.raises(ValueError, match="frames"):
        bubbles.track([np.zeros((2, 4, 4))], [0.0], gate=H)
    other = bubbles.find(np.full((2, 4, 8), DENSE), H)
    with pytest.raises(ValueError, match="frames"):
        bubbles.track([f, other], [0.0, 1.0], gate=H)
    with pytest.raises(ValueError, match="height"):
        bubbles.sample_at_height(bubbles.track([f], [0.0], gate=H), np.nan)
