"""A hand's tension and the animator's keyed pose it holds, read from the F-curves at any frames.

The tension (``relaxed_hand.hands[i].tension``) and the hold per part (``...hold``) are ordinary
keyable properties; the keyed pose is what the animator's F-curves put on the hand's bones, as
*Influence* reads it (a bone no F-curve keys keeps the pose it had when the hand was turned on).
Bakes read whole shots, the live mode one frame or a window ahead; both through
:class:`TensionReader`, kept per hand in the session registry until the action is edited.
"""

from __future__ import annotations

import numpy as np

from ...core.physics.muscles import HOLD_GROUPS, dof_tension
from ..session import SESSION, hand_key, snapshot_of
from .anim_compat import find_object_fcurve


def _curve(obj, index, prop, array_index=0):
    fc = find_object_fcurve(obj, f"relaxed_hand.hands[{index}].{prop}", array_index)
    if fc is None or fc.mute or (fc.group is not None and fc.group.mute):
        return None
    return fc


def _ever_positive(fc):
    """Whether an F-curve can give a value above 0 (a key above 0, or modifiers that may)."""
    if len(fc.modifiers):
        return True
    n = len(fc.keyframe_points)
    values = np.empty(2 * n)
    fc.keyframe_points.foreach_get("co", values)
    return bool(np.any(values[1::2] > 0.0))


class TensionReader:
    """One hand's tension and keyed pose at any frames (see the module doc)."""

    def __init__(self, obj, index, hand, poser):
        self.index = index
        self.tension_curve = _curve(obj, index, "tension")
        self.hold_curves = [_curve(obj, index, "hold", i) for i in range(len(HOLD_GROUPS))]
        self._obj, self._side, self._poser = obj, hand.side, poser
        self._pose = None  # the DirectPose of the hand's bones' bases, made on first use
        self._snapshot = hand.snapshot

    def keyed(self) -> bool:
        """Whether the hand's tension or hold is animated."""
        return self.tension_curve is not None or any(fc is not None for fc in self.hold_curves)

    def active(self, hand) -> bool:
        """Whether the hand can be under tension at any frame (else it is the relaxed hand)."""
        if self.tension_curve is not None:
            return _ever_positive(self.tension_curve)
        return float(hand.tension) > 0.0

    def tension(self, hand, frames) -> np.ndarray:
        """Per-DOF tensions (T, 23) at ``frames``: the hand's tension times each part's hold."""
        frames = [float(f) for f in frames]
        t = _values(self.tension_curve, float(hand.tension), frames)
        hold = np.stack([_values(fc, float(v), frames) for fc, v in zip(self.hold_curves, hand.hold)], axis=1)
        return dof_tension(t, hold)

    def keys(self, frames) -> np.ndarray:
        """The animator's keyed pose (T, 23) at ``frames``, as DOF angles: the hand's bones' own
        keys, relative to the forearm (what moves the arm takes no part)."""
        from .scene_reading import DirectPose

        poser = self._poser
        if self._pose is None:
            held = snapshot_of(self._snapshot) if self._snapshot else None
            self._pose = DirectPose(self._obj, [], poser.keyed_bones(), held=held)
        if all(name in self._pose.still for name in self._pose.order):
            # Nothing of the hand keyed: one keyed pose at every frame.
            return np.repeat(poser.angles_from_bases(self._pose.bases(list(frames)[:1])), len(frames), axis=0)
        return poser.angles_from_bases(self._pose.bases(frames))

    def read(self, hand, frames):
        """(per-DOF tensions (T, 23), keyed poses (T, 23)) at ``frames``."""
        return self.tension(hand, frames), self.keys(frames)


def _values(fc, static, frames):
    if fc is None:
        return np.full(len(frames), static)
    evaluate = fc.evaluate
    return np.array([evaluate(f) for f in frames], dtype=float)


def may_tense(obj, index, hand) -> bool:
    """Whether a hand may be under tension at some frame (its tension keyed, or above 0): what
    decides that its bones' keys reach its simulation."""
    return hand.tension > 0.0 or _curve(obj, index, "tension") is not None


def describe(obj, index, hand) -> str:
    """One phrase for reports: whether and how the hand is under tension."""
    keyed = _curve(obj, index, "tension") is not None
    held = [g for i, g in enumerate(HOLD_GROUPS) if _curve(obj, index, "hold", i) is not None or hand.hold[i] != 1.0]
    parts = "" if not held else f", hold set for {', '.join(held)}"
    if keyed:
        return f"tension keyed{parts}"
    if hand.tension > 0.0:
        return f"tension {hand.tension:g} (not keyed){parts}"
    return "relaxed (tension 0)"


def reader_for(obj, index, hand, poser) -> TensionReader:
    """The hand's :class:`TensionReader`, made once and kept until the armature's action is
    edited (:func:`forget`), its hand turned on or off, or its rig rebuilt."""
    key = hand_key(obj, hand.side)
    held = SESSION.tension.get(key)
    if held is not None and held[0] == (index, hand.snapshot, id(poser)):
        return held[1]
    reader = TensionReader(obj, index, hand, poser)
    SESSION.tension[key] = ((index, hand.snapshot, id(poser)), reader)
    return reader


def forget(obj=None) -> None:
    """Forget the readers of one armature (its action was edited) or all."""
    for key in [k for k in SESSION.tension if obj is None or k[0] == obj.session_uid]:
        del SESSION.tension[key]


__all__ = ["TensionReader", "describe", "forget", "may_tense", "reader_for"]
