"""Rotation maths shared by the control law, robots and tasks (NumPy, no dependencies).

Conventions: quaternions are unit ``(w, x, y, z)`` (scalar first, as MuJoCo and :data:`fp2.backend.
TCP_POSE_QUAT_GRIPPER`); rotation matrices ``R`` map frame coordinates to parent coordinates
(``v_parent = R @ v_frame``); the 6-D rotation encoding is the first two *columns* of ``R``
(Zhou et al. 2019), ``(c0x, c0y, c0z, c1x, c1y, c1z)``.
"""

from __future__ import annotations

import math

import numpy as np


def _as_quat(q: np.ndarray, name: str) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,):
        raise ValueError(f"{name}: expected a (4,) quaternion (w, x, y, z), got shape {q.shape}")
    # A fixed-order sum, not np.linalg.norm (BLAS ddot: its rounding differs between CPUs; see
    # fp2.control.fixed_order): the command's quaternion is normalised every step.
    n = math.sqrt(float(q[0]) ** 2 + float(q[1]) ** 2 + float(q[2]) ** 2 + float(q[3]) ** 2)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"{name}: quaternion {q} has no direction (norm {n})")
    return q / n


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with non-negative w (``q`` and ``-q`` are the same rotation)."""
    q = _as_quat(q, "quat")
    return -q if q[0] < 0 else q


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """``(4,)`` wxyz → ``(3, 3)`` rotation matrix."""
    w, x, y, z = _as_quat(q, "quat")
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def mat_to_quat(r: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation matrix → ``(4,)`` wxyz with w ≥ 0 (Shepperd's method, stable near 180°)."""
    r = np.asarray(r, dtype=np.float64)
    if r.shape != (3, 3):
        raise ValueError(f"rotation matrix: expected shape (3, 3), got {r.shape}")
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    return quat_normalize(q)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` (apply ``b`` first, then ``a``)."""
    aw, ax, ay, az = np.asarray(a, dtype=np.float64)
    bw, bx, by, bz = np.asarray(b, dtype=np.float64)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_error(q_ref: np.ndarray, q_cur: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, parent frame) that turns ``q_cur`` into ``q_ref``: ``log(q_ref ⊗ q_cur⁻¹)``."""
    e = quat_normalize(quat_mul(q_ref, quat_conj(q_cur)))
    s = float(np.linalg.norm(e[1:]))
    if s < 1e-12:
        return np.zeros(3)
    return e[1:] * (2.0 * np.arctan2(s, e[0]) / s)


def axis_angle_to_quat(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    n = float(np.linalg.norm(axis))
    if n < 1e-12:
        raise ValueError(f"axis {axis}: expected a non-zero (3,) vector")
    return np.concatenate([[np.cos(angle_rad / 2)], np.sin(angle_rad / 2) * axis / n])


def rot6d_to_mat(r6: np.ndarray) -> np.ndarray:
    """6-D encoding (two columns) → ``(3, 3)`` rotation by Gram–Schmidt; column 0 keeps its direction."""
    r6 = np.asarray(r6, dtype=np.float64)
    if r6.shape != (6,):
        raise ValueError(f"rot6d: expected shape (6,), got {r6.shape}")
    a, b = r6[:3], r6[3:]
    na = float(np.linalg.norm(a))
    if na < 1e-9:
        raise ValueError(f"rot6d {r6}: first column is zero")
    c0 = a / na
    b = b - (c0 @ b) * c0
    nb = float(np.linalg.norm(b))
    if nb < 1e-9:
        raise ValueError(f"rot6d {r6}: columns are parallel")
    c1 = b / nb
    return np.stack([c0, c1, np.cross(c0, c1)], axis=1)


def mat_to_rot6d(r: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation → its first two columns ``(6,)``."""
    r = np.asarray(r, dtype=np.float64)
    if r.shape != (3, 3):
        raise ValueError(f"rotation matrix: expected shape (3, 3), got {r.shape}")
    return np.concatenate([r[:, 0], r[:, 1]])
