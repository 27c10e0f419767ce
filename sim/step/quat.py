"""Quaternion helpers for Taichi kernels, (w, x, y, z) order, unit quaternions for rotations."""
import taichi as ti


@ti.func
def quat_mul(a, b):
    return ti.Vector([
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ])


@ti.func
def quat_conj(q):
    return ti.Vector([q[0], -q[1], -q[2], -q[3]])


@ti.func
def quat_rotate(q, v):
    """Rotate vector v by unit quaternion q (body frame -> world frame)."""
    u = ti.Vector([q[1], q[2], q[3]])
    t = 2.0 * u.cross(v)
    return v + q[0] * t + u.cross(t)


@ti.func
def quat_rotate_inv(q, v):
    """Rotate v by the inverse of q (world frame -> body frame)."""
    u = ti.Vector([-q[1], -q[2], -q[3]])
    t = 2.0 * u.cross(v)
    return v + q[0] * t + u.cross(t)


@ti.func
def quat_from_rotvec(w):
    """exp map: the rotation by angle |w| about w / |w|."""
    angle = w.norm()
    q = ti.Vector([1.0, 0.0, 0.0, 0.0])
    if angle > 1e-12:
        s = ti.sin(0.5 * angle) / angle
        q = ti.Vector([ti.cos(0.5 * angle), w[0] * s, w[1] * s, w[2] * s])
    else:  # second-order series keeps tiny rotations exact without dividing by ~0
        q = ti.Vector([1.0 - angle * angle / 8.0, 0.5 * w[0], 0.5 * w[1], 0.5 * w[2]])
    return q


@ti.func
def twist_angle(q, axis):
    """Signed angle of the twist part of rotation q about the unit axis (swing-twist decomposition)."""
    v = ti.Vector([q[1], q[2], q[3]])
    w = q[0]
    s = v.dot(axis)
    if w < 0.0:  # q and -q are the same rotation; pick the one with angle in [-pi, pi]
        w, s = -w, -s
    return 2.0 * ti.atan2(s, w)


@ti.func
def angle_between(a, b):
    """Angle between two vectors, accurate for small angles (atan2 rather than acos)."""
    return ti.atan2(a.cross(b).norm(), a.dot(b))
