"""Writing rendered frames: MP4 (H.264 through imageio-ffmpeg), GIF (Pillow) or a folder of PNGs."""
from __future__ import annotations

from pathlib import Path

import numpy as np

MP4_QUALITY = 8  # imageio's 0..10 scale (10: best)


class FrameWriter:
    """Appends (H, W, 3) uint8 frames to an MP4, a GIF or a PNG folder; `count` frames written."""

    def __init__(self, kind: str, path: Path, fps: float):
        self.kind, self.path, self.fps, self.count = kind, Path(path), float(fps), 0
        self._writer = None
        if kind == "mp4":
            import imageio.v2 as iio
            # macro_block_size=2: keep the exact (even) size instead of imageio's default resize to multiples of 16
            self._writer = iio.get_writer(self.path, format="FFMPEG", mode="I", fps=self.fps, codec="libx264",
                                          quality=MP4_QUALITY, macro_block_size=2, pixelformat="yuv420p",
                                          ffmpeg_log_level="error")
        elif kind == "gif":
            import imageio.v2 as iio
            self._writer = iio.get_writer(self.path, mode="I", duration=1000.0 / self.fps, loop=0)
        elif kind == "png":
            self.path.mkdir(parents=True, exist_ok=True)
            for old in self.path.glob("frame_*.png"):  # a re-recording into the same folder: no stale frames
                old.unlink()
        else:
            raise ValueError(f"unknown output kind {kind!r}")

    def append(self, image: np.ndarray):
        if self.kind == "png":
            from app.render.viewers import save_png
            save_png(image, self.path / f"frame_{self.count:05d}.png")
        else:
            self._writer.append_data(image)
        self.count += 1

    def close(self):
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()
