"""Small Taichi-free meshes the renderer and the exporters share: the debris chip and a sphere."""
from __future__ import annotations

import numpy as np

# a fine debris piece is drawn as this chip: an irregular octahedron (body frame, scaled so its
# corners lie as far out as a cell's on average), 8 triangles. A copy of the piece's own cell
# (~38 triangles) doubled the vertices handed to GGUI once ~2000 pieces flew (48 ms a frame).
CHIP_VERTICES = np.array([[0.62, 0.05, 0.0], [-0.48, -0.08, 0.06], [0.05, 0.55, -0.04], [-0.06, -0.5, 0.03],
                          [0.0, 0.06, 0.45], [0.04, -0.03, -0.58]])
CHIP_TRIANGLES = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])


def chip_size(cell_vertices) -> float:
    """The factor that makes CHIP_VERTICES reach as far as the cells' vertices do on average, m
    (a piece of debris scale s is the chip times this times s)."""
    reach = float(np.linalg.norm(np.asarray(cell_vertices, dtype=np.float64), axis=1).mean())
    return reach / float(np.linalg.norm(CHIP_VERTICES, axis=1).mean())


def icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) on the unit sphere, triangles (T, 3) counter-clockwise seen from outside):
    an icosahedron with each triangle split in four `subdivisions` times (2: 320 triangles)."""
    t = (1.0 + 5.0 ** 0.5) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6),
         (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
         (8, 6, 7), (9, 8, 1)]
    verts = [np.array(p, dtype=np.float64) / np.linalg.norm(p) for p in v]
    faces = list(f)
    for _ in range(subdivisions):
        midpoint, split = {}, []

        def middle(a, b):
            key = (min(a, b), max(a, b))
            if key not in midpoint:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                midpoint[key] = len(verts) - 1
            return midpoint[key]
        for a, b, c in faces:
            ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
            split += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = split
    return np.array(verts), np.array(faces, dtype=np.int64)
