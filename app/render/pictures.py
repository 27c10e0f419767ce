"""Quick front-view pictures with Pillow (no GPU, no Taichi): elements as discs coloured by fragment.

Used by the reproduction report and for looking at a state file; the real renderer draws Voronoi
cells (app/ viewers).
"""
from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from app.render.colours import fragment_palette


def front_view(elem_pos, radius, fragment_id=None, colours=None, ball_pos=(), ball_radius=(),
               view=((-0.8, -0.1), (0.8, 1.3)), size=(512, 512), background=(28, 30, 36), title=None):
    """Orthographic view from +z of the region view = ((x0, y0), (x1, y1)) in metres."""
    (x0, y0), (x1, y1) = view
    w, h = size
    scale = min(w / (x1 - x0), h / (y1 - y0))
    img = Image.new("RGB", size, background)
    draw = ImageDraw.Draw(img)
    floor_px = h - (0.0 - y0) * scale
    draw.rectangle([0, floor_px, w, h], fill=(60, 58, 54))
    pos = np.asarray(elem_pos, dtype=np.float64)
    if colours is None:
        ids = np.zeros(len(pos), dtype=int) if fragment_id is None else np.asarray(fragment_id)
        colours = fragment_palette(ids) * 255.0  # the renderer's palette: fragments look alike in both
    order = np.argsort(pos[:, 2])  # back to front
    r_px = max(radius * scale, 1.0)
    for i in order:
        u, v = (pos[i, 0] - x0) * scale, h - (pos[i, 1] - y0) * scale
        shade = np.clip(0.75 + 2.0 * pos[i, 2], 0.5, 1.0)  # nearer is brighter
        c = tuple(int(x) for x in np.asarray(colours[i], dtype=float) * shade)
        draw.ellipse([u - r_px, v - r_px, u + r_px, v + r_px], fill=c)
    for p, r in zip(ball_pos, ball_radius):
        u, v, rr = (p[0] - x0) * scale, h - (p[1] - y0) * scale, r * scale
        draw.ellipse([u - rr, v - rr, u + rr, v + rr], fill=(90, 95, 110), outline=(200, 205, 220))
    if title:
        draw.text((6, 4), title, fill=(235, 235, 235))
    return img


def state_picture(state: dict, radius: float, **kw) -> Image.Image:
    act = state.get("ball_active", np.zeros(0, bool))
    return front_view(state["elem_pos"], radius, state.get("fragment_id"),
                      ball_pos=state["ball_pos"][act] if len(act) else (),
                      ball_radius=state["ball_radius"][act] if len(act) else (), **kw)
