"""Reading exported files back, through the formats' own libraries (pygltflib, usd-core): the
element poses per frame and the world-space triangles of a frame. The tests match them against
the trajectory; `examples/view_export.py` draws a frame from them.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

_COMPONENTS = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}
_DTYPES = {5126: np.float32, 5123: np.uint16, 5125: np.uint32}
_ELEMENT = re.compile(r"element_(\d+)$")


class GltfFile:
    """A .glb/.gltf loaded with pygltflib: accessors as numpy arrays, animation per node."""

    def __init__(self, path):
        import pygltflib
        self.path = Path(path)
        self.gltf = pygltflib.GLTF2().load(str(self.path))
        self._blob = self.gltf.binary_blob()
        if self._blob is None:  # .gltf: the buffer is a file beside it
            self._blob = (self.path.parent / self.gltf.buffers[0].uri).read_bytes()
        self.channels = {}  # (node, path) -> (times, values)
        for anim in self.gltf.animations:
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
                colour = g.materials[material].pbrMetallicRoughness.baseColorFactor[:3]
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
