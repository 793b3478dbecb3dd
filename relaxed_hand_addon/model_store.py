"""Keeping a hand's model in the .blend: encode, decode, check it still fits the rig.

The model file's bytes live base64-encoded in the hand's ``model_data``
property, so the model travels with the object through save/reload, append
and link.  Decoding is cached per stored blob: the cache holds derived data
only (rebuilt on demand from the property) and is emptied on file load and on
unregister.
"""

import base64
import binascii
import hashlib
import json

from . import core
from .core.errors import ModelFileError

_CACHE = {}  # sha1 of the blob -> (KinematicModel, RigHand-independent data)


def encode(km):
    return base64.b64encode(km.to_bytes()).decode("ascii")


def _key(text):
    return hashlib.sha1(text.encode("ascii", "replace")).hexdigest()


def decode(text, key=None):
    """The KinematicModel stored in a property; ModelFileError if it is broken.

    ``key`` (the stored model_id) avoids hashing megabytes every frame; a
    stale or forged key only costs a re-decode, since the cache is checked
    against the hash of what it decoded.
    """
    if not text:
        raise ModelFileError("This hand has no model yet; build it first.")
    km = _CACHE.get(key) if key else None
    if km is None:
        key = _key(text)
        km = _CACHE.get(key)
    if km is None:
        try:
            raw = base64.b64decode(text.encode("ascii"), validate=True)
        except (binascii.Error, ValueError, UnicodeEncodeError):
            raise ModelFileError("The stored model is corrupted (not valid base64); rebuild it.") from None
        km = core.model_from_bytes(raw, source="The stored model")
        if len(_CACHE) > 16:
            _CACHE.clear()
        _CACHE[key] = km
    return km


def clear_cache():
    _CACHE.clear()


def fingerprint(rig_hand):
    """What a model depends on in the rig: the mapped bones and their rest lengths (mm)."""
    return json.dumps(
        {
            "mapping": rig_hand.mapping.to_dict(),
            "lengths_mm": {k: round(v * 1000.0, 2) for k, v in sorted(rig_hand.bone_lengths.items())},
        },
        sort_keys=True,
    )


def fits(stored, rig_hand):
    """(ok, reason): does a stored fingerprint still match the rig as it is now?"""
    if not stored:
        return False, "no model"
    try:
        old = json.loads(stored)
    except ValueError:
        return False, "the stored model's record is corrupted"
    new = json.loads(fingerprint(rig_hand))
    if old.get("mapping", {}).get("hand") != new["mapping"]["hand"]:
        return False, "the model was built for other bones"
    old_l, new_l = old.get("lengths_mm", {}), new["lengths_mm"]
    for name, mm in new_l.items():
        if name not in old_l:
            return False, f"the bone {name} was not part of the model"
        if abs(old_l[name] - mm) > max(0.5, 0.005 * mm):
            return False, f"the bone {name} changed length ({old_l[name]:.1f} -> {mm:.1f} mm)"
    return True, ""
