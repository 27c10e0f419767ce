"""Shatterbox engine: EDEM fracture of bonded-sphere walls (no rendering, no app imports)."""
from .model import Model, build_model
from .scene import (BondSpec, ElementsSpec, FloorSpec, MaterialSpec, Scene, SceneError, Shot, SimSpec,
                    WallSpec, validate_scene)
from .scene_file import load_scene, scene_from_dict
from .simulation import Simulation

__all__ = ["BondSpec", "ElementsSpec", "FloorSpec", "MaterialSpec", "Model", "Scene", "SceneError", "Shot",
           "SimSpec", "Simulation", "WallSpec", "build_model", "load_scene", "scene_from_dict", "validate_scene"]
