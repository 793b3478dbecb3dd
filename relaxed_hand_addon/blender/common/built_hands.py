"""The built hands of this Blender session: each hand's decoded model, rig measurement
and pose plan, kept so that the live handler, the bakes and the command line decode and
measure a hand once, not every frame.

Keyed by armature, side and model: a rebuild gets a new key.  Emptied on file
load, on unregister and by :func:`clear` (after a build or a change of the
mapping), together with :mod:`.model_store`'s decoded models.
"""

from . import armature
from . import model_store
from .hand_props import mapping_from_props
from ...core.errors import ModelFileError

_HANDS = {}  # (object name, side, model key) -> (KinematicModel, RigHand, PosePlan)
_MAX_HANDS = 32


def clear(built=None):
    """Forget every built hand (models are decoded and rigs measured again on next use); after
    a build of ``built`` (an armature object), the decoded models its hands hold now stay: the
    build decoded them from what it stored (:func:`.model_store.prime`)."""
    _HANDS.clear()
    keep = {h.model_id for h in built.relaxed_hand.hands if h.model_id} if built is not None else ()
    model_store.clear_cache(keep)


def hand_state(obj, hand):
    """(KinematicModel, RigHand, PosePlan) of a built hand; raises RelaxedHandError with a sentence."""
    key = (obj.name, hand.side, hand.model_id)
    state = _HANDS.get(key) if hand.model_id else None
    if state is None:
        km = model_store.decode(hand.model_data, hand.model_id)
        rig_hand = armature.measure_hand(obj, mapping_from_props(hand))
        ok, why = model_store.fits(hand.model_fingerprint, rig_hand)
        if not ok:
            raise ModelFileError(f"The stored model no longer fits this rig ({why}); rebuild it.")
        state = (km, rig_hand, armature.PosePlan(obj, rig_hand, km.hand.tree))
        key = (obj.name, hand.side, hand.model_id or model_store._key(hand.model_data))
        if len(_HANDS) > _MAX_HANDS:
            _HANDS.clear()
        _HANDS[key] = state
    return state


def cached_state(obj, hand):
    """The hand's state if it is already decoded, else None (never decodes: for drawing)."""
    return _HANDS.get((obj.name, hand.side, hand.model_id)) if hand.model_id else None
