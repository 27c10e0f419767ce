"""Force models as Taichi functions: sphere contact (paper eq. 4-6), floor contact, gap spring (eq. 7).

Each returns the force and torque on the *first* body of the pair; the solver gathers them per
element, so a pair's force is evaluated from both sides (same formula, opposite sign).
"""
import math

import taichi as ti

from sim.step.quat import angle_between, quat_conj, quat_mul, quat_rotate, quat_rotate_inv, sin_f32, twist_angle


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
def contact_energy(xi, ri, xj, rj, k_n):
    """Spring energy 0.5 k delta^2 of the normal contact spring of two spheres (0 apart), J."""
    overlap = ti.max(0.0, ri + rj - (xj - xi).norm())
    return 0.5 * k_n * overlap * overlap


@ti.func
def sphere_contact(xi, vi, wi, ri, xj, vj, wj, rj, k_n, eta_n, eta_t, mu):
    """Force and torque on sphere i from sphere j when they overlap.

    Normal: linear spring on the overlap and dashpot on the normal relative velocity (eq. 5).
    Tangential: dashpot on the sliding velocity of the contact points (eq. 6), capped at mu x the
    normal force so fast sliding cannot produce more than Coulomb friction.
    """
    force = ti.Vector([0.0, 0.0, 0.0])
    torque = ti.Vector([0.0, 0.0, 0.0])
    d = xj - xi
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
def floor_contact(x, v, w, r, floor_y, k_n, eta_n, eta_t, mu):
    """Force and torque on a sphere pressed into the floor plane y = floor_y."""
    force = ti.Vector([0.0, 0.0, 0.0])
    torque = ti.Vector([0.0, 0.0, 0.0])
    overlap = r - (x[1] - floor_y)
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
def bond_state(xa, qa, va, wa, attach_a, xb, qb, vb, wb, attach_b, rest_length):
    """Geometry of a gap spring between elements a and b.

    The spring joins two attachment points fixed in the elements' body frames, both at the bond
    midpoint at rest; their gap is the paper's displacement from the initial relative position
    measured in the elements' own frames (eq. 7), so the spring restores length and direction, and
    a rigid motion of the pair costs nothing. Returns: axial strain, the bond direction in a's and
    in b's body frame (a -> b and b -> a), signed twist angle about the rest axis of a, world lever
    arms of both ends, the gap b - a between the attachment points and its rate, and the unit
    vector a -> b (the twist torque's axis).
    """
    ra = quat_rotate(qa, attach_a)
    rb = quat_rotate(qb, attach_b)
    gap = (xb + rb) - (xa + ra)
    gap_vel = (vb + wb.cross(rb)) - (va + wa.cross(ra))
    # forces act at the point halfway between the attachment points: the same torques for the
    # spring (force parallel to the gap), and the damping force no longer creates angular momentum
    ra += 0.5 * gap
    rb -= 0.5 * gap
    d = xb - xa
    inv_rest = 1.0 / rest_length
    dist = d.norm()
    strain = (dist - rest_length) * inv_rest
    q_rel = quat_mul(quat_conj(qa), qb)  # b's orientation seen in a's body frame
    twist = twist_angle(q_rel, attach_a * (2.0 * inv_rest))  # |attach_a| is half the rest length
    return strain, quat_rotate_inv(qa, d), quat_rotate_inv(qb, -d), twist, ra, rb, gap, gap_vel, d / dist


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
