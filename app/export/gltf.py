"""ExportData -> glTF 2.0 (.glb: one binary file; .gltf: JSON with its buffer in NAME.bin beside it).

What the file holds (metres, +Y up, as glTF wants and the simulation uses):
- one mesh per Voronoi cell, in its element's body frame (the cells the renderer draws; an
  element without cells, in a scene of explicit elements, is a sphere of its radius);
- one node per element, `element_00042`, whose translation and rotation are animated with LINEAR
  samplers at the exact frame times k / fps (glTF slerps the rotations; the quaternions are made
  sign-continuous first); its `extras` hold the element index, fragment id (at the last frame),
  mean bond level, first break time and whether it is in the painted hard region;
- the balls as spheres of their radius, shown from their launch (a STEP-sampled scale, 0 before);
- fine debris, when exported, as nodes that share a few chip meshes (instances of one shape) and
  appear and vanish with STEP-sampled scales;
- one material per distinct colour (rounded to 1/32) and the colour modes as
  KHR_materials_variants (`material`, `map`, `fragment`, `level`, `strength`): the default
  material is the chosen mode's; viewers that know the extension (Blender, three.js, model-viewer)
  switch between the modes.

Written with pygltflib (its objects and its GLB packing); the bytes are numpy arrays laid out
one after another, 4-byte aligned, in one buffer.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib as gl

from app.export.frames import ExportData
from app.render.colours import BALL_COLOUR, DEBRIS_SHADE
from app.render.shapes import icosphere
from sim.measure.io import write_atomically

VARIANTS = "KHR_materials_variants"
ROUGHNESS = 0.9


class _Buffer:
    """Appends arrays to one byte buffer, one bufferView each (or sharing one), 4-byte aligned."""

    def __init__(self, gltf: gl.GLTF2):
        self.gltf, self.parts, self.size = gltf, [], 0

    def view(self, data: np.ndarray, target=None) -> int:
        """A bufferView of data; vertex attributes (ARRAY_BUFFER) get their stride, which glTF
        requires once several accessors (here: one per cell) read one view."""
        raw = np.ascontiguousarray(data).tobytes()
        pad = -self.size % 4
        if pad:
            self.parts.append(b"\0" * pad)
            self.size += pad
        stride = int(data.dtype.itemsize * data.shape[-1]) if target == gl.ARRAY_BUFFER else None
        self.gltf.bufferViews.append(gl.BufferView(buffer=0, byteOffset=self.size, byteLength=len(raw), target=target,
                                                   byteStride=stride))
        self.parts.append(raw)
        self.size += len(raw)
        return len(self.gltf.bufferViews) - 1

    def accessor(self, view: int, offset: int, count: int, kind: str, component=gl.FLOAT, bounds=None) -> int:
        acc = gl.Accessor(bufferView=view, byteOffset=offset, componentType=component, count=int(count), type=kind)
        if bounds is not None:
            acc.min, acc.max = [float(x) for x in np.atleast_1d(bounds[0])], [float(x) for x in np.atleast_1d(bounds[1])]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.parts)


def _linear(srgb) -> list:
    """sRGB display colour -> glTF's linear baseColorFactor."""
    c = np.asarray(srgb, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).tolist()


class _Materials:
    """One material per distinct (colour, kind): modes that give a cell the same colour share it."""

    def __init__(self, gltf):
        self.gltf, self.index = gltf, {}

    def get(self, rgb, kind: str = "cell") -> int:
        key = (kind, tuple(np.round(np.asarray(rgb, np.float64), 6)))
        if key not in self.index:
            hex_ = "".join(f"{int(round(255 * c)):02x}" for c in key[1])
            self.gltf.materials.append(gl.Material(
                name=f"{kind} #{hex_}", pbrMetallicRoughness=gl.PbrMetallicRoughness(
                    baseColorFactor=_linear(key[1]) + [1.0], metallicFactor=0.0, roughnessFactor=ROUGHNESS)))
            self.index[key] = len(self.gltf.materials) - 1
        return self.index[key]


def _flat(vertices, triangles):
    """(corners (3T, 3), normals (3T, 3)) float32 of a flat-shaded triangle mesh: no shared corners,
    so every face keeps its own normal (the faceted look of the renderer)."""
    corners = np.asarray(vertices, np.float64)[np.asarray(triangles)].reshape(-1, 3)
    a, b, c = corners[0::3], corners[1::3], corners[2::3]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return corners.astype(np.float32), np.repeat(n, 3, axis=0).astype(np.float32)


def _xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """glTF's (x, y, z, w) order, renormalised (validators require unit quaternions; f32 drift)."""
    q = np.asarray(quat_wxyz, np.float64)[..., [1, 2, 3, 0]]
    return np.ascontiguousarray((q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32))


def _primitive(materials: dict, default_mode: str, modes: list, attributes, indices=None) -> gl.Primitive:
    """A triangle primitive with the default mode's material and a KHR_materials_variants mapping
    of every mode (modes that share a material share one mapping)."""
    by_material = {}
    for v, mode in enumerate(modes):
        by_material.setdefault(materials[mode], []).append(v)
    prim = gl.Primitive(attributes=attributes, indices=indices, material=materials[default_mode], mode=gl.TRIANGLES)
    prim.extensions = {VARIANTS: {"mappings": [{"material": m, "variants": vs} for m, vs in by_material.items()]}}
    return prim


def build_gltf(data: ExportData) -> gl.GLTF2:
    """The glTF document of an export, its buffer set as the binary blob."""
    modes = list(data.colours)
    g = gl.GLTF2(asset=gl.Asset(version="2.0", generator="Shatterbox (pygltflib)"))
    g.extensionsUsed = [VARIANTS]
    g.extensions = {VARIANTS: {"variants": [{"name": m} for m in modes]}}
    g.scenes, g.scene = [gl.Scene(name=data.scene_name, nodes=[0], extras=dict(data.info))], 0
    buf, mats = _Buffer(g), _Materials(g)
    root = gl.Node(name=data.scene_name, children=[])
    g.nodes.append(root)
    animation = gl.Animation(name="simulation", channels=[], samplers=[])
    g.animations.append(animation)
    times = buf.accessor(buf.view(data.times_s.astype(np.float32)), 0, data.n_frames, gl.SCALAR,
                         bounds=(data.times_s.min(), data.times_s.max()))

    def group(name):
        node = gl.Node(name=name, children=[])
        g.nodes.append(node)
        root.children.append(len(g.nodes) - 1)
        return node

    def animate(node_ids, path: str, values: np.ndarray, interpolation: str, kind: str):
        """values (nodes, F, k): one sampler and channel per node, all outputs in one bufferView."""
        view = buf.view(values)
        per_node = values[0].nbytes if len(values) else 0
        for j, node in enumerate(node_ids):
            out = buf.accessor(view, j * per_node, data.n_frames, kind)
            animation.samplers.append(gl.AnimationSampler(input=times, output=out, interpolation=interpolation))
            animation.channels.append(gl.AnimationChannel(sampler=len(animation.samplers) - 1,
                                                          target=gl.AnimationChannelTarget(node=node, path=path)))

    def add_nodes(parent, names, meshes, pos0, quat0, extras=None, scale0=None):
        first = len(g.nodes)
        for j, (name, mesh) in enumerate(zip(names, meshes)):
            node = gl.Node(name=name, mesh=int(mesh), translation=pos0[j].tolist(), rotation=quat0[j].tolist(),
                           extras=extras(j) if extras else {})
            if scale0 is not None:
                node.scale = [float(scale0[j])] * 3
            g.nodes.append(node)
            parent.children.append(first + j)
        return list(range(first, first + len(names)))

    # --- the wall ------------------------------------------------------------------------------
    n = data.n_elements
    wall = group("wall")
    if data.cells is not None:
        corners, normals = zip(*(_flat(*data.cells.cell(i)) for i in range(n)))
    else:  # explicit elements: one sphere mesh of their radius for each (their colours differ)
        sv, st = icosphere(2)
        corners, normals = zip(*([_flat(sv * data.element_radius_m, st)] * n))
    p_view = buf.view(np.concatenate(corners), target=gl.ARRAY_BUFFER)
    n_view = buf.view(np.concatenate(normals), target=gl.ARRAY_BUFFER)
    offset = 0
    for i in range(n):
        count = len(corners[i])
        pos_acc = buf.accessor(p_view, offset, count, gl.VEC3, bounds=(corners[i].min(0), corners[i].max(0)))
        nrm_acc = buf.accessor(n_view, offset, count, gl.VEC3)
        offset += corners[i].nbytes
        materials = {m: mats.get(data.colours[m][i]) for m in modes}
        g.meshes.append(gl.Mesh(name=f"cell_{i:05d}", primitives=[
            _primitive(materials, data.color_mode, modes, gl.Attributes(POSITION=pos_acc, NORMAL=nrm_acc))]))
    elem_quat = _xyzw(data.elem_quat)
    nodes = add_nodes(wall, [f"element_{i:05d}" for i in range(n)], range(n), data.elem_pos[0], elem_quat[0],
                      extras=data.element_extras)
    animate(nodes, "translation", np.ascontiguousarray(data.elem_pos.transpose(1, 0, 2)), "LINEAR", gl.VEC3)
    animate(nodes, "rotation", np.ascontiguousarray(elem_quat.transpose(1, 0, 2)), "LINEAR", gl.VEC4)

    # --- balls ---------------------------------------------------------------------------------
    balls = group("balls")
    b = len(data.ball_radius)
    if b:
        sv, st = icosphere(3)
        view = buf.view(sv.astype(np.float32), target=gl.ARRAY_BUFFER)
        sphere_pos = buf.accessor(view, 0, len(sv), gl.VEC3, bounds=(sv.min(0), sv.max(0)))
        sphere_nrm = buf.accessor(view, 0, len(sv), gl.VEC3)   # unit sphere: the normal is the position
        sphere_idx = buf.accessor(buf.view(st.astype(np.uint16 if len(sv) < 65536 else np.uint32).ravel(),
                                           target=gl.ELEMENT_ARRAY_BUFFER), 0, st.size, gl.SCALAR,
                                  component=gl.UNSIGNED_SHORT if len(sv) < 65536 else gl.UNSIGNED_INT)
        ball_mat = mats.get(BALL_COLOUR, "ball")
        g.meshes.append(gl.Mesh(name="ball", primitives=[_primitive(
            {m: ball_mat for m in modes}, data.color_mode, modes,
            gl.Attributes(POSITION=sphere_pos, NORMAL=sphere_nrm), indices=sphere_idx)]))
        ball_quat = _xyzw(data.ball_quat)
        scale = data.ball_visible[..., None] * data.ball_radius[None, :, None] * np.ones(3)
        nodes = add_nodes(balls, [f"ball_{j:02d}" for j in range(b)], [len(g.meshes) - 1] * b, data.ball_pos[0],
                          ball_quat[0], extras=lambda j: {"ball": j, "radius_m": float(data.ball_radius[j])},
                          scale0=scale[0, :, 0])
        animate(nodes, "translation", np.ascontiguousarray(data.ball_pos.transpose(1, 0, 2)), "LINEAR", gl.VEC3)
        animate(nodes, "rotation", np.ascontiguousarray(ball_quat.transpose(1, 0, 2)), "LINEAR", gl.VEC4)
        animate(nodes, "scale", np.ascontiguousarray(scale.transpose(1, 0, 2).astype(np.float32)), "STEP", gl.VEC3)

    # --- debris --------------------------------------------------------------------------------
    d = data.debris
    if d is not None and d.owner.size:
        debris = group("debris")
        corners, normals = _flat(d.chip_vertices, d.chip_triangles)
        pv = buf.view(corners, target=gl.ARRAY_BUFFER)
        nv = buf.view(normals, target=gl.ARRAY_BUFFER)
        chip_pos = buf.accessor(pv, 0, len(corners), gl.VEC3, bounds=(corners.min(0), corners.max(0)))
        chip_nrm = buf.accessor(nv, 0, len(corners), gl.VEC3)
        chip_mesh = {}  # the owners' materials in every mode -> the chip mesh with those materials
        meshes = []
        for owner in d.owner:
            materials = {m: mats.get(data.colours[m][owner] * DEBRIS_SHADE, "debris") for m in modes}
            key = tuple(materials[m] for m in modes)
            if key not in chip_mesh:
                g.meshes.append(gl.Mesh(name=f"chip_{len(chip_mesh):04d}", primitives=[_primitive(
                    materials, data.color_mode, modes, gl.Attributes(POSITION=chip_pos, NORMAL=chip_nrm))]))
                chip_mesh[key] = len(g.meshes) - 1
            meshes.append(chip_mesh[key])
        quat = _xyzw(d.quat)
        scale = (d.scale * d.visible)[..., None] * np.ones(3, np.float32)
        nodes = add_nodes(debris, [f"debris_{p:05d}" for p in range(len(d.owner))], meshes, d.pos[0], quat[0],
                          extras=lambda p: {"debris": p, "element": int(d.owner[p])}, scale0=scale[0, :, 0])
        animate(nodes, "translation", np.ascontiguousarray(d.pos.transpose(1, 0, 2)), "LINEAR", gl.VEC3)
        animate(nodes, "rotation", np.ascontiguousarray(quat.transpose(1, 0, 2)), "LINEAR", gl.VEC4)
        animate(nodes, "scale", np.ascontiguousarray(scale.transpose(1, 0, 2).astype(np.float32)), "STEP", gl.VEC3)

    blob = buf.blob()
    g.buffers = [gl.Buffer(byteLength=len(blob))]
    g.set_binary_blob(blob)
    return g


def write_gltf(data: ExportData, path) -> Path:
    """Write .glb (binary) or .gltf (+ NAME.bin) atomically; returns the path."""
    path = Path(path)
    g = build_gltf(data)
    if path.suffix.lower() == ".glb":
        return write_atomically(path, lambda f: f.writelines(g.save_to_bytes()))
    bin_path = path.with_suffix(".bin")
    blob = g.binary_blob()
    write_atomically(bin_path, lambda f: f.write(blob))
    g.buffers[0].uri = bin_path.name
    text = g.gltf_to_json().encode("utf-8")
    return write_atomically(path, lambda f: f.write(text))
