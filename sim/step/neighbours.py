"""Contact neighbour lists with a skin, made from a hashed grid of fixed-capacity buckets.

Every element keeps the list of elements within 2r + skin of it when the lists were last made,
and every ball the elements within its radius + r + skin; the lists stay valid while no element or
ball has moved more than half the skin since (two bodies closing in each move at most that), so
they are remade only then. The step tracks the largest move (an atomic max, read first).

Made in two passes that fit the step's own loops (`sim.step.solver`), so a rebuild costs no launch
of its own: the step's first loop empties the buckets (after a step that filled them), its second puts each element into the
bucket of its cell (a slot taken with one atomic add), its third makes each body's list from the
27 cells around it and sorts it (the bucket order is the threads' order; sorted lists keep the
contact sums, and so the results, the same on every run). Whether this step rebuilds is decided
from the last move and a request from the host, both fixed for the step's second and third loop:

- `drift2[p]` and `ball_drift2[p]`, the largest squared move of an element and of a ball in the
  step of parity p (each step resets the other one). A pair of elements closes by at most twice
  the first, an element and a ball by the sum of both: a ball may fly almost the whole skin while
  the elements barely move (its own half of the skin had balls in flight remake every list twice
  as often as they needed);
- `rebuild_request`: the host writes 2 (positions written from outside), the next step's first
  loop makes it 1 (this step rebuilds) and the one after 0. No host read is ever needed.
"""
import taichi as ti

from sim.step.forces import hash_cell, same_cell

# Spheres of radius r whose centres lie within 2r + skin (skin <= r) of a centre: at most
# 0.74 x ((3r + r) / r)^3 ~ 47 by packing density (9 on average in the paper's wall at the default
# skin of 1 r); 48 never overflows without deep overlaps (an overflow is counted and reported by
# check_health)
NEIGHBOUR_CAPACITY = 48
# elements per bucket: a cell of 3r holds ~5 centres of a packing (up to 8 without overlaps), and
# a bucket may take several cells (twice as many buckets as elements). 16 overflowed in the app
# (2026-12-25, a 10-minute soak: the wall's pieces in a heap on the floor): the default wall laid
# flat in 1000 random places filled a bucket to 18 once at its packing density, to 22 squeezed to
# 0.8 of its spacing (38 times over 16, never over 24). 32 costs 64 B more per bucket, 134 MB at 10^6
# elements; the loops read min(count, capacity) slots, so no time
BUCKET_CAPACITY = 32
BALL_LIST_CAPACITY = 2048  # elements within reach of one ball (a 0.08 m ball touches ~200)
# balls one element can touch at once: more than 4 balls within reach of one element is a pile of
# balls, and the overflow is reported like any other
ELEMENT_BALLS = 4
# what can overflow, as indices of NeighbourGrid.overflow (check_health says which one did)
OVERFLOW_KINDS = ("neighbour list", "grid bucket", "balls of an element", "ball list")
LIST_OVERFLOW, BUCKET_OVERFLOW, ELEMENT_BALLS_OVERFLOW, BALL_LIST_OVERFLOW = range(len(OVERFLOW_KINDS))


def _next_pow2(n: int) -> int:
    return 1 << max(6, int(n - 1).bit_length())


@ti.data_oriented
class NeighbourGrid:
    def __init__(self, n: int, n_balls: int):
        self.n, self.b = n, n_balls
        self.n_buckets = _next_pow2(2 * n)
        self.list_capacity = NEIGHBOUR_CAPACITY
        self.ball_capacity = min(BALL_LIST_CAPACITY, max(1, n))
        self.bucket_count = ti.field(ti.i32, self.n_buckets)
        self.bucket_elem = ti.field(ti.i32, (self.n_buckets, BUCKET_CAPACITY))
        self.elem_cell = ti.Vector.field(3, ti.i32, n)
        # one column past the capacity: the branch-free list fill writes every candidate somewhere
        self.nbr_count = ti.field(ti.i32, n)
        self.nbr_list = ti.field(ti.i32, (n, NEIGHBOUR_CAPACITY + 1))
        self.elem_ball_count = ti.field(ti.i32, n)  # the balls (slots) within reach of each element
        self.elem_ball = ti.field(ti.i32, (n, ELEMENT_BALLS + 1))
        self.ball_count = ti.field(ti.i32, n_balls)
        self.ball_list = ti.field(ti.i32, (n_balls, self.ball_capacity + 1))
        self.pos_at_build = ti.Vector.field(3, float, n)
        self.ball_pos_at_build = ti.Vector.field(3, float, n_balls)
        self.drift2 = ti.field(float, 2)            # m^2, largest squared move of an element, by step parity
        self.ball_drift2 = ti.field(float, 2)       # m^2, of a ball
        self.rebuild_request = ti.field(ti.i32, ())  # 2 written by the host, 1 this step, 0 none
        self.builds = ti.field(ti.i32, ())          # rebuilds so far (benchmarks and tests)
        # 1 when the last step's second loop filled the buckets: the next step's first loop empties
        # them (emptying 2n buckets every step was ~3 % of a step; lists are remade every ~100)
        self.buckets_filled = ti.field(ti.i32, ())
        self.overflow = ti.field(ti.i32, len(OVERFLOW_KINDS))  # most bodies beyond capacity, by OVERFLOW_KINDS

    @ti.func
    def reset(self):
        """A fresh run: counters at zero, lists made at the next step."""
        self.builds[None] = 0
        for kind in ti.static(range(len(OVERFLOW_KINDS))):
            self.overflow[kind] = 0
        self.rebuild_request[None] = 2
        for p in ti.static(range(2)):
            self.drift2[p] = 0.0
            self.ball_drift2[p] = 0.0

    @ti.func
    def request_rebuild(self):
        self.rebuild_request[None] = 2

    # --- the step's first loop ------------------------------------------------
    @ti.func
    def open_step(self, k, parity):
        """Loop index k of the step's first loop: empty bucket k if the last step filled them; index
        0 also moves the request on and resets the other parity's move."""
        if k == 0:
            self.drift2[1 - parity] = 0.0
            self.ball_drift2[1 - parity] = 0.0
            request = self.rebuild_request[None]
            if request > 0:
                self.rebuild_request[None] = request - 1
        if k < self.n_buckets and self.buckets_filled[None]:
            self.bucket_count[k] = 0

    @ti.func
    def first_loop_length(self, n_bodies):
        """How much of the first loop has work: the buckets only after a step that filled them."""
        return ti.select(self.buckets_filled[None] != 0, ti.max(n_bodies, self.n_buckets), n_bodies)

    @ti.func
    def moved(self, i, x, parity):
        self._track(self.drift2, ti.cast(x - self.pos_at_build[i], float), parity)

    @ti.func
    def ball_moved(self, k, x, parity):
        self._track(self.ball_drift2, x - self.ball_pos_at_build[k], parity)

    @ti.func
    def _track(self, drift2: ti.template(), d, parity):
        d2 = d.dot(d)
        if d2 > drift2[parity]:  # a read first: a float atomic max is a compare-and-swap loop
            ti.atomic_max(drift2[parity], d2)

    @ti.func
    def rebuild_now(self, parity, skin):
        """Whether this step remakes the lists (the same answer in the step's second and third loop)."""
        e2, b2 = self.drift2[parity], self.ball_drift2[parity]
        return self.rebuild_request[None] == 1 or 4.0 * e2 > skin * skin or (
            b2 > 0.0 and ti.sqrt(b2) + ti.sqrt(e2) > skin)

    # --- the second loop ------------------------------------------------------
    @ti.func
    def second_loop(self, k, rebuild):
        """Loop index k of the step's second loop: index 0 notes whether this step fills the buckets
        (read by the next step's first loop, behind the barrier between them)."""
        if k == 0:
            self.buckets_filled[None] = ti.cast(rebuild, ti.i32)

    @ti.func
    def insert(self, i, x, cell_size):
        c = ti.cast(ti.floor(ti.cast(x, float) / cell_size), ti.i32)
        self.elem_cell[i] = c
        h = hash_cell(c, self.n_buckets)
        slot = ti.atomic_add(self.bucket_count[h], 1)
        if slot < BUCKET_CAPACITY:
            self.bucket_elem[h, slot] = i
        else:
            ti.atomic_max(self.overflow[BUCKET_OVERFLOW], slot + 1 - BUCKET_CAPACITY)
        if i == 0:
            self.builds[None] += 1

    # --- the third loop ---------------------------------------------------------
    @ti.func
    def build_list(self, i, pos, reach):
        """Element i's list: the elements within `reach` of it, in index order."""
        xi, ci = pos[i], self.elem_cell[i]
        count = 0
        cap = self.list_capacity
        r2 = reach * reach
        for dz in range(-1, 2):  # run-time loops: unrolling the 27 cells made compiling take ~40 s
            for dy in range(-1, 2):
                for dx in range(-1, 2):
                    cc = ci + ti.Vector([dx, dy, dz])
                    h = hash_cell(cc, self.n_buckets)
                    for slot in range(ti.min(self.bucket_count[h], BUCKET_CAPACITY)):
                        j = self.bucket_elem[h, slot]
                        d = ti.cast(pos[j] - xi, float)  # positions may be f64 (sim.step.state.position_dtype)
                        # branch-free: which candidates pass is unpredictable, a branch per test cost 2x
                        ok = same_cell(self.elem_cell[j], cc) & (d.dot(d) < r2) & (j != i)
                        self.nbr_list[i, ti.min(count, cap)] = j
                        count += ti.cast(ok, ti.i32)
        if count > cap:
            ti.atomic_max(self.overflow[LIST_OVERFLOW], count - cap)
            count = cap
        _sort_row(self.nbr_list, i, 0, count)
        self.nbr_count[i] = count
        self.pos_at_build[i] = ti.cast(xi, float)

    @ti.func
    def build_element_balls(self, i, xi, ball_pos, ball_radius, ball_active, launch_time, extra_reach):
        """The balls in play (flying, or due: an empty slot's launch time is inf) within ball radius
        + extra_reach of element i (the same pairs as the balls' own lists), so a step looks at
        these few rather than at every slot."""
        count = 0
        for k in range(self.b):
            d = ti.cast(ball_pos[k] - xi, float)
            reach = ball_radius[k] + extra_reach
            if ball_in_play(ball_active, launch_time, k) and d.dot(d) < reach * reach:
                self.elem_ball[i, ti.min(count, ELEMENT_BALLS)] = k
                count += 1
        if count > ELEMENT_BALLS:
            ti.atomic_max(self.overflow[ELEMENT_BALLS_OVERFLOW], count - ELEMENT_BALLS)
            count = ELEMENT_BALLS
        self.elem_ball_count[i] = count

    @ti.func
    def build_ball_list(self, k, xk, reach, pos, cell_size):
        """Ball k's list: the elements within `reach` of its centre, cell by cell, each cell's in
        index order."""
        lo = ti.cast(ti.floor((xk - reach) / cell_size), ti.i32)
        hi = ti.cast(ti.floor((xk + reach) / cell_size), ti.i32)
        count = 0
        cap = self.ball_capacity
        for cx in range(lo[0], hi[0] + 1):
            for cy in range(lo[1], hi[1] + 1):
                for cz in range(lo[2], hi[2] + 1):
                    cc = ti.Vector([cx, cy, cz])
                    h = hash_cell(cc, self.n_buckets)
                    first = count
                    for slot in range(ti.min(self.bucket_count[h], BUCKET_CAPACITY)):
                        j = self.bucket_elem[h, slot]
                        d = ti.cast(pos[j] - xk, float)
                        if same_cell(self.elem_cell[j], cc) and d.dot(d) < reach * reach:
                            self.ball_list[k, ti.min(count, cap)] = j
                            count += 1
                    _sort_row(self.ball_list, k, first, ti.min(count, cap))
        if count > cap:
            ti.atomic_max(self.overflow[BALL_LIST_OVERFLOW], count - cap)
            count = cap
        self.ball_count[k] = count
        self.ball_pos_at_build[k] = xk


@ti.func
def ball_in_play(ball_active: ti.template(), launch_time: ti.template(), k):
    """Ball slot k is flying, or due to launch (an empty slot's launch time is inf)."""
    return ball_active[k] != 0 or launch_time[k] < ti.math.inf


@ti.func
def _sort_row(rows: ti.template(), row, lo, hi):
    """Insertion sort of rows[row, lo:hi] (short: a list is ~10-20 long, a cell's part of a ball's
    list at most a bucket)."""
    for a in range(lo + 1, hi):
        key = rows[row, a]
        c = a - 1
        while c >= lo and rows[row, c] > key:
            rows[row, c + 1] = rows[row, c]
            c -= 1
        rows[row, c + 1] = key
