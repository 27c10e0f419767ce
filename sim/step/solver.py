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
Material constants are compile-time constants of the kernel; values users change while running
(gravity, bond strengths) live in fields.
"""

import taichi as ti

from sim.step.forces import bend_exceeds, bond_state, contact_energy, floor_contact, hash_cell, same_cell, sphere_contact
from sim.step.quat import quat_from_rotvec, quat_mul
from sim.step.state import State


def uses_serial_loop(scene, n_elements: int) -> bool:
    """Whether steps run serially, a frame per launch (see SimSpec.step_loop)."""
    from sim.step.runtime import current_arch
    loop = scene.sim.step_loop
    if loop == "auto":
        return current_arch() in ("x64", "arm64") and n_elements <= scene.sim.serial_max_elements
    return loop == "serial"


@ti.data_oriented
class Solver:
    def __init__(self, state: State):
        self.state = state
        scene = state.model.scene
        mat, floor = scene.material, scene.floor
        self.dt = scene.dt
        self.verlet = scene.sim.integrator == "verlet"
        self.n, self.m, self.b = state.n_elements, state.n_bonds, state.n_balls
        self.nb = state.n_buckets
        self.r = state.model.elem_radius
        # neighbour lists reach the contact range plus a skin; they stay valid while no element
        # has moved more than half the skin (two elements closing in each move at most that)
        self.skin = scene.sim.neighbour_skin_radii * self.r
        self.list_reach = 2.0 * self.r + self.skin
        self.cell_size = self.list_reach
        self.cap = state.nbr_capacity
        self.k_c, self.eta_cn, self.eta_ct, self.mu = (mat.contact_stiffness_n_m, mat.contact_damping_normal_n_s_m,
                                                       mat.contact_damping_tangential_n_s_m, mat.friction_coefficient)
        self.k_b, self.k_t, self.eta_b = mat.bond_stiffness_n_m, mat.bond_twist_stiffness_n_m_rad, mat.bond_damping_n_s_m
        self.eps_break, self.bend_break, self.twist_break = (mat.bond_break_strain, mat.bond_break_bend_rad,
                                                             mat.bond_break_twist_rad)
        self.local_damping = mat.local_damping  # compiled out at 0
        wall = scene.wall
        self.anchor_break = mat.bond_break_strain * self.cell_size * (wall.anchor_strength if wall else 1.0)
        self.floor_on = floor.enabled
        self.floor_y, self.k_f, self.eta_fn, self.eta_ft, self.mu_f = (floor.height_m, floor.stiffness_n_m,
                                                                        floor.damping_normal_n_s_m,
                                                                        floor.damping_tangential_n_s_m,
                                                                        floor.friction_coefficient)
        s = state
        # flat references: kernels read fields as attributes of this object
        self.x, self.v, self.q, self.w = s.elem_pos, s.elem_vel, s.elem_quat, s.elem_omega
        self.f, self.tq, self.inv_m, self.inv_i = s.elem_force, s.elem_torque, s.elem_inv_mass, s.elem_inv_inertia
        self.bx, self.bv, self.bq, self.bw = s.ball_pos, s.ball_vel, s.ball_quat, s.ball_omega
        self.bf, self.btq, self.br = s.ball_force, s.ball_torque, s.ball_radius
        self.b_inv_m, self.b_inv_i, self.b_launch, self.b_active = (s.ball_inv_mass, s.ball_inv_inertia,
                                                                    s.ball_launch_time, s.ball_active)
        # sleeping (compiled out when off): an element slower than sleep_speed (and rim speed) for
        # sleep_steps running steps stops being integrated; moving neighbours, balls and broken
        # bonds wake it
        self.sleep_on = scene.sim.sleep
        self.sleep_speed = scene.sim.sleep_speed_m_s
        self.sleep_steps = max(1, round(scene.sim.sleep_after_s / self.dt))
        self.wake_load = scene.sim.sleep_wake_load
        self.compact_fraction = scene.sim.bond_compaction
        self.forces_valid = False
        self.serial = uses_serial_loop(scene, state.n_elements)

    # ------------------------------------------------------------------ public
    def step(self, count: int = 1):
        feed = self.state.debris_feed_on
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
        s = self.state
        for m in range(self.m):
            a, b = s.bond_pairs[m][0], s.bond_pairs[m][1]
            strain, dir_a, dir_b, twist, ra, rb, gap, gap_vel = bond_state(
                self.x[a], self.q[a], self.v[a], self.w[a], s.bond_attach_a[m],
                self.x[b], self.q[b], self.v[b], self.w[b], s.bond_attach_b[m], s.bond_rest_length[m])
            s.bond_ref_strain[m] = strain
            s.bond_ref_dir_a[m] = dir_a
            s.bond_ref_dir_b[m] = dir_b
            s.bond_ref_twist[m] = twist
        for i in range(self.n):
            s.elem_anchor_ref[i] = self.x[i]

    def invalidate(self):
        """Call after writing positions/velocities from outside, so Verlet recomputes forces and
        the neighbour lists are rebuilt."""
        self.forces_valid = False
        self.state.grid_stale[None] = 1
        self.state.elem_awake.fill(1)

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
        h = self.dt * advance
        # time from an integer step count: summing dt in f32 drifts by ~1e-5 s per second
        self.state.step_index[None] += advance
        self.state.time[None] = ti.cast(self.state.step_index[None], float) * self.dt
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
        s = self.state
        drag = ti.exp(-s.drag_per_s[None] * h_kick)  # only while settling; 1 otherwise
        for i in range(self.n):
            if self._is_awake(i):
                f, tq = self.f[i], self.tq[i]
                if ti.static(self.local_damping > 0.0):
                    # Cundall's non-viscous local damping of the forces the element's bonds and
                    # contacts exert (not its weight, so free fall stays exact): each component
                    # loses alpha |F| against the motion, the same fraction of energy per cycle
                    # for a slow sway of a standing shape as for a bond's vibration
                    inner = f - s.gravity[None] / self.inv_m[i]
                    f -= self.local_damping * ti.abs(inner) * ti.math.sign(self.v[i])
                    tq -= self.local_damping * ti.abs(tq) * ti.math.sign(self.w[i])
                self.v[i] = drag * (self.v[i] + h_kick * f * self.inv_m[i])
                self.w[i] = drag * (self.w[i] + h_kick * tq * self.inv_i[i])  # isotropic inertia: no gyroscopic term
                if h_drift != 0.0:
                    self.x[i] += h_drift * self.v[i]
                    self.q[i] = quat_mul(quat_from_rotvec(h_drift * self.w[i]), self.q[i]).normalized()
                    moved = self.x[i] - s.pos_at_build[i]
                    ti.atomic_max(s.max_drift2[None], moved.dot(moved))
            if ti.static(self.sleep_on and not launch):  # end of the step: who sleeps, who wakes
                self._sleep_or_wake(i)
        for k in range(self.b):
            if self.b_active[k]:
                self.bv[k] += h_kick * self.bf[k] * self.b_inv_m[k]
                self.bw[k] += h_kick * self.btq[k] * self.b_inv_i[k]
                self.bx[k] += h_drift * self.bv[k]
                self.bq[k] = quat_mul(quat_from_rotvec(h_drift * self.bw[k]), self.bq[k]).normalized()
            elif ti.static(launch) and self.state.time[None] >= self.b_launch[k]:
                self.b_active[k] = 1  # enters with zero force: its contacts are computed this step
                # where it would be had it flown since its launch time (no step is lost)
                self.bx[k] += (self.state.time[None] - self.b_launch[k]) * self.bv[k]
                self.bf[k] = ti.Vector([0.0, 0.0, 0.0])
                self.btq[k] = ti.Vector([0.0, 0.0, 0.0])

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
        s = self.state
        if s.elem_awake[i]:
            slow = self.v[i].norm() < self.sleep_speed and self.w[i].norm() * self.r < self.sleep_speed
            if s.sleep_enabled[None] and slow and s.elem_wake[i] == 0:
                s.elem_still_steps[i] += 1
                if s.elem_still_steps[i] >= self.sleep_steps:
                    s.elem_awake[i] = 0
                    self.v[i] = ti.Vector([0.0, 0.0, 0.0])
                    self.w[i] = ti.Vector([0.0, 0.0, 0.0])
                    self.f[i] = ti.Vector([0.0, 0.0, 0.0])
                    self.tq[i] = ti.Vector([0.0, 0.0, 0.0])
            else:
                s.elem_still_steps[i] = 0
        elif s.elem_wake[i] or s.sleep_enabled[None] == 0:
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
        if ti.static(self.compact_fraction > 0.0):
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
        s = self.state
        if s.bonds_broken_pending[None] > self.compact_fraction * s.n_active_bonds[None]:
            kept = 0
            for k in range(s.n_active_bonds[None]):
                m = s.bond_active[k]
                if s.bond_intact[m]:
                    s.bond_active[kept] = m
                    kept += 1
            s.n_active_bonds[None] = kept
            s.bonds_broken_pending[None] = 0
            s.bond_compactions[None] += 1

    @ti.func
    def _build_grid(self):
        """Hash the elements into cells of the list reach and rebuild every neighbour list, but only
        when the lists are stale (an element moved half the skin, or positions were written).

        Each loop tests the flag itself rather than sitting inside one `if`: Taichi parallelises
        only loops at the top level of a kernel."""
        s = self.state
        if s.max_drift2[None] > (0.5 * self.skin) ** 2:
            s.grid_stale[None] = 1
        for k in range(self.nb):
            if s.grid_stale[None]:
                s.bucket_count[k] = 0
        for i in range(self.n):
            if s.grid_stale[None]:
                c = ti.cast(ti.floor(self.x[i] / self.cell_size), ti.i32)
                s.elem_cell[i] = c
                h = hash_cell(c, self.nb)
                s.elem_bucket[i] = h
                ti.atomic_add(s.bucket_count[h], 1)
        ti.loop_config(serialize=True)
        for k in range(self.nb):
            if s.grid_stale[None]:
                s.bucket_start[k] = 0 if k == 0 else s.bucket_start[k - 1] + s.bucket_count[k - 1]
                s.bucket_cursor[k] = s.bucket_start[k]
        for i in range(self.n):
            if s.grid_stale[None]:
                slot = ti.atomic_add(s.bucket_cursor[s.elem_bucket[i]], 1)
                s.sorted_elem[slot] = i
        for k in range(self.nb):  # scatter order is racy: sort each (short) bucket for determinism
            if s.grid_stale[None]:
                start = s.bucket_start[k]
                for a in range(start + 1, start + s.bucket_count[k]):
                    key = s.sorted_elem[a]
                    c = a - 1
                    while c >= start and s.sorted_elem[c] > key:
                        s.sorted_elem[c + 1] = s.sorted_elem[c]
                        c -= 1
                    s.sorted_elem[c + 1] = key
        for i in range(self.n):
            if s.grid_stale[None]:
                self._build_list(i)
        if s.grid_stale[None]:
            s.grid_stale[None] = 0
            s.max_drift2[None] = 0.0
            s.grid_builds[None] += 1

    @ti.func
    def _build_list(self, i):
        s = self.state
        xi, ci = self.x[i], s.elem_cell[i]
        count = 0
        for nbr in range(27):  # a run-time loop: unrolling it 27x made compilation take ~40 s
            cc = ci + ti.Vector([nbr % 3 - 1, (nbr // 3) % 3 - 1, nbr // 9 - 1])
            h = hash_cell(cc, self.nb)
            for slot in range(s.bucket_start[h], s.bucket_start[h] + s.bucket_count[h]):
                j = s.sorted_elem[slot]
                if j != i and same_cell(s.elem_cell[j], cc):
                    d = self.x[j] - xi
                    if d.dot(d) < self.list_reach * self.list_reach:
                        if count < self.cap:
                            s.nbr_list[i, count] = j
                        count += 1
        if count > self.cap:
            ti.atomic_max(s.nbr_overflow[None], count - self.cap)
            count = self.cap
        s.nbr_count[i] = count
        s.pos_at_build[i] = xi

    @ti.func
    def _bond_forces(self):
        s = self.state
        # a compile-time bound and a test, not range(n_active_bonds): Vulkan launches a loop with a
        # run-time bound over a grid for the largest possible count (60x slower steps on lavapipe)
        for k in range(self.m):
            if k < s.n_active_bonds[None]:
                m = s.bond_active[k]
                a, b = s.bond_pairs[m][0], s.bond_pairs[m][1]
                if s.bond_intact[m] and (self._is_awake(a) or self._is_awake(b)):  # two sleepers hold still
                    strain, dir_a, dir_b, twist, ra, rb, gap, gap_vel = bond_state(
                        self.x[a], self.q[a], self.v[a], self.w[a], s.bond_attach_a[m],
                        self.x[b], self.q[b], self.v[b], self.w[b], s.bond_attach_b[m], s.bond_rest_length[m])
                    p = s.bond_strength[m]
                    code = 0
                    if s.breaking_enabled[None]:
                        code = self._break_code(m, strain, dir_a, dir_b, twist, p)
                        if ti.static(self.sleep_on):
                            # a sleeper is a fixed end: wake it once the bond carries a good part of
                            # what would break it, so slow creep cannot snap bonds against it
                            if code == 0 and not (self._is_awake(a) and self._is_awake(b)):
                                if self._break_code(m, strain, dir_a, dir_b, twist, p * self.wake_load) != 0:
                                    self._wake(a)
                                    self._wake(b)
                    if code != 0:
                        self._wake(a)
                        self._wake(b)
                        s.bond_intact[m] = 0
                        ti.atomic_add(s.bonds_broken_pending[None], 1)
                        s.bond_broken_by[m] = code
                        s.bond_broken_time[m] = s.time[None]
                        # what the spring held is released into its two elements (fine debris feed on it)
                        s.bond_break_energy[m] = 0.5 * self.k_b * gap.dot(gap) + 0.5 * self.k_t * twist * twist
                    else:
                        fa = self.k_b * gap + self.eta_b * gap_vel
                        axis = (self.x[b] - self.x[a]).normalized()
                        t_twist = self.k_t * twist * axis
                        s.bond_force_a[m] = fa
                        s.bond_torque_a[m] = ra.cross(fa) + t_twist
                        s.bond_torque_b[m] = rb.cross(-fa) - t_twist

    @ti.func
    def _break_code(self, m, strain, dir_a, dir_b, twist, p):
        """Which criterion (1 stretch, 2 bend, 3 twist; 0 none) bond m passes at strength p,
        measured from the reference state (the settled, self-loaded wall), so a weak bond is not
        broken by the weight it already carried when the wall stood."""
        s = self.state
        code = 0
        if ti.abs(strain - s.bond_ref_strain[m]) > self.eps_break * p:
            code = 1
        elif bend_exceeds(dir_a, s.bond_ref_dir_a[m], dir_b, s.bond_ref_dir_b[m], self.bend_break * p):
            code = 2
        elif ti.abs(twist - s.bond_ref_twist[m]) > self.twist_break * p:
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
        s = self.state
        xi, vi, wi = self.x[i], self.v[i], self.w[i]
        moving = vi.norm() >= self.sleep_speed
        force = s.gravity[None] / self.inv_m[i]
        torque = ti.Vector([0.0, 0.0, 0.0])
        e_contact = 0.0
        for e in range(s.adj_offset[i], s.adj_offset[i + 1]):
            m = s.adj_bond[e]
            if s.bond_intact[m]:
                if s.adj_side[e] == 0:
                    force += s.bond_force_a[m]
                    torque += s.bond_torque_a[m]
                else:
                    force -= s.bond_force_a[m]
                    torque += s.bond_torque_b[m]
                if ti.static(self.sleep_on):
                    if moving:
                        self._wake(s.bond_pairs[m][1 - s.adj_side[e]])
        if s.elem_anchored[i]:  # a breakable zero-length gap spring to the element's initial point
            offset = xi - s.elem_anchor_point[i]
            if s.breaking_enabled[None] and (xi - s.elem_anchor_ref[i]).norm() > self.anchor_break * s.elem_anchor_strength[i]:
                s.elem_anchored[i] = 0
            else:
                force += -self.k_b * offset - self.eta_b * vi
        for slot in range(s.nbr_count[i]):
            j = s.nbr_list[i, slot]
            if ti.static(self.sleep_on):
                if moving and (self.x[j] - xi).norm() < 2.0 * self.r:
                    self._wake(j)
            fc, tc = sphere_contact(xi, vi, wi, self.r, self.x[j], self.v[j], self.w[j], self.r,
                                    self.k_c, self.eta_cn, self.eta_ct, self.mu)
            force += fc
            torque += tc
            if ti.static(feed):  # each element of a pair takes half the contact spring's energy
                e_contact += 0.5 * contact_energy(xi, self.r, self.x[j], self.r, self.k_c)
        for k in range(self.b):
            if s.ball_active[k]:
                fc, tc = sphere_contact(xi, vi, wi, self.r, self.bx[k], self.bv[k], self.bw[k], self.br[k],
                                        self.k_c, self.eta_cn, self.eta_ct, self.mu)
                force += fc
                torque += tc
                if ti.static(feed):  # a ball is one rigid body: the element takes all of it
                    e_contact += contact_energy(xi, self.r, self.bx[k], self.br[k], self.k_c)
        if ti.static(self.floor_on):
            fc, tc = floor_contact(xi, vi, wi, self.r, self.floor_y, self.k_f, self.eta_fn, self.eta_ft, self.mu_f)
            force += fc
            torque += tc
            if ti.static(feed):
                dip = ti.max(0.0, self.r - (xi[1] - self.floor_y))
                e_contact += 0.5 * self.k_f * dip * dip
        if ti.static(feed):
            s.elem_contact_peak[i] = ti.max(s.elem_contact_peak[i], e_contact)
        self.f[i] = force
        self.tq[i] = torque

    @ti.func
    def _ball_forces(self):
        s = self.state
        for k in range(self.b):
            if s.ball_active[k]:
                xk, vk, wk, rk = self.bx[k], self.bv[k], self.bw[k], self.br[k]
                force = s.gravity[None] / self.b_inv_m[k]
                torque = ti.Vector([0.0, 0.0, 0.0])
                reach = rk + self.r + 0.5 * self.skin  # elements may be half a skin from where they were hashed
                lo = ti.cast(ti.floor((xk - reach) / self.cell_size), ti.i32)
                hi = ti.cast(ti.floor((xk + reach) / self.cell_size), ti.i32)
                for cx in range(lo[0], hi[0] + 1):
                    for cy in range(lo[1], hi[1] + 1):
                        for cz in range(lo[2], hi[2] + 1):
                            cc = ti.Vector([cx, cy, cz])
                            h = hash_cell(cc, self.nb)
                            for slot in range(s.bucket_start[h], s.bucket_start[h] + s.bucket_count[h]):
                                j = s.sorted_elem[slot]
                                if same_cell(s.elem_cell[j], cc):
                                    self._wake(j)  # within reach of a ball
                                    fc, tc = sphere_contact(xk, vk, wk, rk, self.x[j], self.v[j], self.w[j], self.r,
                                                            self.k_c, self.eta_cn, self.eta_ct, self.mu)
                                    force += fc
                                    torque += tc
                for o in range(self.b):
                    if o != k and s.ball_active[o]:
                        fc, tc = sphere_contact(xk, vk, wk, rk, self.bx[o], self.bv[o], self.bw[o], self.br[o],
                                                self.k_c, self.eta_cn, self.eta_ct, self.mu)
                        force += fc
                        torque += tc
                if ti.static(self.floor_on):
                    fc, tc = floor_contact(xk, vk, wk, rk, self.floor_y, self.k_f, self.eta_fn, self.eta_ft, self.mu_f)
                    force += fc
                    torque += tc
                self.bf[k] = force
                self.btq[k] = torque
