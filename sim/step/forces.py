"""Force models as Taichi functions: sphere contact (paper eq. 4-6), floor contact, gap spring (eq. 7).

Each returns the force and torque on the *first* body of the pair; the solver gathers them per
element, so a pair's force is evaluated from both sides (same formula, opposite sign).
"""
import math

import taichi as ti

from sim.step.quat import angle_between, quat_conj, quat_mul, quat_rotate, sin_f32, twist_angle


@ti.func
def hash_cell(c, n_buckets):
    """Spatial hash of an integer cell (Teschner et al. 2003) into a power-of-two table."""
    h = (c[0] * 73856093) ^ (c[1] * 19349663) ^ (c[2] * 83492791)
    return h & (n_buckets - 1)


@ti.func
def same_cell(a, b):
    return a[0] == b[0] and a[1] == b[1] and a[2] == b[2]


@ti.func
def coulomb_cap(ft, fn, mu):
    """Limit a tangential force to mu x |normal force| (Coulomb friction), keeping its direction."""
    out = ft
    cap = mu * ti.abs(fn)
    ft_norm = ft.norm()
    if ft_norm > cap:
        out = ft * (cap / ft_norm)
    return out


@ti.func
def contact_energy(d, ri, rj, k_n):
    """Spring energy 0.5 k delta^2 of the normal contact spring of two spheres with centres d =
    xj - xi apart (0 apart), J."""
    overlap = ti.max(0.0, ri + rj - d.norm())
    return 0.5 * k_n * overlap * overlap


@ti.func
def sphere_contact(d, vi, wi, ri, vj, wj, rj, k_n, eta_n, eta_t, mu):
    """Force and torque on sphere i from sphere j, its centre d = xj - xi away, when they overlap.

    The callers take d from the positions (f64 on the CPU) and round only it: a difference of
    two rounded f32 positions would carry their rounding (2.4e-7 m at 2 m from the origin).

    Normal: linear spring on the overlap and dashpot on the normal relative velocity (eq. 5).
    Tangential: dashpot on the sliding velocity of the contact points (eq. 6), capped at mu x the
    normal force so fast sliding cannot produce more than Coulomb friction.
    """
    force = ti.Vector([0.0, 0.0, 0.0])
    torque = ti.Vector([0.0, 0.0, 0.0])
    d2 = d.dot(d)
    reach = ri + rj
    if d2 < reach * reach and d2 > 1e-24:  # the square root only for pairs that touch
        dist = ti.sqrt(d2)
        overlap = reach - dist
        n = d / dist
        # both lever arms end at the same point, mid-overlap, so contact torques conserve angular momentum
        arm_i = (ri - 0.5 * overlap) * n
        arm_j = -(rj - 0.5 * overlap) * n
        rel = (vj + wj.cross(arm_j)) - (vi + wi.cross(arm_i))  # velocity of j's contact point relative to i's
        vn = rel.dot(n)
        fn = -k_n * overlap + eta_n * vn  # along n: negative pushes i away from j
        vt = rel - vn * n
        ft = coulomb_cap(eta_t * vt, fn, mu)
        force = fn * n + ft
        torque = arm_i.cross(ft)
    return force, torque


@ti.func
def floor_contact(height, v, w, r, k_n, eta_n, eta_t, mu):
    """Force and torque on a sphere whose centre is `height` above the floor plane, pressed into it."""
    force = ti.Vector([0.0, 0.0, 0.0])
    torque = ti.Vector([0.0, 0.0, 0.0])
    overlap = r - height
    if overlap > 0.0:
        n = ti.Vector([0.0, 1.0, 0.0])
        arm = -r * n
        vc = v + w.cross(arm)
        vn = vc.dot(n)
        fn = k_n * overlap - eta_n * vn
        vt = vc - vn * n
        ft = coulomb_cap(-eta_t * vt, fn, mu)
        force = fn * n + ft
        torque = arm.cross(ft)
    return force, torque


@ti.func
def bond_state(d, qa, va, wa, attach_a, qb, vb, wb, attach_b, rest_length):
    """Geometry of a gap spring between elements a and b, whose centres are d = xb - xa apart.

    The spring joins two attachment points fixed in the elements' body frames, both at the bond
    midpoint at rest; their gap is the paper's displacement from the initial relative position
    measured in the elements' own frames (eq. 7), so the spring restores length and direction, and
    a rigid motion of the pair costs nothing. Returns: axial strain, signed twist angle about the
    rest axis of a, the world lever arms of both attachment points, the gap b - a between them and
    its rate, the centre line d = xb - xa and its unit vector (the twist torque's axis).
    """
    lever_a = quat_rotate(qa, attach_a)
    lever_b = quat_rotate(qb, attach_b)
    gap = d + (lever_b - lever_a)
    gap_vel = (vb + wb.cross(lever_b)) - (va + wa.cross(lever_a))
    inv_rest = 1.0 / rest_length
    dist = d.norm()
    strain = (dist - rest_length) * inv_rest
    q_rel = quat_mul(quat_conj(qa), qb)  # b's orientation seen in a's body frame
    twist = twist_angle(q_rel, attach_a * (2.0 * inv_rest))  # |attach_a| is half the rest length
    return strain, twist, lever_a, lever_b, gap, gap_vel, d, d / dist


@ti.func
def spring_arms(lever_a, lever_b, gap):
    """The spring's lever arms: its forces act halfway between the attachment points, which gives
    the same torques for the spring (force parallel to the gap), and the damping force no longer
    creates angular momentum."""
    return lever_a + 0.5 * gap, lever_b - 0.5 * gap


# the bend bound's slack: far above f32 rounding of the angles it adds (~1e-7 rad), far below a
# breaking angle (bond_break_bend_rad 0.06 x p)
BEND_BOUND_SLACK_RAD = 1e-5


# the cosine form's f32 rounding (its dot products, |lever|^2 = |attach|^2 up to the rotation's
# rounding, the bound's own), as a relative margin of ~80 ulp: the bound stays on the safe side
BEND_COS_ROUNDING = 1e-5


@ti.func
def bend_clear_bound(limit, tilt, attach2):
    """The threshold for bend_clear of one bond end at bend limit `limit` (rad): tilt is the
    reference's fixed angle from the attachment point, attach2 = |attach|^2 (= |lever|^2). inf where
    nothing can be cleared (the limit at or below the tilt, or at pi/2 and above): the exact test
    decides. It depends only on the bond's strength and references, so the serial loop makes it
    once per call (Scratch.bond_bend_bound) rather than once per step."""
    clear_angle = limit - tilt - BEND_BOUND_SLACK_RAD
    out = ti.math.inf
    if clear_angle > 0.0 and clear_angle < 0.5 * math.pi:  # the sine is monotonic below pi / 2
        # sin x >= x - x^3 / 6 for x >= 0 (and > 0 below pi / 2), so 1 - s^2 >= cos^2(clear angle):
        # a threshold as safe, and three operations rather than a series
        s = clear_angle * (1.0 - clear_angle * clear_angle * (1.0 / 6.0))
        out = (1.0 - s * s) * attach2 * (1.0 + BEND_COS_ROUNDING)
    return out


@ti.func
def bend_clear(d, dd, lever, bound):
    """Whether a bond end certainly bends by less than its limit, without rotating d into the
    element's frame (two of the bond loop's four rotations, for the few bonds near breaking only).
    dd = |d|^2; bound = bend_clear_bound(limit, tilt, |attach|^2).

    The end's bend angle is angle(d, R ref) with R its orientation and ref its reference direction;
    its lever arm is R attach, and angle(attach, ref) = tilt (fixed when the reference is taken). On
    the sphere angle(d, R ref) <= angle(d, R attach) + tilt, so angle(d, lever) < limit - tilt means
    no bend break: the same answer as bend_exceeds wherever this says clear. As a cosine,
    (d . lever)^2 > cos^2 |d|^2 |lever|^2 with d . lever > 0: one dot product per step (the sine
    form it replaced took a cross product, three dot products and the sine's series)."""
    dl = d.dot(lever)
    return dl > 0.0 and dl * dl > bound * dd


@ti.func
def bend_exceeds(dir_a, ref_a, dir_b, ref_b, limit):
    """Whether the angle between the bond's reference and current directions, at either end (each
    in that end's body frame), exceeds `limit` (rad). Compares |u x v|^2 with sin^2(limit) |u|^2 |v|^2
    rather than taking two atan2: accurate for small angles (no 1 - cos) and one sine per bond."""
    out = False
    if limit >= 0.5 * math.pi:
        out = ti.max(angle_between(ref_a, dir_a), angle_between(ref_b, dir_b)) > limit
    else:
        s2 = sin_f32(limit) ** 2
        ca, cb = ref_a.cross(dir_a), ref_b.cross(dir_b)
        out = (ref_a.dot(dir_a) <= 0.0 or ca.dot(ca) > s2 * ref_a.dot(ref_a) * dir_a.dot(dir_a)
               or ref_b.dot(dir_b) <= 0.0 or cb.dot(cb) > s2 * ref_b.dot(ref_b) * dir_b.dot(dir_b))
    return out
