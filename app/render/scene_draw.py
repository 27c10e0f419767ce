"""Rendering data: element cells as one world-space triangle buffer, and the camera.

`CellMesh` uploads the build-time Voronoi cells (`model.cells`, body-frame vertices relative to each
element centre) once, and its `update` kernel writes every frame one flat-shaded vertex buffer:
three corners per cell triangle, moved and rotated with the owning element, with the triangle's
normal and the element's colour at each corner. Corners are not shared between triangles, so the
cells look faceted (shared vertices would average the normals across a cell's edges) and the buffer
is drawn without an index buffer. A face between two cells whose bond still holds is inside the
wall and is written as a point (nothing to rasterise): 90 % of the paper's wall's triangles while
it stands, which halved the render on software Vulkan.

The element colours (`element_colours(sim, mode)` for the modes in `COLOR_MODES`) are numpy and live
in `app.render.colours`; `Camera` is a plain description of a perspective view (vertical field of
view, as GGUI uses) that can also project points to pixels.

Everything here that makes Taichi fields needs Taichi initialised first (a `Simulation` does it).
Drawing them is `app/render/viewers.py`.
"""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from sim.step.quat import quat_rotate
from sim.step.state import np_float

# COLOR_MODES and element_colours are re-exported: scene_draw was where callers found them
from app.render.colours import COLOR_MODES, DEBRIS_SHADE, element_colours, material_colours  # noqa: F401
from app.render.shapes import CHIP_TRIANGLES, CHIP_VERTICES, chip_size



# --- camera -----------------------------------------------------------------------------------
@dataclass
class Camera:
    """A perspective camera. fov_deg is the vertical field of view (GGUI's convention).

    The defaults look at the default 1 m x 1 m wall from the +z side, slightly above, with the whole
    wall and some floor in view at a 16:9 aspect (`Camera.framing` computes such a view for any box).
    """
    position: tuple = (0.0, 1.125, 1.405)
    lookat: tuple = (0.0, 0.47, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    fov_deg: float = 45.0

    @classmethod
    def framing(cls, box_lo, box_hi, aspect: float = 16 / 9, fov_deg: float = 45.0, elevation_deg: float = 25.0,
                margin: float = 1.25) -> "Camera":
        """Look at the box from +z and `elevation_deg` above (for the default wall: just above its
        top, so the top face shows), close enough that the box fills the view with `margin` to
        spare (the floor in front shows below it)."""
        lo, hi = np.asarray(box_lo, dtype=np.float64), np.asarray(box_hi, dtype=np.float64)
        centre, size = 0.5 * (lo + hi), hi - lo
        half = margin * max(0.5 * size[1], 0.5 * size[0] / aspect)
        dist = half / math.tan(math.radians(fov_deg) / 2) + 0.5 * size[2]
        e = math.radians(elevation_deg)
        lookat = centre - np.array([0.0, 0.03 * size[1], 0.0])
        position = lookat + dist * np.array([0.0, math.sin(e), math.cos(e)])
        return cls(tuple(position.tolist()), tuple(lookat.tolist()), (0.0, 1.0, 0.0), fov_deg)

    @classmethod
    def for_model(cls, model, aspect: float = 16 / 9) -> "Camera":
        """The scene's `[camera]`: manual as given, or auto framing of the wall box (of the
        elements' bounding box for scenes without a wall)."""
        spec = model.scene.camera
        if spec.framing == "manual":
            return cls(tuple(spec.position_m), tuple(spec.lookat_m), tuple(spec.up), spec.fov_deg)
        if model.box_lo is not None:
            lo, hi = model.box_lo, model.box_hi
        else:
            lo = model.elem_pos0.min(axis=0) - model.elem_radius
            hi = model.elem_pos0.max(axis=0) + model.elem_radius
        return cls.framing(lo, hi, aspect=aspect, fov_deg=spec.fov_deg, elevation_deg=spec.elevation_deg,
                           margin=spec.margin)

    def basis(self):
        """(right, up, forward) unit vectors of the view."""
        pos, at = np.asarray(self.position, float), np.asarray(self.lookat, float)
        f = at - pos
        f /= np.linalg.norm(f)
        r = np.cross(f, np.asarray(self.up, float))
        r /= np.linalg.norm(r)
        return r, np.cross(r, f), f

    def project(self, points, size) -> np.ndarray:
        """Pixel coordinates (x right, y down from the top-left corner, (N, 2)) of world points seen
        in an image of size (W, H). Points behind the camera give NaN."""
        w, h = size
        r, u, f = self.basis()
        d = np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(self.position, float)
        x, y, z = d @ r, d @ u, d @ f
        t = math.tan(math.radians(self.fov_deg) / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            nx = np.where(z > 0, x / (z * t * (w / h)), np.nan)
            ny = np.where(z > 0, y / (z * t), np.nan)
        return np.stack([(nx + 1) * 0.5 * w, (1 - ny) * 0.5 * h], axis=1)

    def apply(self, ti_camera):
        """Set a `ti.ui.Camera` to this view."""
        ti_camera.position(*map(float, self.position))
        ti_camera.lookat(*map(float, self.lookat))
        ti_camera.up(*map(float, self.up))
        ti_camera.fov(float(self.fov_deg))
        return ti_camera


# --- the cell mesh ----------------------------------------------------------------------------
def cell_triangle_normals(cells) -> np.ndarray:
    """Unit outward normal of every cell triangle in the body frame, (T, 3) float64."""
    v, t = cells.vertices, cells.triangles
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


@ti.data_oriented
class Corners:
    """A flat-shaded triangle buffer for GGUI: `capacity` corners (`vertices`), each with its
    triangle's normal (`normals`) and colour (`corner_colours`), f32. GGUI copies a mesh's whole
    buffer twice every frame, drawn or not, so the meshes size theirs to what they draw and make a
    bigger one (`grown_to`) when a frame needs more; a new object, because kernels that write one
    are compiled for its fields."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self.vertices = ti.Vector.field(3, ti.f32, self.capacity)
        self.normals = ti.Vector.field(3, ti.f32, self.capacity)
        self.corner_colours = ti.Vector.field(3, ti.f32, self.capacity)

    def grown_to(self, corners: int, most: int) -> "Corners":
        """This buffer when it holds `corners`, else one with room for 1.25 x as many (at most `most`)."""
        if corners <= self.capacity:
            return self
        return Corners(min(int(most), max(int(1.25 * corners), 2 * self.capacity)))


@ti.data_oriented
class CellMesh:
    """The Voronoi cells of all elements as one flat-shaded triangle buffer.

    Static fields (from `model.cells`, uploaded once): `body_vertices` (V, 3) relative to the owning
    element's centre, `vertex_owner` (V,) element index, `triangles` (T, 3) indices into the global
    vertices (counter-clockwise seen from outside), `body_normals` (T, 3), `colours` (N, 3).
    Per-frame output of `update` (f32, 3 corners per triangle, corner 3 t + k is `triangles[t][k]`):
    `vertices`, `normals`, `corner_colours`, all (3 T, 3), ready for `scene.mesh(vertices,
    normals=normals, per_vertex_color=corner_colours)` with no index buffer.

    inflate_m pushes every face plane of every cell this far outwards (`inflated_vertices`).
    Neighbouring cells own separate copies of their shared vertices, which after moving (settling,
    f32 round-off) no longer coincide exactly, and the rasteriser then leaves single-pixel pinholes
    where three cells meet. Overlapping the cells by a fraction of a millimetre closes those holes,
    but a cell's side face still meets its neighbour's front face in the wall's front plane, where
    the depth test picks either by round-off: so the triangles lying on the wall box's faces
    (axis-aligned normals; `lift` > 0) are also lifted inflate_m off their cell along their
    normal, a skin just in front of the side faces. The viewer uses 0.2 mm (an eighth of a pixel
    for the default wall at 1280 x 720); 0 draws the exact cells.
    """

    def __init__(self, cells, inflate_m: float = 0.0, face_bonds=None):
        if cells is None:
            raise ValueError("the model has no Voronoi cells: build it with with_cells=True "
                             "(Simulation.from_scene(scene, with_cells=True)); only wall scenes have cells")
        n, nv, nt = cells.n_cells, len(cells.vertices), len(cells.triangles)
        self.n_elements, self.n_vertices, self.n_triangles = n, nv, nt
        owner = np.repeat(np.arange(n, dtype=np.int32), np.diff(cells.vertex_offset))
        self.body_vertices = ti.Vector.field(3, ti.f32, nv)
        self.vertex_owner = ti.field(ti.i32, nv)
        self.triangles = ti.Vector.field(3, ti.i32, nt)
        self.body_normals = ti.Vector.field(3, ti.f32, nt)
        self.colours = ti.Vector.field(3, ti.f32, n)
        # update() writes every triangle; update_visible() a buffer grown to what it draws, from
        # a quarter of them (the broken paper wall shows 16 % of its triangles)
        self.out = Corners(max(3, 3 * (nt // 4)))
        normals = cell_triangle_normals(cells)
        on_box = np.abs(normals).max(axis=1) > 1.0 - 1e-9  # faces on the wall box's faces
        self.lift = ti.field(ti.f32, nt)
        self.body_vertices.from_numpy(inflated_vertices(cells, inflate_m).astype(np.float32))
        self.vertex_owner.from_numpy(owner)
        self.triangles.from_numpy(cells.triangles.astype(np.int32))
        self.body_normals.from_numpy(normals.astype(np.float32))
        self.lift.from_numpy(np.where(on_box, inflate_m, 0.0).astype(np.float32))
        # the bond across each triangle's face (-1: none, or a face on the wall box): while it holds,
        # the two cells are joined there and the face is inside the wall, so it is not drawn
        self.face_bond = ti.field(ti.i32, nt)
        self.face_bond.from_numpy(np.full(nt, -1, np.int32) if face_bonds is None else face_bonds.astype(np.int32))
        self.triangle_offset = ti.field(ti.i32, n + 1)   # CSR: cell e owns triangles [offset[e], offset[e+1])
        self.triangle_offset.from_numpy(cells.triangle_offset.astype(np.int32))
        self.visible = ti.field(ti.i32, nt)        # update_visible: whether triangle t is drawn
        self.packed_at = ti.field(ti.i32, nt)      # ... and its place in the packed buffer
        self.mean_triangles = nt / max(n, 1)
        self.set_colours(material_colours(n))

    def set_colours(self, colours):
        c = np.asarray(colours, dtype=np.float32)
        if c.shape != (self.n_elements, 3):
            raise ValueError(f"colours must have shape ({self.n_elements}, 3), got {c.shape}")
        self.colours.from_numpy(np.ascontiguousarray(c))

    # the buffer scene.mesh draws (update: triangle t at corners 3 t .. 3 t + 2)
    vertices = property(lambda self: self.out.vertices)
    normals = property(lambda self: self.out.normals)
    corner_colours = property(lambda self: self.out.corner_colours)

    def update(self, state, colours=None):
        """Write the world-space corners, normals and colours from `state.elem_pos` and
        `state.elem_quat` (any float precision); `colours` (N, 3) replaces the element colours.
        Triangle t's corners are 3 t .. 3 t + 2; a face inside the wall is a point."""
        if colours is not None:
            self.set_colours(colours)
        self.out = self.out.grown_to(3 * self.n_triangles, 3 * self.n_triangles)
        self._update(state.elem_pos, state.elem_quat, state.bond_intact, self.out)

    def update_visible(self, state, eye, colours=None) -> int:
        """Write only the triangles seen from the point `eye` (m), packed from corner 0 in triangle
        order; returns how many corners to draw (`scene.mesh(..., vertex_count=...)`).

        A face inside the wall is left out, and so is a face turned away from the eye: each cell
        is convex, so its back faces lie behind its own front faces. Software Vulkan shades every
        vertex it is given on one thread and GGUI copies the whole buffer every frame, so the
        broken paper wall's 16 % of triangles that can show are all that is written
        (docs/performance.md). With nothing to show, one degenerate triangle is written."""
        if colours is not None:
            self.set_colours(colours)
        eye = ti.Vector([float(c) for c in eye], ti.f32)
        while True:
            corners = 3 * self._update_visible(state.elem_pos, state.elem_quat, state.bond_intact, eye, self.out)
            grown = self.out.grown_to(corners, 3 * self.n_triangles)
            if grown is self.out:
                return max(3, corners)
            self.out = grown

    @ti.func
    def _corners(self, t, first, pos: ti.template(), quat: ti.template(), hidden, out: ti.template()):
        """Triangle t's corners, normal and colour at first .. first + 2 (a point when hidden)."""
        tri = self.triangles[t]
        e = self.vertex_owner[tri[0]]
        q = quat[e]
        p = pos[e]
        nrm = ti.cast(quat_rotate(q, self.body_normals[t]), ti.f32)
        col = self.colours[e]
        lift = nrm * self.lift[t]
        for k in ti.static(range(3)):
            corner = ti.cast(p, ti.f32)
            if not hidden:
                corner = ti.cast(p + quat_rotate(q, self.body_vertices[tri[k]]), ti.f32) + lift
            out.vertices[first + k] = corner
            out.normals[first + k] = nrm
            out.corner_colours[first + k] = col

    @ti.func
    def _inside(self, t, bond_intact: ti.template()):
        m = self.face_bond[t]
        return m >= 0 and bond_intact[m] != 0  # a face between two still-bonded cells

    @ti.kernel
    def _update(self, pos: ti.template(), quat: ti.template(), bond_intact: ti.template(), out: ti.template()):
        for t in self.triangles:
            self._corners(t, 3 * t, pos, quat, self._inside(t, bond_intact), out)

    @ti.kernel
    def _update_visible(self, pos: ti.template(), quat: ti.template(), bond_intact: ti.template(),
                        eye: ti.types.vector(3, ti.f32), out: ti.template()) -> ti.i32:
        for t in self.triangles:
            seen = 0
            if not self._inside(t, bond_intact):
                tri = self.triangles[t]
                e = self.vertex_owner[tri[0]]
                q = quat[e]
                nrm = quat_rotate(q, self.body_normals[t])
                corner = pos[e] + quat_rotate(q, self.body_vertices[tri[0]])
                # front-facing: the eye on the outer side of the face's plane
                seen = ti.cast(nrm.dot(eye - ti.cast(corner, ti.f32)) > 0.0, ti.i32)
            self.visible[t] = seen
        total = 0
        ti.loop_config(serialize=True)  # a prefix sum, so the packed order is the triangles' order
        for t in range(self.n_triangles):
            self.packed_at[t] = total
            total += self.visible[t]
        for t in self.triangles:  # what fits; the caller grows the buffer and calls again
            if self.visible[t] != 0 and 3 * self.packed_at[t] + 3 <= ti.static(out.capacity):
                self._corners(t, 3 * self.packed_at[t], pos, quat, False, out)
        if total == 0:
            self._corners(0, 0, pos, quat, True, out)
        return total


@ti.kernel
def window_image_to_rgb8(buf: ti.types.ndarray(dtype=ti.f32, ndim=3), out: ti.types.ndarray(dtype=ti.u8, ndim=3)):
    """GGUI's read-back image, (W, H, 4) floats in [0, 1] with rows from the bottom, into an
    (H, W, 3) uint8 image with rows from the top: one pass on all cores (numpy's strided
    flip, scale, cast and transpose took 17-26 ms a 1280 x 720 frame)."""
    w, h = buf.shape[0], buf.shape[1]
    for bx, by in ti.ndrange((w + 15) // 16, (h + 15) // 16):  # 16 x 16 tiles: both sides stay in cache
        for i, j in ti.ndrange(16, 16):
            x, y = bx * 16 + i, by * 16 + j
            if x < w and y < h:
                for c in ti.static(range(3)):
                    out[y, x, c] = ti.cast(ti.min(ti.max(buf[x, h - 1 - y, c], 0.0), 1.0) * 255.0 + 0.5, ti.u8)


def cell_face_bonds(model) -> np.ndarray:
    """The bond across each cell triangle's face, (T,) int (-1: none). A Voronoi face is the
    bisector of two centres, so the centre mirrored in a face's plane is the neighbour's; a face
    whose mirror is no element's centre lies on the wall box."""
    from scipy.spatial import cKDTree
    cells, pos = model.cells, model.elem_pos0
    n, nt = cells.n_cells, len(cells.triangles)
    owner = np.repeat(np.arange(n), np.diff(cells.triangle_offset))
    normals = cell_triangle_normals(cells)
    tri = cells.triangles
    centroid = cells.vertices[tri].mean(axis=1)                      # body frame: relative to the owner
    mirror = pos[owner] + 2.0 * np.einsum("ij,ij->i", centroid, normals)[:, None] * normals
    dist, other = cKDTree(pos).query(mirror)
    found = (dist < 0.05 * model.elem_radius) & (other != owner)
    out = np.full(nt, -1, np.int64)
    if model.n_bonds:
        a, b = np.minimum(owner, other), np.maximum(owner, other)
        pairs = np.sort(model.bond_pairs, axis=1)
        keys = pairs[:, 0].astype(np.int64) * n + pairs[:, 1]
        order = np.argsort(keys)
        want = a.astype(np.int64) * n + b
        at = np.clip(np.searchsorted(keys[order], want), 0, len(keys) - 1)
        hit = found & (keys[order][at] == want)
        out[hit] = order[at[hit]]
    return out


def inflated_vertices(cells, inflate_m: float) -> np.ndarray:
    """Body-frame cell vertices with every face plane pushed `inflate_m` outwards (0: unchanged).

    Each vertex moves by the d with n . d = inflate_m for the planes of the triangles around it
    (least squares, exact at the usual vertex of three planes, the box faces weighted most; the
    part off the box faces capped at 4 x inflate_m near slivers). Faces on a box face therefore
    stay coplanar across cells (no visible steps), and neighbouring cells overlap by
    2 x inflate_m inside the wall."""
    v = np.asarray(cells.vertices, dtype=np.float64)
    if inflate_m == 0.0:
        return v
    n = cell_triangle_normals(cells)
    corner_v = cells.triangles.reshape(-1)
    corner_n = np.repeat(n, 3, axis=0)
    # axis-aligned planes (the box faces) weigh most, so vertices where more than three planes
    # meet still keep the wall's outer faces flat
    w = np.where(np.abs(corner_n).max(axis=1) > 1.0 - 1e-9, 1e3, 1.0)
    m = np.zeros((len(v), 3, 3))
    b = np.zeros((len(v), 3))
    np.add.at(m, corner_v, w[:, None, None] * corner_n[:, :, None] * corner_n[:, None, :])
    np.add.at(b, corner_v, (w * inflate_m)[:, None] * corner_n)
    d = np.linalg.solve(m + 1e-9 * np.eye(3), b[:, :, None])[:, :, 0]
    # the exact move off the box faces a vertex lies on (axis directions), and the rest, capped
    axis_n = np.where(np.abs(corner_n) > 1.0 - 1e-9, corner_n, 0.0)
    on_box = np.zeros((len(v), 3))
    np.add.at(on_box, corner_v, axis_n)
    d_box = inflate_m * np.sign(np.round(on_box, 6))
    rest = d - d_box
    length = np.linalg.norm(rest, axis=1, keepdims=True)
    return v + d_box + rest * np.minimum(1.0, 4.0 * inflate_m / np.maximum(length, 1e-300))


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in (w, x, y, z) order."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


@ti.data_oriented
class DebrisMesh:
    """Fine debris (`sim.step.debris.Debris`) as one flat-shaded triangle buffer: each piece is a
    chip (`CHIP_VERTICES`, an irregular octahedron) the size of its element scaled by the piece's
    size, moved and turned with it, in the element's colour darkened by `DEBRIS_SHADE` (fresh
    fracture surfaces).

    `update(eye)` packs the chips' triangles that face the point `eye` one after another (a
    serial prefix sum over the slots' triangles: a chip is convex, so the others are hidden);
    `vertex_count` is how many corners of `vertices`, `normals`, `corner_colours` to draw.
    """

    def __init__(self, cells: CellMesh, debris):
        self.cells, self.debris = cells, debris
        n_tri = len(CHIP_TRIANGLES)
        self.chip_triangles = n_tri
        self.capacity = max(1, debris.cap * n_tri)  # triangles
        size = chip_size(cells.body_vertices.to_numpy())
        v = CHIP_VERTICES[CHIP_TRIANGLES] * size                       # (8, 3 corners, 3), m
        normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        self.chip_corners = ti.Vector.field(3, float, 3 * n_tri)
        self.chip_normals = ti.Vector.field(3, float, n_tri)
        self.chip_corners.from_numpy(v.reshape(-1, 3).astype(np_float()))
        self.chip_normals.from_numpy(normals.astype(np_float()))
        self.visible = ti.field(ti.i32, self.capacity)    # whether slot d's triangle t (d * n_tri + t) is drawn
        self.packed_at = ti.field(ti.i32, self.capacity)  # ... and its place in the packed buffer
        self.out = Corners(3 * min(self.capacity, 1024 * n_tri))
        self.total = 0

    vertices = property(lambda self: self.out.vertices)
    normals = property(lambda self: self.out.normals)
    corner_colours = property(lambda self: self.out.corner_colours)

    @property
    def vertex_count(self) -> int:
        return 3 * self.total

    def update(self, eye):
        d = self.debris
        eye = ti.Vector([float(c) for c in eye], ti.f32)
        while True:
            self.total = self._update(d.pos, d.quat, d.scale, d.owner, d.alive, eye, self.out)
            grown = self.out.grown_to(3 * self.total, 3 * self.capacity)
            if grown is self.out:
                return
            self.out = grown

    @ti.kernel
    def _update(self, pos: ti.template(), quat: ti.template(), scale: ti.template(), owner: ti.template(),
                alive: ti.template(), eye: ti.types.vector(3, ti.f32), out: ti.template()) -> ti.i32:
        c = self.cells
        n_tri = ti.static(self.chip_triangles)
        for d, t in ti.ndrange(self.debris.cap, n_tri):
            seen = 0
            if alive[d]:
                q = quat[d]
                nrm = quat_rotate(q, self.chip_normals[t])
                corner = pos[d] + quat_rotate(q, scale[d] * self.chip_corners[3 * t])
                seen = ti.cast(nrm.dot(eye - ti.cast(corner, ti.f32)) > 0.0, ti.i32)
            self.visible[d * n_tri + t] = seen
        total = 0
        ti.loop_config(serialize=True)
        for i in range(self.capacity):
            self.packed_at[i] = total
            total += self.visible[i]
        for d, t in ti.ndrange(self.debris.cap, n_tri):
            i = d * n_tri + t
            first = 3 * self.packed_at[i]
            if self.visible[i] != 0 and first + 3 <= ti.static(out.capacity):
                q, p, k_scale = quat[d], pos[d], scale[d]
                nrm = ti.cast(quat_rotate(q, self.chip_normals[t]), ti.f32)
                col = c.colours[owner[d]] * DEBRIS_SHADE
                for k in ti.static(range(3)):
                    out.vertices[first + k] = ti.cast(p + quat_rotate(q, k_scale * self.chip_corners[3 * t + k]), ti.f32)
                    out.normals[first + k] = nrm
                    out.corner_colours[first + k] = col
        return total
