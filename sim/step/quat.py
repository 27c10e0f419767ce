"""Quaternion helpers for Taichi kernels, (w, x, y, z) order, unit quaternions for rotations."""
import math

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


def is_f64() -> bool:
    """Whether the kernels compile in f64 (a compile-time fact: use inside ti.static)."""
    return ti.lang.impl.get_runtime().default_fp == ti.f64


UNIT_NEWTON_WITHIN = 1e-4  # |q|^2 this close to 1: one Newton step leaves (3/8) 1e-8, under f32 rounding


@ti.func
def renormalized(q):
    """q / |q| for a quaternion that is unit but for rounding (the product of two unit ones): in f32
    one Newton step for 1 / sqrt(|q|^2) from 1, q (3 - |q|^2) / 2, which leaves an error of
    (3/8) (|q|^2 - 1)^2, under f32 rounding here, instead of a square root and a division on the
    drift's longest chain; anything further from unit, and f64, the exact normalisation."""
    n2 = q.dot(q)
    near_unit = False
    if ti.static(not is_f64()):
        near_unit = ti.abs(n2 - 1.0) < UNIT_NEWTON_WITHIN
    out = q
    if near_unit:
        out = q * (1.5 - 0.5 * n2)
    else:
        out = q.normalized()
    return out


@ti.func
def quat_from_rotvec(w):
    """exp map: the rotation by angle |w| about w / |w|.

    A step turns an element by far less than 0.3 rad: there the half-angle sine and cosine are
    their Taylor series to f32 rounding (the next terms are below 1e-9), without a libm call (the
    sine and cosine were a third of the time of the step's first loop); f64 keeps libm."""
    a2 = w.dot(w)
    series = False
    if ti.static(not is_f64()):
        series = a2 < 0.09
    q = ti.Vector([1.0, 0.0, 0.0, 0.0])
    if series:
        c = 1.0 - a2 * (1.0 / 8.0 - a2 * (1.0 / 384.0 - a2 / 46080.0))           # cos(a / 2)
        s = 0.5 - a2 * (1.0 / 48.0 - a2 * (1.0 / 3840.0 - a2 / 645120.0))        # sin(a / 2) / a
        q = ti.Vector([c, w[0] * s, w[1] * s, w[2] * s])
    elif a2 > 1e-24:
        angle = ti.sqrt(a2)
        s = ti.sin(0.5 * angle) / angle
        q = ti.Vector([ti.cos(0.5 * angle), w[0] * s, w[1] * s, w[2] * s])
    else:  # second-order series keeps tiny rotations exact without dividing by ~0
        q = ti.Vector([1.0 - a2 / 8.0, 0.5 * w[0], 0.5 * w[1], 0.5 * w[2]])
    return q


@ti.func
def sin_f32(x):
    """sin(x) for |x| <= pi / 2 to f32 rounding (odd Taylor series to x^13), no libm call; f64
    keeps libm."""
    out = 0.0
    if ti.static(is_f64()):
        out = ti.sin(x)
    else:
        z = x * x
        out = x * (1.0 - z / 6.0 * (1.0 - z / 20.0 * (1.0 - z / 42.0 * (1.0 - z / 72.0 * (1.0 - z / 110.0 * (1.0 - z / 156.0))))))
    return out


ATAN_SHORT_SERIES_BELOW = 0.0625  # t^6 / 7 = 8.5e-9 relative here, under f32's 6e-8 half ulp


@ti.func
def atan_f32(x):
    """arctan to f32 rounding without a libm call (Cephes atanf: two range reductions and a
    degree-9 odd polynomial): libm's atan2f was ~12 % of a fracture run's step time."""
    t = ti.abs(x)
    y = 0.0
    if t < ATAN_SHORT_SERIES_BELOW:
        # a bond's half twist is nearly always here: the series to t^5 (the next term, t^7 / 7, is
        # under half an f32 ulp of t), two multiply-adds deep instead of the polynomial's four: the
        # twist is on the bond loop's longest chain of dependent operations
        z = t * t
        y = t + t * z * (0.2 * z - 1.0 / 3.0)
    else:
        base = 0.0
        if t > 2.414213562373095:  # tan(3 pi / 8)
            base, t = 0.5 * math.pi, -1.0 / t
        elif t > 0.4142135623730950:  # tan(pi / 8)
            base, t = 0.25 * math.pi, (t - 1.0) / (t + 1.0)
        z = t * t
        y = base + (((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1) * z * t + t
    return ti.math.sign(x) * y


@ti.func
def twist_angle(q, axis):
    """Signed angle of the twist part of rotation q about the unit axis (swing-twist decomposition)."""
    v = ti.Vector([q[1], q[2], q[3]])
    w = q[0]
    s = v.dot(axis)
    if w < 0.0:  # q and -q are the same rotation; pick the one with angle in [-pi, pi]
        w, s = -w, -s
    out = 0.0
    if ti.static(is_f64()):
        out = 2.0 * ti.atan2(s, w)  # f64 references keep libm's accuracy
    elif w > 1e-30:  # w >= 0: the half angle is in [-pi/2, pi/2]
        out = 2.0 * atan_f32(s / w)
    else:
        out = ti.math.sign(s) * math.pi
    return out


@ti.func
def angle_between(a, b):
    """Angle between two vectors, accurate for small angles (atan2 rather than acos)."""
    return ti.atan2(a.cross(b).norm(), a.dot(b))
