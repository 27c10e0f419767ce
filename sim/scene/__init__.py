"""The scene: the static description of a run (dataclasses with units, ranges and docs), its TOML
file format, and the brittleness maps painted on it. Nothing here touches Taichi or moves in time."""
from sim.scene.spec import *  # noqa: F401,F403  (the scene's dataclasses: `from sim.scene import FractureSpec`)
from sim.scene.spec import SECTIONS, Scene, SceneError, check_value, validate_scene  # noqa: F401
