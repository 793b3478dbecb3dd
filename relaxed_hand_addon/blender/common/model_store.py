"""Keeping a hand's model in the .blend: encode, decode, check it still fits the rig.

The model file's bytes live in a custom property (``MODEL_PROPERTY``, raw bytes) of a
hidden text datablock (".relaxed_hand <key>") that the hand points to, and the hand keeps
their SHA-1 (``model_id``).  Not in a property of the rig: Blender copies an object's
properties (and its armature's) into the evaluated copy every time a pose bone changes,
which with megabytes of model made every posed frame cost milliseconds.  Through the
pointer the model travels with the rig through save/reload, append and link.  Raw bytes,
not text: reading them is a copy, where the base64 lines earlier versions wrote into the
text's body took over ten times longer to join and decode; such texts are still read (and
replaced by the binary form on the next build).  Decoded models are kept per stored blob in
the session registry: derived data only (rebuilt on demand from the text), emptied on file
load and on unregister.
"""

import base64
import binascii
import hashlib
import json

from ... import core
from ...core.errors import ModelFileError
from ..session import MAX_MODELS, SESSION

TEXT_PREFIX = ".relaxed_hand "  # the leading dot keeps it out of most ID menus
MODEL_PROPERTY = "relaxed_hand_model"  # the text's custom property holding the model file's bytes
NOTE = ("Relaxed Hand: the stored model of a hand of {rig} ({size:.1f} MB), in this text's custom property "
        "'" + MODEL_PROPERTY + "'. Rebuild the hand to change it; do not edit or delete this text.\n")


def read_blob(hand):
    """The stored model file's bytes of a hand's property group (b"" when none); a text of
    base64 lines (earlier versions) is decoded, ModelFileError if it is not valid base64."""
    text = hand.model_text
    if text is None:
        return b""
    raw = text.get(MODEL_PROPERTY)
    if raw is not None:
        if not isinstance(raw, bytes):
            raise ModelFileError(f"The stored model in the text {text.name!r} is not binary data; rebuild the hand.")
        return raw
    legacy = text.as_string().replace("\n", "")
    if not legacy:
        return b""
    try:
        return base64.b64decode(legacy.encode("ascii"), validate=True)
    except (binascii.Error, ValueError, UnicodeEncodeError):
        raise ModelFileError("The stored model is corrupted (not valid base64); rebuild it.") from None


def write_blob(hand, blob):
    """Store ``blob`` (a model file's bytes; b"" removes it); sets the hand's model_id."""
    import bpy

    old = hand.model_text
    key = blob_key(blob) if blob else ""
    if old is not None and key and hand.model_id == key and old.get(MODEL_PROPERTY) == blob:
        return  # the same model, stored intact
    if blob:
        text = bpy.data.texts.new(TEXT_PREFIX + key[:12])
        text.use_fake_user = False  # kept by the hand that points to it, removed with it
        rig = hand.id_data.name if hand.id_data is not None else "an armature"
        text.from_string(NOTE.format(rig=rig, size=len(blob) / 1e6))
        text[MODEL_PROPERTY] = blob
        hand.model_text = text
    else:
        hand.model_text = None
    hand.model_id = key
    if old is not None and old.users == 0 and old.library is None:
        bpy.data.texts.remove(old)


def encode(km):
    """The bytes a hand stores for ``km`` (its model file)."""
    return km.to_bytes()


def blob_key(blob):
    return hashlib.sha1(blob).hexdigest()


def decode(blob, key=None):
    """The KinematicModel of a stored model's bytes; ModelFileError if it is broken.

    ``key`` (the stored model_id) avoids hashing megabytes every frame; a
    stale or forged key only costs a re-decode, since the cache is checked
    against the hash of what it decoded.
    """
    if not blob:
        raise ModelFileError("This hand has no model yet; build it first.")
    km = SESSION.models.get(key) if key else None
    if km is None:
        key = blob_key(blob)
        km = SESSION.models.get(key)
    if km is None:
        km = core.model_from_bytes(blob, source="The stored model")
        if len(SESSION.models) > MAX_MODELS:
            SESSION.models.clear()
        SESSION.models[key] = km
    return km


def prime(blob, key):
    """Decode a model just stored (``blob``, its ``key``) into the cache and set up what its
    bakes and previews use (the statics tree, the driven MuJoCo model): the first bake or
    preview after a build then starts at once, with the very objects a decode after reopening
    the file would make (the file's model, not the build's, whose grid is not yet float32)."""
    km = decode(blob, key)
    km.hand.tree  # noqa: B018 - built on first use
    km.hand.compiled("free")
    return km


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
