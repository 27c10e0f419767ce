"""Controlled fracture: from a scene's [fracture] settings (map, strategy, p0/pH/n) to bond strengths.

Strategies (docs/method.md §8-§10, and the paper's two baselines, §11):
- `hierarchical`: bonds grouped into levels, p_i = p0 + (pH - p0) (h_i / H)^n (eq. 1). Under a
  map, `fracture.grouping` picks the rule: `shape` (sim.fracture.grouping.shape_levels: the shape at level
  0, its outline and the cracks between brittle pieces at the top level; anchors of brittle
  elements as weak as that top level) or `literal` (sim.fracture.grouping.bond_levels with the map's hard
  bonds as level 0, the paper's text);
- `uniform`: every bond the same strength (`uniform_strength`; 0 = auto: the mean p_i the
  hierarchical grouping gives, or p0 without a map) — figure 7(b);
- `binary`: the map without the hierarchy — hard bonds p0, every other bond one weak value
  (`binary_brittle_strength`; 0 = auto: the mean hierarchical p_i of the brittle bonds) — figure 8.
The auto values give each baseline the same average strength as the method it is compared with, so
a comparison tests the *distribution* of strengths, not their overall level.

Grouping moves no element: it only reads the packed layout, so a new map or new p0/pH/n takes
effect in a running simulation at once (`Simulation.regroup`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from sim.fracture.grouping import bond_levels, shape_levels, strength_from_levels


@dataclass
class Grouping:
    strategy: str
    levels: np.ndarray            # (M,) hierarchy level h_i (all 0 for uniform; 0 hard / 1 brittle for binary)
    strength: np.ndarray          # (M,) p_i
    hard_bonds: Optional[np.ndarray]     # (M,) bool, None without a map
    hard_elements: Optional[np.ndarray]  # (N,) bool: element centre in the hard region, None without a map
    anchor_strength: Optional[np.ndarray] = None  # (N,) p of each element's anchor (1 where the rule says nothing)

    @property
    def top_level(self) -> int:
        return int(self.levels.max()) if len(self.levels) else 0

    def bonds_per_level(self) -> list:
        return np.bincount(self.levels, minlength=self.top_level + 1).tolist() if len(self.levels) else []


class FractureControl:
    """Computes and caches groupings of one model. Levels depend only on the map (and the layout),
    strengths also on p0/pH/n, so moving a slider re-evaluates eq. 1 only."""

    def __init__(self, model):
        self.model = model
        mid = 0.5 * (model.elem_pos0[model.bond_pairs[:, 0]] + model.elem_pos0[model.bond_pairs[:, 1]])
        self._midpoints = mid
        self._cached = None  # (map, threshold, rule, hard bonds, hard elements, levels) of the last grouping

    def forget(self):
        """Drop the cached levels (benchmarks time a full regroup with it)."""
        self._cached = None

    def _map_grouping(self, bmap, threshold, rule=("literal", 0, 0)):
        """Hard masks and hierarchy levels for a map, recomputed only when the map, threshold or rule
        (grouping, piece_level, ring_level) changes. The cache holds the map itself and compares identity, so a
        new map object can never be mistaken for a freed one."""
        c = self._cached
        if c is None or c[0] is not bmap or c[1] != threshold or c[2] != rule:
            from sim.scene.brittleness import hard_bonds, wall_face_uv
            md = self.model
            hard = hard_elements = None
            if bmap is not None and md.box_lo is not None:
                u, v = wall_face_uv(md.elem_pos0, md.box_lo, md.box_hi)
                hard = hard_bonds(self._midpoints, md.box_lo, md.box_hi, bmap, threshold)
                hard_elements = bmap.is_hard(u, v, threshold)
            if not md.n_bonds:
                levels = None
            elif rule[0] == "shape" and hard_elements is not None:
                levels = shape_levels(md.bond_pairs, md.bond_rest_length, md.n_elements, hard_elements, rule[1], rule[2])
                pairs = md.bond_pairs
                hard = hard_elements[pairs[:, 0]] & hard_elements[pairs[:, 1]]  # the shape's own bonds
            else:
                levels = bond_levels(md.bond_pairs, md.bond_rest_length, md.n_elements, hard)
            self._cached = c = (bmap, threshold, rule, hard, hard_elements, levels)
        return c[3], c[4], c[5]

    def group(self, spec, bmap=None) -> Grouping:
        """The grouping for these settings; p_i is also scaled by the model's per-bond strengths
        (explicit `bonds.strength`, 1 otherwise)."""
        g = self._group(spec, bmap)
        g.strength = g.strength * self.model.bond_strength
        return g

    def _group(self, spec, bmap) -> Grouping:
        hard, hard_elements, hier_levels = self._map_grouping(bmap, spec.map_threshold, (spec.grouping, spec.piece_level, spec.ring_level))
        m = self.model.n_bonds
        anchors = np.ones(self.model.n_elements)
        if m == 0:
            return Grouping(spec.strategy, np.zeros(0, np.int32), np.ones(0), hard, hard_elements, anchors)
        hier_strength = strength_from_levels(hier_levels, spec.p0, spec.pH, spec.n)
        if spec.strategy == "hierarchical":
            if spec.grouping == "shape" and hard_elements is not None and hard_elements.any():
                # the foundation follows the map: the shape stands on anchors of level 0, the
                # brittle region on anchors of the top level, so its pieces fall away freely
                anchors = np.where(hard_elements, spec.p0, spec.pH)   # eq. 1 at h = 0 and h = H
            return Grouping("hierarchical", hier_levels.astype(np.int32), hier_strength, hard, hard_elements, anchors)
        if spec.strategy == "uniform":
            p = spec.uniform_strength or (float(hier_strength.mean()) if hard is not None else spec.p0)
            return Grouping("uniform", np.zeros(m, np.int32), np.full(m, p), hard, hard_elements, anchors)
        if hard is None:
            raise ValueError("the binary strategy needs a brittleness map (fracture.map)")
        weak = spec.binary_brittle_strength or (float(hier_strength[~hard].mean()) if (~hard).any() else spec.pH)
        return Grouping("binary", (~hard).astype(np.int32), np.where(hard, spec.p0, weak), hard, hard_elements, anchors)
