"""Brittleness maps: an image painted onto the wall's front face that marks hard bonds (paper section 4).

Image conventions
-----------------
* Any format Pillow reads (PNG, JPEG, BMP, GIF, TIFF, WebP, ...), grey or colour, with or without
  alpha; only the first frame of a multi-frame file is used, and an EXIF orientation tag is applied
  (the map is read the way an image viewer shows it).
* Black = hard, white = brittle. Hardness = darkness = 1 - luminance, in [0, 1], where luminance is
  the ITU-R 601 luma of Pillow's "L" conversion (L = 0.299 R + 0.587 G + 0.114 B) divided by 255.
  16-bit grey ("I;16*", "I") images are scaled by 1/65535 instead of going through "L" (which would
  clip them); "F" images are taken on Pillow's 0..255 scale.
* Transparent pixels count as brittle: the image is composited over white before conversion
  (alpha channels, and a palette or grey image's `transparency` entry, are both honoured).
* A pixel is hard when its hardness >= threshold (default 0.5): grey levels 0..127 are hard,
  128..255 brittle.

Orientation
-----------
`BrittlenessMap.hardness[0]` is the image's TOP row. The image covers the wall's front face (the
+z face, where the camera is) exactly: the image's left edge is the wall's left (-x) side seen
from the front, its top is the wall's top (+y). Face coordinates are u = (x - lo_x) / (hi_x - lo_x)
(left -> right) and v = (y - lo_y) / (hi_y - lo_y) (bottom -> top); z is ignored, so a map is
extruded through the wall's thickness. A lookup picks the pixel containing (u, v): column
floor(u W), row H - 1 - floor(v H), each clipped to the image, so u = 1 and v = 1 fall in the last
pixel and u = 0, v = 0 in the first; points outside [0, 1] (or NaN) are never hard.

Errors: `load_map` raises `MapError` (a ValueError) naming the file for a missing file, a directory,
a file that is not an image or cannot be decoded, a zero-size image, and an image with more than
`max_pixels` pixels (checked from the header, before the pixels are decoded).
"""
from __future__ import annotations

import os
from pathlib import Path
import warnings
from dataclasses import dataclass
from typing import Optional

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

_LUMA_601_PERMILLE = np.array([299.0, 587.0, 114.0])   # ITU-R 601 luma weights x 1000, as in Pillow's "L"
_HIGH_BIT_MODES = {"I", "I;16", "I;16B", "I;16L", "I;16N", "F"}
_ALPHA_MODES = {"LA", "La", "PA", "RGBA", "RGBa"}


class MapError(ValueError):
    """A brittleness map that cannot be used; the message names the file and what is wrong."""


@dataclass(frozen=True, eq=False)
class BrittlenessMap:
    hardness: np.ndarray   # (H, W) float in [0, 1], 1 = hard (black), 0 = brittle (white); row 0 = image top
    source: str            # path or description

    def __post_init__(self):
        h = self.hardness
        if not isinstance(h, np.ndarray) or h.ndim != 2 or h.size == 0 or h.dtype.kind != "f":
            raise MapError(f"{self.source}: hardness must be a non-empty 2-D float array, got "
                           f"{getattr(h, 'shape', type(h).__name__)} {getattr(h, 'dtype', '')}")
        if not (np.all(h >= 0.0) and np.all(h <= 1.0)):
            raise MapError(f"{self.source}: hardness values must lie in [0, 1] (NaN is not allowed)")

    @property
    def shape(self) -> tuple[int, int]:
        return self.hardness.shape

    def hard_fraction(self, threshold: float = 0.5) -> float:
        """Fraction of the pixels that are hard."""
        return float(np.mean(self.hardness >= threshold))

    def hardness_at(self, u, v) -> np.ndarray:
        """Hardness (0..1) of the pixel under face point (u, v) (nearest pixel); 0 (brittle)
        outside [0, 1]. u runs left -> right and v bottom -> top of the wall face; u and v
        broadcast together."""
        u, v = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
        rows_n, cols_n = self.hardness.shape
        inside = (u >= 0.0) & (u <= 1.0) & (v >= 0.0) & (v <= 1.0)   # False for NaN
        uu = np.where(inside, u, 0.0)
        vv = np.where(inside, v, 0.0)
        col = np.minimum((uu * cols_n).astype(np.int64), cols_n - 1)
        row = rows_n - 1 - np.minimum((vv * rows_n).astype(np.int64), rows_n - 1)
        return np.where(inside, self.hardness[row, col], 0.0)

    def is_hard(self, u, v, threshold: float = 0.5) -> np.ndarray:
        """Whether face point (u, v) lies on a hard pixel (see `hardness_at`); outside [0, 1] -> False."""
        u, v = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
        inside = (u >= 0.0) & (u <= 1.0) & (v >= 0.0) & (v <= 1.0)
        return inside & (self.hardness_at(u, v) >= threshold)


def map_from_array(array, source: str = "<array>") -> BrittlenessMap:
    """A map from image values (not hardness): 0 = black = hard, white = brittle; row 0 = top.

    `array` is grey (H, W), grey + alpha (H, W, 2), RGB (H, W, 3) or RGBA (H, W, 4), either uint8
    (0..255) or float in [0, 1]. Colour is reduced with ITU-R 601 luma weights and alpha is
    composited over white (matching Pillow's "L" conversion up to its rounding to 1/255).
    """
    a = np.asarray(array)
    if a.dtype == np.uint8:
        a = a.astype(np.float64) / 255.0
    elif a.dtype.kind == "f":
        a = a.astype(np.float64)
        if not (np.all(a >= 0.0) and np.all(a <= 1.0)):
            raise MapError(f"{source}: float image values must lie in [0, 1] (NaN is not allowed)")
    else:
        raise MapError(f"{source}: image array must be uint8 or float in [0, 1], got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[2] in (1, 2, 3, 4):
        colour = a[..., :3] if a.shape[2] >= 3 else a[..., :1]
        lum = colour @ _LUMA_601_PERMILLE / 1000.0 if a.shape[2] >= 3 else colour[..., 0]   # white is exactly 1
        if a.shape[2] in (2, 4):
            alpha = a[..., -1]
            lum = alpha * lum + (1.0 - alpha)   # over white
    elif a.ndim == 2:
        lum = a
    else:
        raise MapError(f"{source}: image array must be (H, W) or (H, W, 1-4), got shape {a.shape}")
    if lum.size == 0:
        raise MapError(f"{source}: image is empty (size {lum.shape[1] if lum.ndim == 2 else 0}x{lum.shape[0]})")
    hardness = np.clip(1.0 - lum, 0.0, 1.0).astype(np.float32)
    hardness.flags.writeable = False
    return BrittlenessMap(hardness=hardness, source=str(source))


def load_map(path, max_pixels: int = 64_000_000) -> BrittlenessMap:
    """Read a brittleness map image (conventions in the module docstring)."""
    name = str(path)
    if os.path.isdir(path):
        raise MapError(f"{name}: is a directory, not an image file")
    if not os.path.exists(path):
        raise MapError(f"{name}: brittleness map file not found")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)   # max_pixels is our limit
            with Image.open(path) as im:   # reads only the header
                width, height = im.size
                if width <= 0 or height <= 0:
                    raise MapError(f"{name}: image has zero size ({width}x{height})")
                if width * height > max_pixels:
                    raise MapError(f"{name}: image is {width}x{height} = {width * height} pixels, "
                                   f"over the limit of {max_pixels}")
                im.seek(0)
                im = ImageOps.exif_transpose(im)
                lum = _luminance(im)
    except MapError:
        raise
    except Image.DecompressionBombError as exc:
        raise MapError(f"{name}: image is too large to decode safely ({exc})") from exc
    except UnidentifiedImageError as exc:
        raise MapError(f"{name}: not an image Pillow can read") from exc
    except (OSError, ValueError, SyntaxError) as exc:   # truncated or corrupt data, unreadable file
        raise MapError(f"{name}: cannot read or decode the image ({exc})") from exc
    return map_from_array(lum, source=name)


def _luminance(im: Image.Image) -> np.ndarray:
    """Luminance in [0, 1] (float) or 0..255 (uint8), transparent pixels white."""
    if im.mode in _HIGH_BIT_MODES:
        a = np.asarray(im, dtype=np.float64)
        lum = np.clip(a / (255.0 if im.mode == "F" else 65535.0), 0.0, 1.0)
        transparent = im.info.get("transparency")
        if isinstance(transparent, (int, float)):
            lum = np.where(a == transparent, 1.0, lum)
        return lum
    if im.mode in _ALPHA_MODES or "transparency" in im.info:
        rgba = im.convert("RGBA")
        white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
        return np.asarray(Image.alpha_composite(white, rgba).convert("L"), dtype=np.uint8)
    if im.mode not in ("1", "L", "P", "RGB"):
        im = im.convert("RGB")   # CMYK, YCbCr, ... go through RGB
    return np.asarray(im.convert("L"), dtype=np.uint8)


def wall_face_uv(points, box_lo, box_hi) -> tuple[np.ndarray, np.ndarray]:
    """Project 3-D points onto the wall's front face: u = (x - lo_x)/(hi_x - lo_x), v = (y - lo_y)/(hi_y - lo_y)."""
    p = np.asarray(points, dtype=np.float64)
    lo = np.asarray(box_lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(box_hi, dtype=np.float64).reshape(-1)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError(f"box_lo and box_hi must be 3-vectors, got shapes {lo.shape} and {hi.shape}")
    if not (hi[0] > lo[0] and hi[1] > lo[1]):
        raise ValueError(f"box must have positive width and height, got lo={lo.tolist()} hi={hi.tolist()}")
    return (p[:, 0] - lo[0]) / (hi[0] - lo[0]), (p[:, 1] - lo[1]) / (hi[1] - lo[1])


def hard_bonds(bond_midpoints, box_lo, box_hi, bmap: BrittlenessMap, threshold: float = 0.5) -> np.ndarray:
    """(M,) bool: bonds whose midpoint falls in the map's hard (dark) region."""
    mid = np.asarray(bond_midpoints, dtype=np.float64).reshape(-1, 3)
    u, v = wall_face_uv(mid, box_lo, box_hi)
    return bmap.is_hard(u, v, threshold)


def load_scene_map(spec, scene_dir: Optional[Path] = None):
    """The scene's brittleness map, or None. A relative path is taken from the scene file's folder."""
    if not spec.map:
        return None
    path = Path(spec.map)
    if not path.is_absolute() and scene_dir is not None and os.path.exists(scene_dir / path):
        path = scene_dir / path   # os.path.exists: False (not an OSError) for a name too long for the system
    return load_map(path)
