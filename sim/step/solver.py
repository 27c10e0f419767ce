"""The EDEM stepping kernels: three parallel loops per time step, or a whole frame in one launch
(the serial loop, on one CPU thread or shared by several that meet at spin barriers).

A step (velocity Verlet, kick-drift-kick; or symplectic Euler) is three loops, each over every
body at once, so a GPU runs it as three offloaded tasks and a CPU pays three thread-pool round
trips (the neighbour grid, the bond loop's compaction and the clock need no loop of their own):

  1. bodies: the previous step's closing half kick and the sleep test, this step's opening half
     kick and drift, balls launched when due; the grid's buckets emptied (sim.step.neighbours);
  2. bonds: gap-spring forces and breaking; on a rebuild step each element also goes into its
     grid bucket;
  3. gather: on a rebuild step each body first remakes its own neighbour list; then every element
     sums its bond forces, anchor, contacts with elements, balls and the floor, every ball its
     contacts.

Where the serial loop runs on one thread, in f32, the bond loop does 8 bonds at a time in 8-wide
vectors (sim.step.bond_lanes, `_bond_chunk`; see bond_lanes_wanted).

The last step of a call is closed by `_finish` (the closing half kick, the clock, the bond loop's
compaction; in the serial loop the closing half kick is one more pass of loop 1): a frame of steps
needs one host synchronisation, when the caller reads the state.
Every loop writes only its own element's / bond's / ball's outputs (forces are *gathered*, never
scattered with atomics), which keeps results bit-for-bit deterministic on a given arch.

The kernels read the model (`ModelFields`, its constants in `params`), the `State` and the
`Control`, and own their `Scratch`. Only the structure is compiled in: field sizes, the
integrator, the serial or parallel loop, and four switches that remove code when off (sleeping,
the floor, local damping, bond compaction). Material,
floor, sleep and time-step values are run-time fields, so one compiled Solver serves every
simulation of the same structure (`sim.step.workspace`).
"""

import os
from dataclasses import dataclass

import taichi as ti

from sim.step import bond_lanes as lanes
from sim.step.control import Control
from sim.step.forces import (bend_clear, bend_clear_bound, bend_exceeds, bond_state, contact_energy, floor_contact,
                              spring_arms, sphere_contact)
from sim.step.model_fields import ModelFields
from sim.step.neighbours import NeighbourGrid, ball_in_play
from sim.step.quat import angle_between, is_f64, quat_from_rotvec, quat_mul, quat_rotate_inv, renormalized
from sim.step.state import State, placed_together


def uses_serial_loop(scene, n_elements: int) -> bool:
    """Whether steps run serially, a frame per launch (see SimSpec.step_loop)."""
    from sim.runtime import current_arch
    loop, cpu = scene.sim.step_loop, current_arch() in ("x64", "arm64")
    if loop == "serial" and not cpu:
        # a GPU backend ends a long serial loop early without an error (on Vulkan 120 of 2000 steps
        # of one launch ran): refuse rather than give a wrong answer
        from sim.scene.spec import SceneError
        raise SceneError(f"sim.step_loop = \"serial\" runs on CPU backends only, not on {current_arch()}; "
                         f"use \"auto\" or \"parallel\"", scene.source, "sim.step_loop")
    if loop == "auto":  # shared between threads, the frame loop beats a launch per step at every size measured
        return cpu and (n_elements <= scene.sim.serial_max_elements or frame_loop_threads(scene, n_elements) > 1)
    return loop == "serial"


def frame_loop_threads(scene, n_elements: int) -> int:
    """Threads that share the serial loop's frame: Taichi's CPU threads (at most
    sim.frame_loop_threads; 0 = all of them), one where the wall is too small to split. Spinning
    threads need a core each: runs side by side set SHATTERBOX_CPU_THREADS (sim.runtime) or
    SHATTERBOX_FRAME_LOOP_THREADS."""
    from sim.runtime import env_threads, usable_cpu_count
    cap = scene.sim.frame_loop_threads or MAX_FRAME_LOOP_THREADS
    # SHATTERBOX_FRAME_LOOP_THREADS caps it for every scene of a process, leaving Taichi's threads
    # (the parallel loops, the build's kernels) as they are
    cap = min(cap, env_threads("SHATTERBOX_FRAME_LOOP_THREADS") or MAX_FRAME_LOOP_THREADS)
    # never more than the cores: a thread spinning at a barrier for a thread that has no core
    # waits out the scheduler's time slice (Taichi may have been initialised with more threads)
    threads = min(cap, MAX_FRAME_LOOP_THREADS, ti.lang.impl.current_cfg().cpu_max_num_threads, usable_cpu_count())
    return threads if threads > 1 and n_elements >= scene.sim.frame_loop_min_elements else 1


BOND_LANES_ENV = "SHATTERBOX_BOND_LANES"


def bond_lanes_wanted(threads: int) -> bool:
    """Whether the serial loop runs the bond loop 8 bonds at a time (sim.step.bond_lanes; f32
    kernels only). SHATTERBOX_BOND_LANES: "1" always, "0" never, unset or "auto": where the frame
    loop has one thread. On one thread it made the all-awake step 15-30 % cheaper; shared between
    this machine's two virtual cores it was as often 1.5x slower as slightly faster (in some runs
    the second thread added nothing, as if the two cores shared one core's vector units), so two
    threads keep the scalar loop until a machine with real cores measures it."""
    want = os.environ.get(BOND_LANES_ENV, "auto").strip().lower()
    if want not in ("1", "0", "auto", ""):
        raise ValueError(f"{BOND_LANES_ENV}={want!r}: use 1, 0 or auto")
    return want == "1" or (want in ("auto", "") and threads == 1)


# Taichi splits a CPU range loop into blocks of at least 512 iterations, one block per thread: the
# frame loop's iteration t * 512 is thread t's body (the other 511 of its block return at once)
THREAD_STRIDE = 512
CHUNK = 128  # loop indices a thread takes at a time (32: more contention; 512+: idle threads)
# frame_sync slots 64 bytes apart: the barrier's arrivals, then each loop's next free index
SYNC_ARRIVALS, SYNC_NEXT, SYNC_SLOTS = 16, (32, 48, 64), 80
MAX_FRAME_LOOP_THREADS = 16
# each frame loop thread's groups of 8 lanes in the bond loop's buffers (sim.step.bond_lanes): a
# chunk, and two more so no two threads write one cache line
LANE_GROUPS = CHUNK // 8 + 2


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
    threads: int = 1  # the frame loop's threads (serial loop only; see frame_loop_threads)
    f64_positions: bool = False  # sim.step.state.position_dtype
    bond_lanes: bool = True  # the serial loop's bonds 8 at a time in f32 (see bond_lanes_wanted)

    @classmethod
    def of(cls, scene, n_elements: int, bond_capacity: int, extent_m: float = float("inf")) -> "Structure":
        """extent_m: how far from the origin the wall reaches (it sets the positions' precision)."""
        from sim.step.state import position_dtype
        serial = uses_serial_loop(scene, n_elements)
        threads = frame_loop_threads(scene, n_elements) if serial else 1
        return cls(n_elements, bond_capacity, scene.sim.max_balls, scene.sim.integrator == "verlet",
                   serial, bool(scene.sim.sleep), bool(scene.floor.enabled),
                   scene.material.local_damping > 0.0, scene.sim.bond_compaction > 0.0,
                   threads, position_dtype(extent_m, scene.sim.position_precision) == ti.f64,
                   bond_lanes_wanted(threads))

    @property
    def position_type(self):
        """The Taichi type of the element positions (`f64_positions`, else the kernels' float)."""
        return ti.f64 if self.f64_positions else ti.lang.impl.get_runtime().default_fp


@ti.data_oriented
class Scratch:
    """The solver's working memory: derived from the state, rebuilt when stale, never saved."""

    def __init__(self, n: int, mb: int, n_balls: int, lane_threads: int = 0):
        # bond loop: bond_active[:n_active_bonds], the intact bonds in index order (plus those
        # broken since the last compaction, which sim.bond_compaction bounds)
        self.bond_active = ti.field(ti.i32, mb)
        self.n_active_bonds = ti.field(ti.i32, ())
        self.bonds_broken_pending = ti.field(ti.i32, ())  # broken since the last compaction
        self.bond_compactions = ti.field(ti.i32, ())      # compactions so far (benchmarks and tests)
        # each bond end's force and torque, in a slot of its element's contiguous run (end_slot): the
        # bond loop writes them (side by side: both at a random slot, `placed_together`), each
        # element sums its own run; zero for a bond broken since the last compaction
        self.end_force, self.end_torque = placed_together(2 * mb, ti.Vector.field(3, float), ti.Vector.field(3, float))
        # the gather's view of those runs: element i's intact bonds' ends are end_count[i] slots
        # from adj_offset[i], in the model's order; the ends of bonds broken before the last
        # compaction are dropped from the run (in the silhouette scene that is half of them).
        # end_bond / end_other: each slot's bond and the element at its other end; end_slot:
        # where bond m's two ends are (ModelFields.bond_adj_slot until a bond breaks)
        self.end_bond = ti.field(ti.i32, 2 * mb)
        self.end_other = ti.field(ti.i32, 2 * mb)
        self.end_slot = ti.Vector.field(2, ti.i32, mb)
        self.end_count = ti.field(ti.i32, n)
        # each bond's bend bound at its strength, one per end (forces.bend_clear_bound): made at the
        # start of each call of the serial loop (the host changes strengths and references only
        # between calls); the parallel loop makes it in the bond loop
        self.bond_bend_bound = ti.Vector.field(2, float, mb)
        self.grid = NeighbourGrid(n, n_balls)
        # the threaded frame loop's barrier and chunk counters, each on a cache line of its own
        # (a thread spinning on a line shared with the step's constants would slow the others)
        self.frame_sync = ti.field(ti.i32, SYNC_SLOTS)
        if lane_threads:  # the bond loop's per-thread buffers, a chunk each (sim.step.bond_lanes)
            self.lane_in = lanes.buffer(lanes.N_IN, lane_threads * LANE_GROUPS)
            self.lane_out = lanes.buffer(lanes.N_OUT, lane_threads * LANE_GROUPS)
            self.lane_bond = ti.field(ti.i32, lane_threads * LANE_GROUPS * lanes.LANES)
            self.lane_const = lanes.buffer(lanes.N_CONST, (mb + CHUNK) // lanes.LANES)  # a chunk's last group may reach past mb


@ti.data_oriented
class Solver:
    def __init__(self, structure: Structure, model: ModelFields, state: State, control: Control):
        self.structure = structure
        self.model, self.state, self.control = model, state, control
        # the bond loop 8 bonds at a time: the frame loop (CPU backends) in f32
        self.lanes_on = structure.serial and structure.bond_lanes and not is_f64()
        self.scratch = Scratch(structure.n_elements, structure.bond_capacity, structure.n_balls,
                               structure.threads if self.lanes_on else 0)
        self.grid = self.scratch.grid
        self.n, self.m, self.b = structure.n_elements, structure.bond_capacity, structure.n_balls
        self.verlet, self.serial = structure.verlet, structure.serial
        self.threads = structure.threads
        # compile-time switches that remove code (see the module docstring)
        self.sleep_on, self.floor_on = structure.sleep, structure.floor
        self.damping_on, self.compaction_on = structure.local_damping, structure.compaction
        # loop lengths: every loop of a step covers all its kinds of work at once
        self.n_bodies_loop = max(self.n + self.b, self.grid.n_buckets)
        self.n_bonds_loop = max(self.n, self.m)
        self.forces_valid = False

    # ------------------------------------------------------------------ public
    def start(self):
        """A fresh run on the state as it is now (the bond loop holds every intact bond)."""
        self._clear_counters()
        self.notify_changed("all")

    @ti.kernel
    def _clear_counters(self):
        self.grid.reset()
        self.scratch.bond_compactions[None] = 0

    # what each change makes stale: (forces, neighbour lists, bond loop list, sleepers)
    _STALE = {
        "positions": (True, True, False, True),    # or orientations
        "velocities": (True, False, False, True),  # the dashpots
        "bonds": (True, False, True, True),        # intactness written
        "balls": (True, True, False, True),        # balls placed, removed or replaced (a ball's list)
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
            self.forces_valid = False  # the first kick would use them
        if lists or bond_list or wake:  # one launch for the rest
            self._changed(int(lists), int(bond_list), int(wake))

    @ti.kernel
    def _changed(self, positions: ti.i32, bonds: ti.i32, wake: ti.i32):
        if positions:
            self.grid.request_rebuild()
        if bonds:
            self._list_intact_bonds()
        md, sc = self.model, self.scratch
        for e in range(2 * self.m):  # every bond end back in its run, in the model's order
            if bonds:
                sc.end_bond[e] = md.adj_bond[e]
                sc.end_other[e] = md.adj_other[e]
        for m in range(self.m):
            if bonds:
                sc.end_slot[m] = md.bond_adj_slot[m]
        # then the broken bonds' ends out of the runs. The loads stay in their slots' old order:
        # the next step's bond loop rewrites every one before a gather reads it (all awake now,
        # the forces stale)
        for i in range(self.n):
            if bonds:
                self._pack_ends(i, md.adj_offset[i + 1])
            if wake:
                self.state.elem_awake[i] = 1

    def step(self, count: int = 1):
        """`count` steps; the kernels are queued without reading anything back."""
        if self.serial:  # one kernel for both calls: each compiled kernel costs seconds
            if not self.forces_valid:
                self._steps_serial(1, 0)  # forces only, so the first kick has them
            self._steps_serial(count, 1)
        else:
            if not self.forces_valid:
                self._step_kernel(0, 0, 0)
            for k in range(count):
                self._step_kernel(k, 1, int(k > 0))
            self._finish(count, 1)
        self.forces_valid = True
        self.state.steps += count

    @ti.kernel
    def capture_reference(self):
        """Make the current state the reference that breaking is measured from."""
        md, s = self.model, self.state
        for m in range(self.m):
            if m < md.params.n_bonds[None]:
                a, b = md.bond_pairs[m][0], md.bond_pairs[m][1]
                strain, twist, lever_a, lever_b, gap, gap_vel, d, axis = bond_state(
                    self._between(a, b), s.elem_quat[a], s.elem_vel[a], s.elem_omega[a], md.bond_attach_a[m],
                    s.elem_quat[b], s.elem_vel[b], s.elem_omega[b], md.bond_attach_b[m], md.bond_rest_length[m])
                dir_a, dir_b = quat_rotate_inv(s.elem_quat[a], d), quat_rotate_inv(s.elem_quat[b], -d)
                md.bond_ref_strain[m] = strain
                md.bond_ref_dir_a[m] = dir_a
                md.bond_ref_dir_b[m] = dir_b
                md.bond_ref_tilt[m] = ti.Vector([angle_between(md.bond_attach_a[m], dir_a),
                                                 angle_between(md.bond_attach_b[m], dir_b)])
                md.bond_ref_twist[m] = twist
        for i in range(self.n):
            md.elem_anchor_ref[i] = ti.cast(s.elem_pos[i], float)

    @ti.func
    def _between(self, a, b):
        """x_b - x_a in the kernels' float: subtracted in the positions' own precision (f64 on
        the CPU, `sim.step.state.position_dtype`), then rounded, so it carries no position's
        rounding (one f32 ulp is 4.8e-7 m at 4-8 m from the origin: the stiff springs turned it
        into a jitter that kept tall walls from ever resting)."""
        return ti.cast(self.state.elem_pos[b] - self.state.elem_pos[a], float)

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
    def _step_kernel(self, k: ti.i32, advance: ti.i32, close: ti.i32):
        # k: the step's place in this call; advance = 0 only evaluates forces (one kernel serves
        # both, so it is compiled once); close: the step before it is still to be closed.
        # Nothing but the three loops at the top level, the arguments read inside them: any
        # statement there (even an argument passed to a function) is a serial task, a launch of
        # its own on a GPU
        for i in range(self.n_bodies_loop):
            h, t_now, parity = self._clock(k, advance)
            self._open(i, h, t_now, parity, close, 1)
        for i in range(self.n_bonds_loop):
            h, t_now, parity = self._clock(k, advance)
            self._bonds(i, t_now, self._rebuild_now(parity))
        for i in range(self.n + self.b):
            h, t_now, parity = self._clock(k, advance)
            self._gather(i, self._rebuild_now(parity))

    @ti.kernel
    def _steps_serial(self, count: ti.i32, advance: ti.i32):
        # the same steps, their loops nested in a serial loop: one launch, no thread-pool round
        # trip per loop (which at a few thousand elements costs more than the loop's work).
        # The three loops are written out in both kernels: a function holding them, called with
        # the arguments, would add a serial task to every parallel step. Here the step's clock and
        # rebuild decision are taken once per step, not per loop index (the loads cannot be
        # hoisted past the loops' stores to other fields: the compiler cannot tell them apart).
        # With Verlet the last step's closing half kick is one more pass of the first loop
        # (opening = 0), not a loop of its own: one inlined copy of the bodies' code, not two
        steps = count + advance * ti.static(int(self.verlet))
        if ti.static(self.threads == 1):  # on one core
            ti.loop_config(serialize=True)
            for k in range(steps):
                if k == 0:  # the bonds' bend bounds; with the lanes, their constants in bond loop order
                    for j in range(self.scratch.n_active_bonds[None]):
                        self._pack_bond_constants(j)
                close, opening = ti.select(k > 0, 1, 0), ti.select(k < count, 1, 0)
                h, t_now, parity = self._clock(k, advance)
                for i in range(self._loop_length(0)):
                    self._open(i, h, t_now, parity, close, opening)
                if opening:
                    rebuild = self._rebuild_now(parity)  # loop 1 has tracked the moves
                    length = self._loop_length(1)
                    for c in range((length + CHUNK - 1) // CHUNK):
                        self._bond_chunk(0, c * CHUNK, ti.min(c * CHUNK + CHUNK, length), t_now, rebuild)
                    for i in range(self._loop_length(2)):
                        self._gather(i, rebuild)
        else:
            # shared by `threads` threads, an OpenMP-style parallel region: every thread runs the
            # whole frame, takes chunks of each loop from a shared counter (the busy part of a
            # wall moves, so fixed shares would leave one thread waiting) and waits at a spin
            # barrier where the parallel kernel's loops end (~0.2 us against a ~75 us round trip).
            # Every loop index writes only its own outputs, as in the parallel kernel, so which
            # thread takes it changes nothing: the results are bit-for-bit the serial loop's
            sync = ti.static(self.scratch.frame_sync)
            sync[SYNC_ARRIVALS] = 0
            for c in ti.static(range(3)):
                sync[SYNC_NEXT[c]] = 0
            for slot in range(self.threads * THREAD_STRIDE):
                if slot % THREAD_STRIDE == 0:
                    t = slot // THREAD_STRIDE
                    # the bonds' bend bounds (and with the lanes their constants in bond loop
                    # order, sim.step.bond_lanes), shared like a loop, on loop 2's counter (loop 1
                    # sets it to 0 again before its use). Inside the parallel region: a loop of its
                    # own before it made the region's threads start late in some processes (frames
                    # 1.7x slower)
                    length, taken = self.scratch.n_active_bonds[None], 0
                    while True:
                        lo = self._claim(SYNC_NEXT[1], length, t, taken)
                        if lo < 0:
                            break
                        taken += 1
                        for j in range(lo, ti.min(lo + CHUNK, length)):
                            self._pack_bond_constants(j)
                    self._barrier()
                    for k in range(steps):
                        close, opening = ti.select(k > 0, 1, 0), ti.select(k < count, 1, 0)
                        h, t_now, parity = self._clock(k, advance)
                        rebuild = False
                        for loop in ti.static(range(3)):
                            run = 1  # the closing pass runs the first loop only (every thread alike)
                            if ti.static(loop > 0):
                                run = opening
                            if run:
                                if ti.static(loop == 1):  # after the barrier: every move is tracked
                                    rebuild = self._rebuild_now(parity)
                                if t == 0:  # the next loop's counter is idle (its last use ended two barriers ago)
                                    sync[SYNC_NEXT[(loop + 1) % 3]] = 0
                                length = self._loop_length(loop)
                                taken = 0
                                while True:
                                    lo = self._claim(SYNC_NEXT[loop], length, t, taken)
                                    if lo < 0:
                                        break
                                    taken += 1
                                    if ti.static(loop == 1):
                                        self._bond_chunk(t, lo, ti.min(lo + CHUNK, length), t_now, rebuild)
                                    else:
                                        for i in range(lo, ti.min(lo + CHUNK, length)):
                                            if ti.static(loop == 0):
                                                self._open(i, h, t_now, parity, close, opening)
                                            else:
                                                self._gather(i, rebuild)
                                self._barrier()
        self._close_clock(count, advance)

    @ti.func
    def _loop_length(self, loop: ti.template()):
        """Indices of the step's loop 1, 2 or 3 (0, 1, 2) as the serial frame loop runs them: the
        buckets only when they are to be emptied, the bond loop only to its live length (the bonds
        broken before the last compaction are past its end)."""
        length = self.n + self.b
        if ti.static(loop == 0):
            length = self.grid.first_loop_length(self.n + self.b)
        elif ti.static(loop == 1):
            length = ti.max(self.n, self.scratch.n_active_bonds[None])
        return length

    @ti.func
    def _claim(self, counter, length, t, taken):
        """The first index of the next chunk of a loop of `length` for thread t, which has taken
        `taken` of them this loop; -1 when none is left. Chunks are claimed on a shared counter.
        With two threads, thread 0 takes them from the front and thread 1 from the back, so each
        keeps to its own end of the wall from step to step (its elements stay in its cache) and
        they meet where the work balances."""
        sync = ti.static(self.scratch.frame_sync)
        chunks = (length + CHUNK - 1) // CHUNK
        claim = ti.atomic_add(sync[counter], 1)
        lo = -1
        if claim < chunks:
            chunk = claim
            if ti.static(self.threads == 2):
                chunk = ti.select(t == 0, taken, chunks - 1 - taken)
            lo = chunk * CHUNK
        return lo

    @ti.func
    def _barrier(self):
        """Wait until every thread of the frame loop has arrived: the arrivals grow by `threads`
        per barrier, and each thread waits for the next multiple. Taichi's atomics are
        sequentially consistent: what a thread wrote before the barrier, the others see after it."""
        sync = ti.static(self.scratch.frame_sync)
        arrived = ti.atomic_add(sync[SYNC_ARRIVALS], 1) + 1
        target = (arrived + self.threads - 1) // self.threads * self.threads
        while ti.atomic_add(sync[SYNC_ARRIVALS], 0) < target:  # an atomic read: never hoisted
            pass

    @ti.kernel
    def _finish(self, count: ti.i32, advance: ti.i32):
        if ti.static(self.verlet):  # the last step's closing half kick: the first loop's closing pass
            for i in range(self.n + self.b):
                h, t_now, parity = self._clock(count, advance)
                self._open(i, h, t_now, parity, advance, 0)
        self._close_clock(count, advance)

    @ti.func
    def _clock(self, k, advance):
        """(h, t_now, parity) of step k of this call: the clock from an integer step count (summing
        dt in f32 drifts by ~1e-5 s per second); the State's clock is written once, by _close."""
        dt = self.model.params.dt[None]
        step_no = self.state.step_index[None] + k + advance
        return dt * advance, ti.cast(step_no, float) * dt, step_no & 1

    @ti.func
    def _rebuild_now(self, parity):
        return self.grid.rebuild_now(parity, self.model.params.skin[None])

    @ti.func
    def _close_clock(self, count, advance):
        """The end of a call of `count` steps: the clock, and the bond loop's compaction (in a
        serial task: a few times per break-up)."""
        P, s = self.model.params, self.state
        s.step_index[None] += count * advance
        s.time[None] = ti.cast(s.step_index[None], float) * P.dt[None]
        if ti.static(self.compaction_on):
            self._compact_bonds()

    # ------------------------------------------------------------------ loop 1: bodies
    @ti.func
    def _open(self, k, h, t_now, parity, close, opening):
        """Loop index k of the step's first loop: the closing half kick of the step before (close),
        then this step's opening half kick and drift (opening = 0 at the end of a call: only the
        close)."""
        if opening:
            self.grid.open_step(k, parity)
        if k < self.n:
            if ti.static(self.verlet):
                if close:
                    self._close_element(k, h)
                if opening:
                    self._kick(k, 0.5 * h)
                    self._drift(k, h, parity)
            else:  # symplectic Euler: the kick with this position's forces, then the drift
                self._kick(k, h)
                self._drift(k, h, parity)
                if ti.static(self.sleep_on):
                    self._sleep_or_wake(k)
        elif k < self.n + self.b:
            self._open_ball(k - self.n, h, close, opening, parity, t_now)

    @ti.func
    def _close_element(self, i, h):
        self._kick(i, 0.5 * h)
        if ti.static(self.sleep_on):  # the end of a step: who sleeps, who wakes
            self._sleep_or_wake(i)

    @ti.func
    def _kick(self, i, h_kick):
        md, s, c = self.model, self.state, self.control
        if self._is_awake(i):
            drag = 1.0
            if c.drag_per_s[None] != 0.0:  # only while settling
                drag = ti.exp(-c.drag_per_s[None] * h_kick)
            f, tq = s.elem_force[i], s.elem_torque[i]
            if ti.static(self.damping_on):
                # Cundall's non-viscous local damping of the forces the element's bonds and
                # contacts exert (not its weight, so free fall stays exact): each component
                # loses alpha |F| against the motion, the same fraction of energy per cycle
                # for a slow sway of a standing shape as for a bond's vibration
                alpha = md.params.local_damping[None]
                inner = f - c.gravity[None] / md.elem_inv_mass[i]
                f -= alpha * ti.abs(inner) * ti.math.sign(s.elem_vel[i])
                tq -= alpha * ti.abs(tq) * ti.math.sign(s.elem_omega[i])
            s.elem_vel[i] = drag * (s.elem_vel[i] + h_kick * f * md.elem_inv_mass[i])
            # isotropic inertia: no gyroscopic term
            s.elem_omega[i] = drag * (s.elem_omega[i] + h_kick * tq * md.elem_inv_inertia[i])

    @ti.func
    def _drift(self, i, h, parity):
        s = self.state
        if self._is_awake(i) and h != 0.0:
            # the turn before the move: with f64 positions the other order made the loop 2x slower
            # (38 -> 75 us on the peer scene, one thread; the compiler's code, not the arithmetic)
            s.elem_quat[i] = renormalized(quat_mul(quat_from_rotvec(h * s.elem_omega[i]), s.elem_quat[i]))
            s.elem_pos[i] += h * s.elem_vel[i]
            if self._in_play(s.elem_pos[i]):
                self.grid.moved(i, s.elem_pos[i], parity)

    @ti.func
    def _kick_ball(self, k, h_kick):
        s = self.state
        if s.ball_active[k]:
            s.ball_vel[k] += h_kick * s.ball_force[k] * s.ball_inv_mass[k]
            s.ball_omega[k] += h_kick * s.ball_torque[k] * s.ball_inv_inertia[k]

    @ti.func
    def _open_ball(self, k, h, close, opening, parity, t_now):
        s, c = self.state, self.control
        if s.ball_active[k]:
            if ti.static(self.verlet):
                if close:
                    self._kick_ball(k, 0.5 * h)
                if opening:
                    self._kick_ball(k, 0.5 * h)
            else:
                self._kick_ball(k, h)
            if opening:
                s.ball_pos[k] += h * s.ball_vel[k]
                s.ball_quat[k] = renormalized(quat_mul(quat_from_rotvec(h * s.ball_omega[k]), s.ball_quat[k]))
        elif opening and t_now >= c.ball_launch_time[k]:
            s.ball_active[k] = 1  # enters with zero force: its contacts are computed this step
            # where it would be had it flown since its launch time (no step is lost)
            s.ball_pos[k] += (t_now - c.ball_launch_time[k]) * s.ball_vel[k]
            s.ball_force[k] = ti.Vector([0.0, 0.0, 0.0])
            s.ball_torque[k] = ti.Vector([0.0, 0.0, 0.0])
        if opening and self._ball_in_play(k) and self._in_play(s.ball_pos[k]):  # the others have no list to keep valid
            self.grid.ball_moved(k, s.ball_pos[k], parity)

    @ti.func
    def _in_play(self, x):
        """Whether a body at x is in the play region (sim.play_margin_m): only these bodies' moves
        make the contact lists be remade. Ejecta and spent balls flying or rolling far away kept
        every list being remade every ~20 steps (the silhouette scene, 1 s after its last shot);
        beyond the region their contacts with each other go unseen (the floor still holds them),
        and one coming back is tracked again, its move since the last lists remaking them."""
        P = self.model.params
        return (x[0] >= P.play_x_lo[None]) & (x[0] <= P.play_x_hi[None]) & (x[2] >= P.play_z_lo[None]) & (
            x[2] <= P.play_z_hi[None])

    @ti.func
    def _is_awake(self, i):
        awake = True
        if ti.static(self.sleep_on):
            awake = self.state.elem_awake[i] != 0
        return awake

    @ti.func
    def _sleep_or_wake(self, i):
        """Count an awake element's still steps and put it to sleep after sleep_steps; apply the
        wake-ups the last step's force loops wrote (to elem_wake, never to elem_awake, which they
        read: the outcome cannot depend on the loops' thread order)."""
        P, s, c = self.model.params, self.state, self.control
        if s.elem_awake[i]:
            still2 = P.sleep_speed[None] ** 2  # squared: no square roots
            v, w = s.elem_vel[i], s.elem_omega[i]
            slow = v.dot(v) < still2 and w.dot(w) * P.elem_radius[None] ** 2 < still2
            if c.sleep_enabled[None] and slow and s.elem_wake[i] == 0:
                s.elem_still_steps[i] += 1
                if s.elem_still_steps[i] >= P.sleep_steps[None]:
                    s.elem_awake[i] = 0
                    s.elem_vel[i] = ti.Vector([0.0, 0.0, 0.0])
                    s.elem_omega[i] = ti.Vector([0.0, 0.0, 0.0])
                    s.elem_force[i] = ti.Vector([0.0, 0.0, 0.0])
                    s.elem_torque[i] = ti.Vector([0.0, 0.0, 0.0])
            elif s.elem_still_steps[i] != 0:  # written only when set: no store per moving element and step
                s.elem_still_steps[i] = 0
        elif s.elem_wake[i] or c.sleep_enabled[None] == 0:
            s.elem_awake[i] = 1
            s.elem_still_steps[i] = 0
        if s.elem_wake[i]:  # written only when set: the other threads' wake-ups keep their cache lines
            s.elem_wake[i] = 0

    @ti.func
    def _wake_or_kept_awake(self, j, moving, still2):
        """Neighbour j of an element moving or not: wake j if it sleeps and the element moves;
        whether j moves and so keeps the element awake (as an i32), asked only of an element slow
        at the gather: one moving then is hardly ever still at the step's end, and while the wall
        moves this skips reading every neighbour's velocity (peer scene +2-4 % particle-steps/s)."""
        kept = 0
        if moving:
            if self.state.elem_awake[j] == 0:
                self._wake(j)
        else:
            kept = self._moves(j, still2)
        return kept

    @ti.func
    def _moves(self, j, still2):
        vj = self.state.elem_vel[j]
        return ti.cast(vj.dot(vj) >= still2, ti.i32)

    @ti.func
    def _wake(self, i):
        if ti.static(self.sleep_on):
            # every writer writes 1: the race is harmless; read first, so a flag already set is
            # not written again (a write takes the cache line from the core that holds it)
            if self.state.elem_wake[i] == 0:
                self.state.elem_wake[i] = 1

    # ------------------------------------------------------------------ loop 2: bonds
    @ti.func
    def _compact_bonds(self):
        """Drop the broken bonds from the bond loop's list once they are compact_fraction of it.

        In order, so the loop visits the intact bonds in the same order as before and the results
        do not change. The loop sits inside an `if`, which makes it a serial task (at the end of a
        call, not in every step: a top-level loop with a run-time bound would be launched every
        time, on Vulkan over a grid sized for the largest possible bound)."""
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
            for i in range(self.n):
                self._pack_ends(i, self.model.adj_offset[i] + sc.end_count[i])

    @ti.func
    def _pack_ends(self, i, end):
        """Drop the ends of broken bonds from element i's run (slots adj_offset[i] to `end`),
        keeping the others in order, so the gather's sums are what they were (a broken bond's end
        added zero)."""
        md, sc = self.model, self.scratch
        kept = md.adj_offset[i]
        for e in range(md.adj_offset[i], end):
            m = sc.end_bond[e]
            if self.state.bond_intact[m]:
                if kept != e:
                    sc.end_bond[kept] = m
                    sc.end_other[kept] = sc.end_other[e]
                    sc.end_force[kept] = sc.end_force[e]
                    sc.end_torque[kept] = sc.end_torque[e]
                    if md.bond_pairs[m][0] == i:  # the other end's element writes the other component
                        sc.end_slot[m][0] = kept
                    else:
                        sc.end_slot[m][1] = kept
                kept += 1
        sc.end_count[i] = kept - md.adj_offset[i]

    @ti.func
    def _bonds(self, k, t_now, rebuild):
        """Loop index k of the bond loop (a compile-time bound and a test, not range(n_active_bonds):
        Vulkan launches a loop with a run-time bound over a grid for the largest possible count,
        60x slower steps on lavapipe)."""
        sc = self.scratch
        self._bond_loop_grid(k, rebuild)
        if k < sc.n_active_bonds[None]:
            self._bond_force(sc.bond_active[k], t_now)

    @ti.func
    def _bond_loop_grid(self, k, rebuild):
        """The neighbour grid's part of bond loop index k: on a rebuild step element k goes into its bucket."""
        self.grid.second_loop(k, rebuild)
        if k < self.n and rebuild:
            self.grid.insert(k, self.state.elem_pos[k], self.model.params.cell_size[None])

    @ti.func
    def _bond_chunk(self, t, lo, hi, t_now, rebuild):
        """Indices lo to hi of the bond loop, run by the frame loop's thread t: with `lanes_on`
        eight bonds at a time (sim.step.bond_lanes), else one by one."""
        if ti.static(not self.lanes_on):
            for i in range(lo, hi):
                self._bonds(i, t_now, rebuild)
        else:
            sc = self.scratch
            for i in range(lo, hi):
                self._bond_loop_grid(i, rebuild)
            top = ti.min(hi, sc.n_active_bonds[None])
            P = self.model.params
            k_b, k_t, eta_b = P.k_b[None], P.k_t[None], P.eta_b[None]
            eps_break, twist_break = P.eps_break[None], P.twist_break[None]
            if top > lo:
                groups = (top - lo + lanes.LANES - 1) // lanes.LANES
                # thread t's lanes from `slots`, its groups from `first`. The loops run over these
                # indices themselves: with `first` added inside, the compiler kept one pointer per
                # buffer field for the thread and spilled them (two threads no faster than scalar)
                first, slots = t * LANE_GROUPS, t * LANE_GROUPS * lanes.LANES
                for j in range(slots, slots + groups * lanes.LANES):  # lane j: bond loop index lo + j - slots
                    m = self._lane_bond(lo + j - slots, top)
                    sc.lane_bond[j] = m
                    if m >= 0:  # a lane without a bond keeps what it held: finite or not, never read back
                        self._lane_gather(j // lanes.LANES, j % lanes.LANES, m)
                for g in range(first, first + groups):  # lo is a multiple of CHUNK: constants' group lo / 8 + g - first
                    if self._lane_group_live(g * lanes.LANES):
                        lanes.compute(sc.lane_in, sc.lane_const, sc.lane_out, g, lo // lanes.LANES + g - first,
                                      k_b, k_t, eta_b, eps_break, twist_break)
                for j in range(slots, slots + top - lo):
                    self._lane_scatter(j // lanes.LANES, j % lanes.LANES, j, t_now)

    @ti.func
    def _pack_bond_constants(self, k):
        """What the serial loop takes once per call for the bond at bond loop index k: its bend
        bound, and with the lanes its constants."""
        sc = self.scratch
        m = sc.bond_active[k]
        bound = self._bend_bound(m, self.control.bond_strength[m])
        sc.bond_bend_bound[m] = bound
        if ti.static(self.lanes_on):
            self._pack_lane_constants(k, m, bound)

    @ti.func
    def _bend_bound(self, m, p):
        """Bond m's bend bound at strength p, both ends (forces.bend_clear_bound)."""
        md = self.model
        limit, tilt = md.params.bend_break[None] * p, md.bond_ref_tilt[m]
        return ti.Vector([bend_clear_bound(limit, tilt[0], md.bond_attach_a[m].norm_sqr()),
                          bend_clear_bound(limit, tilt[1], md.bond_attach_b[m].norm_sqr())])

    @ti.func
    def _pack_lane_constants(self, k, m, bound):
        """Bond m's constants, with its bend bound, into lane k of the lanes' constants (bond loop order)."""
        md = self.model
        const = ti.static(self.scratch.lane_const)
        grp, lane = k // lanes.LANES, k % lanes.LANES
        attach_a, attach_b = md.bond_attach_a[m], md.bond_attach_b[m]
        for c in ti.static(range(3)):
            const[lanes.C_ATTACH_A + c][grp][lane] = attach_a[c]
            const[lanes.C_ATTACH_B + c][grp][lane] = attach_b[c]
        const[lanes.C_REST][grp][lane] = md.bond_rest_length[m]
        const[lanes.C_REF_STRAIN][grp][lane] = md.bond_ref_strain[m]
        const[lanes.C_REF_TWIST][grp][lane] = md.bond_ref_twist[m]
        const[lanes.C_BEND_BOUND][grp][lane] = bound[0]
        const[lanes.C_BEND_BOUND + 1][grp][lane] = bound[1]
        const[lanes.C_STRENGTH][grp][lane] = self.control.bond_strength[m]

    @ti.func
    def _lane_bond(self, k, top):
        """The bond at bond loop index k if the lanes compute it, else -1 (past `top`, broken, two
        sleepers)."""
        m = -1
        if k < top:
            m = self.scratch.bond_active[k]
            if not self._bond_moves(m):
                m = -1
        return m

    @ti.func
    def _bond_moves(self, m):
        """Whether bond m is intact with an end awake (two sleepers hold still)."""
        a, b = self.model.bond_pairs[m][0], self.model.bond_pairs[m][1]
        return self.state.bond_intact[m] and (self._is_awake(a) or self._is_awake(b))

    @ti.func
    def _lane_group_live(self, slot):
        """Whether the group of lanes from `slot` has a bond to compute: a group of broken bonds or
        sleepers (most of a wall at rest) is skipped, as the scalar loop skips them one by one."""
        live = 0
        for lane in range(lanes.LANES):
            live |= ti.cast(self.scratch.lane_bond[slot + lane] >= 0, ti.i32)
        return live

    @ti.func
    def _lane_gather(self, grp, lane, m):
        """Lane `lane` of group grp of the buffers: bond m's inputs (sim.step.bond_lanes)."""
        md, s, sc = self.model, self.state, self.scratch
        inp = ti.static(sc.lane_in)
        a, b = md.bond_pairs[m][0], md.bond_pairs[m][1]
        d = self._between(a, b)
        qa, qb = s.elem_quat[a], s.elem_quat[b]
        va, wa, vb, wb = s.elem_vel[a], s.elem_omega[a], s.elem_vel[b], s.elem_omega[b]
        for c in ti.static(range(3)):
            inp[lanes.IN_D + c][grp][lane] = d[c]
            inp[lanes.IN_VA + c][grp][lane] = va[c]
            inp[lanes.IN_WA + c][grp][lane] = wa[c]
            inp[lanes.IN_VB + c][grp][lane] = vb[c]
            inp[lanes.IN_WB + c][grp][lane] = wb[c]
        for c in ti.static(range(4)):
            inp[lanes.IN_QA + c][grp][lane] = qa[c]
            inp[lanes.IN_QB + c][grp][lane] = qb[c]
        check = 0.0
        if self.control.breaking_enabled[None]:
            check = 1.0
            if not (self._is_awake(a) and self._is_awake(b)):
                check = 2.0
        inp[lanes.IN_CHECK][grp][lane] = check

    @ti.func
    def _lane_scatter(self, grp, lane, slot, t_now):
        """Lane `slot`'s loads into its bond's end slots; a lane that may break or has a sleeping
        end is decided by the scalar breaking code, on the lane's geometry."""
        sc = self.scratch
        out = ti.static(sc.lane_out)
        m = sc.lane_bond[slot]
        if m >= 0:
            code = 0
            if out[lanes.OUT_SCALAR][grp][lane] > 0.5:
                md, s = self.model, self.state
                a, b = md.bond_pairs[m][0], md.bond_pairs[m][1]
                d = ti.Vector([sc.lane_in[lanes.IN_D + c][grp][lane] for c in ti.static(range(3))])
                lever_a = ti.Vector([out[lanes.OUT_LEVER_A + c][grp][lane] for c in ti.static(range(3))])
                lever_b = ti.Vector([out[lanes.OUT_LEVER_B + c][grp][lane] for c in ti.static(range(3))])
                twist = out[lanes.OUT_TWIST][grp][lane]
                code = self._bond_code(m, a, b, out[lanes.OUT_STRAIN][grp][lane], twist, d, lever_a, lever_b,
                                       s.elem_quat[a], s.elem_quat[b])
                if code != 0:
                    self._break_bond(m, a, b, code, t_now, out[lanes.OUT_GAP2][grp][lane], twist)
            if code == 0:
                self._end_loads(m, ti.Vector([out[lanes.OUT_FA + c][grp][lane] for c in ti.static(range(3))]),
                                ti.Vector([out[lanes.OUT_TA + c][grp][lane] for c in ti.static(range(3))]),
                                ti.Vector([out[lanes.OUT_TB + c][grp][lane] for c in ti.static(range(3))]))

    @ti.func
    def _bond_force(self, m, t_now):
        md, P, s = self.model, self.model.params, self.state
        a, b = md.bond_pairs[m][0], md.bond_pairs[m][1]
        if self._bond_moves(m):
            qa, qb = s.elem_quat[a], s.elem_quat[b]
            strain, twist, lever_a, lever_b, gap, gap_vel, d, axis = bond_state(
                self._between(a, b), qa, s.elem_vel[a], s.elem_omega[a], md.bond_attach_a[m],
                qb, s.elem_vel[b], s.elem_omega[b], md.bond_attach_b[m], md.bond_rest_length[m])
            code = self._bond_code(m, a, b, strain, twist, d, lever_a, lever_b, qa, qb)
            if code != 0:
                self._break_bond(m, a, b, code, t_now, gap.dot(gap), twist)
            else:
                fa = P.k_b[None] * gap + P.eta_b[None] * gap_vel
                t_twist = P.k_t[None] * twist * axis
                ra, rb = spring_arms(lever_a, lever_b, gap)
                self._end_loads(m, fa, ra.cross(fa) + t_twist, rb.cross(-fa) - t_twist)

    @ti.func
    def _bond_code(self, m, a, b, strain, twist, d, lever_a, lever_b, qa, qb):
        """Whether and how (see _break_code) the intact bond m between a and b breaks now; a bond
        with a sleeping end that carries a good part of what would break it wakes both."""
        P, c = self.model.params, self.control
        code = 0
        if c.breaking_enabled[None]:
            p = c.bond_strength[m]
            bound = ti.Vector([0.0, 0.0])
            if ti.static(self.serial):
                bound = self.scratch.bond_bend_bound[m]  # made at the start of this call
            else:  # the parallel loop has no place for a pass per call: made here, every step
                bound = self._bend_bound(m, p)
            code = self._break_code(m, strain, twist, d, lever_a, lever_b, qa, qb, p, bound)
            if ti.static(self.sleep_on):
                # a sleeper is a fixed end: wake it once the bond carries a good part of
                # what would break it, so slow creep cannot snap bonds against it
                if code == 0 and not (self._is_awake(a) and self._is_awake(b)):
                    wake_p = p * P.wake_load[None]
                    if self._break_code(m, strain, twist, d, lever_a, lever_b, qa, qb, wake_p,
                                        self._bend_bound(m, wake_p)) != 0:
                        self._wake(a)
                        self._wake(b)
        return code

    @ti.func
    def _break_bond(self, m, a, b, code, t_now, gap2, twist):
        P, s, sc = self.model.params, self.state, self.scratch
        self._wake(a)
        self._wake(b)
        s.bond_intact[m] = 0
        ti.atomic_add(sc.bonds_broken_pending[None], 1)
        s.bond_broken_by[m] = code
        s.bond_broken_time[m] = t_now
        # what the spring held is released into its two elements (fine debris feed on it)
        s.bond_break_energy[m] = 0.5 * P.k_b[None] * gap2 + 0.5 * P.k_t[None] * twist * twist
        zero = ti.Vector([0.0, 0.0, 0.0])
        self._end_loads(m, zero, zero, zero)

    @ti.func
    def _end_loads(self, m, force_a, torque_a, torque_b):
        """Bond m's force on its first end (the second gets minus it) and torques on both ends."""
        sc = self.scratch
        slot = sc.end_slot[m]
        sc.end_force[slot[0]] = force_a
        sc.end_torque[slot[0]] = torque_a
        sc.end_force[slot[1]] = -force_a
        sc.end_torque[slot[1]] = torque_b

    @ti.func
    def _break_code(self, m, strain, twist, d, lever_a, lever_b, qa, qb, p, bend_bound):
        """Which criterion (1 stretch, 2 bend, 3 twist; 0 none) bond m passes at strength p,
        measured from the reference state (the settled, self-loaded wall), so a weak bond is not
        broken by the weight it already carried when the wall stood."""
        md, P = self.model, self.model.params
        code = 0
        if ti.abs(strain - md.bond_ref_strain[m]) > P.eps_break[None] * p:
            code = 1
        elif self._bends_past(m, d, lever_a, lever_b, qa, qb, P.bend_break[None] * p, bend_bound):
            code = 2
        elif ti.abs(twist - md.bond_ref_twist[m]) > P.twist_break[None] * p:
            code = 3
        return code

    @ti.func
    def _bends_past(self, m, d, lever_a, lever_b, qa, qb, limit, bound):
        """Whether bond m bends past `limit` (rad) at either end: the bound first (bend_clear, with
        `bound` = _bend_bound at that limit's strength), the exact angles in the ends' body frames
        only where it cannot tell."""
        md = self.model
        dd = d.dot(d)
        out = False
        if not (bend_clear(d, dd, lever_a, bound[0]) and bend_clear(-d, dd, lever_b, bound[1])):
            out = bend_exceeds(quat_rotate_inv(qa, d), md.bond_ref_dir_a[m], quat_rotate_inv(qb, -d),
                               md.bond_ref_dir_b[m], limit)
        return out

    # ------------------------------------------------------------------ loop 3: gather
    @ti.func
    def _gather(self, i, rebuild):
        P, s = self.model.params, self.state
        if i < self.n:
            if rebuild:
                self.grid.build_list(i, s.elem_pos, P.list_reach[None])
                self.grid.build_element_balls(i, s.elem_pos[i], s.ball_pos, s.ball_radius, s.ball_active,
                                              self.control.ball_launch_time, P.elem_radius[None] + P.skin[None])
            if self._is_awake(i):
                self._element_force(i)
        else:
            k = i - self.n
            if rebuild and self._ball_in_play(k):  # waiting balls too: their lists are ready when they launch
                reach = s.ball_radius[k] + P.elem_radius[None] + P.skin[None]
                self.grid.build_ball_list(k, s.ball_pos[k], reach, s.elem_pos, P.cell_size[None])
            if s.ball_active[k]:
                self._ball_force(k)

    @ti.func
    def _ball_in_play(self, k):
        return ball_in_play(self.state.ball_active, self.control.ball_launch_time, k)

    @ti.func
    def _element_force(self, i):
        """Gather bond forces, anchor, contacts with elements, balls and the floor on element i; a
        moving element wakes the sleeping elements it is bonded to or touches, and a moving
        neighbour keeps an awake element from sleeping.

        The awake element reads its neighbours' speeds (pull) rather than have every moving
        neighbour set its flag (push): the same flags, but while the wall moves no element writes
        another's, which with several threads took cache lines back and forth every step."""
        md, P, s, c, sc = self.model, self.model.params, self.state, self.control, self.scratch
        r = P.elem_radius[None]
        k_c, eta_cn, eta_ct, mu = P.k_c[None], P.eta_cn[None], P.eta_ct[None], P.mu[None]
        xi, vi, wi = s.elem_pos[i], s.elem_vel[i], s.elem_omega[i]
        still2 = P.sleep_speed[None] ** 2
        moving = vi.dot(vi) >= still2
        kept_awake = 0  # by a moving neighbour
        feed = c.debris_feed[None]  # record collision energies for fine debris
        force = c.gravity[None] / md.elem_inv_mass[i]
        torque = ti.Vector([0.0, 0.0, 0.0])
        e_contact = 0.0
        first = md.adj_offset[i]
        for e in range(first, first + sc.end_count[i]):  # those broken since the last compaction are zero
            force += sc.end_force[e]
            torque += sc.end_torque[e]
            if ti.static(self.sleep_on):
                j = sc.end_other[e]
                if moving:  # wakes a sleeping partner (see _wake_or_kept_awake)
                    if s.elem_awake[j] == 0 and s.bond_intact[sc.end_bond[e]]:
                        self._wake(j)
                elif s.bond_intact[sc.end_bond[e]]:
                    kept_awake |= self._moves(j, still2)
        if s.elem_anchored[i]:  # a breakable zero-length gap spring to the element's initial point
            offset = ti.cast(xi - md.elem_anchor_point[i], float)
            limit = P.anchor_break[None] * c.elem_anchor_strength[i]
            if c.breaking_enabled[None] and ti.cast(xi - md.elem_anchor_ref[i], float).norm() > limit:
                s.elem_anchored[i] = 0
            else:
                force += -P.k_b[None] * offset - P.eta_b[None] * vi
        g = self.grid
        for slot in range(g.nbr_count[i]):
            j = g.nbr_list[i, slot]
            dj = ti.cast(s.elem_pos[j] - xi, float)  # as _between
            # most listed neighbours do not touch: only a touching one's motion is read
            if dj.dot(dj) < 4.0 * r * r:  # squared: no square root
                if ti.static(self.sleep_on):
                    kept_awake |= self._wake_or_kept_awake(j, moving, still2)
                fc, tc = sphere_contact(dj, vi, wi, r, s.elem_vel[j], s.elem_omega[j], r, k_c, eta_cn, eta_ct, mu)
                force += fc
                torque += tc
                if feed:  # each element of a pair takes half the contact spring's energy
                    e_contact += 0.5 * contact_energy(dj, r, r, k_c)
        for slot in range(g.elem_ball_count[i]):
            k = g.elem_ball[i, slot]
            if s.ball_active[k]:
                dk = ti.cast(s.ball_pos[k] - xi, float)
                fc, tc = sphere_contact(dk, vi, wi, r, s.ball_vel[k], s.ball_omega[k], s.ball_radius[k],
                                        k_c, eta_cn, eta_ct, mu)
                force += fc
                torque += tc
                if feed:  # a ball is one rigid body: the element takes all of it
                    e_contact += contact_energy(dk, r, s.ball_radius[k], k_c)
        if ti.static(self.floor_on):
            height = ti.cast(xi[1] - P.floor_y[None], float)
            fc, tc = floor_contact(height, vi, wi, r, P.k_f[None], P.eta_fn[None], P.eta_ft[None], P.mu_f[None])
            force += fc
            torque += tc
            if feed:
                dip = ti.max(0.0, r - height)
                e_contact += 0.5 * P.k_f[None] * dip * dip
        if feed:
            s.elem_contact_peak[i] = ti.max(s.elem_contact_peak[i], e_contact)
        if ti.static(self.sleep_on):
            if kept_awake:
                self._wake(i)
        s.elem_force[i] = force
        s.elem_torque[i] = torque

    @ti.func
    def _ball_force(self, k):
        P, s, g = self.model.params, self.state, self.grid
        r = P.elem_radius[None]
        k_c, eta_cn, eta_ct, mu = P.k_c[None], P.eta_cn[None], P.eta_ct[None], P.mu[None]
        xk, vk, wk, rk = s.ball_pos[k], s.ball_vel[k], s.ball_omega[k], s.ball_radius[k]
        force = self.control.gravity[None] / s.ball_inv_mass[k]
        torque = ti.Vector([0.0, 0.0, 0.0])
        wake_reach = rk + r + 0.5 * P.skin[None]  # a sleeper this close may be touched before the next step
        for slot in range(g.ball_count[k]):
            j = g.ball_list[k, slot]
            dj = ti.cast(s.elem_pos[j] - xk, float)
            if ti.static(self.sleep_on):
                if dj.norm() < wake_reach:
                    self._wake(j)
            fc, tc = sphere_contact(dj, vk, wk, rk, s.elem_vel[j], s.elem_omega[j], r, k_c, eta_cn, eta_ct, mu)
            force += fc
            torque += tc
        for o in range(self.b):
            if o != k and s.ball_active[o]:
                fc, tc = sphere_contact(s.ball_pos[o] - xk, vk, wk, rk, s.ball_vel[o], s.ball_omega[o],
                                        s.ball_radius[o], k_c, eta_cn, eta_ct, mu)
                force += fc
                torque += tc
        if ti.static(self.floor_on):
            fc, tc = floor_contact(xk[1] - P.floor_y[None], vk, wk, rk, P.k_f[None], P.eta_fn[None],
                                   P.eta_ft[None], P.mu_f[None])
            force += fc
            torque += tc
        s.ball_force[k] = force
        s.ball_torque[k] = torque
