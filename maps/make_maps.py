"""Write the sample brittleness maps into maps/ (run: python maps/make_maps.py).

Each map is a 512x512 greyscale PNG, black = hard, white = brittle, drawn with Pillow's ImageDraw
(no fonts, no antialiasing, so pixels are exactly 0 or 255 and the output is deterministic).
The image covers the wall's 1 m front face, so 512 px ~ 1 m and an element of radius 0.017 m is
~9 px in radius (~17 px across). Every hard shape touches the image's bottom row, where the wall
rests on the floor, so the hard piece is supported.

  upper_half_brittle.png  lower half hard, upper half brittle (the paper's first map)
  silhouette.png          a standing armadillo-like figure with thin raised arms, 50 px wide
                          (~3 element diameters), white margin >= 60 px left, right and top
  star.png                a five-pointed star on a plinth
  ring.png                a thick ring on a pedestal
  letters.png             blocky letters "SB" built from rectangles
  tree.png                a trunk with thin forked branches (30-40 px, ~2 element diameters)
  cactus.png              a saguaro: a column with two raised arms
  arch.png                two pillars under a round arch, an opening below it
  lettering.png           "HI" in 44 px strokes, the H's bar a thin bridge
"""
from __future__ import annotations

import sys
from pathlib import Path

from PIL import Image, ImageChops, ImageDraw, ImageOps

SIZE = 512
HARD, BRITTLE = 0, 255
ARM_WIDTH_PX = 50
OUT_DIR = Path(__file__).resolve().parent


def _canvas() -> tuple[Image.Image, ImageDraw.ImageDraw]:
    im = Image.new("L", (SIZE, SIZE), BRITTLE)
    return im, ImageDraw.Draw(im)


def upper_half_brittle() -> Image.Image:
    im, d = _canvas()
    d.rectangle([0, SIZE // 2, SIZE - 1, SIZE - 1], fill=HARD)
    return im


def _stroke(d: ImageDraw.ImageDraw, points, width: int) -> None:
    """A polyline with round joints and ends."""
    d.line(points, fill=HARD, width=width)
    r = width / 2
    for x, y in points:
        d.ellipse([x - r, y - r, x + r, y + r], fill=HARD)


def silhouette() -> Image.Image:
    """Left half of the figure, mirrored onto the right half (the figure is symmetric about x = 255.5)."""
    half, d = _canvas()
    d.ellipse([176, 200, 336, 372], fill=HARD)                       # torso (mirror makes it symmetric)
    d.ellipse([206, 96, 306, 196], fill=HARD)                        # head
    d.rectangle([236, 180, 276, 230], fill=HARD)                     # neck
    d.polygon([(214, 128), (196, 70), (246, 104)], fill=HARD)        # ear
    d.polygon([(184, 330), (244, 330), (240, 486), (190, 486)], fill=HARD)   # leg, 50-60 px wide
    d.rounded_rectangle([166, 476, 244, SIZE + 20], radius=18, fill=HARD)   # foot, cut by the bottom edge
    _stroke(d, [(206, 250), (130, 228), (100, 128)], ARM_WIDTH_PX)  # arm: shoulder, elbow, hand
    d.ellipse([72, 92, 128, 148], fill=HARD)                         # hand (56 px, barely wider than the arm)
    return ImageChops.darker(half, ImageOps.mirror(half))


def star() -> Image.Image:
    import math
    im, d = _canvas()
    cx, cy, outer = 256.0, 300.0, 200.0
    inner = outer * math.sin(math.radians(18)) / math.sin(math.radians(126))   # regular star, ~0.382 R
    pts = []
    for k in range(10):
        a = math.radians(-90 + 36 * k)
        r = outer if k % 2 == 0 else inner
        pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
    d.polygon(pts, fill=HARD)
    foot_y = cy + outer * math.cos(math.radians(36))                  # y of the two lower tips
    d.rectangle([cx - 150, foot_y - 20, cx + 150, SIZE - 1], fill=HARD)   # plinth under both tips
    return im


def ring() -> Image.Image:
    im, d = _canvas()
    cx, cy, outer, inner = 256, 230, 160, 92
    d.ellipse([cx - outer, cy - outer, cx + outer, cy + outer], fill=HARD)
    d.ellipse([cx - inner, cy - inner, cx + inner, cy + inner], fill=BRITTLE)
    d.rectangle([cx - 40, cy + outer - 20, cx + 40, SIZE - 1], fill=HARD)    # pedestal
    d.rectangle([cx - 110, SIZE - 44, cx + 110, SIZE - 1], fill=HARD)        # its foot
    return im


def letters() -> Image.Image:
    """Blocky "SB", strokes 56 px wide, letters 400 px tall standing on the bottom edge."""
    im, d = _canvas()
    t, top, bot = 56, 112, SIZE - 1
    mid = (top + bot) // 2
    # S: x 56..236
    x0, x1 = 56, 236
    d.rectangle([x0, top, x1, top + t - 1], fill=HARD)                  # top bar
    d.rectangle([x0, top, x0 + t - 1, mid + t // 2], fill=HARD)         # upper-left stem
    d.rectangle([x0, mid - t // 2, x1, mid + t // 2], fill=HARD)        # middle bar
    d.rectangle([x1 - t + 1, mid - t // 2, x1, bot], fill=HARD)         # lower-right stem
    d.rectangle([x0, bot - t + 1, x1, bot], fill=HARD)                  # bottom bar
    c = 40                                                              # chamfer the S's bends
    d.polygon([(x0, top), (x0 + c, top), (x0, top + c)], fill=BRITTLE)
    d.polygon([(x1, bot), (x1 - c, bot), (x1, bot - c)], fill=BRITTLE)
    d.polygon([(x0, mid + t // 2), (x0 + c, mid + t // 2), (x0, mid + t // 2 - c)], fill=BRITTLE)
    d.polygon([(x1, mid - t // 2), (x1 - c, mid - t // 2), (x1, mid - t // 2 + c)], fill=BRITTLE)
    # B: x 276..456, with chamfered right corners
    x0, x1 = 276, 456
    d.rectangle([x0, top, x0 + t - 1, bot], fill=HARD)                  # stem
    d.polygon([(x0, top), (x1 - c, top), (x1, top + c), (x1, mid - c // 2), (x1 - c // 2, mid),
               (x1, mid + c // 2), (x1, bot - c), (x1 - c, bot), (x0, bot)], fill=HARD)
    d.rectangle([x0 + t, top + t, x1 - t, mid - t // 2 - 1], fill=BRITTLE)   # upper bowl's hole
    d.rectangle([x0 + t, mid + t // 2 + 1, x1 - t, bot - t], fill=BRITTLE)   # lower bowl's hole
    return im


def tree() -> Image.Image:
    im, d = _canvas()
    _stroke(d, [(256, SIZE + 20), (256, 300)], 64)                              # trunk
    _stroke(d, [(256, 310), (170, 220), (120, 110)], 40)                        # left bough
    _stroke(d, [(170, 220), (215, 120)], 32)                                    # its fork
    _stroke(d, [(256, 300), (350, 210), (400, 100)], 40)                        # right bough
    _stroke(d, [(350, 210), (300, 110)], 32)                                    # its fork
    _stroke(d, [(256, 300), (258, 80)], 36)                                     # leader
    d.rectangle([196, SIZE - 30, 316, SIZE - 1], fill=HARD)                     # root flare
    return im


def cactus() -> Image.Image:
    im, d = _canvas()
    d.rounded_rectangle([216, 70, 296, SIZE + 30], radius=40, fill=HARD)        # column
    _stroke(d, [(236, 330), (130, 330), (130, 170)], 56)                        # left arm, raised
    _stroke(d, [(276, 270), (380, 270), (380, 130)], 56)                        # right arm, raised
    d.rectangle([180, SIZE - 36, 332, SIZE - 1], fill=HARD)                     # base
    return im


def arch() -> Image.Image:
    im, d = _canvas()
    d.rectangle([96, 230, 176, SIZE - 1], fill=HARD)                            # left pillar
    d.rectangle([336, 230, 416, SIZE - 1], fill=HARD)                           # right pillar
    d.pieslice([96, 70, 416, 390], 180, 360, fill=HARD)                         # the arch's crown
    d.pieslice([176, 150, 336, 310], 180, 360, fill=BRITTLE)                    # its opening
    d.rectangle([176, 230, 336, SIZE - 1], fill=BRITTLE)                        # the opening below
    return im


def lettering() -> Image.Image:
    """Blocky "HI", strokes 44 px wide, 380 px tall, standing on the bottom edge."""
    im, d = _canvas()
    t, top, bot = 44, 132, SIZE - 1
    d.rectangle([70, top, 70 + t - 1, bot], fill=HARD)                          # H: left post
    d.rectangle([250, top, 250 + t - 1, bot], fill=HARD)                        # right post
    d.rectangle([70, 300, 250 + t - 1, 300 + t - 1], fill=HARD)                 # the bar
    d.rectangle([380, top, 380 + t - 1, bot], fill=HARD)                        # I: stem
    d.rectangle([344, top, 460, top + t - 1], fill=HARD)                        # serif on top
    d.rectangle([344, bot - t + 1, 460, bot], fill=HARD)                        # serif at the foot
    return im


MAPS = {
    "upper_half_brittle.png": upper_half_brittle,
    "silhouette.png": silhouette,
    "star.png": star,
    "ring.png": ring,
    "letters.png": letters,
    "tree.png": tree,
    "cactus.png": cactus,
    "arch.png": arch,
    "lettering.png": lettering,
}


def main(out_dir: Path = OUT_DIR) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, draw in MAPS.items():
        im = draw()
        assert im.size == (SIZE, SIZE) and im.mode == "L"
        path = out_dir / name
        im.save(path, format="PNG")
        written.append(path)
    return written


if __name__ == "__main__":
    for p in main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT_DIR):
        print(p)
