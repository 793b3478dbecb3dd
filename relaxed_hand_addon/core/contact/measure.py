"""Measuring a hand against its colliders: the points along its bones' axes in the world, and how
far the deepest of them is inside a collider (what contact must keep at zero)."""

from __future__ import annotations

import numpy as np

from ..hand.mjcf import body_layout
from .colliders import signed_distances

STATIONS = 5  # points along each phalanx's axis, ends included


def bone_axis_points(hand, angles: np.ndarray, wrists: np.ndarray, forearms: np.ndarray,
                     stations: int = STATIONS) -> np.ndarray:
    """(N, P, 3) world points along every phalanx's axis and the palm's midline (wrist to the
    knuckles), at DOF angles (N, 23) with the forearm at ``wrists`` (N, 3) / ``forearms`` (N, 3, 3)."""
    key = f"_axis_stations_{stations}"
    local = hand.__dict__.get(key)
    if local is None:
        local = []
        for i, b in enumerate(body_layout(hand.geometry)):
            if b.geom is None:
                continue
            if b.geom[0] == "capsule":
                local += [(i, (t * b.geom[1], 0.0, 0.0)) for t in np.linspace(0.0, 1.0, stations)]
            else:
                centre, half = (np.asarray(v, dtype=float) for v in b.geom[1:])
                local += [(i, (2.0 * half[0] * t, centre[1], centre[2])) for t in np.linspace(0.0, 1.0, stations)]
        object.__setattr__(hand, key, local)
    Rb, pb = hand.tree.body_frames(np.atleast_2d(angles))
    body = np.array([i for i, _ in local])
    offsets = np.array([v for _, v in local])
    in_forearm = pb[:, body] + np.einsum("npij,pj->npi", Rb[:, body], offsets)
    return np.asarray(wrists)[:, None] + np.einsum("nij,npj->npi", np.asarray(forearms), in_forearm)


def bone_turns(hand, angles: np.ndarray, forearms: np.ndarray) -> np.ndarray:
    """(N-1,) degrees: the most any bone's direction (its long axis in the world) turns between
    consecutive frames of DOF angles (N, 23) with the forearm at ``forearms`` (N, 3, 3): what a
    pose that jumps shows."""
    Rb, _ = hand.tree.body_frames(np.atleast_2d(angles))
    axes = np.einsum("nij,nbj->nbi", np.asarray(forearms), Rb[..., :, 0])
    cosine = np.clip(np.einsum("nbi,nbi->nb", axes[1:], axes[:-1]), -1.0, 1.0)
    return np.degrees(np.arccos(cosine)).max(axis=1)


def deepest(track, points: np.ndarray) -> np.ndarray:
    """(N,) how far the deepest of ``points`` (N, P, 3) is inside the collider of ``track`` (a
    :class:`.ColliderTrack`) at each frame, metres (0 where none is inside)."""
    d = signed_distances(track.collider, track.positions, track.rotations, points)
    return np.maximum(0.0, -d.min(axis=1))


def wrist_inside(frames, wrists: np.ndarray, tracks) -> list:
    """[(collider name, first frame, last frame)]: the runs of ``frames`` (N,) where the wrist
    (``wrists`` (N, 3)) is inside a collider of ``tracks``: where the animator's own forearm puts
    it there, and nothing can keep the hand out."""
    out = []
    frames = list(frames)
    for track in tracks:
        inside = signed_distances(track.collider, track.positions, track.rotations,
                                  np.asarray(wrists, dtype=float)[:, None])[:, 0] < 0.0
        k = 0
        while k < len(frames):
            if inside[k]:
                j = k
                while j + 1 < len(frames) and inside[j + 1]:
                    j += 1
                out.append((track.collider.name, int(frames[k]), int(frames[j])))
                k = j + 1
            else:
                k += 1
    return out


__all__ = ["STATIONS", "bone_axis_points", "bone_turns", "deepest", "wrist_inside"]
