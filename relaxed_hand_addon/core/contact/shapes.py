"""The hand's own collision shapes where the character's skin gives them: a capsule radius per
phalanx and the palm's half breadth and thickness, which the contact models (the simulated hand
with colliders, :mod:`.rest`) collide with instead of the model's proportions.  The model's
masses and inertias stay its own."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..errors import GeometryError

# A shape holds this share of the skin's points around its bone (the rest stick out by a little:
# a knuckle's crease, a nail's edge, a vertex of a neighbour's weighted to it).
SKIN_PERCENTILE = 90.0
# Fewer skin points than this around a bone: its shape stays the model's.
MIN_POINTS = 6


@dataclass(frozen=True)
class ContactShapes:
    """``radii``: ((body name, capsule radius m), ...) for the phalanges the skin sized;
    ``palm_half``: (half breadth, half thickness) m of the palm's box, or None (the model's)."""

    radii: tuple = ()
    palm_half: Optional[tuple] = None

    def __post_init__(self):
        radii = tuple(sorted((str(n), float(r)) for n, r in self.radii))
        if not all(np.isfinite(r) and r > 0.0 for _, r in radii):
            raise GeometryError("A hand's collision radii must be positive numbers of metres.")
        object.__setattr__(self, "radii", radii)
        if self.palm_half is not None:
            half = tuple(float(v) for v in self.palm_half)
            if len(half) != 2 or not all(np.isfinite(v) and v > 0.0 for v in half):
                raise GeometryError("A palm's collision box needs a positive half breadth and thickness.")
            object.__setattr__(self, "palm_half", half)

    def radius(self, body: str, default: float) -> float:
        """The capsule radius of ``body`` (the model's ``default`` where the skin gave none)."""
        return dict(self.radii).get(body, default)

    def key(self) -> tuple:
        """What a compiled model depends on (rounded to a micrometre)."""
        return (tuple((n, round(r, 6)) for n, r in self.radii),
                None if self.palm_half is None else tuple(round(v, 6) for v in self.palm_half))


def capsule_radius(head: np.ndarray, tail: np.ndarray, points: np.ndarray) -> Optional[float]:
    """The radius (units of the points) about the segment head-tail that holds SKIN_PERCENTILE of
    ``points`` (P, 3), or None with fewer than MIN_POINTS."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) < MIN_POINTS:
        return None
    head, tail = np.asarray(head, dtype=float), np.asarray(tail, dtype=float)
    axis = tail - head
    t = np.clip((points - head) @ axis / max(float(axis @ axis), 1e-18), 0.0, 1.0)
    distances = np.linalg.norm(points - (head + t[:, None] * axis), axis=1)
    return float(np.percentile(distances, SKIN_PERCENTILE))


def palm_half(local: np.ndarray, centre: np.ndarray) -> Optional[tuple]:
    """(half breadth, half thickness) of the palm's box about its ``centre`` (3,) that hold
    SKIN_PERCENTILE of the palm's skin points ``local`` (P, 3) in the palm's frame (x distal, y
    across, z dorsal), or None with fewer than MIN_POINTS."""
    local = np.asarray(local, dtype=float).reshape(-1, 3)
    if len(local) < MIN_POINTS:
        return None
    offset = np.abs(local - np.asarray(centre, dtype=float))
    return (float(np.percentile(offset[:, 1], SKIN_PERCENTILE)), float(np.percentile(offset[:, 2], SKIN_PERCENTILE)))


__all__ = ["ContactShapes", "MIN_POINTS", "SKIN_PERCENTILE", "capsule_radius", "palm_half"]
