"""The built hands of this Blender session: each hand's decoded model, rig measurement and
poser, kept in the session registry so that the live handler, the bakes and the command line
decode and measure a hand once, not every frame.

Keyed by the armature (its ``session_uid``: a rename keeps it), the side and the model: a
rebuild gets a new key.  Forgotten on file load, on unregister and by :func:`forget` (after a
build or a change of the mapping), together with the decoded models.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

from . import armature, model_store
from . import poser
from .hand_props import mapping_from_props
from ..session import MAX_BUILT, SESSION, hand_key
from ...core.errors import ModelFileError
from ...core.lookup.kinematic_model import KinematicModel
from ...rig.measure import RigHand


class BuiltHand(NamedTuple):
    """What posing a built hand needs: its model, its rig measured, and its poser."""

    model: KinematicModel
    rig: RigHand
    poser: poser.HandPoser


def forget(built=None) -> None:
    """Forget every built hand (models are decoded and rigs measured again on next use); after
    a build of ``built`` (an armature object), the decoded models its hands hold now stay: the
    build decoded them from what it stored (:func:`.model_store.prime`)."""
    keep = tuple(h.model_id for h in built.relaxed_hand.hands if h.model_id) if built is not None else ()
    SESSION.forget_built(keep)


def built_hand(obj, hand) -> BuiltHand:
    """The :class:`BuiltHand` of a built hand; raises RelaxedHandError with a sentence."""
    key = (hand_key(obj, hand.side), hand.model_id)
    state = SESSION.built.get(key) if hand.model_id else None
    if state is None:
        km = model_store.decode(hand.model_data, hand.model_id)
        rig_hand = armature.measure_hand(obj, mapping_from_props(hand))
        ok, why = model_store.fits(hand.model_fingerprint, rig_hand)
        if not ok:
            raise ModelFileError(f"The stored model no longer fits this rig ({why}); rebuild it.")
        state = BuiltHand(km, rig_hand, poser.HandPoser(obj, rig_hand, km.hand.tree))
        key = (hand_key(obj, hand.side), hand.model_id or model_store.blob_key(hand.model_data))
        if len(SESSION.built) > MAX_BUILT:
            SESSION.built.clear()
        SESSION.built[key] = state
    return state


def cached(obj, hand) -> Optional[BuiltHand]:
    """The hand's :class:`BuiltHand` if it is already decoded, else None (never decodes: for drawing)."""
    return SESSION.built.get((hand_key(obj, hand.side), hand.model_id)) if hand.model_id else None


__all__ = ["BuiltHand", "built_hand", "cached", "forget"]
