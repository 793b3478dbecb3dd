"""Reading an arm straight from its F-curves, for bakes of armatures nothing else moves.

A bake needs the forearm's pose and a few bones' rotations at every frame.  Evaluating the
scene for that (``frame_set``) re-evaluates everything in it, the character's deformed mesh
included: most of a kinematic bake's time (docs/performance.md).  When the
armature's bones are moved by its action alone (no constraints, drivers, NLA, parent or object
animation, no other add-on's frame handler, default bone inheritance), the same poses follow
from the F-curves and the rest bones by Blender's own rule (:mod:`..rig.posing`).  Whether
that holds is decided here, and every direct reading is checked against the scene itself at
the first, middle and last frame before it is used: where they differ the bake evaluates the
scene as before, so an unforeseen rig costs time, never a wrong pose.
"""

import functools
import math
from dataclasses import dataclass, field

import bpy
import numpy as np

from ...core.errors import RelaxedHandError
from ...core.pipeline import Track as CoreTrack, whole_frames
from ...rig import posing
from . import armature, built_hands
from .poser import StackedCapture
from .anim_compat import object_fcurves
from .handlers import frame_handlers_paused, ours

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


def fcurve_reader(scene, obj, pose_bones, basis_bones=()):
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

    def __init__(self, obj, pose_bones, basis_bones, held=None):
        """``held``: {bone: quaternion (w, x, y, z)} the rotation of a bone whose rotation no
        F-curve keys, in place of its current one (a live hand's bones hold the relaxed pose;
        the animator's is the one stored when it was turned on).  With no ``pose_bones`` only the
        bases of ``basis_bones`` are read (:meth:`bases`): their chains are not walked."""
        bones = obj.data.bones
        self.parent = {}  # of the bones on the chains only (a character has hundreds)
        for name in (*pose_bones, *basis_bones):
            b = bones[name]
            while b is not None and b.name not in self.parent:
                self.parent[b.name] = b.parent.name if b.parent else None
                b = b.parent if pose_bones else None
        self.order = posing.chain(self.parent, [*pose_bones, *basis_bones]) if pose_bones else list(basis_bones)
        self.pose_bones, self.basis_bones = list(pose_bones), list(basis_bones)
        self.reason = None
        for name in self.order if pose_bones else ():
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
            rotation = channel(name, _rotation_prop(mode))
            if held and name in held and all(fc is None for fc, _ in rotation):
                rotation, mode = [(None, float(v)) for v in held[name]], "QUATERNION"
            self.channels[name] = (location, rotation, channel(name, "scale"), mode)
        self.offsets = posing.rest_offsets(self.parent, self.rest, self.order) if pose_bones else {}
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
            elif len(fc.keyframe_points) == 1 and not len(fc.modifiers) and fc.extrapolation == "CONSTANT":
                out[:, i] = fc.keyframe_points[0].co[1]  # one key: the value at every frame
            else:
                evaluate = fc.evaluate
                out[:, i] = [evaluate(f) for f in frames]
        return out

    def _basis(self, name, frames):
        loc, rot, scale, mode = self.channels[name]
        R = posing.rotation_matrices(mode, self._values(rot, frames))
        return posing.basis_matrices(self._values(loc, frames), R, self._values(scale, frames))

    def bases(self, frames):
        """{bone: (T,3,3) rotation of its basis} of the basis bones at ``frames``."""
        frames = [float(f) for f in frames]
        out = {}
        for name in self.basis_bones:
            B = self.still[name] if name in self.still else self._basis(name, frames)
            out[name] = np.broadcast_to(posing.column_normalized(np.asarray(B)[..., :3, :3]), (len(frames), 3, 3))
        return out

    def read(self, frames):
        """({bone: (T,4,4) pose matrix, armature space}, {bone: (T,4,4) basis}) at ``frames``."""
        frames = [float(f) for f in frames]
        shape = (len(frames), 4, 4)
        basis = {name: self.still[name] if name in self.still else self._basis(name, frames) for name in self.order}
        poses = posing.pose_matrices(self.parent, self.rest, basis, self.pose_bones, self.offsets)
        return ({n: np.broadcast_to(poses[n], shape) for n in self.pose_bones},
                {n: np.broadcast_to(basis[n], shape) for n in self.basis_bones})


def close_enough(a, b, tol):
    for x, y in zip(a, b):
        if abs(x - y) > tol:
            return False
    return True


def flat(m):
    """A 3x3 mathutils matrix as 9 floats, row-major."""
    return (*m[0], *m[1], *m[2])


def capture_agrees(poser, captured, stacked, row):
    """Whether an F-curve reading's bones (a StackedCapture, at ``row``) are what ``captured``
    (:meth:`.poser.HandPoser.capture` of the evaluated frame) holds, as a bake's reading must
    be: what the pose is computed from, not the hand's own bones (just written, maybe not yet
    evaluated)."""
    mapped = {name for name, _ in poser.mapped}
    ev, ba = captured
    tol = CHECK_TOLERANCE
    return (all(close_enough(flat(m), stacked.evaluated[n][row].ravel().tolist(), tol) for n, m in ev.items() if n not in mapped)
            and all(close_enough(flat(m), stacked.basis[n][row].ravel().tolist(), tol) for n, m in ba.items()))


# --- the scene as tracks: a bake's frames, the live mode's frames ahead ------------------------


def forearm_pose(scene, obj_eval, poser):
    """:meth:`.poser.HandPoser.forearm_pose` in the scene's units."""
    return poser.forearm_pose(obj_eval, scene.unit_settings.scale_length or 1.0)


def evaluated_forearms(scene, obj, posers, frames, back_to):
    """Per poser in ``posers``, the forearm poses [(position, rotation)] at ``frames`` (sub-frames
    allowed) read from the evaluated scene (the view layer's depsgraph, each frame evaluated once
    for all hands), the add-on's handlers paused; then the scene put back at ``back_to``."""
    out = [[] for _ in posers]
    with frame_handlers_paused():
        try:
            for f in frames:
                whole = int(math.floor(f + 1e-9))
                scene.frame_set(whole, subframe=float(f - whole))
                obj_eval = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
                for poses, poser in zip(out, posers):
                    poses.append(forearm_pose(scene, obj_eval, poser))
        finally:
            scene.frame_set(back_to)
    return out


def direct_reader(scene, obj, poser, at, captured=None):
    """``read(frames)`` -> forearm poses at ``frames`` straight from the F-curves (see
    the module doc), or None where that does not apply or disagrees with ``at`` = (frame,
    position, rotation), the pose the depsgraph gave at the current frame (a check that costs no
    evaluation).  With ``captured`` (what :meth:`.poser.HandPoser.capture` gives at the current
    frame), it reads the bones a pose depends on too, and ``read.last()`` gives the last call's
    (frames, forearm rotations (T,3,3), StackedCapture), or None where the reading of those bones
    disagrees with ``captured`` (then nothing is prepared from it, see :mod:`..live.prepared_poses`)."""
    from ..common import scene_reading

    pose_bones, basis_bones = poser.direct_bones() if captured is not None else ([poser.forearm, poser.hand], [])
    reader, _ = fcurve_reader(scene, obj, pose_bones, basis_bones)
    if reader is None:
        return None
    unit = scene.unit_settings.scale_length or 1.0
    last = [None]

    def read(frames):
        poses, basis = reader.read(frames)
        if captured is not None:
            R, heads, stacked = poser.from_poses(reader.world, poses, basis)
            last[0] = (list(frames), R, stacked)
        else:
            R, heads = poser.forearm_poses(reader.world, poses)
        heads = heads * unit
        return [(heads[i], R[i]) for i in range(len(frames))]

    frame, position, rotation = at
    (seen_position, seen_rotation), = read([frame])
    if not scene_reading.agrees(seen_rotation, seen_position, rotation, position):
        return None
    agrees = captured is not None and capture_agrees(poser, captured, last[0][2], 0)
    read.last = lambda: last[0] if agrees else None
    return read


@dataclass
class SceneTrack:
    """What a bake reads off the scene for one hand, frame by frame."""

    side: str
    frames: np.ndarray  # evaluated frames (with sub-frames for dynamic bakes)
    times: np.ndarray
    positions: np.ndarray  # (T,3) wrist, metres, world
    rotations: np.ndarray  # (T,3,3) forearm frames, world
    captured: list = field(default_factory=list)  # at whole frames only (or a StackedCapture)
    key_frames: np.ndarray = None  # the whole frames keys are written at
    reading: str = ""  # how the scene was read: "direct" or "evaluated (the reason)"
    direct: object = None  # the checked direct reader (DirectPose) when "direct"
    tension: np.ndarray = None  # (K,23) per-DOF tensions at the whole frames, or None (relaxed)
    keys: np.ndarray = None  # (K,23) the keyed pose they hold
    colliders: tuple = ()  # core ColliderTracks at the whole frames
    skin: object = None  # the hand's collision shapes from its skin (core ContactShapes), or None

    @functools.cached_property
    def key_track(self):
        """The whole frames as the frame pipeline's :class:`core.pipeline.Track` (made once: the
        bake's planning, the live cache's check and the solve all read it)."""
        at = whole_frames(self.frames)
        return CoreTrack(self.key_frames, self.times[at], self.positions[at], self.rotations[at], self.tension,
                         self.keys, self.colliders, self.skin)


def read_subframes(scene, obj, states, wanted, start, direct=None):
    """Forearm poses at sub-frames: ``wanted`` maps a hand's index to {frame: [sub-frame numbers
    inside the step ending at it]} (a :class:`core.pipeline.FramePlan`'s); returns the same shape with
    [(time, position, rotation)].  Each sub-frame is evaluated once for all hands, or read
    straight from the F-curves with ``direct`` (a checked :class:`.DirectPose`)."""
    fps = scene.render.fps / scene.render.fps_base
    unit = scene.unit_settings.scale_length or 1.0
    at = sorted({f for per_hand in wanted.values() for subs in per_hand.values() for f in subs})
    out = {i: {k: [] for k in per_hand} for i, per_hand in wanted.items()}
    if direct is not None:
        poses, basis = direct.read(at)
        read = {i: states[i][3].from_poses(direct.world, poses, basis)[:2] for i in wanted}
        row = {f: j for j, f in enumerate(at)}
        for i, per_hand in wanted.items():
            R, heads = read[i]
            for k, subs in per_hand.items():
                out[i][k] = [((f - start) / fps, heads[row[f]] * unit, R[row[f]]) for f in subs]
        return out
    read = evaluated_forearms(scene, obj, [states[i][3] for i in wanted], at, scene.frame_current)
    row = {f: j for j, f in enumerate(at)}
    for (i, per_hand), poses in zip(wanted.items(), read):
        for k, subs in per_hand.items():
            out[i][k] = [((f - start) / fps, *poses[row[f]]) for f in subs]
    return out


def _direct_reading(scene, obj, states, frames, whole):
    """(DirectPose, per hand (rotations, heads, StackedCapture at the whole frames)) read
    straight from the F-curves, or (None, reason) where that does not apply or disagrees with
    the evaluated scene at the first, middle or last frame (see the module doc)."""
    pose_bones, basis_bones = set(), set()
    for _, _, _, poser in states:
        p, b = poser.direct_bones()
        pose_bones |= set(p)
        basis_bones |= set(b)
    reader, reason = fcurve_reader(scene, obj, sorted(pose_bones), sorted(basis_bones))
    if reader is None:
        return None, reason
    poses, basis = reader.read(frames)
    keys = np.nonzero(whole_frames(frames))[0]
    per_hand = []
    for _, _, _, poser in states:
        R, heads, stacked = poser.from_poses(reader.world, poses, basis)
        stacked = StackedCapture({n: a[keys] for n, a in stacked.evaluated.items()},
                                          {n: a[keys] for n, a in stacked.basis.items()}, len(keys))
        per_hand.append((R, heads, stacked))
    checks = sorted({0, len(whole) // 2, len(whole) - 1})
    for j in checks:
        f = int(whole[j])
        scene.frame_set(f)
        obj_eval = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        row = int(np.nonzero(np.abs(frames - f) < 1e-9)[0][0])
        for (_, _, _, poser), (R, heads, stacked) in zip(states, per_hand):
            ev, ba = poser.capture(obj, obj_eval)
            head = obj_eval.matrix_world @ obj_eval.pose.bones[poser.hand].head
            errors = [np.max(np.abs(np.array(ev[n]) - stacked.evaluated[n][j])) for n in ev]
            errors += [np.max(np.abs(np.array(ba[n]) - stacked.basis[n][j])) for n in ba]
            if not (agrees(R[row], heads[row], poser.forearm_frame(obj_eval), head)
                    and max(errors, default=0.0) <= CHECK_TOLERANCE):
                return None, f"reading the F-curves disagreed with the scene at frame {f}"
    return reader, per_hand


def read_tracks_steps(scene, obj, hands, start, end, *, substeps=1):
    """Read the scene at every frame from ``start`` to ``end`` (and ``substeps`` - 1 sub-frames
    after each), straight from the F-curves where that agrees with the scene, else by evaluating
    it: yields the fraction done after each frame; returns (tracks, states): a
    :class:`SceneTrack` and (hand, model, rig hand, poser) per hand.  Pose data for the keys is
    captured at whole frames only."""
    fps = scene.render.fps / scene.render.fps_base
    unit = scene.unit_settings.scale_length or 1.0
    whole = np.arange(start, end + 1)
    frames = np.concatenate([f + np.arange(substeps) / substeps for f in whole[:-1]] + [whole[-1:]])
    tracks = []
    states = []
    for hand in hands:
        km, rig_hand, poser = built_hands.built_hand(obj, hand)
        states.append((hand, km, rig_hand, poser))
        tracks.append(SceneTrack(hand.side, frames, (frames - start) / fps, np.empty((len(frames), 3)),
                            np.empty((len(frames), 3, 3))))
    original_frame = scene.frame_current
    for t in tracks:
        t.key_frames = whole
    try:
        reader, direct = _direct_reading(scene, obj, states, frames, whole)
    finally:
        scene.frame_set(original_frame)
    if reader is not None:
        for t, (R, heads, stacked) in zip(tracks, direct):
            t.rotations[:] = R
            t.positions[:] = heads * unit
            t.captured = stacked
            t.reading, t.direct = "direct", reader
        yield 1.0
        return checked_tracks(tracks), states
    for t in tracks:
        t.reading = f"evaluated ({direct})"
    # Per frame only mathutils copies are kept; numpy takes them all at the end.
    frames_read = [[] for _ in tracks]
    heads_read = [[] for _ in tracks]
    try:
        for n, f in enumerate(frames):
            i = int(np.floor(f + 1e-9))
            scene.frame_set(i, subframe=float(f - i))
            obj_eval = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
            at_frame = abs(f - i) < 1e-9
            for k, (track, (hand, km, rig_hand, poser)) in enumerate(zip(tracks, states)):
                frames_read[k].append(poser.forearm_frame(obj_eval))
                heads_read[k].append(obj_eval.matrix_world @ obj_eval.pose.bones[rig_hand.mapping.hand].head)
                if at_frame:
                    track.captured.append(poser.capture(obj, obj_eval))
            if at_frame:
                yield (i - start + 1) / len(whole)
    finally:
        scene.frame_set(original_frame)
    for k, t in enumerate(tracks):
        t.rotations[:] = armature.matrices_to_array(frames_read[k])
        t.positions[:] = armature.vectors_to_array(heads_read[k]) * unit
    return checked_tracks(tracks), states


def checked_tracks(tracks):
    for t in tracks:
        if not (np.all(np.isfinite(t.rotations)) and np.all(np.isfinite(t.positions))):
            raise RelaxedHandError(f"The {t.side} forearm has a non-finite pose in the frame range.")
    return tracks



__all__ = ["CHECK_TOLERANCE", "DirectPose", "SceneTrack", "agrees", "capture_agrees", "close_enough", "direct_reader", "evaluated_forearms", "flat", "forearm_pose",
           "fcurve_reader", "read_subframes", "read_tracks_steps", "why_not"]
