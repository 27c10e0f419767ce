"""Energy bookkeeping on the host, in float64, independent of the Taichi kernels.

Used for summaries and for the conservation tests: with every damping term off, kinetic +
gravitational + spring energies must stay constant up to the integrator's error.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from sim.build.model import sphere_inertia


def _cross(a, b):
    """a x b over the last axis, written out: the same bits as np.cross, in about half its time on
    millions of rows (its axis handling copies)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def quat_rotate_np(q, v):
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4), (w, x, y, z)."""
    u = q[..., 1:]
    t = 2.0 * _cross(u, v)
    return v + q[..., :1] * t + _cross(u, t)


def quat_conj_np(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_mul_np(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def bond_angles_np(pos, quat, pairs, attach):
    """(bend, twist) angles of bonds, the same definitions as the kernel, in float64."""
    a, b = pairs[:, 0], pairs[:, 1]
    d = pos[b] - pos[a]
    da = quat_rotate_np(quat_conj_np(quat[a]), d)
    db = quat_rotate_np(quat_conj_np(quat[b]), -d)

    def angle(u, v):
        return np.arctan2(np.linalg.norm(_cross(u, v), axis=-1), np.sum(u * v, axis=-1))

    bend = np.maximum(angle(attach[:, 0], da), angle(attach[:, 1], db))
    return bend, bond_twist_np(quat, pairs, attach)


def bond_twist_np(quat, pairs, attach):
    """Signed twist angles of bonds about their rest axes (the kernel's definition), in float64."""
    q_rel = quat_mul_np(quat_conj_np(quat[pairs[:, 0]]), quat[pairs[:, 1]])
    axis = attach[:, 0] / np.linalg.norm(attach[:, 0], axis=1, keepdims=True)
    w, s = q_rel[:, 0], np.sum(q_rel[:, 1:] * axis, axis=1)
    flip = w < 0
    w, s = np.where(flip, -w, w), np.where(flip, -s, s)
    return 2.0 * np.arctan2(s, w)


def energies(model, snap: dict) -> dict:
    sc, mat = model.scene, model.scene.material
    pos = snap["elem_pos"].astype(np.float64)
    vel = snap["elem_vel"].astype(np.float64)
    omega = snap["elem_omega"].astype(np.float64)
    quat = snap["elem_quat"].astype(np.float64)
    g = np.asarray(sc.sim.gravity_m_s2, dtype=np.float64)
    m, inertia, r = model.elem_mass, model.elem_inertia, model.elem_radius
    kinetic = 0.5 * np.sum(m * np.sum(vel ** 2, 1)) + 0.5 * np.sum(inertia * np.sum(omega ** 2, 1))
    gravity = -np.sum(m * (pos @ g))
    active = snap["ball_active"]
    bpos, brad = snap["ball_pos"][active].astype(np.float64), snap["ball_radius"][active].astype(np.float64)
    if active.any():
        bm = snap["ball_mass"][active]
        bv, bw = snap["ball_vel"][active], snap["ball_omega"][active]
        kinetic += 0.5 * np.sum(bm * np.sum(bv ** 2, 1)) + 0.5 * np.sum(sphere_inertia(bm, brad) * np.sum(bw ** 2, 1))
        gravity += -np.sum(bm * (bpos @ g))
    bond = 0.0
    intact = snap["bond_intact"]
    if intact.any():
        pairs, att = model.bond_pairs[intact], model.bond_attach[intact]
        gap = (pos[pairs[:, 1]] + quat_rotate_np(quat[pairs[:, 1]], att[:, 1])) - \
              (pos[pairs[:, 0]] + quat_rotate_np(quat[pairs[:, 0]], att[:, 0]))
        twist = bond_twist_np(quat, pairs, att)
        bond = 0.5 * mat.bond_stiffness_n_m * np.sum(gap ** 2) + 0.5 * mat.bond_twist_stiffness_n_m_rad * np.sum(twist ** 2)
    anchored = snap["elem_anchored"]
    bond += 0.5 * mat.bond_stiffness_n_m * np.sum((pos[anchored] - model.elem_pos0[anchored]) ** 2)
    contact = 0.0
    if len(pos) > 1:
        pairs = cKDTree(pos).query_pairs(2 * r, output_type="ndarray")
        if len(pairs):
            overlap = 2 * r - np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
            contact += 0.5 * mat.contact_stiffness_n_m * np.sum(np.clip(overlap, 0, None) ** 2)
    spheres = np.concatenate([pos, bpos]), np.concatenate([np.full(len(pos), r), brad])
    for k in range(len(bpos)):
        overlap = brad[k] + spheres[1] - np.linalg.norm(spheres[0] - bpos[k], axis=1)
        overlap[len(pos) + k] = 0.0  # not with itself; ball-ball pairs are counted twice, so halve them
        overlap[len(pos):] *= np.sqrt(0.5)
        contact += 0.5 * mat.contact_stiffness_n_m * np.sum(np.clip(overlap, 0, None) ** 2)
    if sc.floor.enabled:
        overlap = spheres[1] - (spheres[0][:, 1] - sc.floor.height_m)
        contact += 0.5 * sc.floor.stiffness_n_m * np.sum(np.clip(overlap, 0, None) ** 2)
    total = kinetic + gravity + bond + contact
    return {"kinetic_j": float(kinetic), "gravity_j": float(gravity), "bond_j": float(bond),
            "contact_j": float(contact), "total_j": float(total)}
