"""Pose matrices of an armature's bones from their local channels, for many frames at once.

Blender's own rule for a bone whose inheritance is the default (rotation and full scale
inherited, local location; a connected bone's location is ignored, its head stays on its parent's
tail): ``pose = parent_pose @ offset @ basis``, ``offset`` the bone's rest
matrix relative to its parent's (``inv(parent.matrix_local) @ bone.matrix_local``; a root bone's
is its ``matrix_local``), ``basis`` = translation @ rotation @ scale of the channels.  The bakes
use it to read a constraint-free arm straight from its F-curves instead of evaluating the whole
scene at every frame (see ``blender/common/scene_reading.py``, which decides when it applies and checks it
against the depsgraph).  Plain numpy: stacked (T, ...) arrays in, stacked matrices out.
"""

from __future__ import annotations

import numpy as np

from ..core.rotations import quat_to_matrix

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def _axis_rotations(angle, axis):
    """(T,3,3) rotations by ``angle`` (T,) about the coordinate axis 0, 1 or 2."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[:, axis, axis] = 1.0
    out[:, i, i] = c
    out[:, j, j] = c
    out[:, i, j] = -s
    out[:, j, i] = s
    return out


def euler_matrices(angles: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """(T,3,3) rotation matrices of Blender Euler angles (T,3) in radians; ``order`` is the axis
    applied first to last ('XYZ': X first, so R = Rz Ry Rx)."""
    if order not in EULER_ORDERS:
        raise ValueError(f"Unknown Euler order {order!r}; expected one of {', '.join(EULER_ORDERS)}.")
    angles = np.asarray(angles, dtype=float)
    out = None
    for letter in order:
        axis = "XYZ".index(letter)
        R = _axis_rotations(angles[:, axis], axis)
        out = R if out is None else R @ out
    return out


def quaternion_matrices(quats: np.ndarray) -> np.ndarray:
    """(T,3,3) rotations of quaternions (T,4) (w, x, y, z), normalised first as Blender does; a
    zero quaternion is the identity."""
    q = np.array(quats, dtype=float).reshape(-1, 4)
    q[np.linalg.norm(q, axis=1) <= 1e-12] = (1.0, 0.0, 0.0, 0.0)
    return quat_to_matrix(q)


def axis_angle_matrices(axis_angles: np.ndarray) -> np.ndarray:
    """(T,3,3) rotations of Blender axis-angle channels (T,4) (angle, x, y, z); a zero axis is
    the identity."""
    a = np.asarray(axis_angles, dtype=float)
    angle, axis = a[:, 0], a[:, 1:]
    n = np.linalg.norm(axis, axis=1)
    ok = n > 1e-12
    u = np.where(ok[:, None], axis / np.where(ok, n, 1.0)[:, None], 0.0)
    half = np.where(ok, angle, 0.0) / 2.0
    return quaternion_matrices(np.column_stack([np.cos(half), u * np.sin(half)[:, None]]))


def rotation_matrices(mode: str, values: np.ndarray) -> np.ndarray:
    """(T,3,3) rotations of a bone's rotation channels in its rotation ``mode`` ('QUATERNION',
    'AXIS_ANGLE' or an Euler order)."""
    if mode == "QUATERNION":
        return quaternion_matrices(values)
    if mode == "AXIS_ANGLE":
        return axis_angle_matrices(values)
    return euler_matrices(values, mode)


def basis_matrices(location: np.ndarray, rotation: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(T,4,4) local (basis) matrices: translation @ rotation @ scale."""
    location = np.asarray(location, dtype=float)
    out = np.zeros((len(location), 4, 4))
    out[:, :3, :3] = np.asarray(rotation) * np.asarray(scale, dtype=float)[:, None, :]
    out[:, :3, 3] = location
    out[:, 3, 3] = 1.0
    return out


def rest_offsets(parent: dict, rest: dict, names) -> dict:
    """{bone: (4,4) rest matrix relative to its parent's} (``inv(parent rest) @ rest``; a root
    bone's is its rest matrix) for the bones ``names``."""
    out = {name: np.asarray(rest[name], dtype=float) for name in names if parent[name] is None}
    children = [name for name in names if parent[name] is not None]
    if children:
        # One inverse and one product for all of them: numpy's per-call cost is most of a 4x4's.
        parents = np.linalg.inv(np.array([rest[parent[name]] for name in children], dtype=float))
        local = parents @ np.array([rest[name] for name in children], dtype=float)
        out.update(zip(children, local))
    return out


def pose_matrices(parent: dict, rest: dict, basis: dict, wanted, offsets: dict = None) -> dict:
    """{bone: pose matrix in armature space} for the ``wanted`` bones and their ancestors.
    ``parent``: {bone: parent name or None}; ``rest``: {bone: (4,4) matrix_local};
    ``basis``: {bone: (T,4,4), or (4,4) for a bone that does not move} (every bone on the
    chains); ``offsets``: :func:`rest_offsets` of those bones when the caller keeps them.  A
    bone whose chain does not move gets a (4,4) matrix, the others (T,4,4)."""
    out = {}
    if offsets is None:
        offsets = rest_offsets(parent, rest, chain(parent, wanted))

    def pose(name):
        if name not in out:
            p = parent[name]
            local = offsets[name] @ basis[name]
            out[name] = local if p is None else pose(p) @ local
        return out[name]

    for name in wanted:
        pose(name)
    return out


def chain(parent: dict, names) -> list:
    """The bones in ``names`` and all their ancestors, each once, roots first."""
    seen, order = set(), []
    for name in names:
        path = []
        n = name
        while n is not None and n not in seen:
            path.append(n)
            seen.add(n)
            n = parent[n]
        order += reversed(path)
    return order


def column_normalized(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) with unit columns (the scale taken off a rotation-and-scale block)."""
    m = np.asarray(m, dtype=float)
    return m / np.linalg.norm(m, axis=-2, keepdims=True)


__all__ = ["axis_angle_matrices", "basis_matrices", "chain", "column_normalized", "euler_matrices",
           "pose_matrices", "quaternion_matrices", "rest_offsets", "rotation_matrices"]
