"""Small rotation helpers on numpy arrays (quaternions are (w, x, y, z))."""

import numpy as np


def axis_angle_matrix(axis, angle):
    """3x3 rotation about a unit ``axis`` by ``angle`` (radians)."""
    x, y, z = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def quat_to_matrix(q):
    """(..., 4) quaternions (w, x, y, z), normalised here -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=float)
    # Scaled by sqrt(2)/|q|: the products below are then already doubled (fewer array passes:
    # for the few rows of a frame, numpy's per-call cost is the cost).
    q = q * (np.sqrt(2.0) / np.sqrt(np.einsum("...i,...i->...", q, q)))[..., None]
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1.0 - yy - zz
    out[..., 0, 1] = xy - wz
    out[..., 0, 2] = xz + wy
    out[..., 1, 0] = xy + wz
    out[..., 1, 1] = 1.0 - xx - zz
    out[..., 1, 2] = yz - wx
    out[..., 2, 0] = xz - wy
    out[..., 2, 1] = yz + wx
    out[..., 2, 2] = 1.0 - xx - yy
    return out


def matrix_to_quat(R):
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions (w, x, y, z), w >= 0."""
    R = np.asarray(R, dtype=float)
    m = R.reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    # Shepperd's method: build from the largest of 4|q_i|^2 to stay well conditioned.
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=1)
    k = np.argmax(cand, axis=1)
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(k)), k], 1e-300))
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    a01, a02, a12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    q = np.empty((m.shape[0], 4))
    rows = [
        (0.25 * s, d21 / s, d02 / s, d10 / s),
        (d21 / s, 0.25 * s, a01 / s, a02 / s),
        (d02 / s, a01 / s, 0.25 * s, a12 / s),
        (d10 / s, a02 / s, a12 / s, 0.25 * s),
    ]
    for i, row in enumerate(rows):
        sel = k == i
        for j in range(4):
            q[sel, j] = row[j][sel]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(R.shape[:-2] + (4,))


def rotation_log(R):
    """(..., 3, 3) -> (..., 3) rotation vectors (axis * angle), robust near 0 and pi."""
    R = np.asarray(R, dtype=float)
    q = matrix_to_quat(R)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 2.0)
    return v * scale[..., None]


def orthonormal_frame(x, z_hint):
    """Right-handed frame (columns x, y, z) with x along ``x`` and z nearest ``z_hint``."""
    x = np.asarray(x, dtype=float)
    x = x / np.linalg.norm(x)
    z = np.asarray(z_hint, dtype=float) - np.dot(z_hint, x) * x
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise ValueError("the frame's z hint is parallel to its x axis")
    z = z / n
    y = np.cross(z, x)
    return np.column_stack([x, y, z])
