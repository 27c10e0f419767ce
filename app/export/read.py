"""Reading exported files back: the element poses per frame and the world-space triangles of a
frame. The tests match them against the trajectory; `examples/view_export.py` draws a frame from
them. A glTF file is read as what the format is, JSON and a binary buffer (the default scene's
8-frame export, 41,000 JSON objects: 1.3 s; pygltflib's decoding into its dataclasses took 13 s);
USD through usd-core. The Khronos glTF-Validator and usd-core's checks judge the files
themselves (app/export/check.py).
"""
from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import numpy as np

_COMPONENTS = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}
_DTYPES = {5126: np.float32, 5123: np.uint16, 5125: np.uint32}
_ELEMENT = re.compile(r"element_(\d+)$")


class _Json(dict):
    """A glTF JSON object read as the specification names it: `node.mesh` or `node["mesh"]`, None
    where the file leaves a property out."""

    def __getattr__(self, name):
        return self.get(name)

    @classmethod
    def wrap(cls, value):
        if isinstance(value, dict):
            return cls({k: cls.wrap(v) for k, v in value.items()})
        if isinstance(value, list):
            return [cls.wrap(v) for v in value]
        return value


GLB_MAGIC, GLB_JSON, GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942  # "glTF", "JSON", "BIN\0"


def _read_gltf(path: Path) -> tuple[_Json, bytes]:
    """(the JSON document, the binary buffer) of a .glb (its two chunks) or a .gltf (the buffer
    in the file its uri names, beside it)."""
    data = path.read_bytes()
    if len(data) >= 12 and struct.unpack_from("<I", data)[0] == GLB_MAGIC:
        chunks, at = {}, 12
        while at + 8 <= len(data):
            length, kind = struct.unpack_from("<II", data, at)
            chunks[kind] = data[at + 8:at + 8 + length]
            at += 8 + length
        return _Json.wrap(json.loads(chunks[GLB_JSON])), chunks.get(GLB_BIN, b"")
    doc = _Json.wrap(json.loads(data))
    return doc, (path.parent / doc.buffers[0].uri).read_bytes()


class GltfFile:
    """A .glb/.gltf: accessors as numpy arrays, animation per node."""

    def __init__(self, path):
        self.path = Path(path)
        self.gltf, self._blob = _read_gltf(self.path)
        self.channels = {}  # (node, path) -> (times, values)
        for anim in self.gltf.animations or []:
            for ch in anim.channels:
                s = anim.samplers[ch.sampler]
                self.channels[(ch.target.node, ch.target.path)] = (self.accessor(s.input), self.accessor(s.output))

    def accessor(self, index: int) -> np.ndarray:
        acc = self.gltf.accessors[index]
        view = self.gltf.bufferViews[acc.bufferView]
        k = _COMPONENTS[acc.type]
        dtype = np.dtype(_DTYPES[acc.componentType])
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        stride = view.byteStride or dtype.itemsize * k
        raw = np.frombuffer(self._blob, dtype=np.uint8, count=stride * (acc.count - 1) + dtype.itemsize * k, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, (acc.count, dtype.itemsize * k), (stride, 1))
        return np.ascontiguousarray(rows).view(dtype).reshape(acc.count, k) if k > 1 else \
            np.ascontiguousarray(rows).view(dtype).reshape(acc.count)

    def element_nodes(self) -> list:
        """Node indices of the elements, in element order."""
        found = {int(m.group(1)): i for i, node in enumerate(self.gltf.nodes) if (m := _ELEMENT.match(node.name or ""))}
        return [found[e] for e in sorted(found)]

    def element_poses(self):
        """(times (F,), positions (F, N, 3), quaternions (F, N, 4) as (w, x, y, z))."""
        nodes = self.element_nodes()
        times = self.channels[(nodes[0], "translation")][0]
        pos = np.stack([self.channels[(n, "translation")][1] for n in nodes], axis=1)
        xyzw = np.stack([self.channels[(n, "rotation")][1] for n in nodes], axis=1)
        return times.astype(np.float64), pos, xyzw[..., [3, 0, 1, 2]]

    def variants(self) -> list:
        """The KHR_materials_variants names (the colour modes), [] without the extension."""
        return [v["name"] for v in (self.gltf.extensions or {}).get("KHR_materials_variants", {}).get("variants", [])]

    def world_triangles(self, frame: int, include=("element", "ball", "debris"), variant=None):
        """(triangles (T, 3, 3) in world space, linear colour (T, 3) of their material) at a frame,
        every animated node of a kind in `include` at its sampled pose (the exact frame: no
        interpolation needed); nodes scaled to 0 (not shown) are left out. variant: a colour mode
        of `variants()` whose materials to use (None: the default materials)."""
        g = self.gltf
        v_index = None if variant is None else self.variants().index(variant)
        tris, cols = [], []
        for i, node in enumerate(g.nodes):
            if node.mesh is None or not (node.name or "").startswith(tuple(include)):
                continue
            t = self._sample(i, "translation", frame, node.translation or [0, 0, 0])
            q = self._sample(i, "rotation", frame, node.rotation or [0, 0, 0, 1])
            s = self._sample(i, "scale", frame, node.scale or [1, 1, 1])
            if not np.any(s):
                continue
            for prim in g.meshes[node.mesh].primitives:
                v = self.accessor(prim.attributes.POSITION).astype(np.float64) * s
                idx = self.accessor(prim.indices).reshape(-1, 3) if prim.indices is not None else \
                    np.arange(len(v)).reshape(-1, 3)
                world = _rotate_xyzw(q, v) + t
                tris.append(world[idx])
                material = prim.material
                for mapping in ((prim.extensions or {}).get("KHR_materials_variants", {}).get("mappings", [])
                                if v_index is not None else []):
                    if v_index in mapping["variants"]:
                        material = mapping["material"]
                colour = (g.materials[material].pbrMetallicRoughness.baseColorFactor or [1.0, 1.0, 1.0, 1.0])[:3]
                cols.append(np.repeat(np.asarray(colour)[None], len(idx), axis=0))
        return np.concatenate(tris), np.concatenate(cols)

    def _sample(self, node, path, frame, default):
        ch = self.channels.get((node, path))
        return np.asarray(default, np.float64) if ch is None else ch[1][frame].astype(np.float64)


def _rotate_xyzw(q, v):
    u, w = np.asarray(q[:3], np.float64), float(q[3])
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def usd_element_positions(path, frames) -> np.ndarray:
    """World positions (len(frames), N, 3) of the element prims' origins at the given time codes."""
    from pxr import Usd, UsdGeom
    stage = Usd.Stage.Open(str(path))
    prims = sorted((p for p in stage.Traverse() if _ELEMENT.match(p.GetName())), key=lambda p: p.GetName())
    cache = [UsdGeom.XformCache(Usd.TimeCode(f)) for f in frames]
    return np.array([[np.array(c.GetLocalToWorldTransform(p).ExtractTranslation()) for p in prims] for c in cache])
