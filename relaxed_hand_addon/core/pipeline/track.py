"""What the frame pipeline takes: a track of whole frames and the forearm's world pose at each."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import TrajectoryError


def whole_frames(frames: np.ndarray) -> np.ndarray:
    """(N,) bools: which of the (N,) evaluated frames are whole frames (keys go there).  Not
    np.isin, whose first call imports numpy.ma (a fifth of a short bake after opening a file)."""
    frames = np.asarray(frames, dtype=float)
    return np.abs(frames - np.round(frames)) < 1e-9


@dataclass(frozen=True)
class Track:
    """A hand's forearm through consecutive whole frames.

    ``frames`` (N,) whole frame numbers, each one after the one before; ``times`` (N,) seconds;
    ``positions`` (N, 3) the wrist joint centre in world space, metres; ``rotations`` (N, 3, 3)
    the forearm frame in world space (columns: distal, lateral = dorsal x distal, dorsal; Z up).
    ``tension`` (N, 23) per-DOF tensions 0..1 and ``keys`` (N, 23) the keyed pose they hold
    (:mod:`..physics.muscles`), or None: the relaxed hand.  ``colliders``: the
    :class:`..contact.ColliderTrack` s of what the hand may rest on, their poses at these frames;
    ``skin``: the hand's collision shapes from its skin (:class:`..contact.shapes.ContactShapes`),
    or None (the model's).
    """

    frames: np.ndarray
    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    tension: np.ndarray = None
    keys: np.ndarray = None
    colliders: tuple = ()
    skin: object = None

    def __post_init__(self):
        n = len(self.frames)
        if not (len(self.times) == n and np.shape(self.positions) == (n, 3) and np.shape(self.rotations) == (n, 3, 3)):
            raise TrajectoryError("A track needs one time, position (3) and rotation (3x3) per frame.")
        if n > 1 and not np.all(np.diff(np.asarray(self.frames)) == 1):
            raise TrajectoryError("A track's frames must be consecutive whole frames.")
        if (self.tension is None) != (self.keys is None):
            raise TrajectoryError("A track's tension needs its keyed pose, and the other way round.")
        if self.tension is not None:
            from ..physics.muscles import checked_tension

            t, k = checked_tension(self.tension, self.keys)
            if len(t) != n:
                raise TrajectoryError("A track needs one tension and keyed pose per frame.")
            object.__setattr__(self, "tension", t)
            object.__setattr__(self, "keys", k)
        object.__setattr__(self, "colliders", tuple(self.colliders))
        if any(len(c.positions) != n for c in self.colliders):
            raise TrajectoryError("A track needs each collider's pose at every frame.")

    def __len__(self) -> int:
        return len(self.frames)

    def pose(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3)) at the track's k-th frame."""
        return self.positions[k], self.rotations[k]

    def tensed(self, k: int):
        """(per-DOF tensions (23,), keyed pose (23,)) at the track's k-th frame, or None."""
        return None if self.tension is None else (self.tension[k], self.keys[k])

    def colliders_at(self, k: int):
        """(positions (C, 3), rotations (C, 3, 3)) of the colliders at the k-th frame, or None."""
        if not self.colliders:
            return None
        return (np.array([c.positions[k] for c in self.colliders]), np.array([c.rotations[k] for c in self.colliders]))

    def finite(self) -> bool:
        """Whether every pose is finite."""
        return bool(np.all(np.isfinite(self.rotations)) and np.all(np.isfinite(self.positions)))


__all__ = ["Track", "whole_frames"]
