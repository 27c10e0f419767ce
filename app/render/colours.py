"""Element colours, Taichi-free: the colour modes, palettes, ramps and per-element colour helpers.

Pure numpy (plus the scene's map sampling), so the command line can name `COLOR_MODES` and the
Pillow pictures can colour fragments without importing Taichi. `element_colours(sim, mode)` only
reads arrays off the simulation (`grouping`, `fracture_settings`, one `to_numpy` of the intact flags).
"""
from __future__ import annotations

import colorsys

import numpy as np

COLOR_MODES = ("material", "map", "fragment", "level", "strength")

STONE = np.array([0.60, 0.58, 0.55], dtype=np.float32)           # material mode base colour
FRAGMENT_MAIN = np.array([170, 165, 155], dtype=np.float32) / 255  # fragment 0 (the largest)
MAP_HARD = np.array([0.47, 0.17, 0.12], dtype=np.float32)       # map mode: hard (black in the map) brick red
MAP_BRITTLE = np.array([0.86, 0.83, 0.74], dtype=np.float32)    # ... brittle (white) pale sand
NO_BONDS = np.array([0.45, 0.45, 0.45], dtype=np.float32)        # level/strength mode: an element without bonds
BALL_COLOUR = (0.55, 0.58, 0.66)   # every mode: the balls, steel
DEBRIS_SHADE = 0.8                 # debris: their element's colour, darker (fresh fracture surfaces)
# level/strength ramp from hard (strong, level 0) to brittle (weak, top level): dark blue -> teal -> yellow
_RAMP = np.array([[0.16, 0.11, 0.42], [0.17, 0.40, 0.56], [0.13, 0.62, 0.53], [0.45, 0.80, 0.33], [0.99, 0.91, 0.14]],
                 dtype=np.float32)


def _hash01(i: np.ndarray) -> np.ndarray:
    """A 32-bit integer hash (lowbias32) of each index, as a float in [0, 1)."""
    x = np.asarray(i, dtype=np.uint64) & np.uint64(0xFFFFFFFF)
    x ^= x >> np.uint64(16)
    x = (x * np.uint64(0x7FEB352D)) & np.uint64(0xFFFFFFFF)
    x ^= x >> np.uint64(15)
    x = (x * np.uint64(0x846CA68B)) & np.uint64(0xFFFFFFFF)
    x ^= x >> np.uint64(16)
    return (x.astype(np.float64) / 2.0 ** 32).astype(np.float32)


def material_colours(n: int) -> np.ndarray:
    """Stone grey, each cell's brightness varied by +-12 % from a hash of its index (and a faint
    warm/cool tint from a second hash), so neighbouring cells on a flat face stay distinguishable."""
    idx = np.arange(n)
    shade = 0.88 + 0.24 * _hash01(idx)
    tint = (_hash01(idx + 0x9E3779B9) - 0.5) * 0.04
    c = STONE[None, :] * shade[:, None] + np.stack([tint, 0.0 * tint, -tint], axis=1)
    return np.clip(c, 0.0, 1.0).astype(np.float32)


def cell_shade(n: int, amount: float = 0.08) -> np.ndarray:
    """(N,) brightness factors 1 +- amount from a hash of the element index: multiplied into a
    mode's colours (the viewers do, by default) so cells of one colour stay distinguishable."""
    return (1.0 - amount + 2.0 * amount * _hash01(np.arange(n) + 0x632BE5AB)).astype(np.float32)


def map_colours(bmap, points, box_lo, box_hi, threshold: float = 0.5) -> np.ndarray:
    """(N, 3) colours of points from a brittleness map on the wall's front face: the pixel's
    hardness blends MAP_BRITTLE into MAP_HARD, and hard pixels (>= threshold) are fully MAP_HARD,
    so the region that will stand reads at a glance; points off the face are brittle."""
    from sim.scene.brittleness import wall_face_uv
    u, v = wall_face_uv(points, box_lo, box_hi)
    h = bmap.hardness_at(u, v)
    t = np.where(h >= threshold, 1.0, 0.6 * h)[:, None]
    return ((1.0 - t) * MAP_BRITTLE + t * MAP_HARD).astype(np.float32)


def fragment_palette(ids) -> np.ndarray:
    """(N, 3) float32 colour of each fragment id: 0 (the largest) stone grey, the others hues
    spaced by the golden ratio, so a fragment keeps its colour however many fragments there are."""
    uniq, inverse = np.unique(np.asarray(ids, dtype=np.int64).reshape(-1), return_inverse=True)
    hue = np.mod(0.13 + uniq * 0.6180339887498949, 1.0)
    table = np.array([colorsys.hsv_to_rgb(h, 0.65, 0.95) for h in hue], dtype=np.float32).reshape(-1, 3)
    table[uniq == 0] = FRAGMENT_MAIN
    return table[inverse.reshape(-1)]


def ramp(t) -> np.ndarray:
    """The level/strength colour ramp at t in [0, 1] (0: hard/strong, 1: brittle/weak)."""
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0) * (len(_RAMP) - 1)
    k = np.minimum(t.astype(np.int64), len(_RAMP) - 2)
    f = (t - k)[..., None]
    return ((1 - f) * _RAMP[k] + f * _RAMP[k + 1]).astype(np.float32)


def per_element_mean(n: int, bond_pairs: np.ndarray, values: np.ndarray):
    """(mean of a per-bond value over each element's bonds, number of bonds) per element."""
    pairs = np.asarray(bond_pairs, dtype=np.int64).reshape(-1, 2)
    v = np.asarray(values, dtype=np.float64)
    count = np.bincount(pairs.ravel(), minlength=n).astype(np.float64)
    total = np.bincount(pairs[:, 0], weights=v, minlength=n) + np.bincount(pairs[:, 1], weights=v, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan), count


def level_colours(n: int, bond_pairs, bond_level, top_level: int | None = None) -> np.ndarray:
    """Mean hierarchy level of each element's bonds on the ramp, stretched over the range the
    elements span (lowest mean: dark blue, highest: yellow; `top_level` is the fallback scale
    when every element has the same mean); elements without bonds grey. Stretching matters: with
    H ~ 20 levels most elements average a few levels, which on a 0..H scale all look alike."""
    mean, count = per_element_mean(n, bond_pairs, bond_level)
    have = count > 0
    lo = float(np.min(mean[have])) if have.any() else 0.0
    hi = float(np.max(mean[have])) if have.any() else 0.0
    if hi <= lo:
        lo, top = 0.0, int(top_level) if top_level is not None else (int(np.max(bond_level)) if len(bond_level) else 0)
        hi = float(top)
    out = ramp((np.nan_to_num(mean, nan=lo) - lo) / (hi - lo) if hi > lo else np.zeros(n))
    out[~have] = NO_BONDS
    return out


def strength_colours(n: int, bond_pairs, bond_strength, p_range=None) -> np.ndarray:
    """Mean log10 p_i of each element's bonds on the ramp, the strongest p (p_range[1]) dark blue,
    the weakest (p_range[0]) yellow; elements without bonds grey."""
    p = np.maximum(np.asarray(bond_strength, dtype=np.float64), 1e-30)
    mean, count = per_element_mean(n, bond_pairs, np.log10(p))
    lo, hi = (np.log10(p_range[0]), np.log10(p_range[1])) if p_range else (
        (np.log10(p.min()), np.log10(p.max())) if len(p) else (0.0, 0.0))
    t = (hi - np.nan_to_num(mean, nan=hi)) / (hi - lo) if hi > lo else np.zeros(n)
    out = ramp(t)
    out[count == 0] = NO_BONDS
    return out


def element_colours(sim, mode: str = "material") -> np.ndarray:
    """(N, 3) float32 RGB in [0, 1], one per element, for a colour mode of COLOR_MODES:

    - material: stone grey with a per-cell shade from a hash of the element index;
    - map: the brittleness map projected on the wall's front face at each element's initial
      position, hard (dark in the map) brick red to brittle pale sand; the hard region
      (darkness >= fracture map_threshold) at full strength; material colours without a map;
    - fragment: fragment id (connected components through intact bonds, `sim.measure.fragments`) -> palette;
    - level: mean hierarchy level of the element's bonds (`sim.grouping.levels`), stretched over
      the range of the elements' means;
    - strength: mean log10 p_i of the element's bonds (`sim.grouping.strength`), between the
      weakest and strongest of p_H, p_0 and the current strengths."""
    md = sim.model
    n, m = md.n_elements, md.n_bonds
    if mode == "material" or (mode == "map" and (getattr(sim, "map", None) is None or md.box_lo is None)):
        return material_colours(n)
    if mode == "map":
        return map_colours(sim.map, sim.initial_pos, md.box_lo, md.box_hi, sim.fracture_settings.map_threshold)
    if mode == "fragment":
        from sim.measure.fragments import fragment_ids
        intact = sim.state.bond_intact.to_numpy()[:m].astype(bool) if m else np.zeros(0, bool)
        return fragment_palette(fragment_ids(n, md.bond_pairs, intact))
    if mode == "level":
        g = sim.grouping
        level = np.asarray(g.levels)[:m]
        return level_colours(n, md.bond_pairs, level, max([g.top_level] + ([int(level.max())] if m else [])))
    if mode == "strength":
        p = np.asarray(sim.grouping.strength, dtype=np.float64)[:m]
        fr = sim.fracture_settings
        lo = min([fr.pH, fr.p0] + ([float(p.min())] if m else []))
        hi = max([fr.pH, fr.p0] + ([float(p.max())] if m else []))
        return strength_colours(n, md.bond_pairs, p, (lo, hi))
    raise ValueError(f"colour mode {mode!r} is not one of {', '.join(COLOR_MODES)}")
