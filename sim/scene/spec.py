"""Static scene description: what is simulated, before anything is built.

Every physical constant is a named dataclass field carrying its unit, its meaning and its allowed
range in the field metadata; the scene-file loader validates against that metadata and
`docs/scenes.md` documents it. SI units throughout. Axes: y is up, the floor is the plane
y = floor.height_m, the wall's front face looks towards +z (where the camera and the balls come from).

Values the paper gives (wall size, element count and radius) are the defaults; the paper gives no
stiffness or threshold values, so those are chosen for a stable, interactive time step and are
documented as such.
"""
from __future__ import annotations

import dataclasses
import math
from decimal import Decimal
from dataclasses import dataclass, field
from typing import Optional

import numpy as np


def param(default, unit: str, doc: str, lo=None, hi=None, lo_open=False, choices=None, shape=None):
    """A dataclass field with unit, documentation and allowed range for validation and docs.

    `shape` describes list values: "vec3" ([x, y, z]), "vec3s" (list of them), "pairs" (list of
    [i, j]) or "scalars" (list of numbers); tuples of 3 numbers default to "vec3".
    """
    if shape is None and isinstance(default, tuple) and len(default) == 3:
        shape = "vec3"
    meta = {"unit": unit, "doc": doc, "lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "shape": shape}
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda d=tuple(default): d, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class WallSpec:
    """A box filled with randomly packed, bonded elements (the paper's wall, section 5; docs/method.md §2)."""
    size_m: tuple = param((1.0, 1.0, 0.08), "m", "wall width (x), height (y), depth (z); paper: 1.0 x 1.0 x 0.08. Under gravity a wall of the default material 0.08 m deep buckles out of its plane above ~2.7 m tall (the build warns: sim.step.equilibrium.self_weight_buckling_height); the height grows as depth^(2/3) and material.bond_stiffness_n_m^(1/3)", lo=0.0, lo_open=True)
    base_center_m: tuple = param((0.0, 0.0, 0.0), "m", "centre of the wall's bottom face; the wall spans y from here upwards")
    elements: int = param(2048, "", "number of elements to pack into the wall; paper: 2048", lo=1, hi=5_000_000)
    element_radius_m: float = param(0.017, "m", "radius r of every element; paper: 0.017", lo=0.0, lo_open=True)
    anchor_height_m: float = param(0.05, "m", "elements whose centre lies within this height of the wall's bottom are tied to their initial point by a breakable gap spring (the wall's foundation: a free-standing 1 m x 0.08 m wall of soft bonds topples by itself); 0: free-standing on the floor", lo=0.0)
    anchor_strength: float = param(10.0, "", "strength coefficient of the anchor springs: an anchor breaks when its element has moved more than bond_break_strain x (2r + skin, skin = sim.neighbour_skin_radii x r) x this x p from where it stood at t = 0 (the settled wall), p being 1, or under a map with the shape grouping p0 below the shape and pH below the brittle region (a foundation far stronger than the mortar, so a hit breaks the wall rather than knocking it off the floor; docs/method.md §14)", lo=0.0, lo_open=True)
    settle_s: float = param(0.05, "s", "before t = 0 the wall is put in its static equilibrium under gravity (a sparse linear solve), settles for this long (or until every element is slower than settle_rest_speed_m_s) with breaking off and extra drag, and breaking is then measured from the settled state: a bond only breaks on what a hit adds to the weight it already carries (weak bonds, p_i ~ 0.001, would otherwise snap under the wall's own weight); 0: no settling", lo=0.0)
    settle_drag_per_s: float = param(100.0, "1/s", "velocity drag while settling (removes the settling oscillation)", lo=0.0)
    settle_rest_speed_m_s: float = param(5e-4, "m/s", "the settle ends early once every element moves (and spins, at its surface) slower than this, looked at every 25 steps (sim.step.settle.SETTLE_CHECK_STEPS); 0: always the whole settle_s. A strip of the paper's wall at p = 0.001 (the weakest level) keeps every bond after the settle when it ends at up to 1.5e-3 m/s and loses most of them from 2.5e-3 m/s on; from the corrected static solution walls of 10^4 and 10^5 elements, and the paper's wall with f64 positions, are slower than 5e-4 m/s at the first look (25 of the paper wall's 1458 steps); with f32 positions (sim.position_precision, the default within 2 m of the origin) their ~1 mm/s rounding jitter keeps a wall above it, and it settles the whole settle_s", lo=0.0)
    packing: str = param("auto", "", "how the elements are packed: relax: uniform random centres pushed apart gently until none overlap (~600 sweeps, jammed: nearly every element touches a neighbour); stratified: one random centre per cell of a grid, pushed harder (10-20x faster at 10^5 elements, neighbours 0.7 % further apart on average); auto: relax up to 16384 elements, stratified beyond", choices=("auto", "relax", "stratified"))
    packing_iterations: int = param(2000, "", "maximum relaxation sweeps that push overlapping elements apart", lo=1)
    spatial_order: bool = param(True, "", "number the packed elements in Morton (Z-curve) order of their position, so neighbours sit close in memory (faster big walls); false: the packing's random order")


@dataclass
class ElementsSpec:
    """Explicit elements, for tiny analytic scenes (two bonded spheres, a falling sphere...)."""
    positions_m: tuple = param((), "m", "centre of each element, a list of [x, y, z]", shape="vec3s")
    velocities_m_s: tuple = param((), "m/s", "initial velocity of each element (default: at rest)", shape="vec3s")
    angular_velocities_rad_s: tuple = param((), "rad/s", "initial angular velocity of each element (default: none)", shape="vec3s")
    radius_m: float = param(0.017, "m", "radius of every element", lo=0.0, lo_open=True)


@dataclass
class BondSpec:
    """Gap springs: Delaunay edges of the element centres, or an explicit list (docs/method.md §3)."""
    pairs: tuple = param((), "", "explicit bonds as [i, j] element index pairs; empty: Delaunay edges (wall) or none (explicit elements)", shape="pairs")
    strength: tuple = param((), "", "strength coefficient of each explicit pair, multiplying the p_i of the [fracture] strategy (default 1)", lo=0.0, lo_open=True, shape="scalars")
    delaunay: bool = param(True, "", "make bonds from the 3-D Delaunay edges of the element centres when no pairs are given")
    max_length_factor: float = param(2.0, "", "Delaunay edges longer than this x 2r are dropped: they join elements with room for a third one between them (mostly hull slivers along the wall faces)", lo=1.0)


@dataclass
class MaterialSpec:
    """Elements' material: mass, contact law (paper eq. 4-6) and gap-spring law (eq. 7) with breaking (docs/method.md §2-§5)."""
    density_kg_m3: float = param(2400.0, "kg/m^3", "density; an element's mass is density x (wall volume / element count), so the wall weighs what a solid wall would (explicit elements: density x sphere volume)", lo=0.0, lo_open=True)
    contact_stiffness_n_m: float = param(1.0e6, "N/m", "k^cn, normal contact spring between touching spheres (eq. 5); softened from real concrete for an interactive time step", lo=0.0)
    contact_damping_normal_n_s_m: float = param(60.0, "N s/m", "eta^cn, normal contact dashpot (eq. 5)", lo=0.0)
    contact_damping_tangential_n_s_m: float = param(20.0, "N s/m", "eta^ct, tangential contact dashpot (eq. 6)", lo=0.0)
    friction_coefficient: float = param(0.6, "", "caps the tangential contact force at this x the normal force (Coulomb); not in the paper, which has a pure dashpot", lo=0.0)
    bond_stiffness_n_m: float = param(1.0e6, "N/m", "k^p, gap spring between the two elements' bond attachment points (eq. 7); much softer than concrete for an interactive time step, stiff enough that the 1 m wall carries its own weight (at 2e5 N/m it buckles)", lo=0.0)
    bond_twist_stiffness_n_m_rad: float = param(150.0, "N m/rad", "torsional stiffness resisting relative twist about the bond axis", lo=0.0)
    bond_damping_n_s_m: float = param(10.0, "N s/m", "dashpot on the relative velocity of the attachment points (internal friction of the mortar)", lo=0.0)
    bond_break_strain: float = param(0.01, "", "a bond breaks when its strain (length - rest length) / rest length has changed by more than this x p_i since t = 0 (the settled wall, see wall.settle_s)", lo=0.0, lo_open=True)
    bond_break_bend_rad: float = param(0.06, "rad", "a bond breaks when its bend angle (between its direction at t = 0 and now, in either element's body frame) exceeds this x p_i", lo=0.0, lo_open=True)
    local_damping: float = param(0.0, "", "Cundall's non-viscous local damping (as YADE's NewtonIntegrator damping): each component of the force an element's bonds and contacts exert on it (not its weight: free fall stays exact) is reduced by this x its magnitude against the element's motion, so every mode, down to a slow sway of a thin standing shape, loses the same fraction of its energy per cycle (bond dashpots barely touch modes far below a bond's own frequency); 0: none, energy is conserved", lo=0.0, hi=0.9)
    rotational_inertia_scale: float = param(1.0, "", "every element's moment of inertia is this x its own: a wall element's is 2/5 m R^2 with R the radius of a sphere of its cell's volume (the wall's volume / n, R = 1.24 r in the paper's packing), an explicit element's 2/5 m r^2. The spin modes of the bonded network are its highest (they bound the time step), so 2 makes the automatic step ~1.2x longer (43.2 -> 51.9 us on the paper wall); it also makes the elements spin slower than their cells would: 1 (the default) is the physical value, bench/work_precision.py measures what 2 changes", lo=1.0, hi=100.0)
    bond_break_twist_rad: float = param(0.08, "rad", "a bond breaks when its twist angle about the bond axis has changed by more than this x p_i since t = 0", lo=0.0, lo_open=True)


@dataclass
class FloorSpec:
    """The ground plane y = height_m (the paper's polygon floor; a plane will do)."""
    enabled: bool = param(True, "", "whether the floor exists")
    height_m: float = param(0.0, "m", "height of the floor plane")
    stiffness_n_m: float = param(1.0e6, "N/m", "normal spring of a sphere pressed into the floor")
    damping_normal_n_s_m: float = param(60.0, "N s/m", "normal dashpot of floor contacts", lo=0.0)
    damping_tangential_n_s_m: float = param(30.0, "N s/m", "tangential dashpot of floor contacts", lo=0.0)
    friction_coefficient: float = param(0.8, "", "caps the floor's tangential force at this x the normal force", lo=0.0)


@dataclass
class Shot:
    """One ball: a single large rigid EDEM element launched at time_s (the paper's numbered shots)."""
    time_s: float = param(0.0, "s", "launch time; before it the ball does not exist", lo=0.0)
    position_m: tuple = param((0.0, 0.5, 1.0), "m", "centre of the ball at launch")
    velocity_m_s: tuple = param((0.0, 0.0, -15.0), "m/s", "velocity of the ball at launch")
    radius_m: float = param(0.08, "m", "ball radius", lo=0.0, lo_open=True)
    density_kg_m3: float = param(7800.0, "kg/m^3", "ball density (steel: 7800)", lo=0.0, lo_open=True)


@dataclass
class FractureSpec:
    """Bond strengths: hierarchical grouping with a brittleness map (paper sections 3-5) or a baseline (docs/method.md §8-§11)."""
    strategy: str = param("uniform", "", "hierarchical: the paper's grouping and eq. 1; uniform: every bond one strength (fig. 7b); binary: the map without hierarchy, hard p0 and brittle one weak value (fig. 8)", choices=("hierarchical", "uniform", "binary"))
    map: str = param("", "", "brittleness image (black = hard, white = brittle) on the wall's front face, its top at the wall's top; a relative path is taken from the scene file's folder; empty: no map")
    grouping: str = param("shape", "", "how the hierarchical strategy groups the bonds under a map: shape: the hard shape's bonds at level 0, the brittle region's hierarchy up to piece_level, its outline and the cracks between the pieces at the top level (docs/fracture.md); literal: the paper's rule as written (the map's hard bonds at level 0, every other bond in one hierarchy). Without a map both are the paper's hierarchy", choices=("shape", "literal"))
    piece_level: int = param(6, "", "shape grouping: the brittle region's hierarchy stops at this level L, so its pieces hold up to about 2^L elements; every bond above it is a crack at the top level H = L + 1", lo=0, hi=64)
    ring_level: int = param(2, "", "shape grouping: brittle bonds of the elements bonded to the shape keep their hierarchy level only up to this one (pieces of up to about 2^ring_level elements around the shape, so no large piece wedges in its pockets); at least piece_level: no ring", lo=0, hi=64)
    map_threshold: float = param(0.5, "", "a pixel is hard when its darkness (1 - luminance, 0..1) is at least this", lo=0.0, hi=1.0)
    p0: float = param(1.0, "", "strength coefficient of level 0, the strongest (eq. 1); paper: 1.0", lo=0.0, lo_open=True)
    pH: float = param(0.001, "", "strength coefficient of the top level H, the weakest (eq. 1); paper: 0.001", lo=0.0, lo_open=True)
    n: float = param(30.0, "", "exponent of eq. 1: large n weakens only the top levels (large fragments), small n all but level 0 (many small ones); paper: 30", lo=0.0, lo_open=True)
    uniform_strength: float = param(1.0, "", "p of every bond with the uniform strategy; 0: auto, the mean p the hierarchical grouping of the same map gives", lo=0.0)
    binary_brittle_strength: float = param(0.0, "", "p of the brittle bonds with the binary strategy; 0: auto, the mean hierarchical p of those bonds", lo=0.0)


@dataclass
class DebrisSpec:
    """Fine debris (paper 3.1, docs/method.md §12): visual chips shed by elements that take a hit.

    When the spring energy delivered to an element (its peak contact spring energy in collisions
    plus half the stored energy of each of its bonds that breaks) reaches `energy_threshold_j`, it sheds
    `pieces_per_event` debris, each a scaled copy of its own Voronoi cell. Sizes follow the
    Rosin-Rammler distribution P(size < d) = 1 - exp(-(d / d_c)^m) with the characteristic size
    d_c = characteristic_size_fraction x 2r x (E_threshold / E)^size_energy_exponent: more energy, finer debris
    (exponent 1 is Rittinger's law: new surface, hence 1 / size, in proportion to the energy).
    Debris fly ballistically under gravity, bounce on the floor and come to rest there. They do not
    act on the elements (visual only; their mass is not taken from the wall). Off by default: then
    nothing is allocated and no kernel runs for them.
    """
    enabled: bool = param(False, "", "shed fine debris from elements that release enough spring energy")
    energy_threshold_j: float = param(0.5, "J", "spring energy delivered to one element (its peak contact spring energy in collisions plus half the spring energy of each of its bonds that breaks) at which it sheds debris; for the default wall a 15 m/s ball's direct hit delivers 1-25 J, a breaking p = 1 bond about 0.1-0.5 J, and the standing wall's own weight a few mJ", lo=0.0, lo_open=True)
    pieces_per_event: int = param(6, "", "debris an element sheds each time its released energy reaches the threshold", lo=1, hi=64)
    max_events_per_element: int = param(2, "", "how many times one element may shed debris", lo=1, hi=1000)
    rosin_rammler_shape: float = param(1.2, "", "uniformity exponent m of the Rosin-Rammler size distribution (crushed rock: about 0.7-1.5; large m: sizes close to d_c)", lo=0.0, lo_open=True)
    size_energy_exponent: float = param(1.0, "", "d_c falls as (E_threshold / E)^this with the released energy E (1: Rittinger's law; 0: d_c independent of the energy)", lo=0.0)
    characteristic_size_fraction: float = param(0.3, "", "Rosin-Rammler characteristic size d_c at the threshold energy, as a fraction of the element diameter 2r (no piece is larger than its element)", lo=0.0, lo_open=True, hi=1.0)
    min_size_fraction: float = param(0.05, "", "smallest debris size, as a fraction of the element diameter (finer debris are drawn at this size)", lo=0.0, lo_open=True, hi=1.0)
    kinetic_fraction: float = param(0.05, "", "fraction of the released energy that becomes the debris' kinetic energy (relative to their element)", lo=0.0, hi=1.0)
    max_speed_m_s: float = param(6.0, "m/s", "cap on a debris piece's speed relative to its element", lo=0.0)
    max_spin_rad_s: float = param(30.0, "rad/s", "largest initial spin of a debris piece (random axis)", lo=0.0)
    restitution: float = param(0.3, "", "ratio of the normal speed after and before a debris piece hits the floor", lo=0.0, hi=1.0)
    friction_coefficient: float = param(0.6, "", "Coulomb friction of debris on the floor (in impacts and sliding)", lo=0.0)
    max_pieces: int = param(4096, "", "debris slots; when all are used the oldest debris is recycled", lo=1, hi=1_000_000)
    time_step_s: float = param(1.0e-3, "s", "debris are advanced once per frame in sub-steps of at most this", lo=0.0, lo_open=True)


@dataclass
class CameraSpec:
    """Where renders look from (`shatterbox record`, the app's start view). Rendering lives in app/;
    this is only the description. auto frames the wall box from the front, a little above it."""
    framing: str = param("auto", "", "auto: frame the wall (or the elements) from +z, elevation_deg above, with margin to spare; manual: position_m, lookat_m and up", choices=("auto", "manual"))
    position_m: tuple = param((0.0, 1.125, 1.405), "m", "camera position (manual framing)")
    lookat_m: tuple = param((0.0, 0.47, 0.0), "m", "point the camera looks at (manual framing)")
    up: tuple = param((0.0, 1.0, 0.0), "", "up direction of the view (manual framing)")
    fov_deg: float = param(45.0, "deg", "vertical field of view", lo=1.0, hi=170.0)
    elevation_deg: float = param(25.0, "deg", "auto framing: how far above the wall's centre the camera looks down from", lo=-89.0, hi=89.0)
    margin: float = param(1.25, "", "auto framing: the wall fills 1 / margin of the view", lo=0.1, hi=100.0)


@dataclass
class SimSpec:
    """Time stepping, backend and run length."""
    dt_s: float = param(0.0, "s", "requested time step; 0 (the default): automatic, dt_bound_fraction x the stability bound of the built wall (`stable_dt_estimate_s` in the summary); rounded down so a frame is a whole number of steps; a step above the stability bound is refused (see allow_unstable_dt)", lo=0.0)
    dt_bound_fraction: float = param(1.0, "", "automatic time step (dt_s = 0): this fraction of the stability bound (the bound is 1.2-1.4x under the largest stable step measured; BENCHMARKS.md, Stability)", lo=0.0, hi=1.0, lo_open=True)
    frame_rate_hz: float = param(60.0, "Hz", "frames per simulated second (trajectory and video frames)", lo=0.0, lo_open=True)
    frames: int = param(90, "", "frames to simulate when the command line does not say", lo=0)
    gravity_m_s2: tuple = param((0.0, -9.81, 0.0), "m/s^2", "gravitational acceleration")
    integrator: str = param("verlet", "", "velocity Verlet (2nd order) or symplectic Euler (1st order)", choices=("verlet", "euler"))
    arch: str = param("cpu", "", "Taichi backend", choices=("cpu", "gpu", "cuda", "vulkan", "metal"))
    precision: str = param("f32", "", "floating-point precision of the Taichi fields and kernels; element positions follow position_precision (by default f64 on the CPU, at either precision, for a wall reaching past 2 m from the origin: the kernels subtract them in f64 and round the difference, as an f32 position 7 m from the origin is rounded to 4.8e-7 m, which kept tall walls jittering)", choices=("f32", "f64"))
    position_precision: str = param("auto", "", "element positions on the CPU: auto = f64 for a wall reaching past 2 m from the origin (f32 rounds a position there to 2.4e-7 m or more, a jitter that kept tall walls from ever resting), else the kernels' float (at 1-2 m f32 leaves a ~1 mm/s jitter at rest, below the sleep speed, and is 4-8 % faster); f64: always; float: the kernels' float (sim.precision). GPUs keep the kernels' float", choices=("auto", "f64", "float"))
    max_balls: int = param(16, "", "ball slots allocated (at least the number of shots); interactive shots use the free ones", lo=1, hi=4096)
    seed: int = param(1, "", "seed of every random choice (packing)", lo=0)
    neighbour_skin_radii: float = param(1.0, "element radii", "contact neighbour lists reach 2 r + skin; they and the grid are rebuilt only once some element or ball has moved half the skin (0: every step); 1 r rebuilds half as often as 0.5 r and costs 2 % more per step with every element awake", lo=0.0, hi=1.0)
    step_loop: str = param("auto", "", "parallel: one kernel launch per step, each loop spread over the cores (GPUs); serial: a whole frame of steps in one launch (no per-loop thread-pool cost), shared by frame_loop_threads threads; auto: serial on a CPU (up to serial_max_elements where it has one thread); serial runs on CPU backends only", choices=("auto", "parallel", "serial"))
    serial_max_elements: int = param(4096, "", "auto step loop: largest element count stepped serially on one CPU thread (with more threads, every size is)", lo=0)
    frame_loop_threads: int = param(0, "", "serial step loop: most CPU threads that share a frame's steps (each takes a part of every loop, meeting at a barrier between loops); 0 = Taichi's CPU threads (SHATTERBOX_CPU_THREADS sets them); 1 = one core", lo=0, hi=16)
    frame_loop_min_elements: int = param(256, "", "serial step loop: smallest wall whose frame is shared between threads (below it a barrier costs more than the work it splits)", lo=0)
    bond_compaction: float = param(0.125, "", "broken bonds leave the bond loop: its list of bonds is compacted (in order, so results do not change) once this fraction of its entries are broken bonds (0: never, every bond stays in the loop behind its intact test)", lo=0.0, hi=1.0)
    sleep: bool = param(True, "", "elements that have stayed still stop being integrated until something moving touches them, a ball comes near or one of their bonds breaks (compiled out when false)")
    sleep_speed_m_s: float = param(0.005, "m/s", "sleeping: an element sleeps once its speed and rim speed |omega| r stayed below this for sleep_after_s; moving faster than this, it wakes its sleeping neighbours", lo=0.0)
    sleep_after_s: float = param(0.02, "s", "sleeping: how long an element must stay below sleep_speed_m_s (longer than a bond vibration period, ~1.4 ms by default, so a vibrating element is not caught at a turning point)", lo=0.0, lo_open=True)
    sleep_wake_load: float = param(0.25, "", "sleeping: a bond with a sleeping end wakes it once the bond has passed this fraction of its breaking thresholds (stretch, bend or twist x p_i), so bonds cannot snap against a sleeper held fixed", lo=0.0, hi=1.0)
    play_margin_m: float = param(0.0, "m", "the play region: the wall's footprint (x and z) grown by this margin; 0 (the default): the wall's largest extent, at least 1 m (a wall toppling over lands inside it). Only bodies in it make the contact lists be remade when they move; ejecta and spent balls beyond it no longer do (they kept the lists being remade every ~20 steps), and their contacts with each other go unseen there (the floor still holds them); a large value (1e6) turns it off", lo=0.0)
    max_step_travel_radii: float = param(0.25, "", "no tunnelling: no ball or element may move more than this x the smallest radius (element or ball) in one step, elements counted at 2 x the fastest ball (what a heavy ball's hit gives a light element); the automatic step is shortened (sub-stepped) to keep it, a dt_s that breaks it is refused (sim/build/travel.py)", lo=0.0, lo_open=True, hi=2.0)
    max_steps_per_frame: int = param(20000, "", "no tunnelling: a shot so fast that keeping max_step_travel_radii needs more steps per frame than this is refused (lower its speed)", lo=1)
    allow_unstable_dt: bool = param(False, "", "accept a dt_s above the stability bound 2 / omega_max the engine computes from the stiffest bond and contact, or one that breaks max_step_travel_radii (refused otherwise, with the bound in the message); for stability benchmarks")


@dataclass
class Scene:
    """The whole static description. Exactly one of `wall` or `elements` gives the elements."""
    wall: Optional[WallSpec] = None
    elements: Optional[ElementsSpec] = None
    bonds: BondSpec = field(default_factory=BondSpec)
    material: MaterialSpec = field(default_factory=MaterialSpec)
    floor: FloorSpec = field(default_factory=FloorSpec)
    fracture: FractureSpec = field(default_factory=FractureSpec)
    debris: DebrisSpec = field(default_factory=DebrisSpec)
    camera: CameraSpec = field(default_factory=CameraSpec)
    shots: list = field(default_factory=list)
    sim: SimSpec = field(default_factory=SimSpec)
    name: str = "scene"
    source_dir: Optional[str] = None  # folder of the scene file: relative map paths start there
    source_file: Optional[str] = None  # the scene file, named by errors found after loading (None: built in Python)

    @property
    def source(self) -> str:
        """What errors about this scene name: its file, or its name when it has none."""
        return self.source_file or self.name

    def __post_init__(self):
        if self.wall is None and self.elements is None:
            self.wall = WallSpec()

    # --- derived quantities (never stored, so they cannot go stale) ---
    @property
    def steps_per_frame(self) -> int:
        if self.sim.dt_s <= 0.0:
            raise ValueError("sim.dt_s = 0 (automatic) is resolved when the wall is built: use the built model's "
                             "scene (build_model(scene).scene, Simulation.scene)")
        return max(1, math.ceil((1.0 / self.sim.frame_rate_hz) / self.sim.dt_s - 1e-9))

    def with_dt(self, dt_s: float) -> "Scene":
        """This scene with sim.dt_s set (how build_model resolves the automatic time step)."""
        return dataclasses.replace(self, sim=dataclasses.replace(self.sim, dt_s=dt_s))

    @property
    def dt(self) -> float:
        """The time step actually used: a frame is exactly steps_per_frame steps."""
        return 1.0 / (self.sim.frame_rate_hz * self.steps_per_frame)


SECTIONS = {
    "wall": WallSpec, "elements": ElementsSpec, "bonds": BondSpec, "material": MaterialSpec,
    "floor": FloorSpec, "fracture": FractureSpec, "debris": DebrisSpec, "camera": CameraSpec,
    "sim": SimSpec,
}


# Every number becomes a 32-bit float in the Taichi fields (f32 holds 1.2e-38..3.4e38, and products
# such as r^2 or m v^2 must stay inside it): a nonzero magnitude outside this range is a typo or
# garbage, never a physical value of a scene, and is refused rather than overflowing to inf or 0.
SMALLEST_MAGNITUDE, LARGEST_MAGNITUDE = 1e-30, 1e30


class OutOfRangeNumber(float):
    """A number in a scene's text whose magnitude is outside SMALLEST..LARGEST_MAGNITUDE, kept as
    its text for the error message. Read as a float it could silently become 0: once Taichi has run
    in a process the CPU flushes subnormals to zero, so float("5e-324") gives 0.0, a valid value."""

    def __new__(cls, text: str):
        number = super().__new__(cls, 0.0)
        number.text = text
        return number


def parse_number(text: str) -> float:
    """TOML's parse_float: the exact decimal value decides the range, not a float of it."""
    exact = Decimal(text.replace("_", ""))
    if exact.is_finite() and exact != 0 and not (SMALLEST_MAGNITUDE <= abs(exact) <= LARGEST_MAGNITUDE):
        return OutOfRangeNumber(text)
    return float(text)


def _refuse_out_of_range_text(value, meta, source, key):
    items = value if isinstance(value, (list, tuple)) else [value]
    for item in items:
        if isinstance(item, (list, tuple)):
            _refuse_out_of_range_text(item, meta, source, key)
        elif isinstance(item, OutOfRangeNumber):
            unit = f" {meta['unit']}" if meta.get("unit") else ""
            raise SceneError(f"{item.text} is out of range: a value must be 0 or between {SMALLEST_MAGNITUDE:g} and "
                             f"{LARGEST_MAGNITUDE:g}{unit} in magnitude", source, key)


class SceneError(ValueError):
    """A bad scene: names the file, the key and what is allowed."""

    def __init__(self, message: str, source: str = "<scene>", key: str = ""):
        self.source, self.key = source, key
        where = f"{source}: {key}: " if key else f"{source}: "
        super().__init__(where + message)


def check_value(spec_cls, name: str, value, source: str, key: str):
    """Validate one value against its field's metadata; returns the value converted to the field's type."""
    f = {f.name: f for f in dataclasses.fields(spec_cls)}[name]
    meta = f.metadata
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    _refuse_out_of_range_text(value, meta, source, key)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise SceneError(f"expected true or false, got {value!r}", source, key)
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or float(value) != int(value):
            raise SceneError(f"expected a whole number, got {value!r}", source, key)
        value = int(value)
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(f"expected a number, got {value!r}", source, key)
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(f"expected a finite number, got {value!r}", source, key)
        _check_magnitude(np.array([value]), meta, source, key)
    elif isinstance(default, str):
        if not isinstance(value, str):
            raise SceneError(f"expected a string, got {value!r}", source, key)
    elif isinstance(default, tuple):
        return _check_array(value, meta, source, key)
    _check_range(value, meta, source, key)
    return value


def _check_range(value, meta, source, key):
    lo, hi, choices = meta.get("lo"), meta.get("hi"), meta.get("choices")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if choices is not None and value not in choices:
        raise SceneError(f"{value!r} is not one of {', '.join(map(repr, choices))}", source, key)
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        op = ">" if meta.get("lo_open") else ">="
        raise SceneError(f"{value!r} is out of range: must be {op} {lo}{unit}" + (f" and <= {hi}{unit}" if hi is not None else ""), source, key)
    if hi is not None and value > hi:
        raise SceneError(f"{value!r} is out of range: must be <= {hi}{unit}", source, key)


def _check_magnitude(values: np.ndarray, meta, source, key):
    magnitude = np.abs(values)
    bad = (magnitude != 0.0) & ((magnitude < SMALLEST_MAGNITUDE) | (magnitude > LARGEST_MAGNITUDE))
    if np.any(bad):
        unit = f" {meta['unit']}" if meta.get("unit") else ""
        raise SceneError(f"{values[bad][0].item()!r} is out of range: a value must be 0 or between "
                         f"{SMALLEST_MAGNITUDE:g} and {LARGEST_MAGNITUDE:g}{unit} in magnitude", source, key)


def _check_array(value, meta, source, key):
    """Vectors (3 numbers) and lists of vectors, index pairs or numbers (see `param`'s shape)."""
    if not isinstance(value, (list, tuple)):
        raise SceneError(f"expected a list, got {value!r}", source, key)
    flat = list(value)
    while flat and isinstance(flat[0], (list, tuple)):
        flat = [x for item in flat for x in (item if isinstance(item, (list, tuple)) else [item])]
    if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in flat):
        raise SceneError("expected a list of numbers (or of [x, y, z] lists of numbers)", source, key)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError("expected a list of numbers (or of [x, y, z] lists of numbers)", source, key) from None
    shape = meta["shape"]
    if shape == "vec3" and arr.shape != (3,):
        raise SceneError(f"expected 3 numbers [x, y, z], got {value!r}", source, key)
    if shape == "scalars" and arr.ndim != 1:
        raise SceneError("expected a list of numbers", source, key)
    if shape in ("vec3s", "pairs") and arr.size:
        width = 2 if shape == "pairs" else 3
        if arr.ndim != 2 or arr.shape[1] != width:
            raise SceneError(f"expected a list of [{'i, j' if width == 2 else 'x, y, z'}] lists", source, key)
    if not np.all(np.isfinite(arr)):
        raise SceneError("expected finite numbers", source, key)
    _check_magnitude(arr, meta, source, key)
    if meta.get("lo") is not None:
        lo = meta["lo"]
        if np.any(arr < lo) or (meta.get("lo_open") and np.any(arr == lo)):
            raise SceneError(f"every entry must be {'>' if meta.get('lo_open') else '>='} {lo} {meta['unit']}", source, key)
    return tuple(map(tuple, arr.tolist())) if arr.ndim == 2 else tuple(arr.tolist())


def validate_scene(scene: Scene, source: str = "<scene>") -> Scene:
    """Cross-field checks that one field's range cannot express. Raises SceneError."""
    if scene.wall is not None and scene.elements is not None:
        raise SceneError("give either [wall] or [elements], not both", source, "elements")
    specs = [("sim", scene.sim), ("material", scene.material), ("floor", scene.floor), ("bonds", scene.bonds),
             ("fracture", scene.fracture), ("debris", scene.debris),
             ("camera", scene.camera)]
    specs += [("wall", scene.wall)] if scene.wall is not None else [("elements", scene.elements)]
    specs += [(f"shots[{i}]", s) for i, s in enumerate(scene.shots)]
    for section, spec in specs:  # the Python API path gets the same checks as scene files
        for f in dataclasses.fields(spec):
            setattr(spec, f.name, check_value(type(spec), f.name, getattr(spec, f.name), source, f"{section}.{f.name}"))
    if scene.elements is not None:
        e = scene.elements
        n = len(e.positions_m)
        if n == 0:
            raise SceneError("needs at least one element position", source, "elements.positions_m")
        for key in ("velocities_m_s", "angular_velocities_rad_s"):
            if len(getattr(e, key)) not in (0, n):
                raise SceneError(f"has {len(getattr(e, key))} entries but there are {n} elements", source, f"elements.{key}")
    if scene.bonds.pairs:
        n = scene.wall.elements if scene.wall is not None else len(scene.elements.positions_m)
        pairs = np.asarray(scene.bonds.pairs)
        if len(scene.bonds.strength) not in (0, len(pairs)):
            raise SceneError(f"has {len(scene.bonds.strength)} entries but there are {len(pairs)} pairs", source, "bonds.strength")
        if np.any(pairs < 0) or np.any(pairs >= n) or np.any(pairs[:, 0] == pairs[:, 1]) or np.any(pairs != np.round(pairs)):
            raise SceneError(f"every pair must name two different elements in 0..{n - 1}", source, "bonds.pairs")
    if scene.debris.min_size_fraction > scene.debris.characteristic_size_fraction:
        raise SceneError(f"{scene.debris.min_size_fraction} is larger than debris.characteristic_size_fraction "
                         f"({scene.debris.characteristic_size_fraction})", source, "debris.min_size_fraction")
    if scene.fracture.strategy == "binary" and not scene.fracture.map:
        raise SceneError("the binary strategy needs a brittleness map: set fracture.map", source, "fracture.strategy")
    if len(scene.shots) > scene.sim.max_balls:
        raise SceneError(f"{len(scene.shots)} shots need at least that many ball slots", source, "sim.max_balls")
    if scene.wall is not None:
        w = scene.wall
        if 2 * w.element_radius_m > min(w.size_m):
            raise SceneError(f"element diameter {2 * w.element_radius_m} m does not fit in the wall {list(w.size_m)} m", source, "wall.element_radius_m")
    if scene.elements is not None and len(scene.elements.positions_m) > 1:
        from scipy.spatial import cKDTree
        pairs = cKDTree(np.asarray(scene.elements.positions_m)).query_pairs(1e-6 * scene.elements.radius_m)
        if pairs:  # no direction to push them apart along: the contact force would be NaN
            i, j = sorted(min(pairs))
            raise SceneError(f"elements {i} and {j} are at the same position", source, f"elements.positions_m[{j}]")
    if scene.camera.framing == "manual":
        _check_manual_camera(scene.camera, source)
    _check_shots_start_clear(scene, source)
    return scene


def _check_manual_camera(camera: "CameraSpec", source: str):
    """A view needs a direction and an up that is not along it (else its basis is NaN)."""
    view = np.subtract(camera.lookat_m, camera.position_m)
    up = np.asarray(camera.up, dtype=np.float64)
    if not np.linalg.norm(view) > 0.0:
        raise SceneError(f"the camera looks at its own position {list(camera.position_m)}: "
                         f"give camera.lookat_m another point", source, "camera.lookat_m")
    if not np.linalg.norm(up) > 0.0:
        raise SceneError("must not be [0, 0, 0]: it is the direction that is up in the picture", source, "camera.up")
    if np.linalg.norm(np.cross(view / np.linalg.norm(view), up / np.linalg.norm(up))) < 1e-6:
        raise SceneError(f"{list(camera.up)} is along the view direction {view.tolist()}: no picture has that "
                         f"up; give a direction across it, e.g. [0, 1, 0]", source, "camera.up")


# a ball exactly touching the wall or another ball is clear: allow for the rounding of the positions
_TOUCHING = 1.0 - 1e-9


def _check_shots_start_clear(scene: Scene, source: str):
    """A ball must start outside the wall (the box its element centres fill, or every explicit
    element) and apart from every ball launched at the same time: overlapping, the contact springs
    would start compressed by up to a radius and fling both apart at absurd speeds."""
    if scene.wall is not None:
        size, base = np.asarray(scene.wall.size_m), np.asarray(scene.wall.base_center_m)
        box_lo = base - np.array([size[0] / 2, 0.0, size[2] / 2])
        box_hi = box_lo + size
    for i, shot in enumerate(scene.shots):
        centre, radius, key = np.asarray(shot.position_m), shot.radius_m, f"shots[{i}].position_m"
        where = f"the ball (radius {radius:g} m at {[round(float(x), 6) for x in centre]} m)"
        if scene.wall is not None:
            gap = float(np.linalg.norm(np.maximum(0.0, np.maximum(box_lo - centre, centre - box_hi))))
            if gap < radius * _TOUCHING:
                box = ", ".join(f"{axis} {lo:g}..{hi:g}" for axis, lo, hi in zip("xyz", box_lo, box_hi))
                raise SceneError(f"{where} starts inside the wall ({box} m): start it at least its radius "
                                 f"outside, e.g. z >= {box_hi[2] + radius:g} m in front of it", source, key)
        else:
            gaps = np.linalg.norm(np.asarray(scene.elements.positions_m) - centre, axis=1) - scene.elements.radius_m
            if np.any(gaps < radius * _TOUCHING):
                j = int(np.argmin(gaps))
                raise SceneError(f"{where} starts inside element {j} (elements.positions_m[{j}]): start it at "
                                 f"least the two radii from every element", source, key)
        for j, other in enumerate(scene.shots[:i]):
            apart = float(np.linalg.norm(centre - np.asarray(other.position_m)))
            if other.time_s == shot.time_s and apart < (radius + other.radius_m) * _TOUCHING:
                raise SceneError(f"{where} overlaps shots[{j}], launched at the same time ({shot.time_s:g} s): "
                                 f"their centres are {apart:.4g} m apart, under the sum of their radii "
                                 f"({radius + other.radius_m:g} m); move one or launch it later", source, key)
