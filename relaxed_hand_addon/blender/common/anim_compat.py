"""F-curves and actions across Blender 4.5 (Action.fcurves) and 5.x (layers/strips/channelbags)."""


def action_fcurves(action, slot=None):
    """Every F-curve of an action (of ``slot`` only, when the action has slots and one is given)."""
    if action is None:
        return []
    if hasattr(action, "layers") and len(getattr(action, "layers", ())) > 0:
        out = []
        for layer in action.layers:
            for strip in layer.strips:
                for bag in getattr(strip, "channelbags", ()):
                    if slot is not None and getattr(bag, "slot", None) is not None and bag.slot != slot:
                        continue
                    out.extend(bag.fcurves)
        return out
    fcurves = getattr(action, "fcurves", None)
    return list(fcurves) if fcurves is not None else []


def object_fcurves(obj):
    """The F-curves that animate ``obj`` through its active action."""
    ad = obj.animation_data
    if ad is None or ad.action is None:
        return []
    return action_fcurves(ad.action, getattr(ad, "action_slot", None))


def find_object_fcurve(obj, data_path, index=0):
    """The F-curve of ``obj``'s active action for one channel, or None (a lookup, not a scan)."""
    ad = obj.animation_data
    action = ad.action if ad is not None else None
    if action is None:
        return None
    if len(getattr(action, "layers", ())) > 0:
        slot = getattr(ad, "action_slot", None)
        for layer in action.layers:
            for strip in layer.strips:
                if slot is not None and hasattr(strip, "channelbag"):
                    # The slot's own channelbag, asked for directly (the live handler asks every frame).
                    bag = strip.channelbag(slot)
                    fc = bag.fcurves.find(data_path, index=index) if bag is not None else None
                    if fc is not None:
                        return fc
                    continue
                for bag in getattr(strip, "channelbags", ()):
                    if slot is not None and getattr(bag, "slot", None) is not None and bag.slot != slot:
                        continue
                    fc = bag.fcurves.find(data_path, index=index)
                    if fc is not None:
                        return fc
        return None
    fcurves = getattr(action, "fcurves", None)
    return fcurves.find(data_path, index=index) if fcurves is not None else None


def bone_rotation_fcurves(obj):
    """(bone name, rotation property, F-curve) of every pose-bone rotation channel in the
    object's active action."""
    out = []
    for fc in object_fcurves(obj):
        path = fc.data_path
        prop = path.rsplit(".", 1)[-1]
        if path.startswith('pose.bones["') and prop.startswith("rotation_"):
            out.append((path[len('pose.bones["'):path.index('"]')], prop, fc))
    return out


def keyed_rotation_bones(obj):
    """Names of pose bones whose rotation is keyed in the object's active action."""
    return {name for name, _, _ in bone_rotation_fcurves(obj)}


def assign_action(obj, action, like=None):
    """Make ``action`` the object's active action, on the slot named like ``like``'s (5.x)."""
    ad = obj.animation_data or obj.animation_data_create()
    ad.action = action
    if hasattr(ad, "action_slot") and len(getattr(action, "slots", ())):
        wanted = getattr(like, "identifier", None)
        slot = next((s for s in action.slots if s.identifier == wanted), None) or action.slots[0]
        if ad.action_slot != slot:
            ad.action_slot = slot


def new_fcurve(obj, action, data_path, index, group):
    """Create an F-curve for ``obj`` in ``action`` on either action API."""
    if hasattr(action, "fcurves"):  # 4.x: the legacy API (first slot)
        return action.fcurves.new(data_path, index=index, action_group=group)
    from bpy_extras import anim_utils

    ad = obj.animation_data
    slot = ad.action_slot
    if slot is None:
        slot = action.slots[0] if len(action.slots) else action.slots.new(id_type="OBJECT", name=obj.name)
        ad.action_slot = slot
    bag = anim_utils.action_ensure_channelbag_for_slot(action, slot)
    fc = bag.fcurves.new(data_path, index=index)
    grp = bag.groups.get(group) if hasattr(bag.groups, "get") else None
    if grp is None:
        grp = next((g for g in bag.groups if g.name == group), None) or bag.groups.new(group)
    fc.group = grp
    return fc


def remove_fcurve(obj, action, fcurve):
    if hasattr(action, "fcurves"):
        action.fcurves.remove(fcurve)
        return
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                if fcurve in bag.fcurves[:]:
                    bag.fcurves.remove(fcurve)
                    return


def write_keys(fcurve, frames, values):
    """Keys in bulk (keyframe_points.add + foreach_set), linear between frames."""
    import numpy as np

    n = len(frames)
    fcurve.keyframe_points.add(n)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    co[1::2] = values
    fcurve.keyframe_points.foreach_set("co", co)
    fcurve.keyframe_points.foreach_set("interpolation", np.full(n, 1, dtype=np.int32))  # LINEAR
    fcurve.update()
