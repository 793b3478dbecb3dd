"""Small rotation helpers on numpy arrays (quaternions are (w, x, y, z))."""

import math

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


# Up to this many matrices are converted one by one in plain Python: numpy's cost per call is most
# of a few (a live frame converts one or two, many times).
_FEW = 8


def _one_quat(m):
    """One 3x3 (nested lists) -> [w, x, y, z], w >= 0: :func:`matrix_to_quat`'s formulas."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    cand = (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22)
    k = max(range(4), key=cand.__getitem__)
    s = 2.0 * math.sqrt(max(cand[k], 1e-300))
    d21, d02, d10 = m21 - m12, m02 - m20, m10 - m01
    a01, a02, a12 = m01 + m10, m02 + m20, m12 + m21
    q = ((0.25 * s, d21 / s, d02 / s, d10 / s), (d21 / s, 0.25 * s, a01 / s, a02 / s),
         (d02 / s, a01 / s, 0.25 * s, a12 / s), (d10 / s, a02 / s, a12 / s, 0.25 * s))[k]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[0] / n < 0 else 1.0
    return [sign * v / n for v in q]


def matrix_to_quat(R):
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions (w, x, y, z), w >= 0."""
    R = np.asarray(R, dtype=float)
    m = R.reshape(-1, 3, 3)
    if len(m) <= _FEW:
        return np.array([_one_quat(M) for M in m.tolist()]).reshape(R.shape[:-2] + (4,))
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    # Shepperd's method: build from the largest of 4|q_i|^2 to stay well conditioned.
    cand = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=1)
    k = np.argmax(cand, axis=1)
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(k)), k], 1e-300))
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    a01, a02, a12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    quarter = 0.25 * s
    # The four candidates (N, 4, 4), the one built from the largest term picked for each matrix.
    cand4 = np.stack([
        np.stack([quarter, d21 / s, d02 / s, d10 / s], axis=1),
        np.stack([d21 / s, quarter, a01 / s, a02 / s], axis=1),
        np.stack([d02 / s, a01 / s, quarter, a12 / s], axis=1),
        np.stack([d10 / s, a02 / s, a12 / s, quarter], axis=1),
    ], axis=1)
    q = cand4[np.arange(len(k)), k]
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
