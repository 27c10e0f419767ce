"""State: only what a step changes, as Taichi fields (the MuJoCo mjData / Warp State of a run).

Positions, orientations, velocities and spins of the elements and of the balls in flight (with the
balls' size and mass: a ball in flight is a body of the state), the forces of the last step
(Verlet's first half kick needs them), which bonds and anchors still hold and when and why the
others broke, sleeping, and the time. Everything that does not change during a run is in
`sim.step.model_fields.ModelFields`; what the user sets while it runs in `sim.step.control.Control`;
the Solver's scratch (grid, neighbour lists, bond loop list) in `sim.step.solver.Scratch`.

`save()` / `load()` / `copy_from()` make States interchangeable: after loading, tell the solver
`notify_changed("all")`. Fields use the runtime's default float type (`sim.runtime`).
"""
import numpy as np
import taichi as ti

from sim.build.bonds import CRITERIA  # noqa: F401  (re-exported: the codes of bond_broken_by)
from sim.build.model import Model, shot_arrays
from sim.runtime import runs_on_cpu


def np_float():
    """numpy float type of the Taichi runtime's default float."""
    return np_type(ti.lang.impl.get_runtime().default_fp)


# m: a wall reaching further from the origin keeps its positions in f64 on the CPU. An f32 position
# is rounded to 1.2e-7 m within 2 m of the origin (walls this size come to rest in f32, as every
# wall did before f64 positions), 2.4e-7 m at 2-4 m and 4.8e-7 m at 4-8 m
F32_POSITION_LIMIT_M = 2.0


def position_dtype(extent_m: float = float("inf"), choice: str = "auto"):
    """Taichi type of the positions of a wall that reaches `extent_m` from the origin: f64 on the
    CPU beyond F32_POSITION_LIMIT_M at either precision, else the default float.

    In f32 a position is rounded to 2.4e-7 m at 2-4 m from the origin and 4.8e-7 m at 4-8 m; a
    drift of h v below that is lost or rounded up, and the stiff bonds and contacts turned those
    jumps into a jitter that kept every wall taller than ~4 m from ever falling asleep
    (BENCHMARKS.md, "Positions in f64 on the CPU"). The kernels subtract positions in f64 and round the
    difference; everything else stays in the default float. A wall within 2 m keeps f32 positions:
    f64 ones cost its step 4-8 %. GPUs keep f32 (f64 is slow or absent there). `choice` is
    sim.position_precision: "f64" always on the CPU, "float" never."""
    cpu = ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)
    wide = choice == "f64" or (choice == "auto" and extent_m > F32_POSITION_LIMIT_M)
    return ti.f64 if cpu and wide else ti.lang.impl.get_runtime().default_fp


def np_type(dtype):
    """numpy float type of a Taichi float type."""
    return np.float64 if dtype == ti.f64 else np.float32


def placed_together(length: int, *fields):
    """Place fields made without a shape side by side, index by index (an array of structures), on
    a CPU backend; each its own array elsewhere. On a CPU the loops fetch a body's or a bond end's
    fields at a random index: side by side they share cache lines (the silhouette scene's all-awake
    step on one thread 2-4 % faster, BENCHMARKS.md). A GPU keeps the arrays apart (unmeasured here:
    its loops read each field across neighbouring threads, which separate arrays coalesce)."""
    if runs_on_cpu():
        ti.root.dense(ti.i, length).place(*fields)
    else:
        for field in fields:
            ti.root.dense(ti.i, length).place(field)
    return fields


def padded(values, length: int, dtype, fill=0) -> np.ndarray:
    """values along axis 0, padded with `fill` to `length` (the padding slots of a bond capacity)."""
    values = np.asarray(values, dtype)
    out = np.full((length,) + values.shape[1:], fill, dtype)
    out[: len(values)] = values
    return out


@ti.data_oriented
class State:
    # everything here is saved by `save` (the 0-D fields as scalars)
    FIELDS = ("elem_pos", "elem_vel", "elem_quat", "elem_omega", "elem_force", "elem_torque",
              "bond_intact", "bond_broken_by", "bond_broken_time", "bond_break_energy",
              "elem_anchored", "ball_pos", "ball_vel", "ball_quat", "ball_omega", "ball_force", "ball_torque",
              "ball_radius", "ball_inv_mass", "ball_inv_inertia", "ball_active",
              "elem_contact_peak", "elem_awake", "elem_wake", "elem_still_steps", "time", "step_index")

    def __init__(self, n_elements: int, bond_capacity: int, n_balls: int, position_type=None):
        n, mb, b = n_elements, bond_capacity, n_balls
        self.n_elements, self.bond_capacity, self.n_balls = n, mb, b
        self.position_type = position_type or position_dtype()  # `position_dtype`
        self.np_position = np_type(self.position_type)
        # what the bond loop reads at both ends of a bond, side by side (`placed_together`)
        self.elem_pos, self.elem_quat, self.elem_vel, self.elem_omega = placed_together(
            n, ti.Vector.field(3, self.position_type), ti.Vector.field(4, float), ti.Vector.field(3, float),
            ti.Vector.field(3, float))
        self.elem_force = ti.Vector.field(3, float, n)
        self.elem_torque = ti.Vector.field(3, float, n)
        self.bond_intact = ti.field(ti.i32, mb)
        self.bond_broken_by = ti.field(ti.i32, mb)     # sim.build.bonds.CRITERIA code, 0 while intact
        self.bond_broken_time = ti.field(float, mb)    # s, inf while intact
        self.bond_break_energy = ti.field(float, mb)   # spring energy the bond held when it broke, J (debris)
        self.elem_anchored = ti.field(ti.i32, n)       # 1 while tied to its initial point (the foundation)
        self.ball_pos = ti.Vector.field(3, float, b)
        self.ball_vel = ti.Vector.field(3, float, b)
        self.ball_quat = ti.Vector.field(4, float, b)
        self.ball_omega = ti.Vector.field(3, float, b)
        self.ball_force = ti.Vector.field(3, float, b)
        self.ball_torque = ti.Vector.field(3, float, b)
        self.ball_radius = ti.field(float, b)
        self.ball_inv_mass = ti.field(float, b)
        self.ball_inv_inertia = ti.field(float, b)
        self.ball_active = ti.field(ti.i32, b)         # 1 once launched (Control.ball_launch_time passed)
        # fine debris (sim.step.debris): while the debris feed is on, each element's peak contact
        # spring energy since it last shed, J
        self.elem_contact_peak = ti.field(float, n)
        # sleeping (sim.sleep): 1 = integrated; elem_wake collects this step's wake-ups
        self.elem_awake = ti.field(ti.i32, n)
        self.elem_wake = ti.field(ti.i32, n)
        self.elem_still_steps = ti.field(ti.i32, n)
        self.time = ti.field(float, ())
        self.step_index = ti.field(ti.i32, ())  # i32: software Vulkan has no 64-bit integers
        self.steps = 0  # steps taken (host count, for summaries)
        self.n_bonds = 0  # the model's bonds: slots past it are padding (see Workspace) and never hold

    def reset(self, model: Model, bond_count: int):
        """The packed wall at rest, every bond and anchor intact, the scene's balls not yet launched."""
        f = np_float()
        anchored = np.zeros(self.n_elements, dtype=np.int32)
        anchored[model.anchor_elem] = 1
        shots = shot_arrays(model.scene)
        self.n_bonds = bond_count
        self.steps = 0
        # one kernel writes every field (per-field from_numpy / fill would compile one kernel each)
        self._reset(model.elem_pos0.astype(self.np_position), model.elem_vel0.astype(f), model.elem_omega0.astype(f), anchored,
                    shots["pos"].astype(f), shots["vel"].astype(f), shots["radius"].astype(f),
                    (1.0 / shots["mass"]).astype(f), (1.0 / shots["inertia"]).astype(f), bond_count)

    @ti.kernel
    def _reset(self, pos: ti.types.ndarray(), vel: ti.types.ndarray(), omega: ti.types.ndarray(),
               anchored: ti.types.ndarray(), ball_pos: ti.types.ndarray(), ball_vel: ti.types.ndarray(),
               ball_radius: ti.types.ndarray(), ball_inv_mass: ti.types.ndarray(),
               ball_inv_inertia: ti.types.ndarray(), bond_count: ti.i32):
        zero = ti.Vector([0.0, 0.0, 0.0])
        for i in range(self.n_elements):
            self.elem_pos[i] = ti.Vector([pos[i, 0], pos[i, 1], pos[i, 2]])
            self.elem_vel[i] = ti.Vector([vel[i, 0], vel[i, 1], vel[i, 2]])
            self.elem_omega[i] = ti.Vector([omega[i, 0], omega[i, 1], omega[i, 2]])
            self.elem_quat[i] = ti.Vector([1.0, 0.0, 0.0, 0.0])
            self.elem_force[i] = zero
            self.elem_torque[i] = zero
            self.elem_anchored[i] = anchored[i]
            self.elem_contact_peak[i] = 0.0
            self.elem_awake[i] = 1
            self.elem_wake[i] = 0
            self.elem_still_steps[i] = 0
        for m in range(self.bond_capacity):
            self.bond_intact[m] = 1 if m < bond_count else 0  # the padding slots never hold
            self.bond_broken_by[m] = 0
            self.bond_broken_time[m] = ti.math.inf
            self.bond_break_energy[m] = 0.0
        for k in range(self.n_balls):
            self.ball_pos[k] = ti.Vector([ball_pos[k, 0], ball_pos[k, 1], ball_pos[k, 2]])
            self.ball_vel[k] = ti.Vector([ball_vel[k, 0], ball_vel[k, 1], ball_vel[k, 2]])
            self.ball_quat[k] = ti.Vector([1.0, 0.0, 0.0, 0.0])
            self.ball_omega[k] = zero
            self.ball_force[k] = zero
            self.ball_torque[k] = zero
            self.ball_radius[k] = ball_radius[k]
            self.ball_inv_mass[k] = ball_inv_mass[k]
            self.ball_inv_inertia[k] = ball_inv_inertia[k]
            self.ball_active[k] = 0
        self.time[None] = 0.0
        self.step_index[None] = 0

    def place_ball(self, slot: int, position, velocity, radius_m: float, mass_kg: float, inertia_kg_m2: float):
        """Put a ball, not yet launched, into a slot (its launch time is the Control's)."""
        p, v = [float(x) for x in position], [float(x) for x in velocity]
        self._place_ball(int(slot), *p, *v, float(radius_m), 1.0 / float(mass_kg), 1.0 / float(inertia_kg_m2))

    @ti.kernel
    def _place_ball(self, slot: ti.i32, px: float, py: float, pz: float, vx: float, vy: float, vz: float,
                    radius: float, inv_mass: float, inv_inertia: float):
        self.ball_active[slot] = 0
        self.ball_pos[slot] = ti.Vector([px, py, pz])
        self.ball_vel[slot] = ti.Vector([vx, vy, vz])
        self.ball_quat[slot] = ti.Vector([1.0, 0.0, 0.0, 0.0])
        self.ball_omega[slot] = ti.Vector([0.0, 0.0, 0.0])
        self.ball_radius[slot] = radius
        self.ball_inv_mass[slot] = inv_mass
        self.ball_inv_inertia[slot] = inv_inertia

    # --- interchangeable states ---------------------------------------------------------------
    def save(self) -> dict:
        """Every field as a numpy array (0-D fields as scalars), plus the host step count."""
        out = {name: getattr(self, name).to_numpy() for name in self.FIELDS}
        out["steps"], out["n_bonds"] = self.steps, self.n_bonds
        return out

    def load(self, saved: dict):
        """Restore what `save` returned, from this State or another one of the same model."""
        for name in self.FIELDS:
            field, value = getattr(self, name), saved[name]
            if field.shape == ():
                field[None] = value
            else:
                field.from_numpy(np.asarray(value))
        self.steps, self.n_bonds = int(saved["steps"]), int(saved["n_bonds"])

    def copy_from(self, other: "State"):
        self.load(other.save())

    POSE = ("elem_pos", "elem_quat")

    def save_pose(self) -> dict:
        return {name: getattr(self, name).to_numpy() for name in self.POSE}

    def load_pose(self, pose: dict):
        for name in self.POSE:
            getattr(self, name).from_numpy(pose[name])

    def to_numpy(self) -> dict:
        """The dynamic state as numpy arrays (bond arrays without the padding slots), copied out by
        one kernel (a per-field to_numpy compiles one kernel each)."""
        f, n, mb, b = np_float(), self.n_elements, self.bond_capacity, self.n_balls
        out = {"elem_pos": np.empty((n, 3), f), "elem_vel": np.empty((n, 3), f), "elem_quat": np.empty((n, 4), f),
               "elem_omega": np.empty((n, 3), f), "bond_intact": np.empty(mb, np.int32),
               "bond_broken_by": np.empty(mb, np.int32), "bond_broken_time": np.empty(mb, f),
               "bond_break_energy": np.empty(mb, f), "elem_anchored": np.empty(n, np.int32),
               "ball_pos": np.empty((b, 3), f), "ball_vel": np.empty((b, 3), f), "ball_quat": np.empty((b, 4), f),
               "ball_omega": np.empty((b, 3), f), "ball_active": np.empty(b, np.int32), "ball_radius": np.empty(b, f),
               "ball_mass": np.empty(b, f), "time_s": np.empty(1, f)}
        self._export(*out.values())
        m = self.n_bonds
        for key in ("bond_intact", "bond_broken_by", "bond_broken_time", "bond_break_energy"):
            out[key] = out[key][:m]
        for key in ("bond_intact", "elem_anchored", "ball_active"):
            out[key] = out[key].astype(bool)
        out["time_s"] = float(out["time_s"][0])
        return out

    @ti.kernel
    def _export(self, pos: ti.types.ndarray(), vel: ti.types.ndarray(), quat: ti.types.ndarray(),
                omega: ti.types.ndarray(), intact: ti.types.ndarray(), broken_by: ti.types.ndarray(),
                broken_time: ti.types.ndarray(), break_energy: ti.types.ndarray(), anchored: ti.types.ndarray(),
                ball_pos: ti.types.ndarray(), ball_vel: ti.types.ndarray(), ball_quat: ti.types.ndarray(),
                ball_omega: ti.types.ndarray(), ball_active: ti.types.ndarray(), ball_radius: ti.types.ndarray(),
                ball_mass: ti.types.ndarray(), time: ti.types.ndarray()):
        for i in range(self.n_elements):
            for c in ti.static(range(3)):
                pos[i, c] = ti.cast(self.elem_pos[i][c], float)  # snapshots keep the default float
                vel[i, c] = self.elem_vel[i][c]
                omega[i, c] = self.elem_omega[i][c]
            for c in ti.static(range(4)):
                quat[i, c] = self.elem_quat[i][c]
            anchored[i] = self.elem_anchored[i]
        for m in range(self.bond_capacity):
            intact[m] = self.bond_intact[m]
            broken_by[m] = self.bond_broken_by[m]
            broken_time[m] = self.bond_broken_time[m]
            break_energy[m] = self.bond_break_energy[m]
        for k in range(self.n_balls):
            for c in ti.static(range(3)):
                ball_pos[k, c] = self.ball_pos[k][c]
                ball_vel[k, c] = self.ball_vel[k][c]
                ball_omega[k, c] = self.ball_omega[k][c]
            for c in ti.static(range(4)):
                ball_quat[k, c] = self.ball_quat[k][c]
            ball_active[k] = self.ball_active[k]
            ball_radius[k] = self.ball_radius[k]
            ball_mass[k] = 1.0 / self.ball_inv_mass[k]
        time[0] = self.time[None]
