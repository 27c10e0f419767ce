"""The app's memory growth, without the app: resident memory (VmRSS) of a bare Taichi GGUI loop in
a hidden window, per frame, with 0, 1 and 4 draw calls a frame (the app's window makes 4: cells,
floor, debris, balls).

    python bench/ggui_draw_leak.py [--frames 150] [--out bench/results/ggui_draw_leak.json]

Each case runs in its own process, without and with sim/vulkan_layer (which the app enables).
GGUI (Taichi 1.7) makes a new renderable, pipeline bind and uniform buffer for every draw call
of every frame; on software Vulkan (Mesa 22.3 lavapipe, Debian 12) each such draw leaves ~0.3 MB allocated for good (2026-12-16: 0.00, 0.31 and 1.19 MB
a frame for 0, 1 and 4 draws). heaptrack puts the allocations on lavapipe's queue thread, in
libvulkan_lvp.so; Mesa 22.3 compiles a shader variant with the uniforms inlined at each pipeline
bind (lvp_execute.c, update_inline_shader_state) and neither caches nor frees it, which fits.
Nothing on the app's side frees it: memory grows with draw calls x frames, whatever is drawn.
Mesa 25.0 (Debian bookworm-backports) keeps only 0.000, 0.004 and 0.016 MB a frame (2026-12-16),
the draws' descriptor sets (Taichi frees them a pool at a time, and lavapipe never fills a pool);
with the layer 0.000, -0.000 and -0.001 (2026-12-25; bench/results/ggui_draw_leak.json, Mesa
22.3's in ggui_draw_leak_mesa22.json). Writes the MB per frame of each case.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bench.results_io import RESULTS, mesa_version, stamped, write_results  # noqa: E402

CASE = """
import sys, numpy as np, taichi as ti
if sys.argv[3] == "1":
    from sim.vulkan_layer import enable
    enable()
ti.init(arch=ti.cpu, log_level=ti.ERROR, offline_cache_max_size_of_files=1 << 30)
draws, frames = int(sys.argv[1]), int(sys.argv[2])
def rss():
    return int([l for l in open('/proc/self/status') if l.startswith('VmRSS')][0].split()[1]) / 1024
w = ti.ui.Window('leak', (320, 180), show_window=False)
canvas, scene = w.get_canvas(), w.get_scene()
cam = ti.ui.Camera(); cam.position(0, 0, 3); cam.lookat(0, 0, 0)
v = ti.Vector.field(3, ti.f32, 3000); v.from_numpy(np.random.default_rng(0).random((3000, 3), np.float32))
samples = []
for f in range(frames):
    scene.set_camera(cam); scene.ambient_light((0.5, 0.5, 0.5)); scene.point_light((1, 1, 1), (1, 1, 1))
    for d in range(draws):
        if d == 3:
            scene.particles(v, radius=0.01)
        else:
            scene.mesh(v, normals=v, per_vertex_color=v)
    canvas.scene(scene)
    w.get_image_buffer_as_numpy()
    samples.append(rss())
print(samples[frames // 5], samples[-1])
"""


def run_case(draws: int, frames: int, layer: bool) -> dict:
    env = {**os.environ, "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS", "1"), "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-c", CASE, str(draws), str(frames), "1" if layer else "0"],
                         capture_output=True, text=True, env=env, timeout=600, check=True)
    first, last = map(float, res.stdout.split()[-2:])
    counted = frames - 1 - frames // 5   # frames after the first fifth (warm-up: pipelines, caches)
    return {"draws_per_frame": draws, "vulkan_layer": layer, "frames": frames, "rss_mb_at_fifth": round(first, 1), "rss_mb_end": round(last, 1),
            "mb_per_frame": round((last - first) / counted, 3)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=150)
    p.add_argument("--out", default=str(RESULTS / "ggui_draw_leak.json"))
    args = p.parse_args(argv)
    import taichi
    cases = [run_case(d, args.frames, layer) for layer in (False, True) for d in (0, 1, 4)]
    write_results(args.out, stamped(taichi=".".join(map(str, taichi.__version__)), mesa_vulkan_drivers=mesa_version(),
                                    cases=cases))


if __name__ == "__main__":
    main()
