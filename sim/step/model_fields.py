"""The Model on the device: what does not change during a run, as Taichi fields (mjModel / Warp Model).

Per element: inverse mass and inertia, its bonds (adjacency) and its anchor point; per bond: the
two ends, the body-frame attachment vectors and the rest length; the breaking reference (the
settled wall's strains and directions, `sim.step.settle`); and every physical constant of the
scene as a run-time value (`Params`), so a second simulation with another material, floor, time
step or element size reuses the compiled kernels. The breaking reference is written once, by
settling (`Solver.capture_reference`); a reset keeps it.
"""
import numpy as np
import taichi as ti

from sim.build.model import Model
from sim.step.state import np_float, np_type, padded, position_dtype

# name: (dtype, unit and meaning); filled from the scene by `Params.from_scene`
PARAMS = {
    "dt": (float, "s, time step"),
    "elem_radius": (float, "m, element radius r"),
    "skin": (float, "m, neighbour-list skin beyond contact range"),
    "list_reach": (float, "m, 2 r + skin: how far a neighbour list reaches"),
    "cell_size": (float, "m, hashed-grid cell edge (= list_reach)"),
    "k_c": (float, "N/m, contact normal stiffness"),
    "eta_cn": (float, "N s/m, contact normal damping"),
    "eta_ct": (float, "N s/m, contact tangential damping"),
    "mu": (float, "contact friction coefficient"),
    "k_b": (float, "N/m, bond (gap spring) stiffness"),
    "k_t": (float, "N m/rad, bond twist stiffness"),
    "eta_b": (float, "N s/m, bond damping"),
    "eps_break": (float, "bond breaking strain at p = 1"),
    "bend_break": (float, "rad, bond breaking bend angle at p = 1"),
    "twist_break": (float, "rad, bond breaking twist angle at p = 1"),
    "local_damping": (float, "Cundall local damping coefficient alpha"),
    "anchor_break": (float, "m, anchor breaking distance at p = 1"),
    "floor_y": (float, "m, floor height"),
    "k_f": (float, "N/m, floor stiffness"),
    "eta_fn": (float, "N s/m, floor normal damping"),
    "eta_ft": (float, "N s/m, floor tangential damping"),
    "mu_f": (float, "floor friction coefficient"),
    "sleep_speed": (float, "m/s, below this an element counts as still"),
    "sleep_steps": (ti.i32, "still steps before an element sleeps"),
    "wake_load": (float, "fraction of its breaking limit at which a bond wakes a sleeping end"),
    "compact_fraction": (float, "broken fraction of the bond loop that triggers compaction"),
    "n_bonds": (ti.i32, "bonds of the model (slots past it are padding)"),
    "play_x_lo": (float, "m, the play region's (sim.play_margin_m) smallest x"),
    "play_x_hi": (float, "m, its largest x"),
    "play_z_lo": (float, "m, its smallest z"),
    "play_z_hi": (float, "m, its largest z"),
}


def play_region(scene, elem_pos0: np.ndarray, elem_radius: float) -> tuple:
    """(x_lo, x_hi, z_lo, z_hi), m: the wall's footprint grown by sim.play_margin_m (0: its
    largest extent, at least 1 m, so a wall toppling over lands inside it)."""
    lo, hi = elem_pos0.min(axis=0) - elem_radius, elem_pos0.max(axis=0) + elem_radius
    margin = scene.sim.play_margin_m or max(1.0, float((hi - lo).max()))
    return lo[0] - margin, hi[0] + margin, lo[2] - margin, hi[2] + margin


def param_values(scene, elem_radius: float, n_bonds: int, play: tuple) -> dict:
    """The scene's constants under the kernels' names (`PARAMS`); `play` from `play_region`."""
    mat, floor, s = scene.material, scene.floor, scene.sim
    skin = s.neighbour_skin_radii * elem_radius
    reach = 2.0 * elem_radius + skin
    wall = scene.wall
    return {
        "dt": scene.dt, "elem_radius": elem_radius, "skin": skin, "list_reach": reach, "cell_size": reach,
        "k_c": mat.contact_stiffness_n_m, "eta_cn": mat.contact_damping_normal_n_s_m,
        "eta_ct": mat.contact_damping_tangential_n_s_m, "mu": mat.friction_coefficient,
        "k_b": mat.bond_stiffness_n_m, "k_t": mat.bond_twist_stiffness_n_m_rad, "eta_b": mat.bond_damping_n_s_m,
        "eps_break": mat.bond_break_strain, "bend_break": mat.bond_break_bend_rad,
        "twist_break": mat.bond_break_twist_rad, "local_damping": mat.local_damping,
        # an anchor lets go when its element has moved this far from the settled wall
        "anchor_break": mat.bond_break_strain * reach * (wall.anchor_strength if wall else 1.0),
        "floor_y": floor.height_m, "k_f": floor.stiffness_n_m, "eta_fn": floor.damping_normal_n_s_m,
        "eta_ft": floor.damping_tangential_n_s_m, "mu_f": floor.friction_coefficient,
        "sleep_speed": s.sleep_speed_m_s, "sleep_steps": max(1, round(s.sleep_after_s / scene.dt)),
        "wake_load": s.sleep_wake_load, "compact_fraction": s.bond_compaction, "n_bonds": n_bonds,
        "play_x_lo": play[0], "play_x_hi": play[1], "play_z_lo": play[2], "play_z_hi": play[3],
    }


FLOAT_PARAMS = tuple(name for name, (dtype, _) in PARAMS.items() if dtype is float)
INT_PARAMS = tuple(name for name, (dtype, _) in PARAMS.items() if dtype is not float)


@ti.data_oriented
class Params:
    """The run-time constants of `PARAMS`, one 0-D field each (read as `params.k_c[None]`)."""

    def __init__(self):
        for name, (dtype, _doc) in PARAMS.items():
            setattr(self, name, ti.field(dtype, ()))
        self._float_fields = [getattr(self, name) for name in FLOAT_PARAMS]
        self._int_fields = [getattr(self, name) for name in INT_PARAMS]

    def assign(self, values: dict):
        """Write them all in one kernel launch (a per-field write compiles a kernel per field)."""
        self._write(np.array([values[n] for n in FLOAT_PARAMS], dtype=np_float()),
                    np.array([values[n] for n in INT_PARAMS], dtype=np.int32))

    @ti.kernel
    def _write(self, floats: ti.types.ndarray(), ints: ti.types.ndarray()):
        for k in ti.static(range(len(FLOAT_PARAMS))):
            self._float_fields[k][None] = floats[k]
        for k in ti.static(range(len(INT_PARAMS))):
            self._int_fields[k][None] = ints[k]


@ti.data_oriented
class ModelFields:
    def __init__(self, n_elements: int, bond_capacity: int, position_type=None):
        n, mb = n_elements, bond_capacity
        self.position_type = position_type or position_dtype()
        self.n_elements, self.bond_capacity = n, mb
        self.params = Params()
        self.elem_inv_mass = ti.field(float, n)
        self.elem_inv_inertia = ti.field(float, n)
        self.bond_pairs = ti.Vector.field(2, ti.i32, mb)
        self.bond_attach_a = ti.Vector.field(3, float, mb)
        self.bond_attach_b = ti.Vector.field(3, float, mb)
        self.bond_rest_length = ti.field(float, mb)
        # each element's bonds: adj_bond[adj_offset[i]:adj_offset[i + 1]], adj_side 0 = first end,
        # adj_other the element at the bond's other end; bond_adj_slot: where bond m's two ends sit
        # in that list (the bond loop writes each end's force and torque there, so an element
        # gathers its bonds from one contiguous run)
        self.adj_offset = ti.field(ti.i32, n + 1)
        self.adj_bond = ti.field(ti.i32, 2 * mb)
        self.adj_side = ti.field(ti.i32, 2 * mb)
        self.adj_other = ti.field(ti.i32, 2 * mb)
        self.bond_adj_slot = ti.Vector.field(2, ti.i32, mb)
        self.elem_anchor_point = ti.Vector.field(3, self.position_type, n)  # as the positions: no rounding offset
        # breaking reference (sim.step.settle): bond strain, body-frame directions and twist, and
        # the anchors' positions, of the settled wall
        self.bond_ref_strain = ti.field(float, mb)
        self.bond_ref_dir_a = ti.Vector.field(3, float, mb)
        self.bond_ref_dir_b = ti.Vector.field(3, float, mb)
        self.bond_ref_twist = ti.field(float, mb)
        # rad, each end's angle between its attachment point and its reference direction (body
        # frame): the bond loop's cheap bend bound (sim.step.forces.bend_clear) adds it
        self.bond_ref_tilt = ti.Vector.field(2, float, mb)
        self.elem_anchor_ref = ti.Vector.field(3, float, n)

    def upload(self, model: Model):
        """Write a model of these sizes (its bonds padded to the capacity), its constants, and the
        packing as the breaking reference (zero strain and twist; settling replaces it)."""
        f, mb, m = np_float(), self.bond_capacity, model.n_bonds
        play = play_region(model.scene, model.elem_pos0, model.elem_radius)
        self.params.assign(param_values(model.scene, model.elem_radius, m, play))
        attach = model.bond_attach.reshape(-1, 2, 3)
        offset, bond, side = model.adjacency
        pairs = model.bond_pairs.reshape(-1, 2)
        other = pairs[bond, 1 - side] if len(bond) else np.zeros(0, np.int64)
        slot = np.zeros((m, 2), np.int64)
        slot[bond, side] = np.arange(len(bond))
        # one kernel for every field (per-field from_numpy would compile one kernel each)
        self._upload((1.0 / model.elem_mass).astype(f), (1.0 / model.elem_inertia).astype(f),
                     model.elem_pos0.astype(np_type(self.position_type)), padded(pairs, mb, np.int32),
                     padded(attach[:, 0], mb, f), padded(attach[:, 1], mb, f), padded(model.bond_rest_length, mb, f),
                     offset.astype(np.int32), padded(bond, 2 * mb, np.int32), padded(side, 2 * mb, np.int32),
                     padded(other, 2 * mb, np.int32), padded(slot, mb, np.int32))

    @ti.kernel
    def _upload(self, inv_mass: ti.types.ndarray(), inv_inertia: ti.types.ndarray(), pos0: ti.types.ndarray(),
                pairs: ti.types.ndarray(), attach_a: ti.types.ndarray(), attach_b: ti.types.ndarray(),
                rest: ti.types.ndarray(), offset: ti.types.ndarray(), adj_bond: ti.types.ndarray(),
                adj_side: ti.types.ndarray(), adj_other: ti.types.ndarray(), bond_slot: ti.types.ndarray()):
        for i in range(self.n_elements):
            self.elem_inv_mass[i] = inv_mass[i]
            self.elem_inv_inertia[i] = inv_inertia[i]
            self.elem_anchor_point[i] = ti.Vector([pos0[i, 0], pos0[i, 1], pos0[i, 2]])
            self.elem_anchor_ref[i] = ti.cast(self.elem_anchor_point[i], float)
        for i in range(self.n_elements + 1):
            self.adj_offset[i] = offset[i]
        for m in range(self.bond_capacity):
            self.bond_pairs[m] = ti.Vector([pairs[m, 0], pairs[m, 1]])
            self.bond_attach_a[m] = ti.Vector([attach_a[m, 0], attach_a[m, 1], attach_a[m, 2]])
            self.bond_attach_b[m] = ti.Vector([attach_b[m, 0], attach_b[m, 1], attach_b[m, 2]])
            self.bond_rest_length[m] = rest[m]
            self.bond_ref_strain[m] = 0.0
            self.bond_ref_dir_a[m] = self.bond_attach_a[m]  # body-frame a -> b at rest (a scale of it)
            self.bond_ref_dir_b[m] = self.bond_attach_b[m]
            self.bond_ref_twist[m] = 0.0
            self.bond_ref_tilt[m] = ti.Vector([0.0, 0.0])
            self.bond_adj_slot[m] = ti.Vector([bond_slot[m, 0], bond_slot[m, 1]])
        for e in range(2 * self.bond_capacity):
            self.adj_bond[e] = adj_bond[e]
            self.adj_side[e] = adj_side[e]
            self.adj_other[e] = adj_other[e]
