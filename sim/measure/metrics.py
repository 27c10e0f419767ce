"""Measures of a fracture result: shape fidelity, fragment size statistics, Rosin-Rammler fit.

Definitions (also in docs/fracture.md):
- An element is *kept* when it is within `standing_tolerance_m` (default: one element diameter,
  2r) of its position at t = 0; H are the elements whose centre lies on a hard pixel of the map.
- `shape_iou` = |H ∩ K| / |H ∪ K| over element sets, K the kept elements: 1 when exactly the
  painted shape is left where it stood and everything else has fallen or flown away.
- A fragment is *standing* when the median displacement of its elements from their initial
  positions is below the same tolerance; `standing_fragment_iou` = |H ∩ F| / |H ∪ F| with F the
  elements of the largest standing fragment (the measure `shape_iou` was before).
- Fragment size: the equivalent-sphere diameter d = (6 V / pi)^(1/3) of the fragment's volume
  V = mass / density.
- Rosin-Rammler: the mass fraction in fragments smaller than d is R(d) = 1 - exp(-(d / d63)^k);
  d63 is the characteristic size (63.2 % of the mass is in smaller pieces) and k the uniformity
  exponent (large k: nearly equal sizes). Fitted by least squares on ln(-ln(1 - R)) = k ln d - k ln d63
  over the fragments' cumulative mass fractions, excluding the largest fragment (R = 1).
"""
from __future__ import annotations

import math

import numpy as np


def standing_fragments(fragment_id, elem_pos, elem_pos0, tolerance_m: float) -> np.ndarray:
    """Ids of the fragments whose median element displacement is below tolerance_m."""
    disp = np.linalg.norm(np.asarray(elem_pos) - np.asarray(elem_pos0), axis=1)
    ids = np.unique(fragment_id)
    return np.array([f for f in ids if np.median(disp[fragment_id == f]) < tolerance_m], dtype=int)


def shape_iou(hard_elements, elem_pos, elem_pos0, tolerance_m: float) -> float:
    """IoU between the hard region's elements and the kept elements (within tolerance_m of their
    start); nan without any hard element."""
    hard = np.asarray(hard_elements, dtype=bool)
    if not hard.any():
        return float("nan")
    kept = np.linalg.norm(np.asarray(elem_pos) - np.asarray(elem_pos0), axis=1) < tolerance_m
    return float((hard & kept).sum() / (hard | kept).sum())


def standing_fragment_iou(hard_elements, fragment_id, elem_pos, elem_pos0, tolerance_m: float) -> float:
    """IoU between the hard region's elements and the largest standing fragment's elements."""
    hard = np.asarray(hard_elements, dtype=bool)
    standing = standing_fragments(fragment_id, elem_pos, elem_pos0, tolerance_m)
    if not hard.any():
        return float("nan")
    if len(standing) == 0:
        return 0.0
    sizes = np.array([(fragment_id == f).sum() for f in standing])
    largest = standing[np.argmax(sizes)]
    piece = fragment_id == largest
    return float((hard & piece).sum() / (hard | piece).sum())


def rosin_rammler_fit(sizes, masses):
    """(d63, k) fitted to fragment sizes and masses; (nan, nan) with fewer than 3 usable points."""
    sizes, masses = np.asarray(sizes, dtype=float), np.asarray(masses, dtype=float)
    order = np.argsort(sizes)
    sizes, masses = sizes[order], masses[order]
    passing = np.cumsum(masses) / masses.sum()
    # distinct sizes only (many single-element fragments share one size): take the last cumulative value
    last = np.r_[sizes[1:] != sizes[:-1], True]
    sizes, passing = sizes[last], passing[last]
    keep = passing < 1.0 - 1e-12
    x, r = np.log(sizes[keep]), passing[keep]
    if len(x) < 2:
        return float("nan"), float("nan")
    y = np.log(-np.log(1.0 - r))
    k, c = np.polyfit(x, y, 1)
    return float(math.exp(-c / k)) if k != 0 else float("nan"), float(k)


def fragment_statistics(counts, masses, density_kg_m3: float) -> dict:
    """Count, largest fraction, size spread and a Rosin-Rammler fit of a fragment table."""
    counts, masses = np.asarray(counts), np.asarray(masses, dtype=float)
    total = masses.sum()
    sizes = (6.0 * (masses / density_kg_m3) / math.pi) ** (1.0 / 3.0)
    d63, k = rosin_rammler_fit(sizes, masses)
    log_sizes = np.log(sizes)
    return {
        "fragment_count": int(len(counts)),
        "largest_fragment_fraction": float(masses.max() / total) if total > 0 else 0.0,
        "fragments_of_one_element": int((counts == 1).sum()),
        "fragment_size_spread": float(log_sizes.std()) if len(sizes) > 1 else 0.0,  # std of ln(d)
        "fragment_size_median_m": float(np.median(sizes)) if len(sizes) else 0.0,
        "rosin_rammler_d63_m": d63,
        "rosin_rammler_k": k,
    }


def shape_statistics(hard_elements, fragment_id) -> dict:
    """How the brittle region and the shape broke: the fraction of the brittle elements left as
    single elements, and the fraction of the hard elements in their largest fragment."""
    hard = np.asarray(hard_elements, dtype=bool)
    frag = np.asarray(fragment_id)
    counts = np.bincount(frag)
    single = counts[frag] == 1
    out = {"brittle_single_fraction": float(single[~hard].mean()) if (~hard).any() else None,
           "hard_largest_piece_fraction": None}
    if hard.any():
        out["hard_largest_piece_fraction"] = float(np.bincount(frag[hard]).max() / hard.sum())
    return out
