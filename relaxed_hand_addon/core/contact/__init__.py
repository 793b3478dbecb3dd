"""Contact: the colliders a relaxed hand rests on (:mod:`.colliders`)."""

from .colliders import FRICTION, KINDS, Collider, ColliderTrack, signed_distance

__all__ = ["Collider", "ColliderTrack", "FRICTION", "KINDS", "signed_distance"]
