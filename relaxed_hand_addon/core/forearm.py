"""Forearm orientation: (inclination, rotation) as in the paper's Fig. 2 (docs/conventions.md).

Both angles only encode the direction of gravity in the forearm frame
(distal, lateral = dorsal x distal, dorsal); heading about the world vertical
(Z up) is irrelevant.  Unit gravity in the forearm frame is
``(-sin i, -sin r cos i, -cos r cos i)``.
"""

from __future__ import annotations

import math

import numpy as np


def gravity_vector(inclination: float, rotation: float) -> np.ndarray:
    """Unit gravity (3,) in the forearm frame for (inclination, rotation) in radians."""
    ci = math.cos(inclination)
    return np.array([-math.sin(inclination), -math.sin(rotation) * ci, -math.cos(rotation) * ci])


def gravity_vectors(inclinations: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Vectorised :func:`gravity_vector`: (..., 3)."""
    i = np.asarray(inclinations, dtype=float)
    r = np.asarray(rotations, dtype=float)
    ci = np.cos(i)
    return np.stack([-np.sin(i), -np.sin(r) * ci, -np.cos(r) * ci], axis=-1)


def gravity_vector_rates(inclinations: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """d gravity_vectors / d inclination: (..., 3)."""
    i = np.asarray(inclinations, dtype=float)
    r = np.asarray(rotations, dtype=float)
    si = np.sin(i)
    return np.stack([-np.cos(i), np.sin(r) * si, np.cos(r) * si], axis=-1)


def orientation(R: np.ndarray):
    """Forearm world rotation -> (inclination, rotation) in radians.

    ``R`` is 3x3 (or (..., 3, 3)) with columns the forearm's distal, lateral and
    dorsal axes in world space, Z up.  Inclination is the latitude of the distal
    axis (-pi/2..pi/2); rotation the signed angle, right-handed about the distal
    axis, from the upward perpendicular OD to the dorsal axis (-pi..pi], 0 = palm
    down at a horizontal forearm.  Only the world-Z row of ``R`` matters: that is
    gravity seen from the forearm.  At the poles rotation is undefined; the
    result stays finite (the lookup does not depend on it there).
    """
    R = np.asarray(R, dtype=float)
    up = R[..., 2, :]  # world Z expressed in the forearm frame
    norm = np.linalg.norm(up, axis=-1)
    up = up / np.where(norm > 0, norm, 1.0)[..., None]
    inclination = np.arcsin(np.clip(up[..., 0], -1.0, 1.0))
    # +0.0 turns a -0.0 from the pole into 0, so atan2 stays at 0 rather than pi.
    rotation = np.arctan2(up[..., 1] + 0.0, up[..., 2] + 0.0)
    if inclination.ndim == 0:
        return float(inclination), float(rotation)
    return inclination, rotation


def forearm_rotation(inclination, rotation, heading=0.0) -> np.ndarray:
    """A forearm world rotation (columns distal, lateral, dorsal) with these angles.

    ``heading`` turns the result about the world vertical (it does not change
    the angles).  Works on scalars or broadcastable arrays -> (..., 3, 3).
    """
    i = np.asarray(inclination, dtype=float)
    r = np.asarray(rotation, dtype=float)
    h = np.asarray(heading, dtype=float)
    i, r, h = np.broadcast_arrays(i, r, h)
    ci, si, cr, sr = np.cos(i), np.sin(i), np.cos(r), np.sin(r)
    zero = np.zeros_like(i)
    one = np.ones_like(i)
    distal = np.stack([ci, zero, si], -1)
    dorsal0 = np.stack([-si, zero, ci], -1)  # OD: upward, in the vertical plane of the arm
    lateral0 = np.stack([zero, one, zero], -1)  # OC
    dorsal = dorsal0 * cr[..., None] - lateral0 * sr[..., None]
    lateral = lateral0 * cr[..., None] + dorsal0 * sr[..., None]
    R = np.stack([distal, lateral, dorsal], -1)
    ch, sh = np.cos(h), np.sin(h)
    H = np.zeros(h.shape + (3, 3))
    H[..., 0, 0], H[..., 0, 1], H[..., 1, 0], H[..., 1, 1], H[..., 2, 2] = ch, -sh, sh, ch, 1.0
    return H @ R
