"""ExportData -> USD (.usd / .usdc: binary crate, .usda: text), with usd-core.

The stage (metres: metersPerUnit = 1, upAxis = Y; timeCodesPerSecond = framesPerSecond = the
scene's frame rate, so time code k is frame k at k / fps s):

    /World                             Xform, the default prim; variant set `colorMode`
      Wall/element_00042               Xform: xformOp:translate (float3) and xformOp:orient (quatf),
                                       time-sampled every frame
        cell                           Mesh: the element's Voronoi cell in its body frame, faceted
                                       (subdivisionScheme none); primvars:displayColor, and the
                                       constant primvars shatterbox:element, :fragmentId (at the
                                       last frame), :bondLevel (mean), :breakTime (s; absent when
                                       no bond broke), :hard (in the painted hard region)
      Balls/ball_00                    Sphere of the ball's radius, translate/orient samples,
                                       visibility: invisible until launched
      Debris                           PointInstancer of one chip prototype: positions,
                                       orientations, scales, ids (one per piece: stable across
                                       frames) and a per-instance displayColor, per frame

The `colorMode` variants (material, map, fragment, level, strength) set every cell's displayColor;
the selected one is the export's colour mode. Houdini (Solaris / LOPs), Blender, usdview and
Omniverse read the transforms and primvars as they are.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from app.export.frames import ExportData
from app.render.colours import BALL_COLOUR, DEBRIS_SHADE
from sim.measure.io import write_path_atomically


def _usd():
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    return Gf, Sdf, Usd, UsdGeom, Vt


def build_stage(data: ExportData):
    """The export as an in-memory Usd.Stage."""
    Gf, Sdf, Usd, UsdGeom, Vt = _usd()
    stage = Usd.Stage.CreateInMemory(f"{data.scene_name}.usda")
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    stage.SetTimeCodesPerSecond(data.fps)
    stage.SetFramesPerSecond(data.fps)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(max(data.n_frames - 1, 0))
    world = UsdGeom.Xform.Define(stage, "/World").GetPrim()
    stage.SetDefaultPrim(world)
    # layer metadata dictionaries hold scalars and typed arrays: lists become comma-separated text
    stage.GetRootLayer().customLayerData = {"shatterbox": {
        k: ", ".join(map(str, v)) if isinstance(v, (list, tuple)) else v for k, v in data.info.items() if v is not None}}
    frames = range(data.n_frames)
    samples = []  # (xform op, (F, k) values, Gf type): written at the end, in one Sdf change block

    UsdGeom.Scope.Define(stage, "/World/Wall")
    n = data.n_elements
    meshes = []
    for i in range(n):
        path = f"/World/Wall/element_{i:05d}"
        xf = UsdGeom.Xform.Define(stage, path)
        samples.append((xf.AddTranslateOp(UsdGeom.XformOp.PrecisionFloat), data.elem_pos[:, i], Gf.Vec3f))
        samples.append((xf.AddOrientOp(UsdGeom.XformOp.PrecisionFloat), _unit(data.elem_quat[:, i]), Gf.Quatf))
        if data.cells is not None:
            vertices, triangles = data.cells.cell(i)
            mesh = UsdGeom.Mesh.Define(stage, f"{path}/cell")
            mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(vertices.astype(np.float32)))
            mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(triangles), 3, np.int32)))
            mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(triangles.astype(np.int32).ravel()))
            mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([vertices.min(0), vertices.max(0)]).astype(np.float32)))
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            gprim = mesh
        else:
            gprim = UsdGeom.Sphere.Define(stage, f"{path}/cell")
            gprim.CreateRadiusAttr(data.element_radius_m)
            r = data.element_radius_m
            gprim.CreateExtentAttr([(-r, -r, -r), (r, r, r)])
        pv = UsdGeom.PrimvarsAPI(gprim)
        extras = data.element_extras(i)
        pv.CreatePrimvar("shatterbox:element", Sdf.ValueTypeNames.Int, UsdGeom.Tokens.constant).Set(i)
        pv.CreatePrimvar("shatterbox:fragmentId", Sdf.ValueTypeNames.Int, UsdGeom.Tokens.constant).Set(
            extras["fragment_id"])
        if "bond_level" in extras:
            pv.CreatePrimvar("shatterbox:bondLevel", Sdf.ValueTypeNames.Float, UsdGeom.Tokens.constant).Set(
                extras["bond_level"])
        if "break_time_s" in extras:
            pv.CreatePrimvar("shatterbox:breakTime", Sdf.ValueTypeNames.Float, UsdGeom.Tokens.constant).Set(
                extras["break_time_s"])
        if "hard" in extras:
            pv.CreatePrimvar("shatterbox:hard", Sdf.ValueTypeNames.Bool, UsdGeom.Tokens.constant).Set(extras["hard"])
        meshes.append(gprim)

    UsdGeom.Scope.Define(stage, "/World/Balls")
    for j, radius in enumerate(data.ball_radius):
        ball = UsdGeom.Sphere.Define(stage, f"/World/Balls/ball_{j:02d}")
        ball.CreateRadiusAttr(float(radius))
        ball.CreateExtentAttr([(-radius,) * 3, (radius,) * 3])
        ball.CreateDisplayColorAttr([BALL_COLOUR])
        samples.append((ball.AddTranslateOp(UsdGeom.XformOp.PrecisionFloat), data.ball_pos[:, j], Gf.Vec3f))
        samples.append((ball.AddOrientOp(UsdGeom.XformOp.PrecisionFloat), _unit(data.ball_quat[:, j]), Gf.Quatf))
        visibility = ball.CreateVisibilityAttr()
        for k in frames:
            visibility.Set(UsdGeom.Tokens.inherited if data.ball_visible[k, j] else UsdGeom.Tokens.invisible, k)

    if data.debris is not None and data.debris.owner.size:
        _debris(stage, data)

    # the per-frame transforms straight into the layer: 4x faster than through the Usd API,
    # whose every Set notifies the stage (an Sdf change block may not wrap Usd calls)
    layer = stage.GetRootLayer()
    with Sdf.ChangeBlock():
        for op, values, gf_type in samples:
            path = op.GetAttr().GetPath()
            for k, v in enumerate(values.tolist()):
                layer.SetTimeSample(path, k, gf_type(*v))

    # the colour modes as variants of /World, each an `over` of every cell's displayColor, written
    # as Sdf specs (through the Usd API each variant's edits recompose the stage: 2 s of 5)
    with Sdf.ChangeBlock():
        world_spec = layer.GetPrimAtPath("/World")
        variant_set = Sdf.VariantSetSpec(world_spec, "colorMode")
        for mode, colours in data.colours.items():
            Sdf.VariantSpec(variant_set, mode)
            root = Sdf.Path(f"/World{{colorMode={mode}}}")
            for i, gprim in enumerate(meshes):
                spec = Sdf.CreatePrimInLayer(layer, root.AppendPath(gprim.GetPath().MakeRelativePath("/World")))
                attr = Sdf.AttributeSpec(spec, "primvars:displayColor", Sdf.ValueTypeNames.Color3fArray)
                attr.default = Vt.Vec3fArray([Gf.Vec3f(*map(float, colours[i]))])
        world_spec.variantSetNameList.Prepend("colorMode")
        world_spec.variantSelections["colorMode"] = data.color_mode
    return stage


def _unit(quat) -> np.ndarray:
    """(F, 4) float64 unit quaternions (w, x, y, z): Gf.Quatf takes the real part first."""
    q = np.asarray(quat, np.float64)
    return q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-30)


def _debris(stage, data: ExportData):
    Gf, Sdf, Usd, UsdGeom, Vt = _usd()
    d = data.debris
    inst = UsdGeom.PointInstancer.Define(stage, "/World/Debris")
    UsdGeom.Scope.Define(stage, "/World/Debris/Prototypes")
    chip = UsdGeom.Mesh.Define(stage, "/World/Debris/Prototypes/chip")
    chip.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(d.chip_vertices.astype(np.float32)))
    chip.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(d.chip_triangles), 3, np.int32)))
    chip.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(d.chip_triangles.astype(np.int32).ravel()))
    chip.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([d.chip_vertices.min(0), d.chip_vertices.max(0)]).astype(np.float32)))
    chip.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    inst.CreatePrototypesRel().SetTargets([chip.GetPath()])
    attrs = {name: getattr(inst, f"Create{name}Attr")() for name in
             ("Positions", "Orientations", "Scales", "ProtoIndices", "Ids")}
    colour = UsdGeom.PrimvarsAPI(inst).CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray,
                                                     UsdGeom.Tokens.vertex)
    owner_colour = data.colours[data.color_mode][d.owner] * DEBRIS_SHADE
    for k in range(data.n_frames):
        shown = np.flatnonzero(d.visible[k])
        quat = d.quat[k, shown].astype(np.float64)
        quat /= np.maximum(np.linalg.norm(quat, axis=1, keepdims=True), 1e-30)
        attrs["Positions"].Set(Vt.Vec3fArray.FromNumpy(d.pos[k, shown].astype(np.float32)), k)
        # a GfQuath is laid out imaginary first: FromNumpy reads (x, y, z, w) rows
        attrs["Orientations"].Set(Vt.QuathArray.FromNumpy(quat[:, [1, 2, 3, 0]].astype(np.float16)), k)
        attrs["Scales"].Set(Vt.Vec3fArray.FromNumpy(np.repeat(d.scale[k, shown, None], 3, axis=1).astype(np.float32)), k)
        attrs["ProtoIndices"].Set(Vt.IntArray.FromNumpy(np.zeros(len(shown), np.int32)), k)
        attrs["Ids"].Set(Vt.Int64Array.FromNumpy(shown.astype(np.int64)), k)
        colour.Set(Vt.Vec3fArray.FromNumpy(owner_colour[shown].astype(np.float32)), k)


def write_usd(data: ExportData, path) -> Path:
    """Write the stage to path (.usd/.usdc crate, .usda text), atomically; returns the path."""
    path = Path(path)
    stage = build_stage(data)
    args = {"format": "usdc"} if path.suffix.lower() == ".usd" else {}  # .usd could be either: crate

    def export(tmp):
        if not stage.GetRootLayer().Export(tmp, args=args):
            raise OSError(f"USD could not write {path}")
    return write_path_atomically(path, export, suffix=path.suffix)
