"""The bond loop eight bonds at a time: its common path in 8-wide f32 vectors, for the CPU frame
loop (where it has one thread: sim.step.solver.bond_lanes_wanted).

A bond's common path (both ends' levers, the gap and its rate, the stretch, the twist, the force)
is ~440 scalar instructions (docs/performance.md). Taichi's CPU code vectorises nothing across
loop indices, but its vectors of 8 become 8-wide machine vectors (AVX) once they are loaded from
and stored to 8 contiguous floats. So the bond loop's chunk is done in three passes over a small
per-thread buffer (a chunk's worth, in the first-level cache):

  1. gather (scalar): each lane's two element states into `lane_in`, quantity by quantity, 8
     lanes side by side (the bonds' constants are packed in `lane_const` once per call);
  2. compute (8 lanes at once): the geometry, the force and torques, and whether the bond may
     break or has a sleeping end (the cheap tests of `sim.step.forces`: the stretch, the bend's
     bound, the twist) into `lane_out`;
  3. scatter (scalar): each lane's loads into its ends' slots; a lane that may break or has a
     sleeper goes through the scalar breaking code of the solver with the lane's geometry.

The answer is the scalar loop's (the same formulas); the compiler may contract other products into
fused multiply-adds, so it is not the same bit for bit.
"""
import math

import taichi as ti

from sim.step.quat import ATAN_SHORT_SERIES_BELOW

LANES = 8

# lane_in quantities (each the 8 lanes side by side), gathered every step
IN_D = 0              # 3: x_b - x_a
IN_QA, IN_QB = 3, 7   # 4 each: orientations
IN_VA, IN_WA = 11, 14  # 3 each: a's velocity and spin
IN_VB, IN_WB = 17, 20
IN_CHECK = 23         # 0: no breaking test; 1: the tests; 2: the tests and a sleeping end
N_IN = 24

# lane_const quantities, by bond loop index: the bonds' constants, packed once per call of the
# frame loop (the host changes strengths and references only between calls)
C_ATTACH_A, C_ATTACH_B = 0, 3  # 3 each: attachment points in the body frames
C_REST, C_REF_STRAIN, C_REF_TWIST = 6, 7, 8
C_BEND_BOUND = 9               # 2: the bend bounds of the two ends (sim.step.forces.bend_clear_bound)
C_STRENGTH = 11                # p
N_CONST = 12

# lane_out quantities
OUT_FA, OUT_TA, OUT_TB = 0, 3, 6  # 3 each: force on a, torques on a and b
OUT_STRAIN, OUT_TWIST = 9, 10
OUT_LEVER_A, OUT_LEVER_B = 11, 14  # 3 each
OUT_GAP2 = 17                      # |gap|^2 (the energy released if the bond breaks)
OUT_SCALAR = 18                    # 1: the scalar breaking code decides this lane
N_OUT = 19


# A buffer is one field per quantity, an entry of 8 floats per group of 8 lanes: a group's
# quantity is then always one aligned load or store, and a lane's entry is its quantity's field, its
# group's entry and the lane. (With the lanes' quantities in one field, or the lanes as plain
# indices, the compiler computed each entry's address apart and could not prove 8 of them
# contiguous: it gathered them one by one.)
def buffer(n_quantities: int, n_groups: int) -> list:
    return [ti.Vector.field(LANES, float, n_groups) for _ in range(n_quantities)]


@ti.func
def load(buf: ti.template(), grp, q: ti.template()):
    return buf[q][grp]


@ti.func
def load3(buf: ti.template(), grp, q: ti.template()):
    return buf[q][grp], buf[q + 1][grp], buf[q + 2][grp]


@ti.func
def load4(buf: ti.template(), grp, q: ti.template()):
    return buf[q][grp], buf[q + 1][grp], buf[q + 2][grp], buf[q + 3][grp]


@ti.func
def store(buf: ti.template(), grp, q: ti.template(), v):
    buf[q][grp] = v


@ti.func
def store3(buf: ti.template(), grp, q: ti.template(), x, y, z):
    buf[q][grp] = x
    buf[q + 1][grp] = y
    buf[q + 2][grp] = z


@ti.func
def cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@ti.func
def dot(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@ti.func
def rotate(qw, qx, qy, qz, vx, vy, vz):
    """sim.step.quat.quat_rotate, lane by lane."""
    tx, ty, tz = cross(qx, qy, qz, vx, vy, vz)
    tx, ty, tz = 2.0 * tx, 2.0 * ty, 2.0 * tz
    ux, uy, uz = cross(qx, qy, qz, tx, ty, tz)
    return vx + qw * tx + ux, vy + qw * ty + uy, vz + qw * tz + uz


@ti.func
def atan(x):
    """sim.step.quat.atan_f32, lane by lane: the short series, the polynomial only if a lane needs it."""
    t = ti.abs(x)
    z = t * t
    y = t + t * z * (0.2 * z - 1.0 / 3.0)
    far = t >= ATAN_SHORT_SERIES_BELOW
    if far.any():
        high, mid = t > 2.414213562373095, t > 0.4142135623730950
        base = ti.select(high, 0.5 * math.pi, ti.select(mid, 0.25 * math.pi, 0.0))
        r = ti.select(high, -1.0 / ti.max(t, 1e-30), ti.select(mid, (t - 1.0) / (t + 1.0), t))
        zr = r * r
        poly = base + (((8.05374449538e-2 * zr - 1.38776856032e-1) * zr + 1.99777106478e-1) * zr
                       - 3.33329491539e-1) * zr * r + r
        y = ti.select(far, poly, y)
    return ti.math.sign(x) * y


@ti.func
def twist_angle(qa0, qa1, qa2, qa3, b0, b1, b2, b3, ax, ay, az):
    """sim.step.quat.twist_angle of conj(qa) qb about (ax, ay, az), lane by lane."""
    a0, a1, a2, a3 = qa0, -qa1, -qa2, -qa3
    w = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    v1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    v2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    v3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    s = v1 * ax + v2 * ay + v3 * az
    flip = w < 0.0
    w, s = ti.select(flip, -w, w), ti.select(flip, -s, s)
    tiny = w <= 1e-30
    half = atan(s / ti.select(tiny, 1.0, w))
    return ti.select(tiny, ti.math.sign(s) * math.pi, 2.0 * half)


@ti.func
def bend_clear(dx, dy, dz, dd, lx, ly, lz, bound):
    """sim.step.forces.bend_clear, lane by lane."""
    dl = dot(dx, dy, dz, lx, ly, lz)
    return (dl > 0.0) & (dl * dl > bound * dd)


@ti.func
def compute(inp: ti.template(), const: ti.template(), out: ti.template(), grp, grp_k, k_b, k_t, eta_b, eps_break, twist_break):
    """Pass 2 for lane group grp of the buffers, group grp_k of the constants (see the module docstring)."""
    dx, dy, dz = load3(inp, grp, IN_D)
    qa0, qa1, qa2, qa3 = load4(inp, grp, IN_QA)
    qb0, qb1, qb2, qb3 = load4(inp, grp, IN_QB)
    aax, aay, aaz = load3(const, grp_k, C_ATTACH_A)
    abx, aby, abz = load3(const, grp_k, C_ATTACH_B)
    lax, lay, laz = rotate(qa0, qa1, qa2, qa3, aax, aay, aaz)
    lbx, lby, lbz = rotate(qb0, qb1, qb2, qb3, abx, aby, abz)
    gx, gy, gz = dx + (lbx - lax), dy + (lby - lay), dz + (lbz - laz)
    vax, vay, vaz = load3(inp, grp, IN_VA)
    wax, way, waz = load3(inp, grp, IN_WA)
    vbx, vby, vbz = load3(inp, grp, IN_VB)
    wbx, wby, wbz = load3(inp, grp, IN_WB)
    cbx, cby, cbz = cross(wbx, wby, wbz, lbx, lby, lbz)
    cax, cay, caz = cross(wax, way, waz, lax, lay, laz)
    gvx, gvy, gvz = (vbx + cbx) - (vax + cax), (vby + cby) - (vay + cay), (vbz + cbz) - (vaz + caz)
    rest = load(const, grp_k, C_REST)
    inv_rest = 1.0 / rest
    dd = dot(dx, dy, dz, dx, dy, dz)
    dist = ti.sqrt(dd)
    strain = (dist - rest) * inv_rest
    twist_scale = 2.0 * inv_rest  # |attach_a| is half the rest length
    twist = twist_angle(qa0, qa1, qa2, qa3, qb0, qb1, qb2, qb3, aax * twist_scale, aay * twist_scale, aaz * twist_scale)
    # whether the scalar code decides the lane: it may break, or has a sleeping end
    check = load(inp, grp, IN_CHECK)
    p = load(const, grp_k, C_STRENGTH)
    clear = ((ti.abs(strain - load(const, grp_k, C_REF_STRAIN)) <= eps_break * p)
             & (ti.abs(twist - load(const, grp_k, C_REF_TWIST)) <= twist_break * p)
             & bend_clear(dx, dy, dz, dd, lax, lay, laz, load(const, grp_k, C_BEND_BOUND))
             & bend_clear(-dx, -dy, -dz, dd, lbx, lby, lbz, load(const, grp_k, C_BEND_BOUND + 1)))
    scalar = (check > 1.5) | ((check > 0.5) & (clear == 0))
    # the force and torques (sim.step.solver._bond_force)
    fx, fy, fz = k_b * gx + eta_b * gvx, k_b * gy + eta_b * gvy, k_b * gz + eta_b * gvz
    inv_dist = 1.0 / dist
    tw = k_t * twist
    twx, twy, twz = tw * (dx * inv_dist), tw * (dy * inv_dist), tw * (dz * inv_dist)
    rax, ray, raz = lax + 0.5 * gx, lay + 0.5 * gy, laz + 0.5 * gz
    rbx, rby, rbz = lbx - 0.5 * gx, lby - 0.5 * gy, lbz - 0.5 * gz
    tax, tay, taz = cross(rax, ray, raz, fx, fy, fz)
    tbx, tby, tbz = cross(rbx, rby, rbz, -fx, -fy, -fz)
    store3(out, grp, OUT_FA, fx, fy, fz)
    store3(out, grp, OUT_TA, tax + twx, tay + twy, taz + twz)
    store3(out, grp, OUT_TB, tbx - twx, tby - twy, tbz - twz)
    store(out, grp, OUT_STRAIN, strain)
    store(out, grp, OUT_TWIST, twist)
    store3(out, grp, OUT_LEVER_A, lax, lay, laz)
    store3(out, grp, OUT_LEVER_B, lbx, lby, lbz)
    store(out, grp, OUT_GAP2, dot(gx, gy, gz, gx, gy, gz))
    store(out, grp, OUT_SCALAR, ti.select(scalar, 1.0, 0.0))
