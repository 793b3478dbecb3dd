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


def keyed_rotation_bones(obj):
    """Names of pose bones whose rotation is keyed in the object's active action."""
    out = set()
    for fc in object_fcurves(obj):
        path = fc.data_path
        if path.startswith('pose.bones["') and path.rsplit(".", 1)[-1].startswith("rotation_"):
            out.add(path[len('pose.bones["'):path.index('"]')])
    return out
