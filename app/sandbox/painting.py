"""Painting brittleness maps onto the wall: picking rays, wall hits and a paintable map canvas.

Pure numpy (and Pillow for saving), so the interactive app can test its painting without Taichi
or a window. Conventions follow `sim.scene.brittleness`: hardness 1 = hard = black, row 0 = the image
top, and face coordinates u (left -> right) and v (bottom -> top) of the wall's front face, the
plane z = box_hi[2] facing +z.

Brush radii are fractions of the wall WIDTH in both directions, so a dab is a circle in metres on
any wall: on a canvas of wall aspect a = width_m / height_m a radius r spans r in u and r * a in v.
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np
from PIL import Image

from sim.scene.brittleness import BrittlenessMap


# --- picking ----------------------------------------------------------------------------------
def camera_ray(camera, pixel, size) -> tuple[np.ndarray, np.ndarray]:
    """(origin (3,), unit direction (3,)) of the ray through pixel (x right, y down from the
    top-left) of an image of size (W, H): the inverse of `Camera.project`."""
    (px, py), (w, h) = pixel, size
    right, up, forward = camera.basis()
    t = math.tan(math.radians(camera.fov_deg) / 2)
    nx, ny = 2.0 * px / w - 1.0, 1.0 - 2.0 * py / h
    direction = forward + (nx * t * (w / h)) * right + (ny * t) * up
    return np.asarray(camera.position, dtype=np.float64).copy(), direction / np.linalg.norm(direction)


@dataclass(frozen=True, eq=False)
class WallHit:
    point: np.ndarray   # (3,) world point on the front face, m
    u: float            # face coordinates, as sim.scene.brittleness.wall_face_uv
    v: float


def wall_hit(camera, pixel, size, box_lo, box_hi) -> WallHit | None:
    """Where the ray through `pixel` meets the wall's front face (z = box_hi[2], within the box's
    x/y extent, edges included), or None: off the face, face behind the camera, or a camera on the
    -z side of the face (the face is only paintable from the front)."""
    lo, hi = np.asarray(box_lo, dtype=np.float64), np.asarray(box_hi, dtype=np.float64)
    origin, direction = camera_ray(camera, pixel, size)
    if not (origin[2] > hi[2] and direction[2] < 0.0):   # from the front, heading into the face
        return None
    point = origin + ((hi[2] - origin[2]) / direction[2]) * direction
    point[2] = hi[2]   # exactly on the plane, whatever the rounding
    u = (point[0] - lo[0]) / (hi[0] - lo[0])
    v = (point[1] - lo[1]) / (hi[1] - lo[1])
    if not (0.0 <= u <= 1.0 and 0.0 <= v <= 1.0):
        return None
    return WallHit(point=point, u=float(u), v=float(v))


# --- the brush --------------------------------------------------------------------------------
def brush_alpha(distance, softness: float = 0.5) -> np.ndarray:
    """Brush opacity at `distance` from the dab centre in units of its radius: 1 inside
    1 - softness, then a smoothstep down to 0 at 1, 0 beyond. Softness 0 is a hard-edged disc."""
    d = np.asarray(distance, dtype=np.float64)
    inner = 1.0 - float(np.clip(softness, 0.0, 1.0))
    if inner >= 1.0:
        return (d < 1.0).astype(np.float64)
    t = np.clip((d - inner) / (1.0 - inner), 0.0, 1.0)
    return 1.0 - t * t * (3.0 - 2.0 * t)


class MapCanvas:
    """A paintable brittleness map: `hardness` (H, W) float32 in [0, 1], row 0 = top.

    Every edit that changes a pixel sets `changed` (the app clears it after regrouping on stroke
    release) and increments `version` (which autosave and texture uploads compare against).
    `aspect` = wall width / wall height in metres; by default the pixels are taken as square.
    """

    def __init__(self, width_px: int, height_px: int, aspect: float | None = None):
        if int(width_px) < 1 or int(height_px) < 1:
            raise ValueError(f"canvas size must be at least 1 x 1 pixels, got {width_px} x {height_px}")
        self.hardness = np.zeros((int(height_px), int(width_px)), dtype=np.float32)   # all brittle
        self.aspect = float(aspect) if aspect is not None else int(width_px) / int(height_px)
        if not (self.aspect > 0.0 and math.isfinite(self.aspect)):
            raise ValueError(f"wall aspect (width / height) must be positive, got {aspect}")
        self.changed = False
        self.version = 0
        self._saved = None   # (path, version) autosave last wrote

    @classmethod
    def from_map(cls, bmap: BrittlenessMap, aspect: float | None = None) -> "MapCanvas":
        """A canvas starting as a copy of a map's hardness (the map itself is never changed)."""
        rows, cols = bmap.hardness.shape
        canvas = cls(cols, rows, aspect)
        canvas.hardness[...] = bmap.hardness
        return canvas

    @property
    def width_px(self) -> int:
        return self.hardness.shape[1]

    @property
    def height_px(self) -> int:
        return self.hardness.shape[0]

    def _edited(self):
        self.changed = True
        self.version += 1

    # painting
    def dab(self, u: float, v: float, radius_uv: float, hard: bool = True, softness: float = 0.5,
            strength: float = 1.0):
        """One round dab centred on face point (u, v), `radius_uv` a fraction of the wall width:
        each pixel's hardness moves towards 1 (hard) or 0 (brittle) by brush_alpha x strength.
        Returns the changed pixels' bounding box (x0, y0, x1, y1), half-open (columns x0..x1-1,
        rows y0..y1-1, row 0 = top), or None when nothing changed."""
        if not radius_uv > 0.0:
            raise ValueError(f"brush radius must be positive, got {radius_uv}")
        rows_n, cols_n = self.hardness.shape
        radius_v = radius_uv * self.aspect
        # pixels whose centre ((c + 0.5) / W, 1 - (r + 0.5) / H) may lie within the radius
        x0 = max(0, math.floor((u - radius_uv) * cols_n - 0.5))
        x1 = min(cols_n, math.ceil((u + radius_uv) * cols_n - 0.5) + 1)
        y0 = max(0, math.floor((1.0 - v - radius_v) * rows_n - 0.5))
        y1 = min(rows_n, math.ceil((1.0 - v + radius_v) * rows_n - 0.5) + 1)
        if x0 >= x1 or y0 >= y1:
            return None
        du = (np.arange(x0, x1) + 0.5) / cols_n - u
        dv = (1.0 - (np.arange(y0, y1) + 0.5) / rows_n) - v
        distance = np.sqrt(du[None, :] ** 2 + (dv[:, None] / self.aspect) ** 2) / radius_uv   # in wall widths
        weight = brush_alpha(distance, softness) * float(np.clip(strength, 0.0, 1.0))
        old = self.hardness[y0:y1, x0:x1]
        target = 1.0 if hard else 0.0
        new = np.clip(old + (target - old) * weight, 0.0, 1.0).astype(np.float32)
        diff = new != old
        if not diff.any():
            return None
        self.hardness[y0:y1, x0:x1] = new
        self._edited()
        rows, cols = np.nonzero(diff.any(axis=1))[0], np.nonzero(diff.any(axis=0))[0]
        return (x0 + int(cols[0]), y0 + int(rows[0]), x0 + int(cols[-1]) + 1, y0 + int(rows[-1]) + 1)

    def stroke(self, points_uv, radius_uv: float, hard: bool = True, softness: float = 0.5,
               strength: float = 1.0):
        """Dabs along a polyline of face points (N, 2), at most radius / 4 apart (measured as the
        brush is, in wall widths), so a fast mouse move leaves no gaps. Every vertex gets a dab,
        the first one included. Returns the union of the dabs' bounding boxes, or None."""
        pts = np.asarray(points_uv, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0:
            return None
        centres = [pts[:1]]
        for a, b in zip(pts[:-1], pts[1:]):
            length = math.hypot(b[0] - a[0], (b[1] - a[1]) / self.aspect)
            n = max(1, math.ceil(length / (0.25 * radius_uv)))
            t = np.arange(1, n + 1)[:, None] / n
            centres.append(a + t * (b - a))
        box = None
        for u, v in np.concatenate(centres):
            changed = self.dab(u, v, radius_uv, hard, softness, strength)
            if changed is not None:
                box = changed if box is None else (min(box[0], changed[0]), min(box[1], changed[1]),
                                                   max(box[2], changed[2]), max(box[3], changed[3]))
        return box

    def clear(self):
        """All brittle."""
        self.hardness[...] = 0.0
        self._edited()

    def fill(self):
        """All hard."""
        self.hardness[...] = 1.0
        self._edited()

    def invert(self):
        """Hard <-> brittle."""
        np.subtract(1.0, self.hardness, out=self.hardness)
        self._edited()

    # output
    def to_map(self, source: str = "painted") -> BrittlenessMap:
        """A BrittlenessMap of the current hardness: a read-only copy, so later painting leaves it
        (and whatever grouping was computed from it) as it was."""
        hardness = self.hardness.copy()
        hardness.flags.writeable = False
        return BrittlenessMap(hardness=hardness, source=str(source))

    def save_png(self, path):
        """Write the map as an 8-bit grey PNG (black = hard) that `sim.scene.brittleness.load_map` reads
        back to within 1/255. The file is written to a temporary file beside it and moved into
        place, so a crash never leaves a half-written PNG. Raises OSError naming the path."""
        path = os.fspath(path)
        grey = np.round((1.0 - self.hardness.astype(np.float64)) * 255.0).astype(np.uint8)
        image = Image.fromarray(grey)   # uint8 (H, W): mode "L"
        folder = os.path.dirname(os.path.abspath(path))
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=os.path.basename(path) + ".", suffix=".tmp")
            with os.fdopen(fd, "wb") as f:
                os.fchmod(f.fileno(), 0o644)   # mkstemp makes 0600; a saved map should read like any image
                image.save(f, format="PNG")
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException as exc:   # interrupted too: never leave the temporary file behind
            if tmp is not None and os.path.exists(tmp):
                os.remove(tmp)
            if isinstance(exc, OSError):
                raise OSError(f"{path}: cannot write the brittleness map PNG ({exc.strerror or exc})") from exc
            raise

    def autosave(self, path) -> bool:
        """save_png(path) unless this version was already autosaved there; returns whether it wrote."""
        saved = (os.path.abspath(os.fspath(path)), self.version)
        if self._saved == saved:
            return False
        self.save_png(path)
        self._saved = saved
        return True
