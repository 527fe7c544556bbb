"""Small quaternion helpers (MuJoCo's w, x, y, z convention), NumPy only."""

from __future__ import annotations

import numpy as np


def quat_mul(a, b) -> np.ndarray:
    """Hamilton product a * b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conj(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_rotate(q, v) -> np.ndarray:
    """Rotate vector v by unit quaternion q."""
    qv = np.concatenate([[0.0], v])
    return quat_mul(quat_mul(q, qv), quat_conj(q))[1:]


def axis_angle_to_quat(rotvec) -> np.ndarray:
    rotvec = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rotvec)
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = rotvec / angle
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def quat_to_axis_angle(q) -> np.ndarray:
    """Rotation vector of q, with the angle in [0, pi]."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    s = np.linalg.norm(q[1:])
    if s < 1e-12:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(s, q[0])
    return q[1:] / s * angle


def rotation_error(q_current, q_target) -> np.ndarray:
    """World-frame rotation vector taking q_current to q_target."""
    return quat_to_axis_angle(quat_mul(q_target, quat_conj(q_current)))


def euler_to_quat(rx: float, ry: float, rz: float) -> np.ndarray:
    """Extrinsic x-y-z rotations (applied x first), as a quaternion."""
    qx = axis_angle_to_quat([rx, 0, 0])
    qy = axis_angle_to_quat([0, ry, 0])
    qz = axis_angle_to_quat([0, 0, rz])
    return quat_mul(qz, quat_mul(qy, qx))


def yaw_of(q) -> float:
    """Yaw of a (nearly upright) body: heading of its x axis in the table plane (rad)."""
    x = quat_rotate(q, [1.0, 0.0, 0.0])
    return float(np.arctan2(x[1], x[0]))


def twist_about(q, axis) -> tuple[np.ndarray, float]:
    """Swing-twist split of the rotation `q` about a unit `axis`: the twist (the part of `q` that
    turns about `axis`) and the swing's angle (rad, what is left: how far `axis` itself is moved)."""
    q = np.asarray(q, dtype=float)
    axis = np.asarray(axis, dtype=float)
    proj = np.dot(q[1:], axis) * axis
    twist = np.array([q[0], *proj])
    n = np.linalg.norm(twist)
    twist = np.array([1.0, 0.0, 0.0, 0.0]) if n < 1e-12 else twist / n
    swing = quat_mul(q, quat_conj(twist))
    return twist, float(2.0 * np.arccos(np.clip(abs(swing[0]), 0.0, 1.0)))
