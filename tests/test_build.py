"""Building a wall: packing, Delaunay bonds, Voronoi cells, fragments (numpy side, no kernels)."""
import numpy as np
import pytest
from scipy.spatial import Delaunay, cKDTree

from sim import ElementsSpec, Scene, WallSpec, build_model
from sim.build.bonds import bond_adjacency, delaunay_edges
from sim.measure.fragments import fragment_ids, fragment_table
from sim.build.packing import pack_box, spatial_order


@pytest.fixture(scope="module")
def wall_model():
    return build_model(Scene())  # the paper's wall: 2048 elements of r = 0.017 m in 1 x 1 x 0.08 m


def test_packing_has_no_overlap_and_reaches_the_count(wall_model):
    md = wall_model
    r = md.elem_radius
    assert md.n_elements == 2048 and md.packing.removed == 0
    d, _ = cKDTree(md.elem_pos0).query(md.elem_pos0, k=2)
    assert d[:, 1].min() >= 2 * r * (1 - 1e-8)
    assert md.info["min_centre_distance_m"] == pytest.approx(d[:, 1].min())
    # centres inside the wall, and none below r so nothing starts pressed into the floor
    assert np.all(md.elem_pos0 >= md.box_lo + [0, r - 1e-12, 0]) and np.all(md.elem_pos0 <= md.box_hi + 1e-12)


def test_packing_is_deterministic_per_seed():
    a = pack_box(300, 0.02, (0, 0, 0), (0.5, 0.5, 0.1), seed=7)
    b = pack_box(300, 0.02, (0, 0, 0), (0.5, 0.5, 0.1), seed=7)
    c = pack_box(300, 0.02, (0, 0, 0), (0.5, 0.5, 0.1), seed=8)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert np.abs(a.positions - c.positions).max() > 0.01


def test_spatial_order_puts_bonded_elements_close_in_memory():
    scene = Scene(wall=WallSpec(size_m=(1.0, 1.0, 0.08), elements=2048, settle_s=0.0))
    ordered = build_model(scene, with_cells=False)
    scene.wall.spatial_order = False
    packed = build_model(scene, with_cells=False)
    # the same elements, renumbered: a permutation of the packing
    perm = spatial_order(packed.elem_pos0, 2.0 * packed.elem_radius)
    assert sorted(perm) == list(range(packed.n_elements))
    assert np.array_equal(ordered.elem_pos0, packed.elem_pos0[perm])
    assert ordered.n_bonds == packed.n_bonds
    # random packing: a bond's ends are ~N/3 apart in memory; Morton order: a few dozen
    spread = lambda md: np.median(np.abs(np.diff(md.bond_pairs, axis=1)))  # noqa: E731
    assert spread(packed) > 400 and spread(ordered) < 100


def test_overfull_box_drops_elements_and_reports_it():
    res = pack_box(400, 0.05, (0, 0, 0), (0.3, 0.3, 0.3), seed=1, max_iterations=50)
    assert res.removed > 0 and res.achieved == 400 - res.removed
    assert res.min_distance >= 0.1 * (1 - 1e-8)


def test_bonds_are_the_short_delaunay_edges(wall_model):
    md = wall_model
    pos, r = md.elem_pos0, md.elem_radius
    simplices = Delaunay(pos).simplices
    edges = {tuple(sorted((int(s[a]), int(s[b])))) for s in simplices for a in range(4) for b in range(a + 1, 4)}
    short = {e for e in edges if np.linalg.norm(pos[e[0]] - pos[e[1]]) <= 2.0 * 2 * r}
    assert {tuple(p) for p in md.bond_pairs.tolist()} == short
    assert len(delaunay_edges(pos)) == len(edges)
    degree = np.bincount(md.bond_pairs.ravel(), minlength=md.n_elements)
    assert degree.min() >= 3  # every element is held by several bonds
    assert 9.0 < degree.mean() < 14.0  # a packed 3-D Delaunay graph, long hull slivers removed
    np.testing.assert_allclose(md.bond_rest_length, np.linalg.norm(pos[md.bond_pairs[:, 1]] - pos[md.bond_pairs[:, 0]], axis=1))
    # attachment points of both ends meet at the bond midpoint
    mid_a = pos[md.bond_pairs[:, 0]] + md.bond_attach[:, 0]
    mid_b = pos[md.bond_pairs[:, 1]] + md.bond_attach[:, 1]
    np.testing.assert_allclose(mid_a, mid_b, atol=1e-15)


def test_bond_adjacency_lists_each_bond_at_both_ends():
    pairs = np.array([[0, 1], [1, 2], [0, 2], [2, 3]])
    offset, bond, side = bond_adjacency(pairs, 5)
    assert offset.tolist() == [0, 2, 4, 7, 8, 8]
    for e in range(5):
        for k in range(offset[e], offset[e + 1]):
            assert pairs[bond[k], side[k]] == e


def test_voronoi_cells_fill_the_wall(wall_model):
    md = wall_model
    volume = np.prod(md.box_hi - md.box_lo)
    assert md.cells.volumes.sum() == pytest.approx(volume, rel=0.01)
    assert md.cells.volumes.sum() == pytest.approx(volume, rel=1e-9)
    assert len(md.cells.vertex_offset) == md.n_elements + 1


def test_wall_mass_is_density_times_volume(wall_model):
    assert wall_model.elem_mass.sum() == pytest.approx(2400.0 * 1.0 * 1.0 * 0.08)


def _cell_moments(cells, density):
    """Each Voronoi cell's mean moment of inertia about its element's centre, (2/3) rho int |x|^2 dV,
    summed over the tetrahedra (centre, triangle): int |x|^2 = V / 10 (|a|^2 + |b|^2 + |c|^2 + a.b + b.c + c.a)."""
    out = np.zeros(cells.n_cells)
    for i in range(cells.n_cells):
        verts, tris = cells.cell(i)
        a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
        vol = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0
        second = vol / 10.0 * (np.sum(a * a + b * b + c * c + a * b + b * c + c * a, axis=1))
        out[i] = 2.0 / 3.0 * density * second.sum()
    return out


def test_elements_spin_with_their_cells_inertia(wall_model):
    # an element stands for its Voronoi cell: its moment of inertia is a sphere's of the cell's
    # volume, the least any body of that mass and volume has, so under the cells' own about their
    # centres (0.72 of them: cells are not spheres, nor centred on their element); the sphere's
    # radius with the cell's mass (2/5 m r^2, before) gave 0.47 of them
    md = wall_model
    cells = _cell_moments(md.cells, 2400.0)
    ratio = md.elem_inertia.sum() / cells.sum()
    assert 0.65 < ratio < 1.0
    assert (0.4 * md.elem_mass * md.elem_radius ** 2).sum() / cells.sum() < 0.5
    explicit = build_model(Scene(elements=ElementsSpec(positions_m=((0.0, 0.5, 0.0),), radius_m=0.02)), with_cells=False)
    assert explicit.elem_inertia[0] == pytest.approx(0.4 * explicit.elem_mass[0] * 0.02 ** 2, rel=1e-12)


def test_anchors_are_the_bottom_band(wall_model):
    md = wall_model
    y = md.elem_pos0[:, 1]
    assert len(md.anchor_elem) > 20
    assert np.all(y[md.anchor_elem] <= 0.05) and np.all(np.delete(y, md.anchor_elem) > 0.05)


def test_fragments_are_connected_components_largest_first():
    pairs = np.array([[0, 1], [1, 2], [3, 4], [5, 6], [6, 7], [7, 8]])
    intact = np.array([True, True, True, True, False, True])
    ids = fragment_ids(9, pairs, intact)
    # components: {0,1,2}, {3,4}, {5,6}, {7,8}, ties broken by smallest element
    assert ids.tolist() == [0, 0, 0, 1, 1, 2, 2, 3, 3]
    counts, masses = fragment_table(ids, np.arange(9, dtype=float))
    assert counts.tolist() == [3, 2, 2, 2] and masses.tolist() == [3.0, 7.0, 11.0, 15.0]


def test_small_wall_builds_with_requested_count():
    md = build_model(Scene(wall=WallSpec(size_m=(0.3, 0.3, 0.08), elements=150)), with_cells=False)
    assert md.n_elements == 150 and md.cells is None and md.n_bonds > 150


def test_scene_docs_are_up_to_date():
    from pathlib import Path

    from sim.scene.docs import render_markdown
    doc = (Path(__file__).resolve().parents[1] / "docs" / "scenes.md").read_text(encoding="utf-8")
    assert doc == render_markdown(), "docs/scenes.md is stale: python -m sim.scene.docs > docs/scenes.md"
