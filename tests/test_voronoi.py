"""Clipped Voronoi cells (sim/build/voronoi.py): volumes, exact small cases, mesh validity, input errors."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # plain `pytest` from anywhere finds sim/

from sim.build.voronoi import VoronoiCells, clipped_voronoi_cells  # noqa: E402

LO = np.array([0.0, 0.0, 0.0])
HI = np.array([1.0, 1.0, 0.08])
BOX_VOLUME = 0.08


@pytest.fixture(scope="module")
def random_2048():
    rng = np.random.default_rng(12345)
    centres = LO + rng.random((2048, 3)) * (HI - LO)
    return centres, clipped_voronoi_cells(centres, LO, HI)


def check_cells(cells: VoronoiCells, centres, lo, hi, tol=1e-9):
    """Every cell is a closed, consistently outward-wound convex polyhedron inside the box that
    contains its centre, and its volume matches the divergence-theorem volume of its mesh."""
    centres = np.asarray(centres, dtype=float)
    n = len(centres)
    assert cells.vertex_offset.shape == (n + 1,) and cells.triangle_offset.shape == (n + 1,)
    assert cells.vertex_offset[0] == 0 and cells.vertex_offset[-1] == len(cells.vertices)
    assert cells.triangle_offset[0] == 0 and cells.triangle_offset[-1] == len(cells.triangles)
    assert cells.vertices.dtype == np.float64 and cells.triangles.dtype == np.int64
    scale = float(np.max(hi - lo))
    for i in range(n):
        v, t = cells.cell(i)
        # global triangles of cell i index only cell i's vertices
        g = cells.triangles[cells.triangle_offset[i]:cells.triangle_offset[i + 1]]
        assert g.min() >= cells.vertex_offset[i] and g.max() < cells.vertex_offset[i + 1]
        assert len(v) >= 4 and t.min() >= 0 and t.max() < len(v)
        assert len(np.unique(t)) == len(v)  # no unused vertices
        # closed 2-manifold with consistent winding: each directed edge once, its reverse once
        directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        keys = directed[:, 0] * len(v) + directed[:, 1]
        rkeys = directed[:, 1] * len(v) + directed[:, 0]
        assert len(np.unique(keys)) == len(keys)
        assert np.array_equal(np.sort(keys), np.sort(rkeys))
        n_edges = len(keys) // 2
        assert len(v) - n_edges + len(t) == 2  # Euler: a sphere-like closed surface
        # outward normals + convexity: every vertex on the inner side of every triangle's plane,
        # and the centre (body-frame origin) inside
        a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
        normal = np.cross(b - a, c - a)
        area2 = np.linalg.norm(normal, axis=1)
        assert area2.min() > 0.0
        unit = normal / area2[:, None]
        side = np.einsum("tj,vtj->vt", unit, v[:, None, :] - a[None, :, :])
        assert side.max() <= tol * scale
        # outward in the brief's sense too: normal . (triangle centroid - cell centroid) > 0
        assert np.all(np.einsum("ij,ij->i", normal, (a + b + c) / 3.0 - v.mean(axis=0)) > 0.0)
        centre_side = np.einsum("tj,tj->t", unit, -a)
        on_face = np.any(np.isclose(centres[i], lo, rtol=0, atol=1e-12)
                         | np.isclose(centres[i], hi, rtol=0, atol=1e-12))
        assert centre_side.max() <= (tol * scale if on_face else -1e-12)
        # inside the box
        absolute = v + centres[i]
        assert np.all(absolute >= lo - tol * scale) and np.all(absolute <= hi + tol * scale)
        # stored volume = volume of the oriented mesh (positive only if wound outward)
        mesh_volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
        assert mesh_volume == pytest.approx(cells.volumes[i], rel=1e-9, abs=1e-18)
        assert cells.volumes[i] > 0.0


def test_random_2048_tiles_box(random_2048):
    centres, cells = random_2048
    assert cells.n_cells == 2048
    assert cells.volumes.sum() == pytest.approx(BOX_VOLUME, rel=1e-6)
    assert cells.volumes.min() > 0.0
    # mean cell volume is box / N; a typical Poisson-Voronoi cell has ~15 faces, ~26 triangles
    assert cells.volumes.mean() == pytest.approx(BOX_VOLUME / 2048, rel=1e-6)
    assert 15 < len(cells.triangles) / 2048 < 60


def test_random_2048_cells_are_valid(random_2048):
    centres, cells = random_2048
    check_cells(cells, centres, LO, HI)


def test_single_point_is_whole_box():
    lo, hi = np.array([-0.5, 0.2, 1.0]), np.array([0.5, 1.7, 1.3])
    centre = np.array([[0.1, 0.4, 1.25]])
    cells = clipped_voronoi_cells(centre, lo, hi)
    assert cells.volumes[0] == pytest.approx(1.0 * 1.5 * 0.3, rel=1e-12)
    v, t = cells.cell(0)
    assert len(v) == 8 and len(t) == 12
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    got = np.array(sorted(map(tuple, np.round(v + centre[0], 12))))
    np.testing.assert_allclose(got, np.array(sorted(map(tuple, corners))), atol=1e-12)
    check_cells(cells, centre, lo, hi)


@pytest.mark.parametrize("where", ["centre", "corner", "face"])
def test_single_point_anywhere_in_box(where):
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([2.0, 1.0, 0.5])
    p = {"centre": [1.0, 0.5, 0.25], "corner": [2.0, 0.0, 0.5], "face": [0.3, 1.0, 0.2]}[where]
    cells = clipped_voronoi_cells(np.array([p]), lo, hi)
    assert cells.volumes[0] == pytest.approx(1.0, rel=1e-12)
    check_cells(cells, np.array([p]), lo, hi)


def test_two_points_split_at_axis_aligned_bisector():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([2.0, 1.0, 0.5])
    centres = np.array([[0.3, 0.4, 0.1], [0.9, 0.4, 0.1]])  # bisector x = 0.6
    cells = clipped_voronoi_cells(centres, lo, hi)
    np.testing.assert_allclose(cells.volumes, [0.6 * 1.0 * 0.5, 1.4 * 1.0 * 0.5], rtol=1e-12)
    v0, _ = cells.cell(0)
    v1, _ = cells.cell(1)
    assert (v0 + centres[0])[:, 0].max() == pytest.approx(0.6, abs=1e-12)
    assert (v1 + centres[1])[:, 0].min() == pytest.approx(0.6, abs=1e-12)
    check_cells(cells, centres, lo, hi)


def test_two_points_split_at_oblique_bisector():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([2.0, 1.0, 0.5])
    p, q = np.array([0.5, 0.5, 0.25]), np.array([1.3, 0.7, 0.25])
    cells = clipped_voronoi_cells(np.array([p, q]), lo, hi)
    # bisector d.x = c with d in the xy-plane: the cut is a prism over z; it crosses y = 0 and
    # y = 1 at x0 and x1, so p's side is a trapezoid of area (x0 + x1) / 2 times the depth
    d = q - p
    c = 0.5 * (q @ q - p @ p)
    x0, x1 = c / d[0], (c - d[1]) / d[0]
    assert 0.0 < x1 < x0 < 2.0  # (1.05 and 0.8) the cut really is a trapezoid
    v_p = 0.5 * (x0 + x1) * 1.0 * 0.5
    np.testing.assert_allclose(cells.volumes, [v_p, 1.0 - v_p], rtol=1e-12)
    assert v_p == pytest.approx(0.4625, rel=1e-12)
    # p's cell lies on its side of the plane and touches it
    v, _ = cells.cell(0)
    s = (v + p) @ d - c
    assert s.max() == pytest.approx(0.0, abs=1e-12) and s.min() < -0.1
    check_cells(cells, np.array([p, q]), lo, hi)


def test_each_centre_inside_its_cell_and_closest(random_2048):
    centres, cells = random_2048
    rng = np.random.default_rng(7)
    # a random point inside a cell (convex combination of its vertices) is closest to that cell's centre
    for i in rng.choice(len(centres), 200, replace=False):
        v, t = cells.cell(i)
        a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
        unit = np.cross(b - a, c - a)
        unit /= np.linalg.norm(unit, axis=1)[:, None]
        assert np.einsum("tj,tj->t", unit, -a).max() < 0.0  # origin (the centre) strictly inside
        w = rng.dirichlet(np.ones(len(v)))
        x = w @ v + centres[i]
        assert np.argmin(np.linalg.norm(centres - x, axis=1)) == i


def test_lattice_gives_equal_boxes():
    # a regular grid is maximally degenerate for qhull (8 centres co-spherical at every corner)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.5, 0.25])
    g = [(np.arange(k) + 0.5) / k for k in (8, 4, 2)]
    centres = np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3) * (hi - lo) + lo
    cells = clipped_voronoi_cells(centres, lo, hi)
    np.testing.assert_allclose(cells.volumes, np.prod(hi - lo) / 64, rtol=1e-9)
    for i in range(len(centres)):
        v, _ = cells.cell(i)
        np.testing.assert_allclose(np.ptp(v, axis=0), (hi - lo) / [8, 4, 2], rtol=1e-9)
    check_cells(cells, centres, lo, hi)


def test_centres_on_faces_edges_and_corners():
    # a packer that clamps centres into the box puts many exactly on faces
    rng = np.random.default_rng(3)
    centres = LO + rng.random((300, 3)) * (HI - LO)
    centres[:60, 2] = 0.0
    centres[60:120, 2] = HI[2]
    centres[120:130, :2] = 1.0  # on a box edge
    centres[130] = LO
    centres[131] = HI
    cells = clipped_voronoi_cells(centres, LO, HI)
    assert cells.volumes.sum() == pytest.approx(BOX_VOLUME, rel=1e-9)
    check_cells(cells, centres, LO, HI)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_few_points_tile_box(n):
    rng = np.random.default_rng(n)
    centres = LO + rng.random((n, 3)) * (HI - LO)
    cells = clipped_voronoi_cells(centres, LO, HI)
    assert cells.volumes.sum() == pytest.approx(BOX_VOLUME, rel=1e-12)
    check_cells(cells, centres, LO, HI)


def test_cell_accessor_matches_csr(random_2048):
    _, cells = random_2048
    v, t = cells.cell(5)
    v0, v1 = cells.vertex_offset[5], cells.vertex_offset[6]
    np.testing.assert_array_equal(v, cells.vertices[v0:v1])
    np.testing.assert_array_equal(t + v0, cells.triangles[cells.triangle_offset[5]:cells.triangle_offset[6]])


@pytest.mark.parametrize("bad", [[1.2, 0.5, 0.04], [0.5, -1e-9, 0.04], [0.5, 0.5, 0.0800001], [np.nan, 0.5, 0.04]])
def test_points_outside_box_raise(bad):
    centres = np.array([[0.5, 0.5, 0.04], [0.2, 0.3, 0.01], bad])
    with pytest.raises(ValueError, match="outside the box|NaN"):
        clipped_voronoi_cells(centres, LO, HI)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="at least 1 centre"):
        clipped_voronoi_cells(np.zeros((0, 3)), LO, HI)
    with pytest.raises(ValueError, match="shape"):
        clipped_voronoi_cells(np.zeros((4, 2)), LO, HI)
    with pytest.raises(ValueError, match="coincides"):
        clipped_voronoi_cells(np.array([[0.5, 0.5, 0.04], [0.1, 0.1, 0.01], [0.5, 0.5, 0.04]]), LO, HI)
    with pytest.raises(ValueError, match="degenerate box"):
        clipped_voronoi_cells(np.array([[0.5, 0.5, 0.0]]), LO, [1.0, 1.0, 0.0])
