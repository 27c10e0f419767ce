"""Brittleness maps: image loading, conventions (black = hard, row 0 = top), lookups, errors, sample maps."""
import importlib.util
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageFile
from scipy import ndimage

from sim.scene import brittleness
from sim.scene.brittleness import BrittlenessMap, MapError, hard_bonds, load_map, map_from_array, wall_face_uv

MAPS = Path(__file__).resolve().parents[1] / "maps"
LO = np.array([-0.5, 0.0, -0.1])   # a 1 m wall resting on the floor, front face at z = +0.1
HI = np.array([0.5, 1.0, 0.1])
N = 16                              # side of the small test images


def quadrant_array(channels=None, black=0, white=255):
    """N x N image values: top-left quadrant black, the rest white."""
    a = np.full((N, N), white, dtype=np.uint8)
    a[: N // 2, : N // 2] = black
    if channels:
        a = np.repeat(a[..., None], channels, axis=2)
    return a


def png_bytes(width, height, idat=b"", bit_depth=8, colour_type=0):
    """A PNG file with a hand-made IHDR (no valid pixel data unless idat is given)."""
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def assert_top_left_hard(bmap, tol=0.0):
    h = bmap.hardness
    assert h.shape == (N, N)
    assert np.all(h[: N // 2, : N // 2] >= 1.0 - tol)
    assert np.all(h[N // 2:, :] <= tol) and np.all(h[:, N // 2:] <= tol)
    # Orientation on the wall: only small x and large y are hard.
    pts = np.array([[-0.4, 0.9, 0.1],    # left, top -> hard
                    [0.4, 0.9, 0.1],     # right, top
                    [-0.4, 0.1, 0.1],    # left, bottom
                    [0.4, 0.1, 0.1]])    # right, bottom
    u, v = wall_face_uv(pts, LO, HI)
    assert bmap.is_hard(u, v).tolist() == [True, False, False, False]


# ----------------------------------------------------------------------------- formats

def test_grey_png(tmp_path):
    p = tmp_path / "grey.png"
    Image.fromarray(quadrant_array(), "L").save(p)
    m = load_map(p)
    assert m.source == str(p)
    assert m.hardness.dtype.kind == "f"
    assert_top_left_hard(m)


def test_rgb_png(tmp_path):
    p = tmp_path / "rgb.png"
    Image.fromarray(quadrant_array(3), "RGB").save(p)
    assert Image.open(p).mode == "RGB"
    assert_top_left_hard(load_map(p))


def test_rgb_uses_601_luma(tmp_path):
    a = np.zeros((2, 3, 3), dtype=np.uint8)
    a[:, 0] = (255, 0, 0)
    a[:, 1] = (0, 255, 0)
    a[:, 2] = (0, 0, 255)
    p = tmp_path / "rgb_primaries.png"
    Image.fromarray(a, "RGB").save(p)
    h = load_map(p).hardness[0]
    np.testing.assert_allclose(h, 1.0 - np.array([0.299, 0.587, 0.114]), atol=1.5 / 255)
    # Red is hard (darkness 0.70), green brittle (0.41), blue hard (0.89).
    u = np.array([1 / 6, 3 / 6, 5 / 6])
    assert load_map(p).is_hard(u, 0.5).tolist() == [True, False, True]
    np.testing.assert_allclose(map_from_array(a).hardness[0], h, atol=1.0 / 255)


def test_rgba_png_transparent_is_brittle(tmp_path):
    a = np.zeros((N, N, 4), dtype=np.uint8)                # everything black ...
    a[..., 3] = 0                                           # ... and fully transparent
    a[: N // 2, : N // 2, 3] = 255                          # except the opaque top-left quadrant
    a[N - 1, N - 1] = (0, 0, 0, 128)                        # a half-transparent black pixel
    p = tmp_path / "rgba.png"
    Image.fromarray(a, "RGBA").save(p)
    assert Image.open(p).mode == "RGBA"
    m = load_map(p)
    assert m.hardness[N - 1, N - 1] == pytest.approx(0.5, abs=1.5 / 255)
    corner = m.hardness.copy()
    corner[N - 1, N - 1] = 0.0
    assert_top_left_hard(BrittlenessMap(corner, "copy"))


def test_la_png_transparent_is_brittle(tmp_path):
    a = np.zeros((N, N, 2), dtype=np.uint8)
    a[: N // 2, : N // 2, 1] = 255
    p = tmp_path / "la.png"
    Image.fromarray(a, "LA").save(p)
    assert_top_left_hard(load_map(p))


def test_jpeg(tmp_path):
    p = tmp_path / "map.jpg"
    Image.fromarray(quadrant_array(3), "RGB").save(p, quality=95)
    assert Image.open(p).format == "JPEG"
    m = load_map(p)
    assert_top_left_hard(m, tol=0.1)                       # lossy: values near 0 and 1, not exact


def test_palette_png(tmp_path):
    im = Image.fromarray(quadrant_array(), "L").convert("P")
    p = tmp_path / "palette.png"
    im.save(p)
    assert Image.open(p).mode == "P"
    assert_top_left_hard(load_map(p))


def test_palette_png_transparency_entry_is_brittle(tmp_path):
    im = Image.new("P", (N, N), 1)
    im.putpalette([0, 0, 0, 0, 0, 0, 255, 255, 255])        # index 0 black, 1 black, 2 white
    px = np.asarray(im).copy()
    px[:, :] = 2
    px[: N // 2, : N // 2] = 1                             # opaque black: hard
    px[: N // 2, N // 2:] = 0                              # transparent black: brittle
    im = Image.fromarray(px, "P")
    im.putpalette([0, 0, 0, 0, 0, 0, 255, 255, 255])
    p = tmp_path / "palette_trns.png"
    im.save(p, transparency=0)
    assert Image.open(p).info.get("transparency") is not None
    assert_top_left_hard(load_map(p))


def test_16_bit_grey_png_is_scaled_not_clipped(tmp_path):
    a = np.full((N, N), 65535, dtype=np.uint16)
    a[: N // 2, : N // 2] = 0
    a[N - 1, N - 1] = 40000                                 # Pillow's "L" conversion would clip this to 255
    p = tmp_path / "grey16.png"
    Image.fromarray(a).save(p)                               # uint16 -> mode "I;16"
    assert Image.open(p).mode in ("I;16", "I")
    m = load_map(p)
    assert m.hardness[N - 1, N - 1] == pytest.approx(1.0 - 40000 / 65535, abs=1e-6)
    corner = m.hardness.copy()
    corner[N - 1, N - 1] = 0.0
    assert_top_left_hard(BrittlenessMap(corner, "copy"))


def test_bmp_and_1_bit(tmp_path):
    p = tmp_path / "map.bmp"
    Image.fromarray(quadrant_array(), "L").convert("1").save(p)
    assert Image.open(p).mode == "1"
    assert_top_left_hard(load_map(p))


def test_threshold_splits_grey_levels(tmp_path):
    a = np.array([[127, 128, 0, 255]], dtype=np.uint8)
    p = tmp_path / "levels.png"
    Image.fromarray(a, "L").save(p)
    m = load_map(p)
    u = (np.arange(4) + 0.5) / 4
    assert m.is_hard(u, 0.5).tolist() == [True, False, True, False]
    assert m.is_hard(u, 0.5, threshold=0.9).tolist() == [False, False, True, False]
    assert m.is_hard(u, 0.5, threshold=0.0).tolist() == [True, True, True, True]


# ----------------------------------------------------------------------------- arrays and lookups

def test_map_from_array_kinds():
    grey = quadrant_array()
    assert_top_left_hard(map_from_array(grey))
    assert_top_left_hard(map_from_array(grey.astype(np.float64) / 255.0))
    assert_top_left_hard(map_from_array(quadrant_array(3)))
    rgba = np.zeros((N, N, 4))
    rgba[: N // 2, : N // 2, 3] = 1.0                       # float RGBA: opaque black quadrant, rest transparent
    assert_top_left_hard(map_from_array(rgba))
    m = map_from_array(grey, source="painted")
    assert m.source == "painted"
    assert not m.hardness.flags.writeable


@pytest.mark.parametrize("bad, what", [
    (np.zeros((0, 10), dtype=np.uint8), "empty"),
    (np.zeros((4, 4), dtype=np.int64), "dtype"),
    (np.full((4, 4), 1.5), "[0, 1]"),
    (np.full((4, 4), np.nan), "[0, 1]"),
    (np.zeros((4, 4, 5), dtype=np.uint8), "shape"),
    (np.zeros(4, dtype=np.uint8), "shape"),
])
def test_map_from_array_rejects(bad, what):
    with pytest.raises(MapError) as err:
        map_from_array(bad, source="my-array")
    assert "my-array" in str(err.value) and what in str(err.value)


def test_brittleness_map_validates_hardness():
    with pytest.raises(MapError, match="src"):
        BrittlenessMap(np.full((2, 2), 2.0), "src")
    with pytest.raises(MapError, match="src"):
        BrittlenessMap(np.zeros((2, 2, 2)), "src")


def test_wall_face_uv_orientation():
    pts = np.array([[-0.5, 0.0, 0.1],     # bottom-left corner of the front face
                    [0.5, 1.0, -0.1],     # top-right corner (back face: z is ignored)
                    [0.0, 0.25, 0.0],
                    [0.25, 0.75, 0.1],
                    [1.0, -0.5, 0.0]])    # outside the box
    u, v = wall_face_uv(pts, LO, HI)
    np.testing.assert_allclose(u, [0.0, 1.0, 0.5, 0.75, 1.5])
    np.testing.assert_allclose(v, [0.0, 1.0, 0.25, 0.75, -0.5])
    u2, v2 = wall_face_uv(pts + [2.0, 3.0, 0.0], LO + [2.0, 3.0, 0.0], HI + [2.0, 3.0, 0.0])
    np.testing.assert_allclose(u2, u)
    np.testing.assert_allclose(v2, v)


@pytest.mark.parametrize("pts, lo, hi", [
    (np.zeros((3, 2)), LO, HI),
    (np.zeros((3, 3)), LO[:2], HI),
    (np.zeros((3, 3)), LO, np.array([-0.5, 1.0, 0.1])),   # zero width
])
def test_wall_face_uv_rejects(pts, lo, hi):
    with pytest.raises(ValueError):
        wall_face_uv(pts, lo, hi)


def test_hard_bonds_upper_half_brittle():
    bmap = load_map(MAPS / "upper_half_brittle.png")
    mids = np.array([[0.0, 0.1, 0.0],      # low: hard
                     [-0.45, 0.45, 0.1],   # just below the middle: hard
                     [0.45, 0.55, -0.1],   # just above: brittle
                     [0.0, 0.9, 0.0],      # high: brittle
                     [0.0, 0.0, 0.0],      # on the floor edge: hard
                     [0.0, 1.0, 0.0],      # top edge: brittle
                     [0.7, 0.1, 0.0],      # outside the wall: never hard
                     [0.0, -0.01, 0.0]])
    assert hard_bonds(mids, LO, HI, bmap).tolist() == [True, True, False, False, True, False, False, False]
    assert hard_bonds(np.zeros((0, 3)), LO, HI, bmap).shape == (0,)
    assert not hard_bonds(mids, LO, HI, bmap, threshold=1.5).any()


def test_nearest_pixel_at_edges():
    for row, col, u, v in [(0, 0, 0.0, 1.0), (0, 3, 1.0, 1.0), (3, 0, 0.0, 0.0), (3, 3, 1.0, 0.0)]:
        h = np.zeros((4, 4), dtype=np.float32)
        h[row, col] = 1.0
        m = BrittlenessMap(h, "one pixel")
        corners_u = np.array([0.0, 1.0, 0.0, 1.0])
        corners_v = np.array([1.0, 1.0, 0.0, 0.0])
        expect = (corners_u == u) & (corners_v == v)
        assert m.is_hard(corners_u, corners_v).tolist() == expect.tolist()
        # Just inside the image's pixel, still hard; just outside [0, 1], never.
        eps = 1e-9
        assert m.is_hard(abs(u - eps), abs(v - eps))
        assert not m.is_hard(u + (eps if u else -eps), v)
        assert not m.is_hard(u, v + (eps if v else -eps))
    h = np.zeros((4, 4), dtype=np.float32)
    h[2, 1] = 1.0                         # row 2 from the top covers v in [0.25, 0.5), column 1 u in [0.25, 0.5)
    m = BrittlenessMap(h, "inner")
    assert m.is_hard([0.25, 0.4999, 0.5, 0.2499, 0.3, 0.3], [0.3, 0.3, 0.3, 0.3, 0.25, 0.5]).tolist() == \
        [True, True, False, False, True, False]
    assert not m.is_hard(np.nan, 0.3) and not m.is_hard(0.3, np.nan)
    assert m.is_hard(np.full((2, 3), 0.3), 0.3).shape == (2, 3)


# ----------------------------------------------------------------------------- bad maps

def _raises_naming(path, **kw):
    with pytest.raises(MapError) as err:
        load_map(path, **kw)
    assert str(path) in str(err.value)
    return str(err.value)


def test_missing_file(tmp_path):
    assert "not found" in _raises_naming(tmp_path / "nope.png")


def test_directory(tmp_path):
    assert "is a directory, not an image" in _raises_naming(tmp_path)


def test_not_an_image(tmp_path):
    p = tmp_path / "notes.png"
    p.write_text("this is not a PNG\n")
    assert "not an image" in _raises_naming(p)


def test_zero_width_png_bytes(tmp_path):
    p = tmp_path / "zero.png"
    p.write_bytes(png_bytes(0, 10))
    _raises_naming(p)                      # Pillow refuses to identify it


def test_zero_size_image(tmp_path, monkeypatch):
    p = tmp_path / "zero.png"
    Image.new("L", (4, 4)).save(p)
    monkeypatch.setattr(brittleness.Image, "open", lambda path: Image.new("L", (0, 10)))
    assert "zero size" in _raises_naming(p)


def test_truncated_image(tmp_path):
    p = tmp_path / "cut.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64), dtype=np.uint8), "L").save(p)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    assert "decode" in _raises_naming(p)


def test_over_max_pixels(tmp_path):
    p = tmp_path / "small.png"
    Image.fromarray(quadrant_array(), "L").save(p)
    assert "over the limit" in _raises_naming(p, max_pixels=N * N - 1)
    assert load_map(p, max_pixels=N * N).hardness.shape == (N, N)


@pytest.mark.parametrize("side, max_pixels", [(10_000, 64_000_000), (100_000, 10 ** 12)])
def test_huge_header_rejected_without_decoding(tmp_path, monkeypatch, side, max_pixels):
    """10000^2 is over our default limit; 100000^2 is over Pillow's decompression-bomb limit."""
    p = tmp_path / "huge.png"
    p.write_bytes(png_bytes(side, side))   # header only, no pixel data
    assert p.stat().st_size < 100
    decoded = []
    monkeypatch.setattr(ImageFile.ImageFile, "load", lambda self: decoded.append(1))
    msg = _raises_naming(p, max_pixels=max_pixels)
    assert "large" in msg or "over the limit" in msg
    assert decoded == []


# ----------------------------------------------------------------------------- sample maps

SAMPLE_FRACTIONS = {                     # name: (min, max) hard fraction
    "upper_half_brittle.png": (0.49, 0.51),
    "silhouette.png": (0.10, 0.50),
    "star.png": (0.10, 0.50),
    "ring.png": (0.10, 0.50),
    "letters.png": (0.10, 0.50),
    "tree.png": (0.10, 0.50),
    "cactus.png": (0.10, 0.50),
    "arch.png": (0.10, 0.50),
    "lettering.png": (0.10, 0.50),
}


@pytest.mark.parametrize("name", sorted(SAMPLE_FRACTIONS))
def test_sample_map(name):
    m = load_map(MAPS / name)
    assert m.hardness.shape == (512, 512)
    assert set(np.unique(m.hardness).tolist()) == {0.0, 1.0}          # pure black and white
    lo, hi = SAMPLE_FRACTIONS[name]
    assert lo <= m.hard_fraction() <= hi
    hard = m.hardness >= 0.5
    assert hard[-1].any(), "every hard shape stands on the wall's bottom edge"
    labels, n = ndimage.label(hard)
    touching = set(np.unique(labels[-1])) - {0}
    assert touching == set(range(1, n + 1)), "every hard piece touches the bottom row"


def test_sample_maps_all_present():
    assert sorted(p.name for p in MAPS.glob("*.png")) == sorted(SAMPLE_FRACTIONS)


def test_upper_half_brittle_orientation():
    m = load_map(MAPS / "upper_half_brittle.png")
    assert np.all(m.hardness[256:] == 1.0) and np.all(m.hardness[:256] == 0.0)


def test_silhouette_shape():
    hard = load_map(MAPS / "silhouette.png").hardness >= 0.5
    labels, n = ndimage.label(hard)
    assert n == 1
    assert hard[-1].sum() >= 100                                       # feet stand on the bottom edge
    rows = np.flatnonzero(hard.any(axis=1))
    cols = np.flatnonzero(hard.any(axis=0))
    assert rows[0] >= 60 and cols[0] >= 60 and cols[-1] <= 511 - 60    # brittle margin left, right, top
    # Thin arms: in the raised hands/forearms (upper corners, beside the head) the widest inscribed
    # disc is 2-4 element diameters (element radius 0.017 m ~ 8.7 px).
    dist = ndimage.distance_transform_edt(hard)
    element_d = 2 * 0.017 * 512
    for arm in (dist[60:220, :170], dist[60:220, 342:]):
        assert arm.max() > 0
        assert 2 * element_d <= 2 * arm.max() <= 4 * element_d
    # The torso is much thicker than the arms.
    assert 2 * dist[250:350, 170:342].max() > 6 * element_d


def test_make_maps_reproduces_committed_pngs(tmp_path):
    spec = importlib.util.spec_from_file_location("make_maps", MAPS / "make_maps.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    written = mod.main(tmp_path)
    assert sorted(p.name for p in written) == sorted(SAMPLE_FRACTIONS)
    for p in written:
        np.testing.assert_array_equal(np.asarray(Image.open(p)), np.asarray(Image.open(MAPS / p.name)),
                                      err_msg=p.name)
