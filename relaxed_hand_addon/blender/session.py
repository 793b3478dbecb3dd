"""What one Blender session holds for the add-on, in one typed registry.

Decoded models, built hands (model, rig measurement, poser), the live mode's simulation caches,
prepared poses and tension readers are derived data: rebuilt from the .blend on demand, never saved.  They are
keyed by the armature's ``session_uid``, which survives renaming the armature (its name does
not), and forgotten together by :meth:`Session.clear` on file load and unregister.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Protocol

HandKey = tuple  # (armature's session_uid, side)

# A session keeps at most this many built hands and decoded models (a file with more hands than
# that decodes the oldest again when it comes back).
MAX_BUILT = 32
MAX_MODELS = 16


def hand_key(obj, side: str) -> HandKey:
    """The registry's key of an armature's hand (evaluated copies share the original's)."""
    return (obj.session_uid, side)


class SimulationEntry(Protocol):
    """What the registry asks of a hand's simulation cache (the live mode's)."""

    def close(self) -> None:
        """Stop whatever runs in the background for this entry (waits for it)."""

    def wait(self) -> None:
        """Wait for a run in the background, if one is going."""

    def keyed_angles(self, model_id, start, end, frames, positions, rotations, muscles=False):
        """The cached angles at ``frames`` when the cache holds all of them (simulated with the
        hand's muscles or without, as ``muscles`` says), else None."""


@dataclass
class Session:
    """The add-on's state for this Blender session (see the module doc)."""

    models: dict = field(default_factory=dict)  # sha1 of a stored model's bytes -> KinematicModel
    built: dict = field(default_factory=dict)  # (HandKey, model_id) -> BuiltHand
    simulations: dict[HandKey, SimulationEntry] = field(default_factory=dict)  # the live mode's caches
    prepared: dict = field(default_factory=dict)  # HandKey -> the live mode's prepared poses
    snapshots: dict = field(default_factory=dict)  # a toggle-on snapshot's text -> its parsed poses
    tension: dict = field(default_factory=dict)  # HandKey -> (what it was made for, its TensionReader)
    tensed: dict = field(default_factory=dict)  # HandKey -> the live kinematic hand's frames solved under tension
    colliders: dict = field(default_factory=dict)  # HandKey -> the static colliders it rests on; (HandKey, "live") -> the live kinematic hand's shapes
    rests: dict = field(default_factory=dict)  # HandKey -> the live kinematic hand's frames rested on them
    skins: dict = field(default_factory=dict)  # HandKey -> (what it was made from, the hand's shapes from its skin)

    def clear(self) -> None:
        """Forget everything (file load, unregister); background runs are waited for first."""
        self.close_simulations()
        self.models.clear()
        self.built.clear()
        self.prepared.clear()
        self.snapshots.clear()
        self.tension.clear()
        self.tensed.clear()
        self.colliders.clear()
        self.rests.clear()
        self.skins.clear()

    def close_simulations(self, armature_uid: Optional[int] = None, side: Optional[str] = None) -> None:
        """Forget the simulation caches of one hand, one armature (its ``session_uid``) or all."""
        for key in [k for k in self.simulations if _matches(k, armature_uid, side)]:
            self.simulations.pop(key).close()

    def forget_prepared(self, armature_uid: Optional[int] = None, side: Optional[str] = None) -> None:
        """Forget the prepared poses of one hand, one armature or all."""
        for key in [k for k in self.prepared if _matches(k, armature_uid, side)]:
            del self.prepared[key]

    def join_runs(self) -> None:
        """Wait for every background run (at Blender's exit: no MuJoCo run outlives Python)."""
        for cache in list(self.simulations.values()):
            cache.wait()

    def forget_built(self, keep_models: tuple = ()) -> None:
        """Forget the built hands (decoded and measured again on next use) and the decoded models
        but those of the keys in ``keep_models``."""
        self.built.clear()
        for key in [k for k in self.models if k not in keep_models]:
            del self.models[key]


def _matches(key: HandKey, armature_uid: Optional[int], side: Optional[str]) -> bool:
    return (armature_uid is None or key[0] == armature_uid) and (side is None or key[1] == side)


# The registry: the one piece of mutable state in the Blender package beside registration, since
# Blender hands its handlers no place of ours to keep derived data between calls.
SESSION = Session()


def snapshot_of(text: str) -> dict:
    """The animator's pose stored at toggle-on (read-only), parsed once per distinct text."""
    poses = SESSION.snapshots.get(text)
    if poses is None:
        import json

        try:
            poses = json.loads(text) if text else {}
        except ValueError:
            poses = {}
        if len(SESSION.snapshots) >= 16:
            SESSION.snapshots.clear()
        SESSION.snapshots[text] = poses
    return poses


__all__ = ["HandKey", "SESSION", "Session", "hand_key", "snapshot_of"]
