"""Painting the brittleness map (picking rays, wall hits, the map canvas, saving) and the orbit camera.

numpy and Pillow only: no Taichi kernels, no window.
"""
import math
import os

import numpy as np
import pytest
from PIL import Image

from app.render.orbit import MAX_DISTANCE_M, MIN_DISTANCE_M, OrbitCamera
from app.sandbox.painting import MapCanvas, brush_alpha, camera_ray, wall_hit
from app.render.scene_draw import Camera
from sim.scene.brittleness import hard_bonds, load_map, map_from_array

LO = np.array([-0.5, 0.0, -0.04])   # the default 1 m wall, front face at z = +0.04
HI = np.array([0.5, 1.0, 0.04])
SIZE = (1280, 720)
CAMERA = Camera.framing(LO, HI)


def face_point(u, v, lo=LO, hi=HI):
    return np.array([lo[0] + u * (hi[0] - lo[0]), lo[1] + v * (hi[1] - lo[1]), hi[2]])


def pixel_of(camera, point, size=SIZE):
    return camera.project(point, size)[0]


# --- picking ----------------------------------------------------------------------------------
def test_camera_ray_inverts_project():
    for pixel in [(0.0, 0.0), (640.0, 360.0), (1279.5, 3.25), (17.0, 719.0)]:
        origin, direction = camera_ray(CAMERA, pixel, SIZE)
        assert np.linalg.norm(direction) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(origin, CAMERA.position, atol=0)
        for distance in (0.3, 2.0):
            np.testing.assert_allclose(pixel_of(CAMERA, origin + distance * direction), pixel, atol=1e-9)


def test_wall_hit_returns_the_face_point_under_its_pixel():
    for u, v in [(0.5, 0.5), (0.1, 0.9), (0.93, 0.07), (0.0, 1.0)]:
        point = face_point(u, v)
        hit = wall_hit(CAMERA, pixel_of(CAMERA, point), SIZE, LO, HI)
        assert hit is not None
        np.testing.assert_allclose(hit.point, point, atol=1e-9)
        assert (hit.u, hit.v) == (pytest.approx(u, abs=1e-9), pytest.approx(v, abs=1e-9))


def test_wall_hit_misses_off_the_face_behind_the_camera_and_from_behind():
    for u, v in [(1.05, 0.5), (-0.02, 0.5), (0.5, 1.1), (0.5, -0.1)]:   # on the plane, off the face
        assert wall_hit(CAMERA, pixel_of(CAMERA, face_point(u, v)), SIZE, LO, HI) is None
    looking_away = Camera((0.0, 0.5, 2.0), (0.0, 0.5, 3.0))
    assert all(wall_hit(looking_away, p, SIZE, LO, HI) is None for p in [(0, 0), (640, 360), (1279, 719)])
    behind_wall = Camera((0.0, 0.5, -2.0), (0.0, 0.5, 0.0))   # the plane z = 0.04 is ahead, seen from -z
    assert pixel_of(behind_wall, face_point(0.5, 0.5)) == pytest.approx((640, 360))
    assert wall_hit(behind_wall, (640, 360), SIZE, LO, HI) is None


# --- the brush --------------------------------------------------------------------------------
def test_brush_profile():
    d = np.linspace(0.0, 1.5, 301)
    alpha = brush_alpha(d, softness=0.5)
    assert alpha[0] == 1.0
    np.testing.assert_array_equal(alpha[d <= 0.5], 1.0)                 # full inside (1 - softness) x radius
    np.testing.assert_array_equal(alpha[d >= 1.0], 0.0)                 # nothing from the radius on
    assert np.all(np.diff(alpha) <= 0.0)
    assert brush_alpha(0.75, 0.5) == pytest.approx(0.5)                   # smoothstep's midpoint
    assert brush_alpha(0.6, 0.5) == pytest.approx(1 - (0.2 ** 2 * (3 - 0.4)))
    np.testing.assert_array_equal(brush_alpha([0.0, 0.999, 1.0], softness=0.0), [1.0, 1.0, 0.0])


def test_dab_follows_the_profile_and_reports_its_box():
    canvas = MapCanvas(64, 32)   # square pixels: aspect 2
    box = canvas.dab(0.5, 0.5, 0.1, hard=True, softness=0.5)
    cols, rows = np.meshgrid(np.arange(64), np.arange(32))
    distance = np.hypot((cols + 0.5) / 64 - 0.5, ((1 - (rows + 0.5) / 32) - 0.5) / 2) / 0.1
    np.testing.assert_allclose(canvas.hardness, brush_alpha(distance, 0.5), atol=1e-6)
    ys, xs = np.nonzero(canvas.hardness)
    assert box == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    assert (canvas.changed, canvas.version) == (True, 1)
    assert canvas.dab(0.5, 0.5, 0.02) is None and canvas.version == 1     # the centre is hard already
    canvas.dab(0.5, 0.5, 0.02, hard=False, softness=0.0, strength=0.25)   # a quarter of the way to brittle
    assert canvas.hardness[15, 31] == pytest.approx(0.75)


def test_dab_is_round_in_metres_on_a_non_square_wall():
    width_m, height_m = 2.0, 0.5
    canvas = MapCanvas(200, 200, aspect=width_m / height_m)   # pixels 10 mm x 2.5 mm
    canvas.dab(0.5, 0.5, 0.1, softness=0.0)                   # radius 0.2 m
    ys, xs = np.nonzero(canvas.hardness == 1.0)
    across_m = (xs.max() - xs.min() + 1) * width_m / 200
    tall_m = (ys.max() - ys.min() + 1) * height_m / 200
    assert across_m == pytest.approx(0.4, abs=width_m / 200)
    assert tall_m == pytest.approx(0.4, abs=height_m / 200)


def test_fast_stroke_leaves_no_gaps():
    canvas = MapCanvas(400, 100, aspect=4.0)
    start, end, radius = np.array([0.1, 0.5]), np.array([0.9, 0.5]), 0.02   # 40 radii in one move
    box = canvas.stroke([start, end], radius, hard=True, softness=0.5)
    cols, rows = np.meshgrid(np.arange(400), np.arange(100))
    u, v = (cols + 0.5) / 400, 1 - (rows + 0.5) / 100
    along = np.clip((u - start[0]) / (end[0] - start[0]), 0.0, 1.0)
    distance = np.hypot(u - (start[0] + along * (end[0] - start[0])), (v - 0.5) / 4.0)   # in wall widths
    np.testing.assert_array_equal(canvas.hardness[distance < 0.45 * radius], 1.0)   # the solid core is unbroken
    np.testing.assert_array_equal(canvas.hardness[distance >= radius], 0.0)
    ys, xs = np.nonzero(canvas.hardness)
    assert box == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)


def test_clear_fill_invert():
    canvas = MapCanvas(8, 4)
    canvas.fill()
    np.testing.assert_array_equal(canvas.hardness, 1.0)
    canvas.dab(0.0, 1.0, 0.3, hard=False, softness=0.0)   # top-left corner brittle
    assert canvas.hardness[0, 0] == 0.0 and canvas.hardness[-1, -1] == 1.0
    canvas.invert()
    assert canvas.hardness[0, 0] == 1.0 and canvas.hardness[-1, -1] == 0.0
    canvas.clear()
    np.testing.assert_array_equal(canvas.hardness, 0.0)
    assert canvas.version == 4 and canvas.hardness.dtype == np.float32


# --- maps -------------------------------------------------------------------------------------
def test_to_map_is_a_copy_that_marks_the_painted_bonds_hard():
    canvas = MapCanvas(100, 100, aspect=1.0)
    painted = face_point(0.25, 0.75)   # picked on screen, as the app does
    hit = wall_hit(CAMERA, pixel_of(CAMERA, painted), SIZE, LO, HI)
    canvas.dab(hit.u, hit.v, 0.1, hard=True)
    bmap = canvas.to_map()
    midpoints = np.array([painted, face_point(0.75, 0.25), face_point(0.25, 0.75 + 0.12)])
    np.testing.assert_array_equal(hard_bonds(midpoints, LO, HI, bmap), [True, False, False])
    cols, rows = np.meshgrid(np.arange(100), np.arange(100))
    at_centres = bmap.is_hard((cols + 0.5) / 100, 1 - (rows + 0.5) / 100)
    np.testing.assert_array_equal(at_centres, canvas.hardness >= 0.5)
    before = bmap.hardness.copy()
    canvas.fill()
    np.testing.assert_array_equal(bmap.hardness, before)   # later painting leaves the map alone
    assert not bmap.hardness.flags.writeable
    source = map_from_array(np.full((4, 4), 255, np.uint8))
    MapCanvas.from_map(source).fill()
    np.testing.assert_array_equal(source.hardness, 0.0)


def test_save_png_round_trips_through_load_map(tmp_path):
    canvas = MapCanvas(37, 23)
    canvas.hardness[...] = np.random.default_rng(3).random((23, 37), dtype=np.float32)
    canvas.hardness[0, :5] = 1.0   # black top-left: hard
    path = tmp_path / "painted.png"
    canvas.save_png(path)
    with Image.open(path) as im:
        assert (im.format, im.mode, im.size) == ("PNG", "L", (37, 23))
        assert im.getpixel((0, 0)) == 0
    loaded = load_map(path)
    assert np.abs(loaded.hardness - canvas.hardness).max() <= 0.5 / 255 + 1e-6
    with pytest.raises(OSError, match="no-such-folder"):
        canvas.save_png(tmp_path / "no-such-folder" / "map.png")


def test_autosave_is_atomic_and_only_writes_edits(tmp_path, monkeypatch):
    canvas = MapCanvas(16, 16)
    path = tmp_path / "autosave.png"
    canvas.dab(0.5, 0.5, 0.2)
    assert canvas.autosave(path) and not canvas.autosave(path)
    saved = load_map(path).hardness.copy()

    def crash_half_way(image, fp, *args, **kwargs):
        fp.write(b"\x89PNG\r\n")   # a truncated file, then the disk fills up
        raise OSError(28, "No space left on device")

    canvas.fill()
    monkeypatch.setattr(Image.Image, "save", crash_half_way)
    with pytest.raises(OSError, match="autosave.png"):
        canvas.autosave(path)
    monkeypatch.undo()
    np.testing.assert_array_equal(load_map(path).hardness, saved)   # the last good autosave is intact
    assert os.listdir(tmp_path) == ["autosave.png"]                  # and no temporary file is left
    assert canvas.autosave(path)
    np.testing.assert_array_equal(load_map(path).hardness, 1.0)
    assert os.listdir(tmp_path) == ["autosave.png"]


# --- orbit camera -----------------------------------------------------------------------------
@pytest.mark.parametrize("camera", [Camera(), CAMERA, Camera((-3.0, 0.2, -1.0), (0.4, 0.5, 0.1), fov_deg=30.0),
                                    Camera((0.0, 5.0, 0.2), (0.0, 0.0, 0.0))])
def test_orbit_camera_round_trip(camera):
    view = OrbitCamera.from_camera(camera).camera()
    np.testing.assert_allclose(view.position, camera.position, atol=1e-9)
    np.testing.assert_allclose(view.lookat, camera.lookat, atol=1e-9)
    assert view.up == (0.0, 1.0, 0.0) and view.fov_deg == camera.fov_deg


def test_orbit_keeps_the_distance_and_clamps_pitch():
    orbit = OrbitCamera.from_camera(CAMERA)
    distance = orbit.distance_m
    for d_yaw, d_pitch in [(30.0, 20.0), (-400.0, -75.0), (0.0, 500.0)]:
        orbit.orbit(d_yaw, d_pitch)
        assert np.linalg.norm(orbit.position - orbit.target) == pytest.approx(distance, rel=1e-12)
    assert orbit.pitch_deg == 89.0
    eye = orbit.position - orbit.target
    assert math.degrees(math.asin(eye[1] / distance)) == pytest.approx(89.0)
    orbit.orbit(0.0, -1000.0)
    assert orbit.pitch_deg == -89.0
    assert OrbitCamera.from_camera(Camera((0.0, 5.0, 0.01), (0.0, 0.0, 0.0))).pitch_deg == 89.0   # nearly top-down


def test_pan_moves_target_and_eye_together_in_the_view_plane():
    orbit = OrbitCamera.from_camera(CAMERA)
    right, up, forward = orbit.camera().basis()
    target0, eye0 = orbit.target.copy(), orbit.position
    orbit.pan(0.3, -0.1)
    moved = orbit.target - target0
    np.testing.assert_allclose(orbit.position - eye0, moved, atol=1e-12)
    view_height = 2 * orbit.distance_m * math.tan(math.radians(orbit.fov_deg) / 2)
    np.testing.assert_allclose(moved, view_height * (0.3 * right - 0.1 * up), atol=1e-12)
    assert moved @ forward == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(orbit.camera().basis()[2], forward, atol=1e-12)   # the view direction is kept


def test_zoom_clamps_and_reset_restores():
    orbit = OrbitCamera.from_camera(CAMERA)
    distance = orbit.distance_m
    orbit.zoom(0.5)
    assert orbit.distance_m == pytest.approx(0.5 * distance)
    orbit.zoom(1e-6)
    assert orbit.distance_m == MIN_DISTANCE_M
    orbit.zoom(1e9)
    assert orbit.distance_m == MAX_DISTANCE_M
    with pytest.raises(ValueError):
        orbit.zoom(0.0)
    orbit.orbit(40.0, 10.0)
    orbit.pan(1.0, 1.0)
    orbit.reset()
    np.testing.assert_allclose(orbit.camera().position, CAMERA.position, atol=1e-9)
    np.testing.assert_allclose(orbit.camera().lookat, CAMERA.lookat, atol=1e-9)
