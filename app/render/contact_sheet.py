"""Contact sheets: the final frames of many runs in one grid PNG, each under a short label (Pillow).

The pictures carry the sheet; the text stays small: a title bar (what the runs share), and under
each picture what sets the run apart (wrapped onto at most three lines) and one line of its main
results. A run without
a picture (it failed before its first frame) gets a dark red panel with the reason, so a sheet
always has one cell per run, in order. Frames of different sizes are scaled to one cell width.
Uses PIL's default font (scalable when Pillow has FreeType, else its small bitmap font).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from PIL import Image, ImageDraw, ImageFont

BACKGROUND = (22, 24, 29)
PANEL = (34, 37, 44)
FAILED_PANEL = (74, 30, 32)
TITLE_COLOUR = (240, 240, 240)
LABEL_COLOUR = (228, 228, 228)
DETAIL_COLOUR = (150, 156, 168)
FAILED_COLOUR = (255, 140, 130)
MAX_CELL_WIDTH = 400   # px: a 1280x720 video still gives a sheet one can take in at a glance
MIN_CELL_WIDTH = 240   # px: room for a label under small test frames
MAX_LABEL_LINES = 3
GAP = 10               # px between cells and around the sheet
LABEL_SIZE, DETAIL_SIZE, TITLE_SIZE = 14, 12, 20


@dataclass
class Cell:
    """One run on the sheet: its final frame (a path, or None), its label pieces (each a parameter,
    wrapped between pieces) and a results line."""
    image: Optional[Path]
    label: list
    detail: str = ""
    failed: bool = False
    lines: list = field(default_factory=list)  # extra lines for the panel of a run without a picture


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # Pillow < 10.1, or without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def _fit(draw: ImageDraw.ImageDraw, text: str, font, width: float) -> str:
    """The text, cut with '...' to fit `width` pixels."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "...", font=font) > width:
        text = text[:-1]
    return text.rstrip() + "..."


def _wrap(draw: ImageDraw.ImageDraw, pieces: list, font, width: float, sep: str = "   ",
          max_lines: int = MAX_LABEL_LINES) -> list:
    """Lines of pieces joined by `sep`, each line as wide as fits, at most `max_lines`."""
    lines = []
    for piece in pieces:
        joined = f"{lines[-1]}{sep}{piece}" if lines else piece
        if lines and draw.textlength(joined, font=font) <= width:
            lines[-1] = joined
        else:
            lines.append(piece)
    if len(lines) > max_lines:
        lines = lines[:max_lines - 1] + [sep.join(lines[max_lines - 1:])]
    return [_fit(draw, line, font, width) for line in lines]


def _line_height(font) -> int:
    left, top, right, bottom = font.getbbox("Ag")
    return bottom + 3


def _open_frame(path: Optional[Path]) -> Optional[Image.Image]:
    if path is None or not Path(path).is_file():
        return None
    try:
        with Image.open(path) as img:
            return img.convert("RGB")
    except OSError:
        return None


def make_contact_sheet(cells: list[Cell], columns: Optional[int] = None, title: str = "",
                       subtitle: str = "") -> Image.Image:
    """The grid image: `columns` cells a row (default: a near-square grid)."""
    fonts = {"label": _font(LABEL_SIZE), "detail": _font(DETAIL_SIZE), "title": _font(TITLE_SIZE)}
    frames = [_open_frame(c.image) for c in cells]
    sizes = [f.size for f in frames if f is not None] or [(320, 240)]
    cell_w = max(MIN_CELL_WIDTH, min(MAX_CELL_WIDTH, max(w for w, _ in sizes)))
    pic_h = max(round(h * cell_w / w) for w, h in sizes)
    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    labels = [_wrap(measure, c.label, fonts["label"], cell_w) for c in cells]
    label_lines = max((len(lines) for lines in labels), default=1)
    label_h = label_lines * _line_height(fonts["label"]) + _line_height(fonts["detail"]) + 6
    n = max(len(cells), 1)
    columns = max(1, min(columns or math.ceil(math.sqrt(n)), n))
    rows = math.ceil(n / columns)
    title_h = 0
    if title or subtitle:
        title_h = _line_height(fonts["title"]) + (_line_height(fonts["detail"]) if subtitle else 0) + GAP
    sheet = Image.new("RGB", (GAP + columns * (cell_w + GAP), GAP + title_h + rows * (pic_h + label_h + GAP)), BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    text_w = sheet.width - 2 * GAP
    if title:
        draw.text((GAP, GAP), _fit(draw, title, fonts["title"], text_w), font=fonts["title"], fill=TITLE_COLOUR)
    if subtitle:
        draw.text((GAP, GAP + _line_height(fonts["title"])), _fit(draw, subtitle, fonts["detail"], text_w),
                  font=fonts["detail"], fill=DETAIL_COLOUR)
    for index, (cell, frame, label) in enumerate(zip(cells, frames, labels)):
        x = GAP + (index % columns) * (cell_w + GAP)
        y = GAP + title_h + (index // columns) * (pic_h + label_h + GAP)
        _draw_picture(sheet, draw, cell, frame, (x, y, cell_w, pic_h), fonts)
        text_y = y + pic_h + 4
        for line in label:
            draw.text((x, text_y), line, font=fonts["label"], fill=LABEL_COLOUR)
            text_y += _line_height(fonts["label"])
        draw.text((x, text_y), _fit(draw, cell.detail, fonts["detail"], cell_w), font=fonts["detail"],
                  fill=FAILED_COLOUR if cell.failed else DETAIL_COLOUR)
    return sheet


def _draw_picture(sheet, draw, cell: Cell, frame, box, fonts):
    x, y, w, h = box
    draw.rectangle([x, y, x + w - 1, y + h - 1], fill=FAILED_PANEL if frame is None and cell.failed else PANEL)
    if frame is not None:
        scale = min(w / frame.width, h / frame.height)
        thumb = frame.resize((max(1, round(frame.width * scale)), max(1, round(frame.height * scale))), Image.LANCZOS)
        sheet.paste(thumb, (x + (w - thumb.width) // 2, y + (h - thumb.height) // 2))
        if cell.failed:  # a picture of a run that stopped part-way: say so on it
            draw.rectangle([x, y, x + w - 1, y + h - 1], outline=FAILED_COLOUR, width=3)
        return
    line_h = _line_height(fonts["detail"])
    fitting = max(1, (h - 12) // line_h)
    lines = [wrapped for line in (cell.lines or ["no picture"])
             for wrapped in _wrap(draw, line.split(), fonts["detail"], w - 16, " ", fitting)][-fitting:]
    top = y + max(6, (h - line_h * len(lines)) // 2)
    for i, line in enumerate(lines):
        draw.text((x + 8, top + i * line_h), line, font=fonts["detail"], fill=FAILED_COLOUR if cell.failed else DETAIL_COLOUR)


def save_contact_sheet(path, cells: list[Cell], columns: Optional[int] = None, title: str = "",
                       subtitle: str = "") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    make_contact_sheet(cells, columns, title, subtitle).save(path)
    return path
