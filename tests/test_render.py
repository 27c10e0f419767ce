"""Rendering: cell meshes (closed, convex, moved with their elements), colour modes, the camera and
an offscreen GGUI render of a small wall.

The Taichi tests take conftest's `arch` fixture (cpu, and vulkan where available). The offscreen
render also needs GGUI to open a hidden window (a Vulkan driver, e.g. Debian's lavapipe); it is
skipped when that fails, unless SHATTERBOX_REQUIRE_VULKAN=1, where it fails instead.
"""

import numpy as np
import pytest

from sim import BondSpec, ElementsSpec, FloorSpec, Scene, WallSpec, build_model
from sim.step.state import np_float

from app.render.colours import (FRAGMENT_MAIN, MAP_BRITTLE, MAP_HARD, NO_BONDS, STONE, element_colours, fragment_palette,
                                map_colours, ramp)
from app.render.scene_draw import Camera, CellMesh, cell_face_bonds, cell_triangle_normals, inflated_vertices, quat_to_matrix
from app.render.viewers import BACKGROUND, NullViewer, OffscreenViewer

from conftest import ROOT, precision_for, require_offscreen

SMALL_WALL = Scene(wall=WallSpec(size_m=(0.4, 0.4, 0.08), elements=200, settle_s=0.0))


@pytest.fixture(scope="module")
def wall_model():
    return build_model(SMALL_WALL, with_cells=True)


@pytest.fixture(scope="module")
def wall_sim(arch, wall_model):
    from sim.simulation import Simulation
    return Simulation(wall_model, arch=arch, precision=precision_for(arch))




# --- geometry (numpy only) --------------------------------------------------------------------
def test_cell_meshes_are_closed_and_convex(wall_model):
    cells = wall_model.cells
    assert cells.n_cells == wall_model.n_elements
    scale = float(np.max(wall_model.box_hi - wall_model.box_lo))
    for i in range(cells.n_cells):
        v, t = cells.cell(i)
        # closed and consistently oriented: every directed edge once, its reverse once
        directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        keys = directed[:, 0] * len(v) + directed[:, 1]
        rev = directed[:, 1] * len(v) + directed[:, 0]
        assert len(np.unique(keys)) == len(keys), f"cell {i}: an edge is used twice in one direction"
        assert set(keys.tolist()) == set(rev.tolist()), f"cell {i}: an edge has only one triangle"
        assert len(v) - len(keys) // 2 + len(t) == 2, f"cell {i}: not a sphere (Euler characteristic)"
        # convex with outward normals: every vertex on the inner side of every face plane
        a = v[t[:, 0]]
        n = np.cross(v[t[:, 1]] - a, v[t[:, 2]] - a)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        side = np.einsum("tk,tvk->tv", n, v[None, :, :] - a[:, None, :])
        assert side.max() <= 1e-9 * scale, f"cell {i}: not convex ({side.max():.3g} m outside a face)"
        assert np.all(np.einsum("tk,tk->t", n, a - v.mean(axis=0)) > 0), f"cell {i}: a face points inwards"


def test_inflated_cells_keep_the_wall_faces_flat(wall_model):
    cells, d = wall_model.cells, 2e-4
    v1 = inflated_vertices(cells, d)
    n = cell_triangle_normals(cells)
    corner = cells.triangles.reshape(-1)
    offset = np.einsum("ck,ck->c", np.repeat(n, 3, axis=0), (v1 - cells.vertices)[corner])
    on_box = np.repeat(np.abs(n).max(axis=1) > 1 - 1e-9, 3)
    np.testing.assert_allclose(offset[on_box], d, atol=1e-12)  # the wall's outer faces move out by exactly d
    assert np.median(offset[~on_box]) == pytest.approx(d)       # inner faces too, nearly everywhere
    assert np.linalg.norm(v1 - cells.vertices, axis=1).max() <= 4.0 * np.sqrt(2.0) * d + 1e-12
    np.testing.assert_array_equal(inflated_vertices(cells, 0.0), cells.vertices)


def test_camera_projects_like_ggui():
    pytest.importorskip("taichi")
    from taichi._lib import core as ti_core
    if not ti_core.GGUI_AVAILABLE:
        pytest.skip("this Taichi build has no GGUI")
    import taichi as ti
    cam = Camera.framing((-0.5, 0.0, -0.04), (0.5, 1.0, 0.04), aspect=16 / 9)
    tc = cam.apply(ti.ui.Camera())
    view, proj = np.array(tc.get_view_matrix()), np.array(tc.get_projection_matrix(16 / 9))
    pts = np.random.default_rng(0).uniform([-0.6, -0.1, -0.3], [0.6, 1.1, 0.3], (20, 3))
    clip = np.hstack([pts, np.ones((20, 1))]) @ view @ proj  # GGUI's matrices are row-major, row vectors
    ndc = clip[:, :2] / clip[:, 3:4]
    px = cam.project(pts, (1280, 720))
    np.testing.assert_allclose(px[:, 0] / 1280 * 2 - 1, ndc[:, 0], atol=1e-5)
    np.testing.assert_allclose(1 - px[:, 1] / 720 * 2, ndc[:, 1], atol=1e-5)
    # the default camera is the framing of the default wall
    np.testing.assert_allclose(Camera().position, cam.position, atol=2e-3)
    np.testing.assert_allclose(Camera().lookat, cam.lookat, atol=2e-3)


def test_null_viewer_draws_nothing():
    v = NullViewer()
    v.begin()
    v.draw(None)
    assert v.frame() is None
    v.close()


# --- Taichi: the cell mesh kernel and colours -------------------------------------------------
def test_update_moves_and_rotates_every_cell(wall_sim):
    sim, cells = wall_sim, wall_sim.model.cells
    st = sim.state
    mesh = CellMesh(cells)  # inflate_m = 0: the exact cells
    pos, quat = st.elem_pos.to_numpy(), st.elem_quat.to_numpy()
    rng = np.random.default_rng(3)
    some = np.array([0, 7, 42, cells.n_cells - 1])
    q = rng.normal(size=(len(some), 4))
    quat[some] = q / np.linalg.norm(q, axis=1, keepdims=True)
    quat[5] = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # 90 degrees about z
    pos[some] += rng.uniform(-0.2, 0.2, (len(some), 3))
    st.elem_quat.from_numpy(quat.astype(np_float()))
    st.elem_pos.from_numpy(pos.astype(np_float()))
    colours = rng.uniform(size=(cells.n_cells, 3)).astype(np.float32)
    mesh.update(st, colours)

    tri = cells.triangles
    owner = np.repeat(np.arange(cells.n_cells), np.diff(cells.vertex_offset))[tri[:, 0]]
    rot = quat_to_matrix(quat[owner])
    want = pos[owner][:, None, :] + np.einsum("tij,tkj->tki", rot, cells.vertices[tri])
    got = mesh.vertices.to_numpy().reshape(-1, 3, 3)
    np.testing.assert_allclose(got, want, atol=2e-6)
    normals = mesh.normals.to_numpy().reshape(-1, 3, 3)
    want_n = np.einsum("tij,tj->ti", rot, cell_triangle_normals(cells))
    np.testing.assert_allclose(normals, np.repeat(want_n[:, None, :], 3, axis=1), atol=1e-5)
    np.testing.assert_allclose(mesh.corner_colours.to_numpy().reshape(-1, 3, 3),
                               np.repeat(colours[owner][:, None, :], 3, axis=1))
    # element 5, turned 90 degrees about z: body x goes to world y
    v5, _ = cells.cell(5)
    t5 = np.flatnonzero(owner == 5)
    k = tri[t5[0], 0] - cells.vertex_offset[5]
    np.testing.assert_allclose(got[t5[0], 0], pos[5] + [-v5[k, 1], v5[k, 0], v5[k, 2]], atol=2e-6)
    sim.reset()


def test_a_face_between_bonded_cells_is_drawn_only_once_the_bond_breaks(wall_sim):
    """Each cell face knows the bond across it (its owner's centre mirrored in the face is the
    neighbour's); while that bond holds the face is inside the wall and collapses to a point."""
    sim, cells, md = wall_sim, wall_sim.model.cells, wall_sim.model
    faces = cell_face_bonds(md)
    tri = cells.triangles
    owner = np.repeat(np.arange(cells.n_cells), np.diff(cells.triangle_offset))
    bonded = faces >= 0
    assert bonded.mean() > 0.7  # most faces are between two cells of the wall
    assert np.all((md.bond_pairs[faces[bonded]] == owner[bonded, None]).any(axis=1))  # the owner is an end
    on_box = np.abs(cell_triangle_normals(cells)).max(axis=1) > 1.0 - 1e-9
    assert not bonded[on_box].any()  # the wall's outer faces have no bond across them
    mesh = CellMesh(cells, face_bonds=faces)
    st = sim.state
    mesh.update(st)
    corners = mesh.vertices.to_numpy().reshape(-1, 3, 3)
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    assert np.all(area[bonded] == 0.0) and np.all(area[~bonded] > 0.0)
    broken = faces[bonded][0]
    intact = st.bond_intact.to_numpy()
    intact[broken] = 0
    st.bond_intact.from_numpy(intact)
    mesh.update(st)
    corners = mesh.vertices.to_numpy().reshape(-1, 3, 3)
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    assert np.all(area[faces == broken] > 0.0)  # both cells' faces of the broken bond are back
    assert len(np.unique(owner[faces == broken])) == 2
    sim.reset()


def test_update_visible_packs_the_faces_the_eye_sees_in_triangle_order(wall_sim):
    """update_visible writes the triangles update writes, less the faces inside the wall and those
    turned away from the eye (convex cells: their own front faces hide them), one after another in
    triangle order, growing its buffer when they do not fit."""
    sim, cells, md = wall_sim, wall_sim.model.cells, wall_sim.model
    st = sim.state
    faces = cell_face_bonds(md)
    rng = np.random.default_rng(5)
    q = rng.normal(size=(cells.n_cells, 4))
    st.elem_quat.from_numpy((q / np.linalg.norm(q, axis=1, keepdims=True)).astype(np_float()))
    intact = st.bond_intact.to_numpy()
    intact[rng.random(len(intact)) < 0.5] = 0  # half the faces between cells exposed
    st.bond_intact.from_numpy(intact)
    eye = np.array([0.3, 0.9, 1.2])
    full = CellMesh(cells, face_bonds=faces)
    full.update(st)
    corners = full.vertices.to_numpy().reshape(-1, 3, 3)
    normals = full.normals.to_numpy()[::3]
    inside = (faces >= 0) & (intact[np.maximum(faces, 0)] != 0)
    seen = ~inside & (np.einsum("ij,ij->i", normals, eye - corners[:, 0]) > 0.0)
    assert 0.25 < seen.mean() < 0.6  # more than the buffer's first size: it must grow
    mesh = CellMesh(cells, face_bonds=faces)
    first_capacity = mesh.out.capacity
    count = mesh.update_visible(st, eye)
    assert count == 3 * seen.sum() and mesh.out.capacity >= count > first_capacity
    got = mesh.vertices.to_numpy()[:count].reshape(-1, 3, 3)
    np.testing.assert_allclose(got, corners[seen], atol=1e-6)
    np.testing.assert_allclose(mesh.normals.to_numpy()[:count:3], normals[seen], atol=1e-6)
    # from behind the wall other faces show (the top faces from both sides)
    behind = ~inside & (np.einsum("ij,ij->i", normals, [0.3, 0.9, -1.2] - corners[:, 0]) > 0.0)
    assert mesh.update_visible(st, [0.3, 0.9, -1.2]) == 3 * behind.sum()
    assert (behind & ~seen).sum() > 0.5 * behind.sum()
    sim.reset()


def test_window_image_to_rgb8_flips_rounds_and_drops_alpha(wall_sim):  # wall_sim: Taichi initialised
    from app.render.scene_draw import window_image_to_rgb8
    rng = np.random.default_rng(1)
    buf = rng.random((37, 21, 4)).astype(np.float32)  # GGUI's (W, H, 4), rows from the bottom
    buf[0, 0, 0], buf[1, 0, 0] = 1.0, 0.0
    out = np.empty((21, 37, 3), np.uint8)
    window_image_to_rgb8(buf, out)
    np.testing.assert_array_equal(out, (buf[:, ::-1, :3] * 255.0 + 0.5).astype(np.uint8).transpose(1, 0, 2))
    assert out[20, 0, 0] == 255 and out[20, 1, 0] == 0


@pytest.fixture(scope="module")
def row_sim(arch):
    """Five elements in a row, bonds 0-1, 1-2, 2-3 (element 4 has none)."""
    from sim.simulation import Simulation
    scene = Scene(elements=ElementsSpec(positions_m=[[0.04 * i, 0.5, 0.0] for i in range(5)]),
                  bonds=BondSpec(pairs=[[0, 1], [1, 2], [2, 3]]), floor=FloorSpec(enabled=False))
    return Simulation(build_model(scene), arch=arch, precision=precision_for(arch))


def test_colour_modes_for_a_hand_made_split(row_sim):
    sim = row_sim
    sim.state.bond_intact[1] = 0  # split {0, 1} | {2, 3}; {4} is alone
    frag = element_colours(sim, "fragment")
    assert frag.shape == (5, 3) and frag.dtype == np.float32
    # fragments by size, ties by first element: {0, 1} -> 0, {2, 3} -> 1, {4} -> 2
    np.testing.assert_array_equal(frag[0], FRAGMENT_MAIN)
    np.testing.assert_array_equal(frag[1], frag[0])
    np.testing.assert_array_equal(frag[2], fragment_palette([1])[0])
    np.testing.assert_array_equal(frag[3], frag[2])
    np.testing.assert_array_equal(frag[4], fragment_palette([2])[0])
    assert np.abs(frag[2] - frag[0]).max() > 0.1 and np.abs(frag[4] - frag[2]).max() > 0.1

    # the colours read the grouping (levels and strengths as numpy), not the Taichi fields
    from types import SimpleNamespace
    from sim.fracture.strengths import Grouping
    grouped = SimpleNamespace(model=sim.model, state=sim.state, fracture_settings=sim.fracture_settings,
                              grouping=Grouping("hierarchical", np.array([0, 1, 2]), np.array([1.0, 0.1, 0.01]),
                                                None, None))
    level = element_colours(grouped, "level")  # mean levels 0, 0.5, 1.5, 2 over the top level 2
    np.testing.assert_allclose(level[:4], ramp([0.0, 0.25, 0.75, 1.0]), atol=1e-6)
    np.testing.assert_array_equal(level[4], NO_BONDS)
    strength = element_colours(grouped, "strength")  # mean log10 p 0, -0.5, -1.5, -2 between pH = 1e-3 and p0 = 1
    np.testing.assert_allclose(strength[:4], ramp([0.0, 1 / 6, 0.5, 2 / 3]), atol=1e-6)
    np.testing.assert_array_equal(strength[4], NO_BONDS)

    stone = element_colours(sim, "material")
    np.testing.assert_array_equal(stone, element_colours(sim, "material"))  # a hash, not random
    assert np.all(np.abs(stone / STONE - 1) < 0.2) and len(np.unique(stone[:, 0])) == 5
    with pytest.raises(ValueError, match="colour mode"):
        element_colours(sim, "rainbow")
    with pytest.raises(ValueError, match="with_cells=True"):
        CellMesh(sim.model.cells)  # explicit elements have no cells
    sim.reset()


def test_pictures_and_the_renderer_share_the_fragment_palette():
    """One palette, Taichi-free: a fragment has the same colour in a Pillow picture as in a render."""
    import subprocess
    import sys
    from app.render.pictures import front_view
    ids = np.array([0, 0, 1, 2, 7])
    table = fragment_palette(ids)
    assert table.shape == (5, 3) and table.dtype == np.float32
    np.testing.assert_array_equal(table[0], FRAGMENT_MAIN)
    assert len({tuple(c) for c in table[2:].round(3)}) == 3 and fragment_palette([]).shape == (0, 3)
    np.testing.assert_array_equal(fragment_palette([7])[0], table[4])  # an id's colour is its own, whatever the others
    pos = np.array([[-0.4, 0.5, 0.0], [-0.2, 0.5, 0.0], [0.0, 0.5, 0.0], [0.2, 0.5, 0.0], [0.4, 0.5, 0.0]])
    view = ((-0.8, -0.1), (0.8, 1.5))
    img = np.asarray(front_view(pos, 0.05, ids, view=view, size=(160, 160)))  # 100 px per metre
    for (x, y, _), want in zip(pos, table):
        u, v = int(round((x + 0.8) * 100)), int(round(160 - (y + 0.1) * 100))
        np.testing.assert_allclose(img[v, u], want * 255 * 0.75, atol=2)  # z = 0 is drawn at 0.75 brightness
    code = "import sys, app.render.colours, app.render.pictures; sys.exit('taichi' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def test_map_colours_paint_the_hard_region():
    from sim.scene.brittleness import map_from_array
    dark_left = np.zeros((4, 8))  # image values: black (hard) on the left half
    dark_left[:, 4:] = 0.75       # the right half light grey: hardness 0.25, brittle
    bmap = map_from_array(dark_left)
    lo, hi = np.array([-0.5, 0.0, -0.04]), np.array([0.5, 1.0, 0.04])
    pts = np.array([[-0.3, 0.5, 0.0], [0.3, 0.5, 0.0], [0.3, 1.5, 0.0]])  # hard, brittle, off the face
    c = map_colours(bmap, pts, lo, hi, threshold=0.5)
    np.testing.assert_allclose(c[0], MAP_HARD, atol=1e-6)
    np.testing.assert_allclose(c[1], 0.85 * MAP_BRITTLE + 0.15 * MAP_HARD, atol=1e-6)
    np.testing.assert_allclose(c[2], MAP_BRITTLE, atol=1e-6)


def test_camera_from_the_scene(wall_model):
    import dataclasses
    auto = Camera.for_model(wall_model, aspect=16 / 9)
    framed = Camera.framing(wall_model.box_lo, wall_model.box_hi, aspect=16 / 9)
    assert auto == framed
    scene = dataclasses.replace(wall_model.scene)
    scene.camera = dataclasses.replace(scene.camera, framing="manual", position_m=(1.0, 2.0, 3.0),
                                       lookat_m=(0.0, 0.5, 0.0), fov_deg=30.0)
    manual = Camera.for_model(dataclasses.replace(wall_model, scene=scene))
    assert manual == Camera((1.0, 2.0, 3.0), (0.0, 0.5, 0.0), (0.0, 1.0, 0.0), 30.0)


# --- the offscreen render ---------------------------------------------------------------------
def _background_mask(img, background=BACKGROUND):
    bg = np.round(np.asarray(background) * 255).astype(int)
    return np.all(np.abs(img.astype(int) - bg) <= 2, axis=-1)


def _wall_rects(cam, lo, hi, size):
    """(inner rectangle of the projected front face, bounding box of the projected box) in pixels,
    each (x0, y0, x1, y1)."""
    front = cam.project([[x, y, hi[2]] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])], size)
    xl, xr = front[front[:, 0] < size[0] / 2, 0], front[front[:, 0] >= size[0] / 2, 0]
    yt, yb = front[front[:, 1] < size[1] / 2, 1], front[front[:, 1] >= size[1] / 2, 1]
    inner = (xl.max(), yt.max(), xr.min(), yb.min())
    allc = cam.project([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], size)
    return inner, (*allc.min(axis=0), *allc.max(axis=0))


def _check_wall_coverage(img, cam, lo, hi, margin=2):
    h, w = img.shape[:2]
    bgm = _background_mask(img)
    (ix0, iy0, ix1, iy1), (ox0, oy0, ox1, oy1) = _wall_rects(cam, lo, hi, (w, h))
    inner = bgm[int(np.ceil(iy0)) + margin:int(iy1) - margin, int(np.ceil(ix0)) + margin:int(ix1) - margin]
    assert inner.size > 0.1 * w * h, "the wall should fill a good part of the view"
    assert 1.0 - inner.mean() >= 0.995, f"only {1 - inner.mean():.3f} of the wall's front face is drawn"
    outside = np.ones_like(bgm)
    outside[max(int(oy0) - margin, 0):int(np.ceil(oy1)) + margin, max(int(ox0) - margin, 0):int(np.ceil(ox1)) + margin] = False
    assert bgm[outside].mean() >= 0.999, f"{1 - bgm[outside].mean():.4f} of the pixels outside the wall are drawn"


def test_offscreen_render_shows_the_wall_where_the_camera_puts_it(wall_sim):
    require_offscreen()
    sim, md = wall_sim, wall_sim.model
    size = (320, 180)
    viewer = OffscreenViewer(size=size, floor=False)
    try:
        img = viewer.render(sim)
        assert img.shape == (180, 320, 3) and img.dtype == np.uint8
        cam = viewer.camera
        _check_wall_coverage(img, cam, md.box_lo, md.box_hi)
        # wall pixels are lit stone, not flat: several distinct shades
        (ix0, iy0, ix1, iy1), _ = _wall_rects(cam, md.box_lo, md.box_hi, size)
        patch = img[int(iy0) + 2:int(iy1) - 2, int(ix0) + 2:int(ix1) - 2].reshape(-1, 3)
        assert len(np.unique(patch, axis=0)) > 50 and 60 < patch.mean() < 230

        # the next frame shows the moved state (no stale frame): shift the wall by 6 cm in x
        shift = np.array([0.06, 0.0, 0.0])
        sim.state.elem_pos.from_numpy((sim.state.elem_pos.to_numpy() + shift).astype(np_float()))
        img2 = viewer.render(sim)
        _check_wall_coverage(img2, cam, md.box_lo + shift, md.box_hi + shift)

        # the floor fills the bottom of the view; fragment colours of an intact wall: all grey
        viewer.close()
        viewer = OffscreenViewer(size=size, color_mode="fragment", camera=cam)
        img3 = viewer.render(sim)
        assert not _background_mask(img3)[-3:, :].any()
        assert _background_mask(img3).mean() < _background_mask(img2).mean()
    finally:
        viewer.close()
        sim.reset()


def test_every_frame_shows_the_wall(arch):
    """GGUI 1.7 on lavapipe dropped the wall from a window's second render (3 runs in 4 with this
    800-cell wall; not with 200 cells), and from every frame after a draw call first appeared (a
    ball): every frame must show it (see WARMUP_RENDERS in app/render/viewers.py)."""
    require_offscreen()
    if arch != "cpu":
        pytest.skip("one backend is enough")
    from sim.simulation import Simulation
    scene = Scene(wall=WallSpec(size_m=(1.0, 1.0, 0.08), elements=800, element_radius_m=0.0233, settle_s=0.0))
    sim = Simulation(build_model(scene, with_cells=True))
    viewer = OffscreenViewer(size=(320, 240), floor=False)
    try:
        for frame in range(4):
            if frame == 2:
                sim.fire([0.0, 0.5, 0.6], [0.0, 0.0, -1.0], radius_m=0.05)
            _check_wall_coverage(viewer.render(sim), viewer.camera, sim.model.box_lo, sim.model.box_hi)
    finally:
        viewer.close()


def test_offscreen_render_of_the_default_scene(arch):
    """The README's scene: its 2048 cells fill the wall's projected face and nothing is drawn
    outside it (floor off; no ball has been launched at t = 0)."""
    require_offscreen()
    if arch != "cpu":
        pytest.skip("one backend is enough")
    from sim import load_scene
    from sim.simulation import Simulation
    scene = load_scene(ROOT / "scenes" / "default.toml", ["wall.settle_s=0.0"])
    sim = Simulation(build_model(scene, with_cells=True))
    md = sim.model
    viewer = OffscreenViewer(size=(480, 270), floor=False)
    try:
        img = viewer.render(sim)
        assert img.std() > 10
        _check_wall_coverage(img, viewer.camera, md.box_lo, md.box_hi)
        assert md.n_elements == 2048 and viewer.cells.n_elements == 2048
    finally:
        viewer.close()
