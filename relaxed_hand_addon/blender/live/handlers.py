"""Live mode: the frame handlers that set the mapped bones from the forearm's orientation.

``frame_change_post`` reads the forearm through the depsgraph it is given
(evaluated data, so final renders see it too), looks the relaxed pose up in
the hand's kinematic model and writes the mapped pose bones, blended with the
animator's own pose by the hand's influence.  Turning a hand off restores the
animator's pose; nothing is keyed.  A dynamic hand's state comes from :mod:`.dynamic`; the
poses prepared before a frame's evaluation from :mod:`.prepared_poses`; a render's and a
save's bookkeeping from :mod:`.syncing`.
"""

import functools
import json
import math
import threading

import bpy
from bpy.app.handlers import persistent
from mathutils import Quaternion

from . import dynamic, prepared_poses, resting, simulation_cache, syncing, tensed
from ..common import pose_writing, tension
from ..common.anim_compat import find_object_fcurve, keyed_rotation_bones
from ..common.built_hands import built_hand
from ..session import SESSION, snapshot_of


def snapshot(obj, hand, rig_hand):
    data = {name: list(pose_writing.get_basis(obj.pose.bones[name])) for name in rig_hand.mapping.bones()[1:]
            if name in obj.pose.bones}
    hand.snapshot = json.dumps(data)


def restore(obj, hand):
    """Put back the animator's pose of unkeyed mapped bones (keyed ones re-evaluate)."""
    if not hand.snapshot:
        return
    try:
        data = json.loads(hand.snapshot)
    except ValueError:
        data = {}
    keyed = keyed_rotation_bones(obj)
    for name, q in data.items():
        pb = obj.pose.bones.get(name)
        if pb is not None and name not in keyed:
            pose_writing.set_basis(pb, Quaternion(q))
    hand.snapshot = ""


def on_toggle(hand, context):
    obj = hand.id_data
    prepared_poses.clear(obj, hand.side)
    if hand.enabled:
        try:
            _, rig_hand, _ = built_hand(obj, hand)
        except Exception as exc:  # a clear sentence in the panel, never a traceback
            hand.last_error = str(exc)
            return
        if not hand.snapshot:
            # Blender runs the update on every assignment, also of the value it has: a hand
            # already live keeps the animator's pose it took when it was turned on (its bones
            # now hold the relaxed pose, which must never become "the animator's").
            snapshot(obj, hand, rig_hand)
        hand.last_error = ""
        if context.scene:
            apply_scene(context.scene, context.evaluated_depsgraph_get())
    else:
        restore(obj, hand)
        if context.scene:
            context.scene.frame_set(context.scene.frame_current)


def _influence(obj, index, hand, frame):
    """The influence at this frame: its F-curve when keyed (renders evaluate their own
    depsgraph, so the original's value may be another frame's), else the property."""
    fc = find_object_fcurve(obj, f"relaxed_hand.hands[{index}].influence")
    v = fc.evaluate(frame) if fc is not None else hand.influence
    # A script may have written anything: clamp, and treat NaN as "animator's pose".
    return min(max(float(v), 0.0), 1.0) if math.isfinite(v) else 0.0


def on_mode_change(hand, context):
    """A change of the hand's mode, tension or hold: what was derived from the old one goes."""
    obj = hand.id_data
    simulation_cache.clear(obj, hand.side)
    prepared_poses.clear(obj, hand.side)
    tension.forget(obj)
    tensed.forget(obj)
    resting.forget(obj)
    if hand.enabled and context.scene:
        apply_scene(context.scene, context.evaluated_depsgraph_get())


def apply_hand(obj, obj_eval, index, hand, keyed, frame, scene=None, depsgraph=None, can_read=False):
    """Pose one hand for the current frame.  ``keyed()``: the names of the bones whose
    rotation the active action keys (asked only when the animator's pose is blended in)."""
    built = built_hand(obj, hand)
    km, poser = built.model, built.poser
    rendering = depsgraph is not None and getattr(depsgraph, "mode", "VIEWPORT") == "RENDER"
    state = None
    if hand.live_mode == "DYNAMIC" and depsgraph is not None:
        state = dynamic.dynamic_state(scene, obj, hand, built, depsgraph=depsgraph, index=index, frame=frame,
                                      can_read=can_read, rendering=rendering)
        obj_eval = obj.evaluated_get(depsgraph)  # the scene may have been moved and back
    weight = _influence(obj, index, hand, frame)
    q = state.q if state is not None else tensed.tensed_angles(scene, obj, obj_eval, index, hand, km, poser, frame,
                                                              can_read=can_read and not rendering)
    rested = None
    if state is None and scene is not None:
        rested = resting.rested_angles(scene, obj, obj_eval, index, hand, km, poser, frame,
                                       can_read=can_read and not rendering, rig=built.rig)
        q = rested if rested is not None else q
    # A prepared pose is the lookup's: not a frame rested on a collider.
    prepared = (not rendering and rested is None
                and prepared_poses.verified(obj, obj_eval, hand, poser, frame, state, weight))
    if not prepared:
        _pose_hand(obj, obj_eval, hand, km, poser, keyed, weight, q)
    if can_read and not rendering and scene is not None and state is None and rested is None:
        # A dynamic hand's poses are prepared by its runs ahead (see dynamic_state); a hand resting
        # on a collider is posed after the frame's evaluation (its pose depends on the frame before).
        prepared_poses.prepare_ahead(scene, obj, obj_eval, index, hand, km, poser, frame)


def _pose_hand(obj, obj_eval, hand, km, poser, keyed, weight, q=None):
    """Write the hand's pose at the evaluated frame: its relaxed pose at the angles ``q`` (None:
    the lookup's at the evaluated forearm), blended with the animator's by ``weight`` (and
    added to it, for an additive hand)."""
    if q is None:
        q = km.lookup(*poser.orientation(obj_eval))
    relaxed = poser.bases(obj, obj_eval, q)
    if weight >= 1.0 and not hand.additive:
        # The relaxed pose itself is finite (a finite forearm, a checked model).
        pose_writing.write_bases(obj, relaxed)
        return
    # Only the animator's pose, blended in, can bring a NaN.
    keyed = keyed()
    base = snapshot_of(hand.snapshot)
    if hand.additive:
        neutral = poser.bases(obj, obj_eval, km.hand.set_points)
    bones = obj.pose.bones
    blended = {}
    for name, target in relaxed.items():
        pb = bones[name]
        animator = pose_writing.get_basis(pb) if name in keyed or name not in base else Quaternion(base[name])
        if hand.additive:
            target = animator @ (neutral[name].inverted() @ target)
        target = animator.slerp(target, weight) if weight < 1.0 else target
        if all(math.isfinite(c) for c in target):
            blended[name] = target  # else keep the animator's: never a NaN pose
    pose_writing.write_bases(obj, blended)


def apply_scene(scene, depsgraph):
    rendering = getattr(depsgraph, "mode", "VIEWPORT") == "RENDER"
    for obj in syncing.live_armatures(scene):
        obj_eval = obj.evaluated_get(depsgraph)
        if rendering:
            syncing.sync_animation(obj, obj_eval)
        # Scanning the action is asked for once a frame at most, by a hand that blends.
        keyed = functools.lru_cache(maxsize=1)(lambda obj=obj: keyed_rotation_bones(obj))
        for index, hand in enumerate(obj.relaxed_hand.hands):
            if not hand.enabled:
                continue
            try:
                apply_hand(obj, obj_eval, index, hand, keyed, scene.frame_current + scene.frame_subframe, scene,
                           depsgraph, can_read=not rendering or bpy.app.background)
                if hand.last_error:
                    hand.last_error = ""
            except Exception as exc:  # reported in the panel, the rig stays as keyed
                msg = str(exc) or type(exc).__name__
                if hand.last_error != msg:
                    hand.last_error = msg


@persistent
def frame_change_post(scene, depsgraph):
    apply_scene(scene, depsgraph)


@persistent
def frame_change_pre(scene, _depsgraph=None):
    """Write the live hands' prepared poses for the frame about to be evaluated (see
    :mod:`.prepared_poses`); the post handler checks them once the frame is evaluated.  Blender
    passes no depsgraph here: the context's is the one about to evaluate the frame, for the
    context's scene, on the main thread (a UI render's thread never touches it)."""
    if (scene.frame_subframe != 0.0 or threading.current_thread() is not threading.main_thread()
            or scene != bpy.context.scene):
        return
    armatures = list(syncing.live_armatures(scene))
    if not armatures or not prepared_poses.has_any():
        return
    depsgraph = bpy.context.evaluated_depsgraph_get()  # evaluated already: the frame's time is not yet set
    frame = scene.frame_current
    for obj in armatures:
        obj_eval = obj.evaluated_get(depsgraph)
        for hand in obj.relaxed_hand.hands:
            if not hand.enabled:
                continue
            state = None
            if hand.live_mode == "DYNAMIC":
                cache = simulation_cache.existing(obj, hand)
                state = cache.states.get(frame) if cache is not None else None
                if state is None:
                    continue
            try:
                prepared_poses.write_frame(obj, obj_eval, hand, frame, state)
            except Exception:  # never in the way of the frame: the post handler poses the hand
                prepared_poses.clear(obj, hand.side)


def check_caches(scene, objects, full):
    """Invalidate the dynamic hands' caches of ``objects`` (armatures) from the first frame an
    edit can reach (see :func:`.simulation_cache.first_changed_frame`).  ``full``: the action's keys
    may have changed (compare every F-curve); otherwise only the NLA, drivers, constraints and
    parent (cheap: the live hands' own pose writes update the armature every frame)."""
    for obj in objects:
        caches = simulation_cache.caches_of(obj)
        if not caches:
            continue
        fingerprint = simulation_cache.animation_fingerprint(obj, dynamic.hand_bones(obj), curves=full)
        for side, cache in caches.items():
            if cache.animation is None:
                continue
            # Without the curves read, each cache keeps its own (a copy: caches never share one).
            new = fingerprint if full else {**fingerprint, "curves": cache.animation["curves"]}
            first = simulation_cache.first_changed_frame(cache.animation, new)
            cache.animation = new
            # The frames being simulated ahead count too: read before the edit, they are stale.
            known = [*cache.states, *(cache.ahead.frames if cache.ahead is not None else ())]
            if first is None or not known:
                continue
            frame = min(known) if first == -math.inf else int(math.floor(first))
            if any(f >= frame for f in known):
                cache.invalidate_from(frame)
                cache.note = f"The animation changed: the cache is cleared from frame {max(frame, scene.frame_start)}."


@persistent
def depsgraph_update_post(scene, depsgraph):
    if SESSION.tension or SESSION.tensed or SESSION.rests:
        # A tension reader holds the action's F-curves (an edit may remove them), and the frames
        # solved ahead (or rested, from the frames before) were read from them.
        for u in depsgraph.updates:
            if isinstance(u.id.original, bpy.types.Action):
                tension.forget()
                tensed.forget()
                resting.check(scene)
                break
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]
    cached = [o for o in armatures if simulation_cache.caches_of(o)]
    prepared = [o for o in armatures if prepared_poses.has(o)]
    if not cached and not prepared:
        return
    ids = [u.id.original for u in depsgraph.updates]
    actions = {i for i in ids if isinstance(i, bpy.types.Action)}
    for o in prepared:
        if o.animation_data is not None and o.animation_data.action in actions:
            prepared_poses.clear(o)  # keys edited: the frames prepared from them are stale
    if not cached:
        return
    objects = {i for i in ids if isinstance(i, bpy.types.Object)}
    keys = [o for o in cached if o.animation_data is not None and o.animation_data.action in actions]
    if keys:
        check_caches(scene, keys, full=True)
    rest = [o for o in cached if o in objects and o not in keys]
    if rest:
        check_caches(scene, rest, full=False)


@persistent
def render_done(scene, *_args):
    syncing.resync_to_frame(scene)


@persistent
def save_pre(*_args):
    for scene in bpy.data.scenes:
        syncing.animators_pose(scene)


@persistent
def save_post(*_args):
    scene = bpy.context.scene
    if scene is not None:
        apply_scene(scene, bpy.context.evaluated_depsgraph_get())


@persistent
def load_post(*_args):
    """A file saved with live hands resumes them at once (its models are decoded again)."""
    SESSION.clear()
    scene = bpy.context.scene
    if scene is not None and any(True for _ in syncing.live_armatures(scene)):
        apply_scene(scene, bpy.context.evaluated_depsgraph_get())


def handlers():
    """(Blender's handler list name, our handler) of the live mode, for the registration list."""
    return (("frame_change_pre", frame_change_pre), ("frame_change_post", frame_change_post),
            ("depsgraph_update_post", depsgraph_update_post), ("load_post", load_post), ("save_pre", save_pre),
            ("save_post", save_post), ("render_complete", render_done), ("render_cancel", render_done))


__all__ = ["apply_scene", "frame_change_post", "on_toggle", "restore"]
