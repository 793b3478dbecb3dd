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


def _segment_distances(a0, a1, b0, b1):
    """(...,) the shortest distances between segments a0-a1 and b0-b1 (..., 3) each (the closest
    points clamped to both segments)."""
    u, v, w = a1 - a0, b1 - b0, a0 - b0
    a, b, c = (u * u).sum(-1), (u * v).sum(-1), (v * v).sum(-1)
    d, e = (u * w).sum(-1), (v * w).sum(-1)
    den = np.maximum(a * c - b * b, 1e-18)
    s = np.clip((b * e - c * d) / den, 0.0, 1.0)
    t = np.clip((b * s + e) / np.maximum(c, 1e-18), 0.0, 1.0)
    s = np.clip((b * t - d) / np.maximum(a, 1e-18), 0.0, 1.0)  # s again for the clamped t
    return np.linalg.norm(w + s[..., None] * u - t[..., None] * v, axis=-1)


def self_penetration(hand, angles: np.ndarray, stations: int = 9) -> np.ndarray:
    """(N,) metres: how far the deepest fingertip (each digit's last phalanx, its capsule) is inside
    another digit's capsules or the palm at DOF angles (N, 23); 0 where none is.  The palm is
    its box, measured at ``stations`` points along the fingertip's axis."""
    layout = body_layout(hand.geometry)
    digit = {i: b.name.split("_")[0] for i, b in enumerate(layout) if b.geom is not None and b.geom[0] == "capsule"}
    tips = [i for i, b in enumerate(layout) if b.tip is not None]
    palm = next(i for i, b in enumerate(layout) if b.geom is not None and b.geom[0] == "box")
    Rb, pb = hand.tree.body_frames(np.atleast_2d(angles))

    def ends(i):
        return pb[:, i], pb[:, i] + Rb[:, i, :, 0] * layout[i].geom[1]

    depth = np.zeros(len(Rb))
    for t in tips:
        t0, t1 = ends(t)
        rt = layout[t].geom[2]
        for o, name in digit.items():
            if name == digit[t]:
                continue
            o0, o1 = ends(o)
            depth = np.maximum(depth, rt + layout[o].geom[2] - _segment_distances(t0, t1, o0, o1))
        # The palm's box in its own frame: the tip's axis points there, less the capsule's radius.
        centre, half = (np.asarray(v, dtype=float) for v in layout[palm].geom[1:])
        along = np.linspace(0.0, 1.0, stations)[None, :, None]
        points = t0[:, None] + along * (t1 - t0)[:, None]
        local = np.einsum("npi,nij->npj", points - pb[:, palm][:, None], Rb[:, palm]) - centre
        d = np.abs(local) - half
        box = np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(np.max(d, axis=-1), 0.0)
        depth = np.maximum(depth, rt - box.min(axis=1))
    return np.maximum(depth, 0.0)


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


__all__ = ["STATIONS", "bone_axis_points", "bone_turns", "deepest", "self_penetration", "wrist_inside"]
