"""Colliders: what a relaxed hand rests on (a table, a thigh, an armrest, a knee), as the
primitive that fits it, following its animation frame by frame.

A collider's shape is given in its own frame (metres): a plane (its +Z side is free space; a
table top's infinite extension), a box (half extents), a sphere (radius), a capsule (radius and
half length along its Z axis) or the convex hull of points (a mesh; MuJoCo collides meshes as
their convex hulls, so a concave object, a chair, is given as several hulls or primitives).
Its world pose at every frame of a track is a :class:`ColliderTrack`.  In the simulated hand
(:mod:`..hand.mjcf`) each collider is a mocap body, moved every step to its pose interpolated
between frames, and the hand's capsules and palm collide with it, with friction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import GeometryError
from ..hand import paper_data

KINDS = ("plane", "box", "sphere", "capsule", "hull")
# Coulomb friction of the hand's skin on a collider (the cited table's).
FRICTION = paper_data.SKIN_FRICTION


@dataclass(frozen=True)
class Collider:
    """A collider's shape in its own frame (see the module doc).  ``size``: plane () or (half x,
    half y) of a finite one; box (half x, half y, half z); sphere (radius,); capsule (radius, half
    length); hull: ``points`` (V, 3)."""

    name: str
    kind: str
    size: tuple = ()
    points: np.ndarray = None

    def __post_init__(self):
        what = f"The collider {self.name!r}"
        if self.kind not in KINDS:
            raise GeometryError(f"{what} has an unknown shape {self.kind!r}; use one of {', '.join(KINDS)}.")
        size = tuple(float(v) for v in self.size)
        want = {"plane": (0, 2), "box": (3,), "sphere": (1,), "capsule": (2,), "hull": (0,)}[self.kind]
        if len(size) not in want:
            raise GeometryError(f"{what} ({self.kind}) needs {' or '.join(map(str, want))} sizes, not {len(size)}.")
        if not all(math.isfinite(v) and v > 0.0 for v in size):
            raise GeometryError(f"{what} has a size that is not a positive number of metres.")
        object.__setattr__(self, "size", size)
        if self.kind == "hull":
            pts = np.asarray(self.points, dtype=float) if self.points is not None else np.zeros((0, 3))
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.all(np.isfinite(pts)):
                raise GeometryError(f"{what} needs at least 4 finite points for its convex hull.")
            centred = pts - pts.mean(axis=0)
            if np.linalg.matrix_rank(centred, tol=1e-6 * max(1e-9, float(np.max(np.abs(centred))))) < 3:
                raise GeometryError(f"{what} is flat: its convex hull has no volume (use a plane or a box).")
            object.__setattr__(self, "points", pts)

    def mjcf(self, index: int):
        """(asset lines, the geom line) of this collider as collider number ``index``."""
        # priority: the contact takes this geom's friction (MuJoCo otherwise takes the larger of
        # the pair's, and the hand's capsules carry MuJoCo's default of 1).
        common = (f'name="collider_{index}" contype="0" conaffinity="1" condim="3" priority="1" '
                  f'friction="{FRICTION!r} 0.005 0.0001"')
        if self.kind == "hull":
            vertex = " ".join(repr(float(v)) for v in self.points.ravel())
            return [f'<mesh name="collider_{index}_hull" vertex="{vertex}"/>'], \
                f'<geom {common} type="mesh" mesh="collider_{index}_hull"/>'
        if self.kind == "plane":
            half = self.size if self.size else (0.0, 0.0)
            return [], f'<geom {common} type="plane" size="{half[0]!r} {half[1]!r} 1"/>'
        if self.kind == "capsule":
            r, half = self.size
            return [], f'<geom {common} type="capsule" size="{r!r} {half!r}"/>'
        return [], f'<geom {common} type="{self.kind}" size="{" ".join(repr(v) for v in self.size)}"/>'

    def key(self) -> tuple:
        """What the simulated model depends on (two colliders alike compile alike)."""
        pts = () if self.points is None else tuple(np.round(self.points.ravel(), 12).tolist())
        return (self.kind, self.size, pts)


@dataclass(frozen=True)
class ColliderTrack:
    """A collider's world pose at each of a track's frames: ``positions`` (N, 3) metres,
    ``rotations`` (N, 3, 3)."""

    collider: Collider
    positions: np.ndarray
    rotations: np.ndarray

    def __post_init__(self):
        p = np.asarray(self.positions, dtype=float)
        R = np.asarray(self.rotations, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or R.shape != (len(p), 3, 3):
            raise GeometryError(f"The collider {self.collider.name!r} needs a position and a rotation per frame.")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
            raise GeometryError(f"The collider {self.collider.name!r} has a non-finite pose.")
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "rotations", R)


def signed_distance(collider: Collider, position: np.ndarray, rotation: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed distances (P,) of world ``points`` (P, 3) from a collider at a pose (negative
    inside): exact for the primitives, a hull's by its bounding planes (:func:`hull_planes`)."""
    return signed_distances(collider, np.asarray(position, float)[None], np.asarray(rotation, float)[None],
                            np.asarray(points, float)[None])[0]


def signed_distances(collider: Collider, positions: np.ndarray, rotations: np.ndarray, points: np.ndarray) -> np.ndarray:
    """:func:`signed_distance` at N poses at once: ``positions`` (N, 3), ``rotations`` (N, 3, 3),
    world ``points`` (N, P, 3) -> (N, P)."""
    local = np.einsum("npi,nij->npj", np.asarray(points, dtype=float) - np.asarray(positions, float)[:, None],
                      np.asarray(rotations, dtype=float))
    kind, size = collider.kind, collider.size
    if kind == "plane":
        return local[..., 2]
    if kind == "sphere":
        return np.linalg.norm(local, axis=-1) - size[0]
    if kind == "capsule":
        r, half = size
        axis = np.zeros_like(local)
        axis[..., 2] = np.clip(local[..., 2], -half, half)
        return np.linalg.norm(local - axis, axis=-1) - r
    if kind == "box":
        d = np.abs(local) - np.array(size)
        return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(np.max(d, axis=-1), 0.0)
    planes = collider.__dict__.get("_planes")
    if planes is None:
        planes = hull_planes(collider.points)
        object.__setattr__(collider, "_planes", planes)
    return np.max(local @ planes[:, :3].T - planes[:, 3], axis=-1)


def _directions(n_spiral=48):
    """Unit directions: the 26 of a cube's faces, edges and corners, and ``n_spiral`` spread evenly."""
    grid = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)],
                    dtype=float)
    golden = np.pi * (3.0 - np.sqrt(5.0))
    k = np.arange(n_spiral)
    z = 1.0 - 2.0 * (k + 0.5) / n_spiral
    spiral = np.stack([np.sqrt(1 - z * z) * np.cos(golden * k), np.sqrt(1 - z * z) * np.sin(golden * k), z], axis=1)
    d = np.concatenate([grid, spiral])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


HULL_DIRECTIONS = _directions()


def hull_planes(points: np.ndarray) -> np.ndarray:
    """(F, 4) outward planes (unit normal, offset: n . x <= offset inside) bounding the convex
    hull of ``points`` (V, 3): its supporting plane along each of HULL_DIRECTIONS.  Exact on a
    box's faces; around a curved or slanted hull it bounds it from outside, within a few percent
    of its size at its corners: a point it puts outside is outside the hull."""
    v = np.asarray(points, dtype=float).reshape(-1, 3)
    return np.concatenate([HULL_DIRECTIONS, np.max(v @ HULL_DIRECTIONS.T, axis=0)[:, None]], axis=1)


__all__ = ["Collider", "ColliderTrack", "FRICTION", "HULL_DIRECTIONS", "KINDS", "hull_planes", "signed_distance", "signed_distances"]
