"""Reading an arm straight from its F-curves, for bakes of armatures nothing else moves.

A bake needs the forearm's pose and a few bones' rotations at every frame.  Evaluating the
scene for that (``frame_set``) re-evaluates everything in it, the character's deformed mesh
included: about 0.5-0.7 ms a frame on the sample scene, most of a kinematic bake.  When the
armature's bones are moved by its action alone (no constraints, drivers, NLA, parent or object
animation, no other add-on's frame handler, default bone inheritance), the same poses follow
from the F-curves and the rest bones by Blender's own rule (:mod:`..rig.posing`).  Whether
that holds is decided here, and every direct reading is checked against the scene itself at
the first, middle and last frame before it is used: where they differ the bake evaluates the
scene as before, so an unforeseen rig costs time, never a wrong pose.
"""

import bpy
import numpy as np

from ..rig import posing
from .anim_compat import object_fcurves
from .handler_pause import ours

# Object channels whose animation moves the armature as a whole.
OBJECT_TRANSFORMS = ("location", "rotation_euler", "rotation_quaternion", "rotation_axis_angle", "scale",
                     "delta_location", "delta_rotation_euler", "delta_rotation_quaternion", "delta_scale")
# A direct reading agrees with the scene's to single precision (mathutils works in floats).
CHECK_TOLERANCE = 1e-4


def why_not(scene, obj):
    """None where the armature's bones follow from its action alone; else the reason, one
    phrase (the bake's report gives it)."""
    if obj.parent is not None:
        return "the armature has a parent"
    if len(obj.constraints):
        return "the armature has object constraints"
    if obj.data.pose_position != "POSE":
        return "the armature is in its rest position"
    if any(len(pb.constraints) for pb in obj.pose.bones):
        return "bones have constraints"
    handlers = bpy.app.handlers
    if any(not ours(h) for h in (*handlers.frame_change_pre, *handlers.frame_change_post)):
        return "another add-on or script has a frame handler"
    if scene.render.frame_map_old != scene.render.frame_map_new:
        return "the scene remaps time"
    ad = obj.animation_data
    if ad is None:
        return None
    if len(ad.drivers):
        return "the armature has drivers"
    if len(ad.nla_tracks):
        return "the armature has NLA tracks"
    if getattr(ad, "action_influence", 1.0) != 1.0 or getattr(ad, "action_blend_type", "REPLACE") != "REPLACE":
        return "the action is blended"
    if any(fc.data_path in OBJECT_TRANSFORMS for fc in object_fcurves(obj)):
        return "the armature object itself is animated"
    return None


def reader(scene, obj, pose_bones, basis_bones=()):
    """(:class:`DirectPose` of these bones, None) where the armature's bones can be read from its
    F-curves; else (None, the reason)."""
    reason = why_not(scene, obj)
    if reason is not None:
        return None, reason
    direct = DirectPose(obj, pose_bones, basis_bones)
    return (None, direct.reason) if direct.reason is not None else (direct, None)


def agrees(rotation, position, rotation_seen, position_seen):
    """Whether a forearm pose read from the F-curves (3x3 rotation, wrist position) is the one
    the evaluated scene gives, to CHECK_TOLERANCE (the position relative to its size, at least
    one unit)."""
    position_seen = np.asarray(position_seen, dtype=float)
    size = max(1.0, float(np.max(np.abs(position_seen))))
    return bool(np.max(np.abs(np.asarray(rotation) - np.asarray(rotation_seen))) <= CHECK_TOLERANCE
                and np.max(np.abs(np.asarray(position) - position_seen)) / size <= CHECK_TOLERANCE)


def _path(name, prop):
    return f'pose.bones["{bpy.utils.escape_identifier(name)}"].{prop}'


def _rotation_prop(mode):
    return {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")


class DirectPose:
    """The pose matrices of ``pose_bones`` and the bases of ``basis_bones`` at any frames, from
    the active action's F-curves; ``reason`` is set (and nothing can be read) when a bone on the
    chains does not inherit the default way."""

    def __init__(self, obj, pose_bones, basis_bones):
        bones = obj.data.bones
        self.parent = {}  # of the bones on the chains only (a character has hundreds)
        for name in (*pose_bones, *basis_bones):
            b = bones[name]
            while b is not None and b.name not in self.parent:
                self.parent[b.name] = b.parent.name if b.parent else None
                b = b.parent
        self.order = posing.chain(self.parent, [*pose_bones, *basis_bones])
        self.pose_bones, self.basis_bones = list(pose_bones), list(basis_bones)
        self.reason = None
        for name in self.order:
            b = bones[name]
            if not b.use_inherit_rotation or b.inherit_scale != "FULL" or not b.use_local_location:
                self.reason = f"the bone {name!r} does not inherit its parent's rotation and scale the default way"
                return
        self.rest = {n: np.array(bones[n].matrix_local, dtype=float) for n in self.order}
        self.world = np.array(obj.matrix_world, dtype=float)
        curves = {}
        for fc in object_fcurves(obj):
            muted = fc.mute or (fc.group is not None and fc.group.mute)
            if not muted:
                curves[(fc.data_path, fc.array_index)] = fc
        def channel(name, prop):
            """[(F-curve or None, the value when unkeyed)] of one property of a pose bone."""
            values = getattr(obj.pose.bones[name], prop)
            return [(curves.get((_path(name, prop), i)), float(v)) for i, v in enumerate(values)]

        self.channels = {}  # bone -> (location, rotation, scale channels, rotation mode)
        for name in self.order:
            mode = obj.pose.bones[name].rotation_mode
            # A connected bone's head stays on its parent's tail: Blender ignores its location.
            location = [(None, 0.0)] * 3 if bones[name].use_connect else channel(name, "location")
            self.channels[name] = (location, channel(name, _rotation_prop(mode)), channel(name, "scale"), mode)
        self.offsets = posing.rest_offsets(self.parent, self.rest, self.order)
        # A bone none of whose channels is keyed has one basis at every frame: computed once,
        # for all such bones of one rotation mode together.
        still = {}
        for name, (loc, rot, scale, mode) in self.channels.items():
            if all(fc is None for fc, _ in (*loc, *rot, *scale)):
                still.setdefault(mode, []).append(name)
        self.still = {}
        for mode, names in still.items():
            static = [[[v for _, v in c] for c in self.channels[n][:3]] for n in names]
            R = posing.rotation_matrices(mode, [rot for _, rot, _ in static])
            B = posing.basis_matrices([loc for loc, _, _ in static], R, [scale for _, _, scale in static])
            self.still.update(zip(names, B))

    def _values(self, channel, frames):
        out = np.empty((len(frames), len(channel)))
        for i, (fc, static) in enumerate(channel):
            if fc is None:
                out[:, i] = static
            else:
                evaluate = fc.evaluate
                out[:, i] = [evaluate(f) for f in frames]
        return out

    def _basis(self, name, frames):
        loc, rot, scale, mode = self.channels[name]
        R = posing.rotation_matrices(mode, self._values(rot, frames))
        return posing.basis_matrices(self._values(loc, frames), R, self._values(scale, frames))

    def read(self, frames):
        """({bone: (T,4,4) pose matrix, armature space}, {bone: (T,4,4) basis}) at ``frames``."""
        frames = [float(f) for f in frames]
        shape = (len(frames), 4, 4)
        basis = {name: self.still[name] if name in self.still else self._basis(name, frames) for name in self.order}
        poses = posing.pose_matrices(self.parent, self.rest, basis, self.pose_bones, self.offsets)
        return ({n: np.broadcast_to(poses[n], shape) for n in self.pose_bones},
                {n: np.broadcast_to(basis[n], shape) for n in self.basis_bones})


__all__ = ["CHECK_TOLERANCE", "DirectPose", "agrees", "reader", "why_not"]
