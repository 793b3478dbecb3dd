"""Keeping the original armature in step where Blender does not: a render's own depsgraph, and
saving a file with live hands (it holds the animator's pose, not the relaxed one)."""

from mathutils import Quaternion

from ..common import pose_writing
from ..common.anim_compat import action_fcurves, bone_rotation_fcurves, object_fcurves
from ..session import snapshot_of


def live_armatures(scene):
    """The scene's writable armatures with at least one live hand (a linked, non-overridden
    armature is read-only: nothing can be written to it)."""
    for obj in scene.objects:
        settings = getattr(obj, "relaxed_hand", None) if obj.type == "ARMATURE" else None
        if settings is None or not any(h.enabled for h in settings.hands):
            continue
        if obj.library is not None and obj.override_library is None:
            continue
        yield obj


def _animated_channels(obj):
    """(data path, index) of every channel the object's animation drives: its action's
    F-curves and those of its NLA strips' actions."""
    ad = obj.animation_data
    channels = {(fc.data_path, fc.array_index) for fc in object_fcurves(obj)}
    for track in (ad.nla_tracks if ad is not None else ()):
        for strip in track.strips:
            channels |= {(fc.data_path, fc.array_index) for fc in action_fcurves(strip.action)}
    return sorted(channels)


def _is_array(value):
    return hasattr(value, "__len__") and not isinstance(value, str)


def _write_channel(obj, data_path, index, value):
    """Set ``obj``'s channel ``data_path``[index] (an F-curve's target) to ``value``."""
    if data_path.endswith('"]'):  # a custom property: owner["name"]
        cut = data_path.rindex('["')
        owner = obj.path_resolve(data_path[:cut]) if cut else obj
        key = data_path[cut + 2:-2]
        current = owner[key]
        if _is_array(current):
            current[index] = value
        else:
            owner[key] = type(current)(value)
        return
    owner_path, _, prop = data_path.rpartition(".")
    owner = obj.path_resolve(owner_path) if owner_path else obj
    current = getattr(owner, prop)
    if _is_array(current):
        current[index] = value
    else:
        setattr(owner, prop, type(current)(value))


def sync_animation(obj, obj_eval):
    """Copy this depsgraph's animated values into the original armature.

    A render evaluates a depsgraph of its own and, unlike the viewport's, does
    not write animated values back to the original data.  Posing the hand
    writes original data, and the render then re-copies the whole armature
    from it: without this its arms would be at the viewport's frame."""
    for path, index in _animated_channels(obj):
        try:
            value = obj_eval.path_resolve(path)
            if _is_array(value):
                value = value[index]
            _write_channel(obj, path, index, value)
        except (AttributeError, KeyError, IndexError, TypeError, ValueError):
            continue  # a channel whose target is gone: Blender ignores it too


def resync_to_frame(scene):
    """After a render, give the live armatures their animated values at the viewport's frame."""
    frame = scene.frame_current + scene.frame_subframe
    for obj in live_armatures(scene):
        for fc in object_fcurves(obj):
            if fc.mute:
                continue
            try:
                _write_channel(obj, fc.data_path, fc.array_index, fc.evaluate(frame))
            except (AttributeError, KeyError, IndexError, TypeError, ValueError):
                continue


def animators_pose(scene):
    """Put the animator's pose back on every live hand: keyed rotations as their F-curves give
    them at this frame, unkeyed ones from the toggle-on snapshot.  Used around saving, so a file
    saved with the passive hand on holds the animator's pose (and opens with it where the
    extension is not installed)."""
    frame = scene.frame_current + scene.frame_subframe
    for obj in live_armatures(scene):
        names = set()
        channels = bone_rotation_fcurves(obj)
        keyed = {name for name, _, _ in channels}
        for hand in obj.relaxed_hand.hands:
            if not hand.enabled:
                continue
            base = snapshot_of(hand.snapshot)
            names |= set(base)
            for name, q in base.items():
                pb = obj.pose.bones.get(name)
                if pb is not None and name not in keyed:
                    pose_writing.set_basis(pb, Quaternion(q))
        for name, prop, fc in channels:
            pb = obj.pose.bones.get(name)
            if name in names and pb is not None and not fc.mute:
                getattr(pb, prop)[fc.array_index] = fc.evaluate(frame)


__all__ = ["animators_pose", "live_armatures", "resync_to_frame", "sync_animation"]
