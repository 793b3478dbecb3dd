"""Keeping a hand's model in the .blend: encode, decode, check it still fits the rig.

The model file's bytes live base64-encoded in a hidden text datablock
(".relaxed_hand <key>") that the hand points to, and the hand keeps its
SHA-1 (``model_id``).  Not in a property of the rig: Blender copies an
object's properties (and its armature's) into the evaluated copy every time
a pose bone changes, which with megabytes of model made every posed frame
cost milliseconds.  Through the pointer the model travels with the rig
through save/reload, append and link.  Decoding is cached per stored blob:
the cache holds derived data only (rebuilt on demand from the text) and is
emptied on file load and on unregister.
"""

import base64
import binascii
import hashlib
import json

from .. import core
from ..core.errors import ModelFileError

_CACHE = {}  # sha1 of the blob -> (KinematicModel, RigHand-independent data)


TEXT_PREFIX = ".relaxed_hand "  # the leading dot keeps it out of most ID menus
LINE = 4096  # characters per text line (Blender's text datablock is built of lines)


def read_blob(hand):
    """The stored model text of a hand's property group ("" when none)."""
    text = hand.model_text
    return text.as_string().replace("\n", "") if text is not None else ""


def write_blob(hand, blob):
    """Store ``blob`` as the hand's model ("" removes it); sets the hand's model_id."""
    import bpy

    old = hand.model_text
    key = _key(blob) if blob else ""
    if old is not None and key and hand.model_id == key and read_blob(hand) == blob:
        return  # the same model, stored intact
    if blob:
        text = bpy.data.texts.new(TEXT_PREFIX + key[:12])
        text.use_fake_user = False  # kept by the hand that points to it, removed with it
        text.from_string("\n".join(blob[k:k + LINE] for k in range(0, len(blob), LINE)))
        hand.model_text = text
    else:
        hand.model_text = None
    hand.model_id = key
    if old is not None and old.users == 0 and old.library is None:
        bpy.data.texts.remove(old)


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


def prime(text, key):
    """Decode a model just stored (``text``, its ``key``) into the cache and set up what its
    bakes and previews use (the statics tree, the driven MuJoCo model): the first bake or
    preview after a build then starts at once, with the very objects a decode after reopening
    the file would make (the file's model, not the build's, whose grid is not yet float32)."""
    km = decode(text, key)
    km.hand.tree  # noqa: B018 - built on first use
    km.hand.compiled("free")
    return km


def clear_cache(keep=()):
    """Forget the decoded models but those of the keys in ``keep``."""
    for key in [k for k in _CACHE if k not in keep]:
        del _CACHE[key]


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
