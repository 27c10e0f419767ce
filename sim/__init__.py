"""Shatterbox engine: EDEM fracture of bonded-sphere walls (no rendering, no app imports).

Taichi is imported only when a model is built or a simulation made, so scene handling loads fast
and prints nothing.
"""
from sim.build.model import Model, build_model
from sim.scene.spec import (BondSpec, DebrisSpec, ElementsSpec, FloorSpec, FractureSpec, MaterialSpec, Scene, SceneError, Shot, SimSpec,
                    WallSpec, validate_scene)
from sim.scene.file import load_scene, scene_from_dict

__all__ = ["BondSpec", "DebrisSpec", "ElementsSpec", "FloorSpec", "FractureSpec", "MaterialSpec", "Model", "Scene", "SceneError", "Shot",
           "SimSpec", "Simulation", "WallSpec", "build_model", "load_scene", "scene_from_dict", "validate_scene"]


def __getattr__(name):
    if name == "Simulation":
        from sim.simulation import Simulation
        return Simulation
    raise AttributeError(f"module 'sim' has no attribute {name!r}")
