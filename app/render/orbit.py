"""An orbit camera for the interactive app: yaw/pitch/distance around a target, pan and zoom.

The eye sits at target + distance x (cos pitch sin yaw, sin pitch, cos pitch cos yaw): yaw 0 and
pitch 0 look from +z towards -z (at the wall's front face), positive pitch looks down from above.
Up is always +y, so pitch stays within +-89 degrees (the view would flip at +-90). Pure numpy;
`camera()` gives the `app.render.scene_draw.Camera` to draw with.
"""
from __future__ import annotations

import math

import numpy as np

MIN_DISTANCE_M = 0.05
MAX_DISTANCE_M = 100.0
MAX_PITCH_DEG = 89.0


class OrbitCamera:
    def __init__(self, target=(0.0, 0.0, 0.0), yaw_deg: float = 0.0, pitch_deg: float = 0.0,
                 distance_m: float = 1.0, fov_deg: float = 45.0):
        if not distance_m > 0.0:
            raise ValueError(f"orbit distance must be positive, got {distance_m} m")
        self.target = np.array(target, dtype=np.float64).reshape(3)
        self.yaw_deg = float(yaw_deg)
        self.pitch_deg = float(np.clip(pitch_deg, -MAX_PITCH_DEG, MAX_PITCH_DEG))
        self.distance_m = float(distance_m)
        self.fov_deg = float(fov_deg)   # vertical, as Camera
        self._home = (self.target.copy(), self.yaw_deg, self.pitch_deg, self.distance_m, self.fov_deg)

    @classmethod
    def from_camera(cls, camera) -> "OrbitCamera":
        """Orbit around `camera.lookat` through `camera.position` (camera.up is taken as +y)."""
        target = np.asarray(camera.lookat, dtype=np.float64)
        offset = np.asarray(camera.position, dtype=np.float64) - target
        # atan2 rather than asin: accurate near the horizon as well, for an exact round trip
        pitch = math.degrees(math.atan2(offset[1], math.hypot(offset[0], offset[2])))
        yaw = math.degrees(math.atan2(offset[0], offset[2]))
        return cls(target, yaw, pitch, float(np.linalg.norm(offset)), camera.fov_deg)

    @property
    def position(self) -> np.ndarray:
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        direction = np.array([math.cos(pitch) * math.sin(yaw), math.sin(pitch), math.cos(pitch) * math.cos(yaw)])
        return self.target + self.distance_m * direction

    def camera(self):
        """The current view as an `app.render.scene_draw.Camera`."""
        from app.render.scene_draw import Camera   # app.render.scene_draw imports Taichi; keep this module importable without it
        return Camera(tuple(self.position.tolist()), tuple(self.target.tolist()), (0.0, 1.0, 0.0), self.fov_deg)

    def orbit(self, d_yaw_deg: float, d_pitch_deg: float):
        """Turn around the target; pitch is clamped to +-89 degrees, the distance is kept."""
        self.yaw_deg = math.remainder(self.yaw_deg + d_yaw_deg, 360.0)
        self.pitch_deg = float(np.clip(self.pitch_deg + d_pitch_deg, -MAX_PITCH_DEG, MAX_PITCH_DEG))

    def pan(self, dx: float, dy: float):
        """Move target and eye together along the view's right (dx) and up (dy) vectors, in units
        of the view height at the target's distance (dx = 0.1: a tenth of the screen height)."""
        right, up, _ = self.camera().basis()
        view_height = 2.0 * self.distance_m * math.tan(math.radians(self.fov_deg) / 2)
        self.target = self.target + view_height * (dx * right + dy * up)

    def zoom(self, factor: float):
        """Distance x factor (< 1 moves closer), clamped to [0.05, 100] m."""
        if not factor > 0.0:
            raise ValueError(f"zoom factor must be positive, got {factor}")
        self.distance_m = float(np.clip(self.distance_m * factor, MIN_DISTANCE_M, MAX_DISTANCE_M))

    def reset(self):
        """Back to the view this orbit camera was made with."""
        target, self.yaw_deg, self.pitch_deg, self.distance_m, self.fov_deg = self._home
        self.target = target.copy()
