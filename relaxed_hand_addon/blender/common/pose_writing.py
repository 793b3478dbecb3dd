"""Writing poses into pose bones: a bone's rotation in its own rotation mode, sign-continuous,
through raw arrays and one tag (the live handler), or into the evaluated copy too (the poses
prepared before a frame's evaluation)."""

from mathutils import Quaternion


def get_basis(pb):
    """A pose bone's local rotation as a Quaternion, whatever its rotation mode."""
    if pb.rotation_mode == "QUATERNION":
        return pb.rotation_quaternion.copy()
    if pb.rotation_mode == "AXIS_ANGLE":
        w = pb.rotation_axis_angle
        return Quaternion((w[1], w[2], w[3]), w[0])
    return pb.rotation_euler.to_quaternion()


def rotation_channels(pb):
    """(property name, channel count) of a pose bone's rotation in its rotation mode."""
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion", 4
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", 4
    return "rotation_euler", 3


def set_basis(pb, quat):
    """Write a Quaternion into a pose bone in its own rotation mode."""
    prop, values = _basis_values(pb, quat)
    setattr(pb, prop, values)


def _continuous(quat, current):
    """``quat`` (w, x, y, z) as a tuple, its sign flipped where that keeps it on the side of the
    ``current`` quaternion's (what is there), so nothing interpolates the long way round."""
    w, x, y, z = quat
    a, b, c, d = current
    if w * a + x * b + y * c + z * d < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


def _basis_values(pb, quat):
    """(property name, values) that put Quaternion ``quat`` into a pose bone in its rotation mode."""
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion", _continuous(quat, pb.rotation_quaternion)
    if mode == "AXIS_ANGLE":
        axis, angle = quat.to_axis_angle()
        return "rotation_axis_angle", (angle, axis[0], axis[1], axis[2])
    return "rotation_euler", tuple(quat.to_euler(mode, pb.rotation_euler))


def write_bases(obj, bases):
    """Write {bone: Quaternion} local rotations into ``obj``'s pose bones (as :func:`set_basis`
    does each) and tag the armature once.

    Setting a pose bone's rotation through RNA tags the object and queues a
    notifier at every write; the live handler writes a whole hand each frame,
    so it sets the raw arrays and tags the object once.
    Any tag of the original copies it into the evaluated object, which then
    re-evaluates whole (its pose, and what depends on it: deformed meshes,
    other objects' constraints and drivers).  RNA's own pose update tags
    geometry too, which costs more for the same evaluated result, so the
    object's transform is tagged instead (a test reads the same frame's
    evaluated pose and deformed mesh; docs/performance.md has the figures).
    """
    bones = obj.pose.bones
    for name, quat in bases.items():
        _, raw, values = _raw_values(bones[name], quat)
        raw.foreach_set(values)
    if bases:
        obj.update_tag(refresh={"OBJECT"})


def _raw_values(pb, quat):
    """(property, its raw array, values) that put ``quat`` (a Quaternion or (w, x, y, z)) into
    pose bone ``pb`` in its rotation mode.  A quaternion bone's raw array is read and written in
    place (no mathutils wrapper per bone: half the cost of a hand's write), the sign kept
    continuous with what is there."""
    if pb.rotation_mode == "QUATERNION":
        raw = pb.path_resolve("rotation_quaternion", False)
        w, x, y, z = quat
        a, b, c, d = raw[:]
        return "rotation_quaternion", raw, (-w, -x, -y, -z) if w * a + x * b + y * c + z * d < 0.0 else (w, x, y, z)
    prop, values = _basis_values(pb, quat if isinstance(quat, Quaternion) else Quaternion(quat))
    return prop, pb.path_resolve(prop, False), values


def write_prepared(obj, obj_eval, bases):
    """Write {bone: (w, x, y, z)} local rotations into ``obj``'s pose bones and into the same
    bones of its evaluated copy ``obj_eval``, tagging nothing: before a frame is evaluated, the
    evaluated armature is then posed with them without being copied again from the original
    (see :mod:`..live.prepared_poses`), and a later copy (an edit tags the rig) copies the same values.
    Bone by bone, as :func:`write_bases`: a collection's ``foreach_set`` over every bone
    would be fewer calls, but it updates the armature as RNA does (measured: a copy and a second
    evaluation of the frame).  Returns {bone: (property, values as the evaluated bone holds
    them)}, for :func:`held_prepared`."""
    bones, eval_bones = obj.pose.bones, obj_eval.pose.bones
    held = {}
    for name, quat in bases.items():
        prop, raw, values = _raw_values(bones[name], quat)
        raw.foreach_set(values)
        target = eval_bones[name].path_resolve(prop, False)
        target.foreach_set(values)
        held[name] = (prop, target[:])
    return held


def held_prepared(obj_eval, held):
    """Whether the evaluated bones hold exactly what :func:`write_prepared` wrote (a keyed
    bone's F-curve, or a copy from an original something else changed, shows here)."""
    eval_bones = obj_eval.pose.bones
    return all(getattr(eval_bones[name], prop)[:] == values for name, (prop, values) in held.items())


__all__ = ["get_basis", "held_prepared", "rotation_channels", "set_basis", "write_bases", "write_prepared"]
