"""The EDEM stepping kernels: one launch per time step (parallel loop) or per frame (serial loop).

Per step (velocity Verlet, kick-drift-kick; or symplectic Euler):
  half kick with last step's forces -> drift positions and orientations -> launch due balls ->
  rebuild the hashed grid -> bond forces and breaking -> gather forces on elements -> forces on
  balls -> second half kick.
Every loop writes only its own element's / bond's / ball's outputs (forces are *gathered*, never
scattered with atomics), which keeps results bit-for-bit deterministic on a given arch and makes
the loops cheap; each top-level loop of the kernel runs in parallel, one after another.
Broken bonds leave the bond loop: it runs over a list of bond indices that `_compact_bonds`
compacts, in order, once sim.bond_compaction of it are broken.

The kernels read the model (`ModelFields`, its constants in `params`), the `State` and the
`Control`, and own their `Scratch`. Only the structure is compiled in: field sizes, the
integrator, the serial or parallel loop, and four switches that remove code when off (sleeping,
the floor, local damping, bond compaction; and the debris feed, a template argument). Material,
floor, sleep and time-step values are run-time fields, so one compiled Solver serves every
simulation of the same structure (`sim.step.workspace`).
"""

from dataclasses import dataclass

import taichi as ti

from sim.step.control import Control
from sim.step.forces import bend_exceeds, bond_state, contact_energy, floor_contact, hash_cell, same_cell, sphere_contact
from sim.step.model_fields import ModelFields
from sim.step.quat import quat_from_rotvec, quat_mul
from sim.step.state import State

# Spheres of radius r whose centres lie within 2r + skin (skin <= r) of a centre: at most
# 0.74 x ((3r + r) / r)^3 ~ 47 by packing density, ~28 for the default skin; 48 never overflows
# without deep overlaps (an overflow is counted in nbr_overflow and reported by check_health)
NEIGHBOUR_CAPACITY = 48


def uses_serial_loop(scene, n_elements: int) -> bool:
    """Whether steps run serially, a frame per launch (see SimSpec.step_loop)."""
    from sim.step.runtime import current_arch
    loop, cpu = scene.sim.step_loop, current_arch() in ("x64", "arm64")
    if loop == "serial" and not cpu:
        # a GPU backend ends a long serial loop early without an error (on Vulkan 120 of 2000 steps
        # of one launch ran): refuse rather than give a wrong answer
        from sim.scene.spec import SceneError
        raise SceneError(f"sim.step_loop = \"serial\" runs on CPU backends only, not on {current_arch()}; "
                         f"use \"auto\" or \"parallel\"", scene.name, "sim.step_loop")
    if loop == "auto":
        return cpu and n_elements <= scene.sim.serial_max_elements
    return loop == "serial"


@dataclass(frozen=True)
class Structure:
    """What the kernels are compiled for: two simulations with equal Structures share them."""
    n_elements: int
    bond_capacity: int
    n_balls: int
    verlet: bool
    serial: bool
    sleep: bool
    floor: bool
    local_damping: bool
    compaction: bool

    @classmethod
    def of(cls, scene, n_elements: int, bond_capacity: int) -> "Structure":
        return cls(n_elements, bond_capacity, scene.sim.max_balls, scene.sim.integrator == "verlet",
                   uses_serial_loop(scene, n_elements), bool(scene.sim.sleep), bool(scene.floor.enabled),
                   scene.material.local_damping > 0.0, scene.sim.bond_compaction > 0.0)


def _next_pow2(n: int) -> int:
    return 1 << max(6, int(n - 1).bit_length())


@ti.data_oriented
class Scratch:
    """The solver's working memory: derived from the state, rebuilt when stale, never saved."""

    def __init__(self, n: int, mb: int):
        self.n_buckets = _next_pow2(2 * n)
        nb = self.n_buckets
        # bond loop: bond_active[:n_active_bonds], the intact bonds in index order (plus those
        # broken since the last compaction, which sim.bond_compaction bounds)
        self.bond_active = ti.field(ti.i32, mb)
        self.n_active_bonds = ti.field(ti.i32, ())
        self.bonds_broken_pending = ti.field(ti.i32, ())  # broken since the last compaction
        self.bond_compactions = ti.field(ti.i32, ())      # compactions so far (benchmarks and tests)
        self.bond_force_a = ti.Vector.field(3, float, mb)  # force on the first end; the second gets minus it
        self.bond_torque_a = ti.Vector.field(3, float, mb)
        self.bond_torque_b = ti.Vector.field(3, float, mb)
        # hashed uniform grid (counting sort by bucket)
        self.elem_cell = ti.Vector.field(3, ti.i32, n)
        self.elem_bucket = ti.field(ti.i32, n)
        self.bucket_count = ti.field(ti.i32, nb)
        self.bucket_start = ti.field(ti.i32, nb)
        self.bucket_cursor = ti.field(ti.i32, nb)
        self.sorted_elem = ti.field(ti.i32, n)
        # Verlet neighbour lists: each element's neighbours within contact range + skin when the
        # grid was last built; valid until some element has moved half the skin since
        self.nbr_capacity = NEIGHBOUR_CAPACITY
        self.nbr_count = ti.field(ti.i32, n)
        self.nbr_list = ti.field(ti.i32, (n, NEIGHBOUR_CAPACITY))
        self.pos_at_build = ti.Vector.field(3, float, n)
        self.max_drift2 = ti.field(float, ())    # largest squared move since the build, m^2
        self.grid_stale = ti.field(ti.i32, ())   # 1: rebuild grid and lists before the next forces
        self.grid_builds = ti.field(ti.i32, ())  # rebuilds so far (benchmarks and tests)
        self.nbr_overflow = ti.field(ti.i32, ())  # most neighbours an element had beyond capacity


@ti.data_oriented
class Solver:
    def __init__(self, structure: Structure, model: ModelFields, state: State, control: Control):
        self.structure = structure
        self.model, self.state, self.control = model, state, control
        self.scratch = Scratch(structure.n_elements, structure.bond_capacity)
        self.n, self.m, self.b = structure.n_elements, structure.bond_capacity, structure.n_balls
        self.nb, self.cap = self.scratch.n_buckets, self.scratch.nbr_capacity
        self.verlet, self.serial = structure.verlet, structure.serial
        # compile-time switches that remove code (see the module docstring)
        self.sleep_on, self.floor_on = structure.sleep, structure.floor
        self.damping_on, self.compaction_on = structure.local_damping, structure.compaction
        self.forces_valid = False

    # ------------------------------------------------------------------ public
    def start(self):
        """A fresh run on the state as it is now (the bond loop holds every intact bond)."""
        self._clear_counters()
        self.notify_changed("all")

    @ti.kernel
    def _clear_counters(self):
        sc = self.scratch
        sc.grid_builds[None] = 0
        sc.bond_compactions[None] = 0
        sc.nbr_overflow[None] = 0
        sc.grid_stale[None] = 1

    # what each change makes stale: (forces, neighbour lists, bond loop list, sleepers)
    _STALE = {
        "positions": (True, True, False, True),    # or orientations
        "velocities": (True, False, False, True),  # the dashpots
        "bonds": (True, False, True, True),        # intactness written
        "balls": (True, True, False, True),        # balls removed or replaced (a fired ball needs nothing)
        "gravity": (False, False, False, True),    # sleepers rest under the old gravity
        "all": (True, True, True, True),
    }
    CHANGES = tuple(_STALE)

    def notify_changed(self, what: str):
        """Tell the solver what was written from outside its kernels, so it recomputes what depends
        on it (see _STALE): "positions", "velocities", "bonds", "balls", "gravity" or
        "all"."""
        if what not in self._STALE:
            raise ValueError(f"notify_changed({what!r}): not one of {', '.join(self.CHANGES)}")
        forces, lists, bond_list, wake = self._STALE[what]
        if forces:
            self.forces_valid = False  # Verlet's first half kick would use them
        if lists or bond_list or wake:  # one launch for the rest
            self._changed(int(lists), int(bond_list), int(wake))

    @ti.kernel
    def _changed(self, positions: ti.i32, bonds: ti.i32, wake: ti.i32):
        if positions:
            self.scratch.grid_stale[None] = 1
        if bonds:
            self._list_intact_bonds()
        if wake:
            for i in range(self.n):
                self.state.elem_awake[i] = 1

    def step(self, count: int = 1):
        feed = self.control.debris_feed_on
        if self.serial:  # one kernel for both calls: each compiled kernel costs seconds
            if self.verlet and not self.forces_valid:
                self._steps_serial(1, 0, feed)  # forces only, so the first half kick has them
            self._steps_serial(count, 1, feed)
        else:
            if self.verlet and not self.forces_valid:
                self._step_kernel(0, feed)
            for _ in range(count):
                self._step_kernel(1, feed)
        self.forces_valid = True
        self.state.steps += count

    @ti.kernel
    def capture_reference(self):
        """Make the current state the reference that breaking is measured from."""
        md, s = self.model, self.state
        for m in range(self.m):
            if m < md.params.n_bonds[None]:
                a, b = md.bond_pairs[m][0], md.bond_pairs[m][1]
                strain, dir_a, dir_b, twist, ra, rb, gap, gap_vel = bond_state(
                    s.elem_pos[a], s.elem_quat[a], s.elem_vel[a], s.elem_omega[a], md.bond_attach_a[m],
                    s.elem_pos[b], s.elem_quat[b], s.elem_vel[b], s.elem_omega[b], md.bond_attach_b[m],
                    md.bond_rest_length[m])
                md.bond_ref_strain[m] = strain
                md.bond_ref_dir_a[m] = dir_a
                md.bond_ref_dir_b[m] = dir_b
                md.bond_ref_twist[m] = twist
        for i in range(self.n):
            md.elem_anchor_ref[i] = s.elem_pos[i]

    @ti.func
    def _list_intact_bonds(self):
        """The bond loop's list: every intact bond, in index order (as compaction keeps it); a
        serial task of its own (inside an `if`)."""
        sc = self.scratch
        count = 0
        for m in range(self.m):
            if self.state.bond_intact[m]:
                sc.bond_active[count] = m
                count += 1
        sc.n_active_bonds[None] = count
        sc.bonds_broken_pending[None] = 0

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _step_kernel(self, advance: ti.i32, feed: ti.template()):
        # advance = 0 only evaluates forces; one kernel serves both so it is compiled once.
        # feed (compile time): record collision energies for fine debris; without debris the
        # kernel has none of that code
        self._one_step(advance, feed)

    @ti.kernel
    def _steps_serial(self, count: ti.i32, advance: ti.i32, feed: ti.template()):
        # the same step, its loops nested in a serial loop: one launch, one core, no thread-pool
        # round trip per loop (which at a few thousand elements costs more than the loop's work)
        ti.loop_config(serialize=True)
        for _ in range(count):
            self._one_step(advance, feed)

    @ti.func
    def _one_step(self, advance, feed: ti.template()):
        P, s = self.model.params, self.state
        h = P.dt[None] * advance
        # time from an integer step count: summing dt in f32 drifts by ~1e-5 s per second
        s.step_index[None] += advance
        s.time[None] = ti.cast(s.step_index[None], float) * P.dt[None]
        if ti.static(self.verlet):
            self._integrate(0.5 * h, h, True)  # half kick with last step's forces, drift, launch due balls
            self._forces(feed)
            self._integrate(0.5 * h, 0.0, False)
        else:
            self._integrate(0.0, 0.0, True)
            self._forces(feed)
            self._integrate(h, h, False)

    # ------------------------------------------------------------------ integration
    @ti.func
    def _integrate(self, h_kick, h_drift, launch: ti.template()):
        """Kick velocities by h_kick, then drift positions and orientations by h_drift.

        One loop per body kind (each parallel loop costs a thread-pool round trip, which at 2048
        elements is a good part of a step).
        """
        md, s, c, sc = self.model, self.state, self.control, self.scratch
        drag = ti.exp(-c.drag_per_s[None] * h_kick)  # only while settling; 1 otherwise
        alpha = md.params.local_damping[None]
        for i in range(self.n):
            if self._is_awake(i):
                f, tq = s.elem_force[i], s.elem_torque[i]
                if ti.static(self.damping_on):
                    # Cundall's non-viscous local damping of the forces the element's bonds and
                    # contacts exert (not its weight, so free fall stays exact): each component
                    # loses alpha |F| against the motion, the same fraction of energy per cycle
                    # for a slow sway of a standing shape as for a bond's vibration
                    inner = f - c.gravity[None] / md.elem_inv_mass[i]
                    f -= alpha * ti.abs(inner) * ti.math.sign(s.elem_vel[i])
                    tq -= alpha * ti.abs(tq) * ti.math.sign(s.elem_omega[i])
                s.elem_vel[i] = drag * (s.elem_vel[i] + h_kick * f * md.elem_inv_mass[i])
                # isotropic inertia: no gyroscopic term
                s.elem_omega[i] = drag * (s.elem_omega[i] + h_kick * tq * md.elem_inv_inertia[i])
                if h_drift != 0.0:
                    s.elem_pos[i] += h_drift * s.elem_vel[i]
                    s.elem_quat[i] = quat_mul(quat_from_rotvec(h_drift * s.elem_omega[i]), s.elem_quat[i]).normalized()
                    moved = s.elem_pos[i] - sc.pos_at_build[i]
                    ti.atomic_max(sc.max_drift2[None], moved.dot(moved))
            if ti.static(self.sleep_on and not launch):  # end of the step: who sleeps, who wakes
                self._sleep_or_wake(i)
        for k in range(self.b):
            if s.ball_active[k]:
                s.ball_vel[k] += h_kick * s.ball_force[k] * s.ball_inv_mass[k]
                s.ball_omega[k] += h_kick * s.ball_torque[k] * s.ball_inv_inertia[k]
                s.ball_pos[k] += h_drift * s.ball_vel[k]
                s.ball_quat[k] = quat_mul(quat_from_rotvec(h_drift * s.ball_omega[k]), s.ball_quat[k]).normalized()
            elif ti.static(launch) and s.time[None] >= c.ball_launch_time[k]:
                s.ball_active[k] = 1  # enters with zero force: its contacts are computed this step
                # where it would be had it flown since its launch time (no step is lost)
                s.ball_pos[k] += (s.time[None] - c.ball_launch_time[k]) * s.ball_vel[k]
                s.ball_force[k] = ti.Vector([0.0, 0.0, 0.0])
                s.ball_torque[k] = ti.Vector([0.0, 0.0, 0.0])

    @ti.func
    def _is_awake(self, i):
        awake = True
        if ti.static(self.sleep_on):
            awake = self.state.elem_awake[i] != 0
        return awake

    @ti.func
    def _sleep_or_wake(self, i):
        """Count an awake element's still steps and put it to sleep after sleep_steps; apply the
        wake-ups this step's force loops wrote (to elem_wake, never to elem_awake, which they
        read: the outcome cannot depend on the loops' thread order)."""
        P, s, c = self.model.params, self.state, self.control
        if s.elem_awake[i]:
            still = P.sleep_speed[None]
            slow = s.elem_vel[i].norm() < still and s.elem_omega[i].norm() * P.elem_radius[None] < still
            if c.sleep_enabled[None] and slow and s.elem_wake[i] == 0:
                s.elem_still_steps[i] += 1
                if s.elem_still_steps[i] >= P.sleep_steps[None]:
                    s.elem_awake[i] = 0
                    s.elem_vel[i] = ti.Vector([0.0, 0.0, 0.0])
                    s.elem_omega[i] = ti.Vector([0.0, 0.0, 0.0])
                    s.elem_force[i] = ti.Vector([0.0, 0.0, 0.0])
                    s.elem_torque[i] = ti.Vector([0.0, 0.0, 0.0])
            else:
                s.elem_still_steps[i] = 0
        elif s.elem_wake[i] or c.sleep_enabled[None] == 0:
            s.elem_awake[i] = 1
            s.elem_still_steps[i] = 0
        s.elem_wake[i] = 0

    @ti.func
    def _wake(self, i):
        if ti.static(self.sleep_on):
            self.state.elem_wake[i] = 1  # every writer writes 1: the race is harmless

    # ------------------------------------------------------------------ forces
    @ti.func
    def _forces(self, feed: ti.template()):
        if ti.static(self.compaction_on):
            self._compact_bonds()  # last step's breaks; shares the serial task that opens _build_grid
        self._build_grid()
        self._bond_forces()
        self._element_forces(feed)
        self._ball_forces()

    @ti.func
    def _compact_bonds(self):
        """Drop the broken bonds from the bond loop's list once they are compact_fraction of it.

        In order, so the loop visits the intact bonds in the same order as before and the results
        do not change. The loop sits inside an `if`, which makes it part of a serial task (with the
        grid's staleness test, no launch of its own): it runs a few times per break-up, and a
        top-level loop with a run-time bound would be launched every step (on Vulkan over a grid
        sized for the largest possible bound)."""
        sc = self.scratch
        if sc.bonds_broken_pending[None] > self.model.params.compact_fraction[None] * sc.n_active_bonds[None]:
            kept = 0
            for k in range(sc.n_active_bonds[None]):
                m = sc.bond_active[k]
                if self.state.bond_intact[m]:
                    sc.bond_active[kept] = m
                    kept += 1
            sc.n_active_bonds[None] = kept
            sc.bonds_broken_pending[None] = 0
            sc.bond_compactions[None] += 1

    @ti.func
    def _build_grid(self):
        """Hash the elements into cells of the list reach and rebuild every neighbour list, but only
        when the lists are stale (an element moved half the skin, or positions were written).

        Each loop tests the flag itself rather than sitting inside one `if`: Taichi parallelises
        only loops at the top level of a kernel."""
        sc, s = self.scratch, self.state
        cell_size = self.model.params.cell_size[None]
        if sc.max_drift2[None] > (0.5 * self.model.params.skin[None]) ** 2:
            sc.grid_stale[None] = 1
        for k in range(self.nb):
            if sc.grid_stale[None]:
                sc.bucket_count[k] = 0
        for i in range(self.n):
            if sc.grid_stale[None]:
                c = ti.cast(ti.floor(s.elem_pos[i] / cell_size), ti.i32)
                sc.elem_cell[i] = c
                h = hash_cell(c, self.nb)
                sc.elem_bucket[i] = h
                ti.atomic_add(sc.bucket_count[h], 1)
        ti.loop_config(serialize=True)
        for k in range(self.nb):
            if sc.grid_stale[None]:
                sc.bucket_start[k] = 0 if k == 0 else sc.bucket_start[k - 1] + sc.bucket_count[k - 1]
                sc.bucket_cursor[k] = sc.bucket_start[k]
        for i in range(self.n):
            if sc.grid_stale[None]:
                slot = ti.atomic_add(sc.bucket_cursor[sc.elem_bucket[i]], 1)
                sc.sorted_elem[slot] = i
        for k in range(self.nb):  # scatter order is racy: sort each (short) bucket for determinism
            if sc.grid_stale[None]:
                start = sc.bucket_start[k]
                for a in range(start + 1, start + sc.bucket_count[k]):
                    key = sc.sorted_elem[a]
                    c = a - 1
                    while c >= start and sc.sorted_elem[c] > key:
                        sc.sorted_elem[c + 1] = sc.sorted_elem[c]
                        c -= 1
                    sc.sorted_elem[c + 1] = key
        for i in range(self.n):
            if sc.grid_stale[None]:
                self._build_list(i)
        if sc.grid_stale[None]:
            sc.grid_stale[None] = 0
            sc.max_drift2[None] = 0.0
            sc.grid_builds[None] += 1

    @ti.func
    def _build_list(self, i):
        sc, s = self.scratch, self.state
        reach = self.model.params.list_reach[None]
        xi, ci = s.elem_pos[i], sc.elem_cell[i]
        count = 0
        for nbr in range(27):  # a run-time loop: unrolling it 27x made compilation take ~40 s
            cc = ci + ti.Vector([nbr % 3 - 1, (nbr // 3) % 3 - 1, nbr // 9 - 1])
            h = hash_cell(cc, self.nb)
            for slot in range(sc.bucket_start[h], sc.bucket_start[h] + sc.bucket_count[h]):
                j = sc.sorted_elem[slot]
                if j != i and same_cell(sc.elem_cell[j], cc):
                    d = s.elem_pos[j] - xi
                    if d.dot(d) < reach * reach:
                        if count < self.cap:
                            sc.nbr_list[i, count] = j
                        count += 1
        if count > self.cap:
            ti.atomic_max(sc.nbr_overflow[None], count - self.cap)
            count = self.cap
        sc.nbr_count[i] = count
        sc.pos_at_build[i] = xi

    @ti.func
    def _bond_forces(self):
        md, P, s, c, sc = self.model, self.model.params, self.state, self.control, self.scratch
        k_b, k_t, eta_b, wake_load = P.k_b[None], P.k_t[None], P.eta_b[None], P.wake_load[None]
        # a compile-time bound and a test, not range(n_active_bonds): Vulkan launches a loop with a
        # run-time bound over a grid for the largest possible count (60x slower steps on lavapipe)
        for k in range(self.m):
            if k < sc.n_active_bonds[None]:
                m = sc.bond_active[k]
                a, b = md.bond_pairs[m][0], md.bond_pairs[m][1]
                if s.bond_intact[m] and (self._is_awake(a) or self._is_awake(b)):  # two sleepers hold still
                    strain, dir_a, dir_b, twist, ra, rb, gap, gap_vel = bond_state(
                        s.elem_pos[a], s.elem_quat[a], s.elem_vel[a], s.elem_omega[a], md.bond_attach_a[m],
                        s.elem_pos[b], s.elem_quat[b], s.elem_vel[b], s.elem_omega[b], md.bond_attach_b[m], md.bond_rest_length[m])
                    p = c.bond_strength[m]
                    code = 0
                    if c.breaking_enabled[None]:
                        code = self._break_code(m, strain, dir_a, dir_b, twist, p)
                        if ti.static(self.sleep_on):
                            # a sleeper is a fixed end: wake it once the bond carries a good part of
                            # what would break it, so slow creep cannot snap bonds against it
                            if code == 0 and not (self._is_awake(a) and self._is_awake(b)):
                                if self._break_code(m, strain, dir_a, dir_b, twist, p * wake_load) != 0:
                                    self._wake(a)
                                    self._wake(b)
                    if code != 0:
                        self._wake(a)
                        self._wake(b)
                        s.bond_intact[m] = 0
                        ti.atomic_add(sc.bonds_broken_pending[None], 1)
                        s.bond_broken_by[m] = code
                        s.bond_broken_time[m] = s.time[None]
                        # what the spring held is released into its two elements (fine debris feed on it)
                        s.bond_break_energy[m] = 0.5 * k_b * gap.dot(gap) + 0.5 * k_t * twist * twist
                    else:
                        fa = k_b * gap + eta_b * gap_vel
                        axis = (s.elem_pos[b] - s.elem_pos[a]).normalized()
                        t_twist = k_t * twist * axis
                        sc.bond_force_a[m] = fa
                        sc.bond_torque_a[m] = ra.cross(fa) + t_twist
                        sc.bond_torque_b[m] = rb.cross(-fa) - t_twist

    @ti.func
    def _break_code(self, m, strain, dir_a, dir_b, twist, p):
        """Which criterion (1 stretch, 2 bend, 3 twist; 0 none) bond m passes at strength p,
        measured from the reference state (the settled, self-loaded wall), so a weak bond is not
        broken by the weight it already carried when the wall stood."""
        md, P = self.model, self.model.params
        code = 0
        if ti.abs(strain - md.bond_ref_strain[m]) > P.eps_break[None] * p:
            code = 1
        elif bend_exceeds(dir_a, md.bond_ref_dir_a[m], dir_b, md.bond_ref_dir_b[m], P.bend_break[None] * p):
            code = 2
        elif ti.abs(twist - md.bond_ref_twist[m]) > P.twist_break[None] * p:
            code = 3
        return code

    @ti.func
    def _element_forces(self, feed: ti.template()):
        for i in range(self.n):
            if self._is_awake(i):
                self._element_force(i, feed)

    @ti.func
    def _element_force(self, i, feed: ti.template()):
        """Gather bond forces, anchor, contacts with elements, balls and the floor on element i; a
        moving element wakes the sleeping elements it is bonded to or touches."""
        md, P, s, c, sc = self.model, self.model.params, self.state, self.control, self.scratch
        r = P.elem_radius[None]
        k_c, eta_cn, eta_ct, mu = P.k_c[None], P.eta_cn[None], P.eta_ct[None], P.mu[None]
        xi, vi, wi = s.elem_pos[i], s.elem_vel[i], s.elem_omega[i]
        moving = vi.norm() >= P.sleep_speed[None]
        force = c.gravity[None] / md.elem_inv_mass[i]
        torque = ti.Vector([0.0, 0.0, 0.0])
        e_contact = 0.0
        for e in range(md.adj_offset[i], md.adj_offset[i + 1]):
            m = md.adj_bond[e]
            if s.bond_intact[m]:
                if md.adj_side[e] == 0:
                    force += sc.bond_force_a[m]
                    torque += sc.bond_torque_a[m]
                else:
                    force -= sc.bond_force_a[m]
                    torque += sc.bond_torque_b[m]
                if ti.static(self.sleep_on):
                    if moving:
                        self._wake(md.bond_pairs[m][1 - md.adj_side[e]])
        if s.elem_anchored[i]:  # a breakable zero-length gap spring to the element's initial point
            offset = xi - md.elem_anchor_point[i]
            limit = P.anchor_break[None] * c.elem_anchor_strength[i]
            if c.breaking_enabled[None] and (xi - md.elem_anchor_ref[i]).norm() > limit:
                s.elem_anchored[i] = 0
            else:
                force += -P.k_b[None] * offset - P.eta_b[None] * vi
        for slot in range(sc.nbr_count[i]):
            j = sc.nbr_list[i, slot]
            if ti.static(self.sleep_on):
                if moving and (s.elem_pos[j] - xi).norm() < 2.0 * r:
                    self._wake(j)
            fc, tc = sphere_contact(xi, vi, wi, r, s.elem_pos[j], s.elem_vel[j], s.elem_omega[j], r, k_c, eta_cn, eta_ct, mu)
            force += fc
            torque += tc
            if ti.static(feed):  # each element of a pair takes half the contact spring's energy
                e_contact += 0.5 * contact_energy(xi, r, s.elem_pos[j], r, k_c)
        for k in range(self.b):
            if s.ball_active[k]:
                fc, tc = sphere_contact(xi, vi, wi, r, s.ball_pos[k], s.ball_vel[k], s.ball_omega[k],
                                        s.ball_radius[k], k_c, eta_cn, eta_ct, mu)
                force += fc
                torque += tc
                if ti.static(feed):  # a ball is one rigid body: the element takes all of it
                    e_contact += contact_energy(xi, r, s.ball_pos[k], s.ball_radius[k], k_c)
        if ti.static(self.floor_on):
            fc, tc = floor_contact(xi, vi, wi, r, P.floor_y[None], P.k_f[None], P.eta_fn[None], P.eta_ft[None],
                                   P.mu_f[None])
            force += fc
            torque += tc
            if ti.static(feed):
                dip = ti.max(0.0, r - (xi[1] - P.floor_y[None]))
                e_contact += 0.5 * P.k_f[None] * dip * dip
        if ti.static(feed):
            s.elem_contact_peak[i] = ti.max(s.elem_contact_peak[i], e_contact)
        s.elem_force[i] = force
        s.elem_torque[i] = torque

    @ti.func
    def _ball_forces(self):
        P, s, c, sc = self.model.params, self.state, self.control, self.scratch
        r, cell_size = P.elem_radius[None], P.cell_size[None]
        k_c, eta_cn, eta_ct, mu = P.k_c[None], P.eta_cn[None], P.eta_ct[None], P.mu[None]
        for k in range(self.b):
            if s.ball_active[k]:
                xk, vk, wk, rk = s.ball_pos[k], s.ball_vel[k], s.ball_omega[k], s.ball_radius[k]
                force = c.gravity[None] / s.ball_inv_mass[k]
                torque = ti.Vector([0.0, 0.0, 0.0])
                reach = rk + r + 0.5 * P.skin[None]  # elements may be half a skin from where they were hashed
                lo = ti.cast(ti.floor((xk - reach) / cell_size), ti.i32)
                hi = ti.cast(ti.floor((xk + reach) / cell_size), ti.i32)
                for cx in range(lo[0], hi[0] + 1):
                    for cy in range(lo[1], hi[1] + 1):
                        for cz in range(lo[2], hi[2] + 1):
                            cc = ti.Vector([cx, cy, cz])
                            h = hash_cell(cc, self.nb)
                            for slot in range(sc.bucket_start[h], sc.bucket_start[h] + sc.bucket_count[h]):
                                j = sc.sorted_elem[slot]
                                if same_cell(sc.elem_cell[j], cc):
                                    self._wake(j)  # within reach of a ball
                                    fc, tc = sphere_contact(xk, vk, wk, rk, s.elem_pos[j], s.elem_vel[j], s.elem_omega[j], r,
                                                            k_c, eta_cn, eta_ct, mu)
                                    force += fc
                                    torque += tc
                for o in range(self.b):
                    if o != k and s.ball_active[o]:
                        fc, tc = sphere_contact(xk, vk, wk, rk, s.ball_pos[o], s.ball_vel[o], s.ball_omega[o],
                                                s.ball_radius[o], k_c, eta_cn, eta_ct, mu)
                        force += fc
                        torque += tc
                if ti.static(self.floor_on):
                    fc, tc = floor_contact(xk, vk, wk, rk, P.floor_y[None], P.k_f[None], P.eta_fn[None],
                                           P.eta_ft[None], P.mu_f[None])
                    force += fc
                    torque += tc
                s.ball_force[k] = force
                s.ball_torque[k] = torque
