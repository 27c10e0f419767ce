"""Model: the built, static description of a scene as numpy arrays (nothing here changes in time).

`build_model(scene)` packs the wall, makes the Delaunay bonds and the Voronoi cells, and computes
masses and bond rest geometry (docs/method.md §2-§3). A Simulation copies it into Taichi fields
(`sim.step.model_fields`) next to the State of the run (`sim.step.state`).
Initial orientations are the identity, so body-frame rest vectors equal world vectors at build.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from sim.build.bonds import bond_adjacency, delaunay_bonds
from sim.build.packing import PackingResult, min_centre_distance, pack_box, spatial_order
from sim.build.pages import small_pages
from sim.build.travel import check_reachable, travel_dt
from sim.scene.spec import Scene


@dataclass
class Model:
    scene: Scene
    elem_pos0: np.ndarray          # (N, 3) m, initial centres
    elem_vel0: np.ndarray          # (N, 3) m/s
    elem_omega0: np.ndarray        # (N, 3) rad/s
    elem_radius: float             # m
    elem_mass: np.ndarray          # (N,) kg
    elem_inertia: np.ndarray       # (N,) kg m^2, isotropic (no gyroscopic term): see element_inertia
    bond_pairs: np.ndarray         # (M, 2) int, first end < second end for Delaunay bonds
    bond_rest_length: np.ndarray   # (M,) m
    bond_attach: np.ndarray        # (M, 2, 3) m, body-frame vector from each end's centre to the bond midpoint
    bond_strength: np.ndarray      # (M,) p_i, strength coefficient scaling all three thresholds
    bond_level: np.ndarray         # (M,) hierarchy level h_i (0 until grouped)
    adjacency: tuple               # (offset (N+1,), bond (2M,), side (2M,)) bonds per element
    anchor_elem: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # (A,) anchored elements
    box_lo: Optional[np.ndarray] = None   # wall box, m (None for explicit elements)
    box_hi: Optional[np.ndarray] = None
    cells: object = None           # sim.build.voronoi.VoronoiCells in body frames, wall scenes only
    packing: Optional[PackingResult] = None
    info: dict = field(default_factory=dict)
    # K of the bonded network, kept from the stability bound to the static equilibrium (both need it;
    # its assembly takes seconds at 10^5 elements): derived from the fields above, never compared
    _stiffness: object = field(default=None, init=False, repr=False, compare=False)

    @property
    def n_elements(self) -> int:
        return len(self.elem_pos0)

    @property
    def n_bonds(self) -> int:
        return len(self.bond_pairs)

    def stiffness(self):
        """The bonded network's stiffness K (`sim.build.stiffness.bonded_stiffness`), assembled once
        and kept until `take_stiffness`."""
        if self._stiffness is None:
            from sim.build.stiffness import bonded_stiffness
            self._stiffness = bonded_stiffness(self)
        return self._stiffness

    def take_stiffness(self):
        """K for its last user, who may change it in place: the model keeps no copy (4 GB at 10^6
        elements)."""
        stiffness, self._stiffness = self.stiffness(), None
        return stiffness

    def drop_stiffness(self):
        self._stiffness = None

    def stable_dt_estimate(self) -> float:
        """The largest stable time step, s (`sim.build.stability`: the bonded network's highest
        mode, contacts and damping); computed once per model."""
        if "stable_dt_s" not in self.info:
            from sim.build.stability import stable_dt
            t0 = time.perf_counter()
            self.info["stable_dt_s"] = stable_dt(self)
            self.info.setdefault("build_phases_s", {})["stability"] = time.perf_counter() - t0
        return self.info["stable_dt_s"]


def _wall_elements(scene: Scene):
    w = scene.wall
    size = np.asarray(w.size_m, dtype=np.float64)
    base = np.asarray(w.base_center_m, dtype=np.float64)
    box_lo = base - np.array([size[0] / 2, 0.0, size[2] / 2])
    box_hi = box_lo + size
    r = w.element_radius_m
    # centres stay inside the wall; the bottom is raised by r so the wall rests on the floor
    # without any initial floor penetration
    centre_lo = box_lo + np.array([0.0, r, 0.0])
    packing = pack_box(w.elements, r, centre_lo, box_hi, seed=scene.sim.seed, max_iterations=w.packing_iterations,
                       method=w.packing)
    pos = packing.positions
    if w.spatial_order:
        pos = pos[spatial_order(pos, 2.0 * r)]
    n = len(pos)
    mass = np.full(n, scene.material.density_kg_m3 * float(np.prod(size)) / n)
    # an element stands for its Voronoi cell: the wall's volume / n, ~1.9x its sphere's
    cell_radius = max(r, (3.0 * float(np.prod(size)) / n / (4.0 * math.pi)) ** (1.0 / 3.0))
    return pos, np.zeros_like(pos), np.zeros_like(pos), r, mass, cell_radius, box_lo, box_hi, packing


def _explicit_elements(scene: Scene):
    e = scene.elements
    pos = np.asarray(e.positions_m, dtype=np.float64).reshape(-1, 3)
    n = len(pos)
    vel = np.asarray(e.velocities_m_s, dtype=np.float64).reshape(-1, 3) if e.velocities_m_s else np.zeros((n, 3))
    omega = np.asarray(e.angular_velocities_rad_s, dtype=np.float64).reshape(-1, 3) if e.angular_velocities_rad_s else np.zeros((n, 3))
    r = e.radius_m
    mass = np.full(n, ball_mass_inertia(r, scene.material.density_kg_m3)[0])
    return pos, vel, omega, r, mass, r, None, None, None


@small_pages()
def build_model(scene: Scene, with_cells: bool = True, progress=None) -> Model:
    """Build the static model of a scene. `with_cells=False` skips the Voronoi cells (run-only).
    `model.info["build_phases_s"]` says how long each part took (packing, bonds, cells, stability).

    Where Taichi runs on a CPU, a big wall's packing sweeps and the stiffness K run as its kernels
    on every core (sim/build/packing_kernels.py, stiffness_kernels.py; numpy where it runs on a
    GPU). Their sums run in another order than numpy's, so their bits differ: Taichi not yet
    started is started here as the scene says (sim.arch, sim.precision), as its Simulation would
    be, so a scene gives the same model whoever builds it."""
    from sim.runtime import current_arch, init_taichi
    if current_arch() is None:
        init_taichi(scene.sim.arch, scene.sim.precision)
    phases, clock = {}, time.perf_counter()

    def lap(name):
        nonlocal clock
        now = time.perf_counter()
        phases[name] = now - clock
        clock = now
        if progress:
            progress(name)

    if scene.wall is not None:
        pos, vel, omega, r, mass, inertia_radius, box_lo, box_hi, packing = _wall_elements(scene)
    else:
        pos, vel, omega, r, mass, inertia_radius, box_lo, box_hi, packing = _explicit_elements(scene)
    lap("packing")
    if scene.bonds.pairs:
        pairs = np.asarray(scene.bonds.pairs, dtype=np.int64).reshape(-1, 2)
    elif scene.bonds.delaunay and scene.wall is not None:
        pairs = delaunay_bonds(pos, r, scene.bonds.max_length_factor)
    else:
        pairs = np.zeros((0, 2), dtype=np.int64)
    rest = pos[pairs[:, 1]] - pos[pairs[:, 0]]
    rest_length = np.linalg.norm(rest, axis=1)
    if len(pairs) and rest_length.min() <= 0:
        raise ValueError("a bond joins two elements at the same position")
    attach = np.stack([0.5 * rest, -0.5 * rest], axis=1)
    lap("bonds")
    cells = None
    if with_cells and box_lo is not None:
        from sim.build.voronoi import clipped_voronoi_cells
        cells = clipped_voronoi_cells(pos, box_lo, box_hi)
        lap("cells")
    anchors = np.zeros(0, dtype=np.int64)
    if scene.wall is not None and scene.wall.anchor_height_m > 0:
        anchors = np.flatnonzero(pos[:, 1] - box_lo[1] <= scene.wall.anchor_height_m)
    # a packing's centres are pos in another order: its distance is theirs (a k-d tree: 1.5 s at 10^6)
    closest = packing.min_distance if packing else min_centre_distance(pos)
    info = {"min_centre_distance_m": closest, "elements_requested": packing.requested if packing else len(pos),
            "build_phases_s": phases}
    if packing:
        info.update(packing_iterations=packing.iterations, elements_removed=packing.removed)
    model = Model(
        scene=scene, elem_pos0=pos, elem_vel0=vel, elem_omega0=omega, elem_radius=r, elem_mass=mass,
        elem_inertia=element_inertia(mass, inertia_radius, scene.material.rotational_inertia_scale), bond_pairs=pairs, bond_rest_length=rest_length, bond_attach=attach,
        bond_strength=np.asarray(scene.bonds.strength, dtype=np.float64) if scene.bonds.strength else np.ones(len(pairs)), bond_level=np.zeros(len(pairs), dtype=np.int32),
        adjacency=bond_adjacency(pairs, len(pos)), anchor_elem=anchors, box_lo=box_lo, box_hi=box_hi, cells=cells,
        packing=packing, info=info,
    )
    check_reachable(scene, r, vel, scene.source)
    if scene.sim.dt_s <= 0.0:  # automatic: a fraction of this wall's own bound, sub-stepped for fast bodies
        model.scene = scene.with_dt(min(scene.sim.dt_bound_fraction * model.stable_dt_estimate(), travel_dt(scene, r, vel)))
    return model


def element_inertia(mass_kg, inertia_radius_m, scale=1.0):
    """An element's moment of inertia (kg m^2): a solid sphere's 2/5 m R^2, R the radius of the
    sphere of the element's own volume (a wall element stands for its Voronoi cell, the wall's volume
    / n: R = 1.24 r in the paper's packing; an explicit element is its sphere, R = r), times
    material.rotational_inertia_scale. Of all bodies of one mass and volume the sphere has the least
    mean moment: the paper wall's cells have 1.38x this about their elements' centres (they are
    neither spheres nor centred on them; tests/test_build.py), so this is their inertia from below,
    without the cells (a run builds none). The cell's mass with the sphere's radius (2/5 m r^2, what
    this replaces) spun an element 1.5x too easily, and the spin modes bound the time step."""
    return sphere_inertia(mass_kg, inertia_radius_m) * scale


def sphere_inertia(mass_kg, radius_m):
    """Moment of inertia of a solid sphere, 2/5 m r^2, kg m^2 (elements and balls alike)."""
    return 0.4 * mass_kg * np.asarray(radius_m, dtype=np.float64) ** 2


def ball_mass_inertia(radius_m, density_kg_m3):
    """Mass (kg) and moment of inertia (kg m^2) of a solid ball."""
    mass = density_kg_m3 * 4.0 / 3.0 * math.pi * np.asarray(radius_m, dtype=np.float64) ** 3
    return mass, sphere_inertia(mass, radius_m)


def shot_arrays(scene: Scene) -> dict:
    """Ball slots as arrays, capacity sim.max_balls; unused slots never launch."""
    cap = scene.sim.max_balls
    out = {
        "radius": np.full(cap, 0.05), "density": np.full(cap, 7800.0),  # empty slots never launch
        "pos": np.zeros((cap, 3)), "vel": np.zeros((cap, 3)), "launch_time": np.full(cap, np.inf),
    }
    for i, s in enumerate(scene.shots):
        out["radius"][i] = s.radius_m
        out["density"][i] = s.density_kg_m3
        out["pos"][i] = s.position_m
        out["vel"][i] = s.velocity_m_s
        out["launch_time"][i] = s.time_s
    out["mass"], out["inertia"] = ball_mass_inertia(out["radius"], out["density"])
    return out
