"""Voronoi cell of every sphere centre, clipped to an axis-aligned box (build-time geometry).

Each element is drawn as its Voronoi cell clipped to the object box (docs/method.md §7; masses do
not come from the cells: the wall's mass is shared equally, sim/build/model.py). Cells come from
the mirror trick: reflecting every centre across the six box faces makes each original centre's
Voronoi cell bounded and equal to its clipped cell, so one scipy Voronoi call does all of them.
Centres on (or within round-off of) a face would coincide with their own mirror, so those few cells
are built instead by half-space intersection with their nearest neighbours.

numpy + scipy.spatial only; runs once when a scene is built.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError, Voronoi, cKDTree

# Lengths below are relative to the longest box side.
_SNAP_REL = 1e-9        # vertices this close to a face are put on it; centres this close are duplicates
_NEAR_FACE_REL = 1e-6   # centres this close to a face skip the mirror trick (mirror ~ coincident)
_OUTSIDE_REL = 1e-7     # a mirror-trick vertex further out than this means qhull went wrong
_VOLUME_RECHECK = 1e-9  # relative total-volume error that triggers the all-half-space rebuild
_VOLUME_FAIL = 1e-6     # ... and that is an error even after it
_FIRST_NEIGHBOURS = 32  # half-space path: neighbours tried first (a cell has ~15 faces)
_MIRROR_REACH_NN = 4.0  # only centres within this x the largest nearest-neighbour distance of a face are mirrored


@dataclass(frozen=True, eq=False)  # eq=False: element-wise array equality has no single truth value
class VoronoiCells:
    vertices: np.ndarray         # (V, 3) float64, relative to the owning element's centre (body frame)
    vertex_offset: np.ndarray    # (N+1,) int64, CSR: cell i owns vertices[vertex_offset[i]:vertex_offset[i+1]]
    triangles: np.ndarray        # (T, 3) int64, into the GLOBAL vertices; counter-clockwise seen from outside
    triangle_offset: np.ndarray  # (N+1,) int64, CSR over triangles per cell
    volumes: np.ndarray          # (N,) float64, cell volume, m^3

    @property
    def n_cells(self) -> int:
        return len(self.volumes)

    def cell(self, i) -> tuple[np.ndarray, np.ndarray]:
        """(local vertices (k, 3), local triangles (t, 3) indexing those local vertices) of cell i."""
        v0, v1 = self.vertex_offset[i], self.vertex_offset[i + 1]
        t0, t1 = self.triangle_offset[i], self.triangle_offset[i + 1]
        return self.vertices[v0:v1], self.triangles[t0:t1] - v0


def clipped_voronoi_cells(centres: np.ndarray, box_lo, box_hi) -> VoronoiCells:
    """Voronoi cell of each centre clipped to the box [box_lo, box_hi], as a convex triangle mesh.

    Centres must lie in the closed box (on a face is fine) and be pairwise distinct.
    Raises ValueError for bad shapes, non-finite values, an empty box, centres outside it,
    no centres, or coincident centres.
    """
    pts, lo, hi = _validate(centres, box_lo, box_hi)
    n = len(pts)
    scale = float((hi - lo).max())
    snap = _SNAP_REL * scale

    tree = cKDTree(pts)
    if n > 1:
        d_nn = tree.query(pts, k=2)[0][:, 1]
        if d_nn.min() <= snap:
            i = int(d_nn.argmin())
            raise ValueError(f"degenerate input: centre {i} {pts[i].tolist()} coincides with another "
                             f"centre (distance {d_nn[i]:.3g} m); Voronoi cells need distinct centres")
    else:
        d_nn = np.full(1, np.inf)

    cells = _mirror_cells(pts, lo, hi, scale, reach=_MIRROR_REACH_NN * float(d_nn.max()) if n > 1 else np.inf)
    for i in range(n):
        if cells[i] is None:
            cells[i] = _halfspace_cell(i, pts, tree, d_nn[i], lo, hi, scale)
    result = _assemble(cells)

    box_volume = float(np.prod(hi - lo))
    if abs(result.volumes.sum() - box_volume) > _VOLUME_RECHECK * box_volume:
        # cells overlap or leave gaps: qhull mis-handled a near-degenerate set, so redo every cell
        # with the independent (slower, per-cell exact) half-space construction
        cells = [_halfspace_cell(i, pts, tree, d_nn[i], lo, hi, scale) for i in range(n)]
        result = _assemble(cells)
        err = abs(result.volumes.sum() - box_volume) / box_volume
        if err > _VOLUME_FAIL:
            raise ValueError(f"degenerate input: clipped Voronoi cells do not tile the box "
                             f"(relative volume error {err:.3g})")
    return result


def _validate(centres, box_lo, box_hi):
    pts = np.asarray(centres, dtype=np.float64)
    lo = np.asarray(box_lo, dtype=np.float64)
    hi = np.asarray(box_hi, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError(f"box_lo and box_hi must be 3-vectors, got shapes {lo.shape} and {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(hi <= lo):
        raise ValueError(f"degenerate box {lo.tolist()}..{hi.tolist()}: need finite box_lo < box_hi on every axis")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"centres must have shape (N, 3), got {pts.shape}")
    if len(pts) < 1:
        raise ValueError("need at least 1 centre to build Voronoi cells, got 0")
    if not np.all(np.isfinite(pts)):
        raise ValueError("centres contain NaN or infinity")
    outside = np.any((pts < lo) | (pts > hi), axis=1)
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(f"{int(outside.sum())} centre(s) lie outside the box {lo.tolist()}..{hi.tolist()}, "
                         f"first is centre {i} at {pts[i].tolist()}")
    return pts, lo, hi


def _mirror_cells(pts, lo, hi, scale, reach=np.inf):
    """Cells by the mirror trick; None where a cell must be built by half-spaces instead.

    Inside the box a mirror is never nearer than its original, so a centre's clipped cell needs
    only its own mirror: centres further than `reach` from a face (whose cells cannot touch it) get
    none. A cell that did reach the face without its mirror is unbounded or pokes out of the box,
    which the checks below catch (its cell is then built by half-spaces)."""
    n = len(pts)
    gap_lo, gap_hi = pts - lo, hi - pts
    near = _NEAR_FACE_REL * scale
    mirrors = []
    for axis in range(3):
        for plane, gap in ((lo[axis], gap_lo[:, axis]), (hi[axis], gap_hi[:, axis])):
            # a centre (almost) on this face would (almost) coincide with its mirror and break qhull;
            # dropping that mirror leaves every other cell unchanged (the mirror never beats the
            # original inside the box) and only that centre's own cell needs the half-space path
            m = pts[(gap > near) & (gap < reach)].copy()
            m[:, axis] = 2.0 * plane - m[:, axis]
            mirrors.append(m)
    on_face = (np.minimum(gap_lo, gap_hi) <= near).any(axis=1)
    try:
        vor = Voronoi(np.vstack([pts, *mirrors]))
    except QhullError:  # too few or too flat input (e.g. one centre in a corner): all by half-spaces
        return [None] * n

    snap = _SNAP_REL * scale
    outside = _OUTSIDE_REL * scale
    cells = [None] * n
    for i in np.flatnonzero(~on_face):
        region = vor.regions[vor.point_region[i]]
        if len(region) < 4 or -1 in region:
            continue
        v = vor.vertices[region]
        if np.any(v < lo - outside) or np.any(v > hi + outside):
            continue
        cells[i] = _hull_cell(v, pts[i], lo, hi, snap)
    return cells


def _halfspace_cell(i, pts, tree, d_nn, lo, hi, scale):
    """Cell i as box ∩ bisector half-spaces of its nearest neighbours, in its body frame.

    Starts with a few neighbours and doubles until every centre left out is further than twice the
    cell's radius (the 'security radius': such a centre's bisector cannot touch the cell).
    """
    n = len(pts)
    p = pts[i]
    snap = _SNAP_REL * scale
    # interior point: step from p towards the box centre, far enough to clear the box faces when p is
    # on one, short enough (<= d_nn/4) to stay well inside every bisector
    to_centre = 0.5 * (lo + hi) - p
    dist = float(np.linalg.norm(to_centre))
    t = 0.5 if dist == 0.0 else min(0.5, 0.25 * d_nn / dist)
    interior = t * to_centre
    eye = np.eye(3)
    # rows [a, b] mean a.x + b <= 0 in body-frame coordinates x
    box_hs = np.vstack([np.hstack([eye, -(hi - p)[:, None]]), np.hstack([-eye, -(p - lo)[:, None]])])
    k = min(n - 1, _FIRST_NEIGHBOURS)
    while True:
        if k > 0:
            dists, idx = tree.query(p, k=k + 1)
            keep = idx != i
            dists, a = dists[keep][:k], pts[idx[keep][:k]] - p
            hs = np.vstack([box_hs, np.hstack([a, -0.5 * np.einsum("ij,ij->i", a, a)[:, None]])])
        else:
            dists, hs = np.zeros(0), box_hs
        try:
            v = HalfspaceIntersection(hs, interior).intersections
        except QhullError as exc:
            raise ValueError(f"degenerate input: cannot build the cell of centre {i} at {p.tolist()}") from exc
        radius = float(np.sqrt(np.einsum("ij,ij->i", v, v).max()))
        if k >= n - 1 or dists[-1] > 2.0 * radius + snap:
            break
        k = min(n - 1, 2 * k)
    cell = _hull_cell(v + p, p, lo, hi, snap)
    if cell is None:
        raise ValueError(f"degenerate input: the cell of centre {i} at {p.tolist()} has no volume")
    return cell


def _hull_cell(v, centre, lo, hi, snap):
    """(body-frame vertices, triangles, volume) of the hull of absolute points v; None if unusable."""
    # put round-off strays exactly on the box faces so neighbouring cells share exact planes
    v = np.where(v < lo + snap, lo, np.where(v > hi - snap, hi, v)) - centre
    try:
        hull = ConvexHull(v)
    except QhullError:
        return None
    # the centre must be inside (or, for centres on a face, on) its own cell
    if hull.volume <= 0.0 or hull.equations[:, 3].max() > snap:
        return None
    used = hull.vertices
    remap = np.empty(len(v), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[hull.simplices], float(hull.volume)


def _assemble(cells) -> VoronoiCells:
    n = len(cells)
    nv = np.array([len(c[0]) for c in cells], dtype=np.int64)
    nt = np.array([len(c[1]) for c in cells], dtype=np.int64)
    vertex_offset = np.zeros(n + 1, dtype=np.int64)
    triangle_offset = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(nv, out=vertex_offset[1:])
    np.cumsum(nt, out=triangle_offset[1:])
    vertices = np.concatenate([c[0] for c in cells]).astype(np.float64, copy=False)
    triangles = np.concatenate([c[1] for c in cells]) + np.repeat(vertex_offset[:-1], nt)[:, None]
    volumes = np.array([c[2] for c in cells], dtype=np.float64)

    # qhull's simplices have arbitrary winding: flip those whose normal points at the cell's inside
    # (the vertex mean is strictly inside a convex cell)
    centroid = np.add.reduceat(vertices, vertex_offset[:-1], axis=0) / nv[:, None]
    a, b, c = (vertices[triangles[:, j]] for j in range(3))
    normal = np.cross(b - a, c - a)
    inward = np.einsum("ij,ij->i", normal, (a + b + c) / 3.0 - np.repeat(centroid, nt, axis=0)) < 0.0
    triangles[inward] = triangles[inward][:, [0, 2, 1]]
    return VoronoiCells(vertices, vertex_offset, triangles, triangle_offset, volumes)
