"""Draw frames of an exported glTF file, from the file alone (no simulation): what a viewer
that opens the .glb sees. The file is read with pygltflib (`app.export.read.GltfFile`), each
element, ball and debris node posed at the frame, and the triangles drawn with Taichi GGUI
offscreen, lit as the recorder lights the simulation.

    python examples/view_export.py recordings/default.glb --frames 0,45,90 --out docs/img/export_view.png
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.export.read import GltfFile  # noqa: E402
from app.render.scene_draw import Camera  # noqa: E402
from app.render.viewers import AMBIENT, BACKGROUND, FLOOR_COLOUR, LIGHT_COLOUR, LIGHT_POS  # noqa: E402


def srgb(linear):
    c = np.asarray(linear, dtype=np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def render(gltf: GltfFile, frames, size=(960, 540), variant=None) -> list:
    import taichi as ti
    from sim.runtime import OFFLINE_CACHE_BYTES
    ti.init(arch=ti.cpu, log_level=ti.ERROR, offline_cache_max_size_of_files=OFFLINE_CACHE_BYTES)
    window = ti.ui.Window("export", size, show_window=False, vsync=False)
    canvas, scene, camera = window.get_canvas(), window.get_scene(), ti.ui.Camera()
    first, _ = gltf.world_triangles(0, include=("element",))
    lo, hi = first.reshape(-1, 3).min(0), first.reshape(-1, 3).max(0)
    view = Camera.framing(lo, hi, aspect=size[0] / size[1])
    floor = np.array([[-5, 0, -5], [-5, 0, 5], [5, 0, 5], [-5, 0, -5], [5, 0, 5], [5, 0, -5]], np.float32)
    floor[:, 1] = lo[1] - 1e-4
    floor_v = ti.Vector.field(3, ti.f32, 6)
    floor_v.from_numpy(floor)
    images = []
    for frame in frames:
        tris, colours = gltf.world_triangles(frame, variant=variant)
        n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
        v = ti.Vector.field(3, ti.f32, 3 * len(tris))
        nv = ti.Vector.field(3, ti.f32, 3 * len(tris))
        cv = ti.Vector.field(3, ti.f32, 3 * len(tris))
        v.from_numpy(tris.reshape(-1, 3).astype(np.float32))
        nv.from_numpy(np.repeat(n, 3, axis=0).astype(np.float32))
        cv.from_numpy(np.repeat(srgb(colours), 3, axis=0).astype(np.float32))
        for _ in range(3):  # GGUI on lavapipe: the first renders of a window can come back blank
            view.apply(camera)
            scene.set_camera(camera)
            scene.ambient_light(AMBIENT)
            scene.point_light(pos=LIGHT_POS, color=LIGHT_COLOUR)
            scene.mesh(floor_v, color=FLOOR_COLOUR, two_sided=True)
            scene.mesh(v, normals=nv, per_vertex_color=cv)
            canvas.set_background_color(BACKGROUND)
            canvas.scene(scene)
            image = window.get_image_buffer_as_numpy()
        # (W, H, 4) floats, origin bottom left -> (H, W, 3) uint8 rows from the top
        images.append(np.ascontiguousarray((np.clip(image[:, ::-1, :3], 0, 1) * 255 + 0.5).astype(np.uint8).transpose(1, 0, 2)))
    return images


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", help="an exported .glb or .gltf")
    p.add_argument("--frames", default="0,-1", help="comma-separated frame indices (negative: from the end)")
    p.add_argument("--out", default="export_view.png", help="PNG: the frames side by side")
    p.add_argument("--variant", default=None, help="a colour mode stored in the file (KHR_materials_variants: "
                                                    "material, map, fragment, level, strength); default: the file's")
    args = p.parse_args(argv)
    gltf = GltfFile(args.file)
    count = len(gltf.element_poses()[0])
    frames = [int(f) % count for f in args.frames.split(",")]
    if args.variant is not None and args.variant not in gltf.variants():
        p.error(f"--variant {args.variant!r}: the file has {', '.join(gltf.variants()) or 'no variants'}")
    images = render(gltf, frames, variant=args.variant)
    from PIL import Image, ImageDraw
    strip = Image.fromarray(np.concatenate(images, axis=1))
    draw = ImageDraw.Draw(strip)
    fps = (count - 1) / max(gltf.element_poses()[0][-1], 1e-30) if count > 1 else 0.0
    for j, frame in enumerate(frames):
        draw.text((10 + j * images[0].shape[1], 10), f"{Path(args.file).name}  frame {frame}" + (f"  ({args.variant})" if args.variant else "")
                  + (f"  t = {frame / fps:.2f} s" if fps and math.isfinite(fps) else ""), fill=(235, 235, 235))
    strip.save(args.out)
    print(f"wrote {args.out} ({len(frames)} frames of {args.file})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
