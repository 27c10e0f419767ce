"""Viewers: what draws a Simulation each frame.

A viewer is driven as

    viewer.begin()        # start a frame
    viewer.draw(sim)      # put the simulation's current state into it
    img = viewer.frame()  # finish it: (H, W, 3) uint8, or None for a viewer that renders nothing
    ...
    viewer.close()

`NullViewer` draws nothing (headless runs, benchmarks). `OffscreenViewer` renders with Taichi GGUI
into a hidden window (`show_window=False`) and reads the image back: elements as their Voronoi
cells (`app.render.scene_draw.CellMesh`; the model must be built with `with_cells=True`, else elements are
drawn as spheres), balls as shaded spheres, the floor as a large quad. GGUI renders through Vulkan
whatever Taichi backend the simulation runs on (Taichi 1.7: arch=cpu and arch=vulkan both work,
on Debian's software Vulkan, lavapipe, too); without a Vulkan driver opening the viewer raises
`RuntimeError` saying so.
"""
from __future__ import annotations

import subprocess
import sys
import time
from typing import Optional, Protocol

import numpy as np

from app.render.colours import BALL_COLOUR, COLOR_MODES, cell_shade, element_colours
from app.render.scene_draw import Camera, CellMesh, DebrisMesh, cell_face_bonds, window_image_to_rgb8

BACKGROUND = (0.11, 0.12, 0.14)
FLOOR_COLOUR = (0.32, 0.31, 0.29)
AMBIENT = (0.35, 0.35, 0.35)
LIGHT_POS = (-1.5, 1.8, 2.6)    # upper left, in front of the wall: front, top and side faces differ
LIGHT_COLOUR = (0.75, 0.75, 0.75)

# GGUI 1.7 on lavapipe intermittently renders a window's second frame blank (background only):
# with Taichi on cpu, 1-65 % of fresh windows of the 800-cell test wall, never another frame, none
# with Taichi on vulkan, on Mesa 22.3 and 25.0 alike (bench/ggui_blank_frame.py, 2026-12-16); the
# first two renders of a model are done and thrown away (then 0 blank frames in 30 + 40 windows x 4)
WARMUP_RENDERS = 2

NO_VULKAN = ("GGUI offscreen rendering needs a Vulkan driver (Debian: apt-get install mesa-vulkan-drivers "
             "libvulkan1 for the software one, lavapipe)")


class Viewer(Protocol):
    def begin(self) -> None: ...
    def draw(self, sim) -> None: ...
    def frame(self) -> Optional[np.ndarray]: ...
    def close(self) -> None: ...


class NullViewer:
    """Draws nothing; `frame()` returns None."""

    def begin(self) -> None:
        pass

    def draw(self, sim) -> None:
        pass

    def frame(self) -> None:
        return None

    def close(self) -> None:
        pass


def offscreen_available(timeout_s: float = 120.0) -> tuple[bool, str]:
    """Whether a GGUI offscreen window opens and reads back here (probed in a subprocess, so a broken
    driver cannot take the caller down): (ok, reason when not)."""
    code = ("import taichi as ti; ti.init(arch=ti.cpu, log_level=ti.ERROR, offline_cache_max_size_of_files=1 << 30); "
            "w = ti.ui.Window('probe', (16, 16), show_window=False); "
            "w.get_canvas().set_background_color((1.0, 0.0, 0.0)); "
            "img = w.get_image_buffer_as_numpy(); import sys; "
            "sys.exit(0 if img.shape[:2] == (16, 16) and img[..., 0].min() > 0.9 else 3)")
    try:
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"GGUI probe failed: {exc}"
    if res.returncode == 0:
        return True, ""
    tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or [f"exit code {res.returncode}"]
    return False, f"{NO_VULKAN}; probe said: {tail[0]}"


def _ti():
    import taichi as ti
    return ti


class OffscreenViewer:
    """GGUI rendering into a hidden window, read back as an (H, W, 3) uint8 image per frame.

    size: (W, H) pixels. camera: a `Camera`; None: the scene's `[camera]` (`Camera.for_model`:
    auto framing of the wall box by default). color_mode: one of
    COLOR_MODES (may be changed between frames). cell_shading: multiply the fragment/level/strength
    colours by a per-cell brightness (`cell_shade`) so cells of one colour stay distinguishable
    (material mode has its own). floor: draw the floor quad (when the scene has a floor).
    inflate_m: cells are drawn this much larger (see `CellMesh`: closes pinholes between cells).
    The window opens at the first `draw` (Taichi must be initialised, which making the
    Simulation does). `timings` holds the last frame's seconds: update (cell kernel and colours),
    submit (GGUI copies of the vertex buffers), render_readback (rasterisation and read-back),
    convert (to uint8).
    """

    show_window = False  # WindowViewer shows it

    def __init__(self, size=(1280, 720), camera: Optional[Camera] = None, color_mode: str = "material",
                 background=BACKGROUND, floor: bool = True, floor_size_m: float = 20.0, cell_shading: bool = True,
                 inflate_m: float = 2e-4, title: str = "Shatterbox"):
        if color_mode not in COLOR_MODES:
            raise ValueError(f"colour mode {color_mode!r} is not one of {', '.join(COLOR_MODES)}")
        self.size = (int(size[0]), int(size[1]))
        self.camera = camera
        self.color_mode = color_mode
        self.background = tuple(map(float, background))
        self.floor = floor
        self.floor_size_m = float(floor_size_m)
        self.cell_shading = cell_shading
        self.inflate_m = float(inflate_m)
        self.title = title
        self.timings: dict = {}
        self._window = None
        self._model = None
        self._colour_key = None
        self._drawn = False

    # --- setup --------------------------------------------------------------------------------
    def _open(self):
        ti = _ti()
        from sim.runtime import current_arch
        if current_arch() is None:
            raise RuntimeError("Taichi is not initialised: make the Simulation before drawing it")
        from sim.vulkan_layer import enable
        enable()  # GGUI's Vulkan instance is created with the window
        try:
            self._window = ti.ui.Window(self.title, self.size, vsync=False, show_window=self.show_window)
        except Exception as exc:  # noqa: BLE001  (GGUI raises plain RuntimeError/Exception)
            raise RuntimeError(f"{NO_VULKAN}: {exc}") from exc
        self._canvas = self._window.get_canvas()
        self._scene = self._window.get_scene()
        self._ti_camera = ti.ui.Camera()

    def _bind(self, sim):
        """Allocate the render buffers of a model (once per model)."""
        ti = _ti()
        md = sim.model
        self._model = md
        self._colour_key = None
        self._debris_mesh = None
        self.cells = (CellMesh(md.cells, inflate_m=self.inflate_m, face_bonds=cell_face_bonds(md))
                      if md.cells is not None else None)
        if self.cells is None:  # explicit elements: spheres of the element radius
            self._elem_centres = ti.Vector.field(3, ti.f32, md.n_elements)
            self._elem_colours = ti.Vector.field(3, ti.f32, md.n_elements)
        self._warmups = WARMUP_RENDERS
        self._no_debris = ti.Vector.field(3, ti.f32, 3)
        self._no_debris.from_numpy(np.array([[0.0, -1e3, 0.0]] * 3, np.float32))
        nb = sim.state.n_balls
        self._ball_centres = ti.Vector.field(3, ti.f32, nb)
        self._ball_radii = ti.field(ti.f32, nb)
        self._floor = None
        if self.floor and md.scene.floor.enabled:
            self._floor = ti.Vector.field(3, ti.f32, 6)
            self._floor_normals = ti.Vector.field(3, ti.f32, 6)
            c = np.zeros(3) if md.box_lo is None else 0.5 * (md.box_lo + md.box_hi)
            h, s = md.scene.floor.height_m - 1e-4, 0.5 * self.floor_size_m  # a hair below the cells' bottom faces
            quad = np.array([[-s, h, -s], [-s, h, s], [s, h, s], [-s, h, -s], [s, h, s], [s, h, -s]])
            quad[:, [0, 2]] += c[[0, 2]]
            self._floor.from_numpy(quad.astype(np.float32))
            self._floor_normals.from_numpy(np.tile([0.0, 1.0, 0.0], (6, 1)).astype(np.float32))
        if self.camera is None:  # the scene's [camera]
            self.camera = Camera.for_model(md, aspect=self.size[0] / self.size[1])

    # --- frames -------------------------------------------------------------------------------
    def begin(self) -> None:
        self._drawn = False

    def draw(self, sim) -> None:
        if self._window is None:
            self._open()
        if self._model is not sim.model:
            self._bind(sim)
        t0 = time.perf_counter()
        st = sim.state
        key = self.color_mode if self.color_mode == "material" else None  # material colours never change
        colours = None
        if key is None or key != self._colour_key:
            colours = element_colours(sim, self.color_mode)
            if self.cell_shading and self.color_mode != "material":
                colours = colours * cell_shade(len(colours))[:, None]
            self._colour_key = key
        if self.cells is not None:
            self._cell_corners = self.cells.update_visible(st, self.camera.position, colours)
        else:
            self._elem_centres.from_numpy(st.elem_pos.to_numpy().astype(np.float32))
            if colours is not None:
                self._elem_colours.from_numpy(colours)
        active = st.ball_active.to_numpy().astype(bool)
        k = int(active.sum())
        centres = np.zeros((st.n_balls, 3), np.float32)
        centres[:, 1] = -1e3  # unused slots: far below, radius 0
        radii = np.zeros(st.n_balls, np.float32)
        centres[:k] = st.ball_pos.to_numpy()[active]
        radii[:k] = st.ball_radius.to_numpy()[active]
        self._ball_centres.from_numpy(centres)
        self._ball_radii.from_numpy(radii)
        debris_vertices = self._update_debris(sim)
        _ti().sync()
        t1 = time.perf_counter()
        self._submit(sim, k, debris_vertices)
        if self._warmups:  # see WARMUP_RENDERS
            for _ in range(self._warmups):
                self._window.get_image_buffer_as_numpy()
                self._submit(sim, k, debris_vertices)
            self._warmups = 0
        self.timings = {"update": t1 - t0, "submit": time.perf_counter() - t1}
        self._drawn = True

    def _submit(self, sim, k: int, debris_vertices: int):
        """Put this frame's draw calls into the GGUI scene and canvas."""
        scene = self._scene
        self.camera.apply(self._ti_camera)
        scene.set_camera(self._ti_camera)
        scene.ambient_light(AMBIENT)
        scene.point_light(pos=LIGHT_POS, color=LIGHT_COLOUR)
        # The same draw calls in the same order every frame, empty ones included: GGUI 1.7 reuses
        # its renderables by call order, and a call appearing mid-run (the first ball, the first
        # debris) intermittently dropped the wall or the floor from every later frame.
        if self.cells is not None:
            scene.mesh(self.cells.vertices, normals=self.cells.normals, per_vertex_color=self.cells.corner_colours,
                       vertex_count=self._cell_corners)
        else:
            scene.particles(self._elem_centres, radius=float(sim.model.elem_radius), per_vertex_color=self._elem_colours)
        if self._floor is not None:
            scene.mesh(self._floor, normals=self._floor_normals, color=FLOOR_COLOUR)
        if self.cells is not None:
            if debris_vertices:
                dm = self._debris_mesh
                scene.mesh(dm.vertices, normals=dm.normals, per_vertex_color=dm.corner_colours,
                           vertex_count=debris_vertices)
            else:  # one degenerate triangle: nothing to see, but the call is there
                scene.mesh(self._no_debris, normals=self._no_debris, color=FLOOR_COLOUR)
        scene.particles(self._ball_centres, radius=0.05, color=BALL_COLOUR, per_vertex_radius=self._ball_radii,
                        index_count=max(k, 1))
        self._canvas.set_background_color(self.background)
        self._canvas.scene(scene)

    def _update_debris(self, sim) -> int:
        """Fill the debris buffer (one chip per piece) when the simulation sheds debris; returns
        the corners to draw (0: none, or a model without cells, whose debris are not drawn)."""
        debris = getattr(sim, "debris", None)
        if debris is None or self.cells is None or debris.count[None] == 0:
            return 0
        if self._debris_mesh is None or self._debris_mesh.debris is not debris:
            self._debris_mesh = DebrisMesh(self.cells, debris)
        self._debris_mesh.update(self.camera.position)
        return self._debris_mesh.vertex_count

    def frame(self) -> np.ndarray:
        """The frame drawn since `begin` as (H, W, 3) uint8, rows from the top."""
        if self._window is None:
            raise RuntimeError("nothing drawn yet: call draw(sim) before frame()")
        if not self._drawn:  # an empty frame: just the background
            self._canvas.set_background_color(self.background)
        t0 = time.perf_counter()
        buf = self._window.get_image_buffer_as_numpy()  # (W, H, 4) float in [0, 1], origin bottom left
        t1 = time.perf_counter()
        img = np.empty((buf.shape[1], buf.shape[0], 3), np.uint8)
        window_image_to_rgb8(buf, img)
        self.timings.update(render_readback=t1 - t0, convert=time.perf_counter() - t1)
        self._drawn = False
        return img

    def render(self, sim) -> np.ndarray:
        """begin + draw + frame."""
        self.begin()
        self.draw(sim)
        return self.frame()

    def close(self) -> None:
        if self._window is not None:
            self._window.destroy()
        self._window = None
        self._model = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class WindowViewer(OffscreenViewer):
    """The same drawing in a visible GGUI window (the sandbox app): `open()` it, then per frame
    `begin()`, `draw(sim)`, draw any GUI on `window.get_gui()`, and `show()`."""

    show_window = True

    def open(self):
        if self._window is None:
            self._open()
        return self._window

    @property
    def window(self):
        return self._window

    def show(self):
        self._window.show()
        self._drawn = False


def save_png(image: np.ndarray, path) -> None:
    """Write an (H, W, 3) uint8 frame to a PNG (Pillow)."""
    from PIL import Image
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(path)
