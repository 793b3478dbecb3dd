"""Live mode: a frame handler that sets the mapped bones from the forearm's orientation.

``frame_change_post`` reads the forearm through the depsgraph it is given
(evaluated data, so final renders see it too), looks the relaxed pose up in
the hand's kinematic model and writes the mapped pose bones, blended with the
animator's own pose by the hand's influence.  Turning a hand off restores the
animator's pose; nothing is keyed.
"""

import functools
import json
import math
import threading

import bpy
import numpy as np
from bpy.app.handlers import persistent
from mathutils import Quaternion

from ..common import armature
from . import prepared_poses
from ..session import SESSION, snapshot_of
from ..common import scene_reading
from . import simulation_cache
from ..common.built_hands import built_hand
from ..common.hand_props import mapping_from_props
from ..common.anim_compat import (
    action_fcurves,
    bone_rotation_fcurves,
    find_object_fcurve,
    keyed_rotation_bones,
    object_fcurves,
)

def snapshot(obj, hand, rig_hand):
    data = {name: list(armature.get_basis(obj.pose.bones[name])) for name in rig_hand.mapping.bones()[1:]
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
            armature.set_basis(pb, Quaternion(q))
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
    obj = hand.id_data
    simulation_cache.clear(obj, hand.side)
    prepared_poses.clear(obj, hand.side)
    if hand.enabled and context.scene:
        apply_scene(context.scene, context.evaluated_depsgraph_get())


def _window(cache, first, poses, read, end, after=None):
    """The frame pipeline's plan for simulating the frames ``first``, ``first`` + 1, ... (their
    forearm ``poses``) on from the cached frame before ``first``: (plan, track, sub-frame
    readings).  ``after`` is the pose after the last frame when the caller has it, else it is
    read if a cut there must see it (none past the scene's ``end``); ``read(frames)`` gives
    poses (None: the scene cannot be moved, and nothing is read at sub-frames)."""
    from ...core.pipeline import Track, plan_frames

    frames = list(range(first, first + len(poses)))
    last = frames[-1]
    if after is None and read is not None:
        after = lambda: read([last + 1])[0] if last + 1 <= end else None  # noqa: E731
    P = np.array([p for p, _ in poses], dtype=float).reshape(-1, 3)
    R = np.array([r for _, r in poses], dtype=float).reshape(-1, 3, 3)
    plan = plan_frames(frames, P, R, fps=cache.fps, run_start=cache.run_start[first - 1],
                       before=[cache.poses[f] for f in (first - 2, first - 1) if f in cache.poses], after=after)
    wanted = plan.wanted() if read is not None else []
    between = plan.between(read(wanted), cache.time) if wanted else {}
    return plan, Track(np.array(frames), np.array([cache.time(f) for f in frames]), P, R), between


def _step_frames(cache, first, poses, read, end, after=None):
    """Simulate the frames ``first``, ``first`` + 1, ... (their forearm ``poses``) from the cached
    frame before ``first`` as the frame pipeline plans them (:func:`_window`); a cut restarts the
    simulation there from the relaxed pose, as the bake does.  Stores and returns the states."""
    from ...core.pipeline import simulate_plan

    plan, track, between = _window(cache, first, poses, read, end, after)
    states = simulate_plan(cache.sim, plan, track, between, state=cache.states[first - 1])
    for k, (f, state) in enumerate(zip(plan.frames, states)):
        cache.record(f, state, *track.pose(k), plan.run_start[f])
        if f in plan.cuts:
            cache.cuts.add(f)
            cache.note = f"A cut in the animation at frame {f}: the hand starts again from the relaxed pose, as the bake does."
    return states


def _simulate_ahead(cache, frame, read_direct, end, count=simulation_cache.AHEAD_FRAMES, poses_for_run=None):
    """While the animation plays on from ``frame``: once fewer than the cache's margin of frames
    after it (AHEAD_MARGIN, the left hand AHEAD_STAGGER sooner) are simulated, start simulating
    the next ``count`` (AHEAD_FRAMES) in the background
    (:func:`.simulation_cache.simulate_ahead`), where the F-curves alone give the arm (read now, with
    the sub-frames the motion wants); never across a cut, which is left to the frame handler
    when it gets there.  ``poses_for_run(frames, rotations, capture)``: where the hand's poses may be
    prepared (see :mod:`.prepared_poses`), the function the run calls with its frames' angles once
    simulated, in its thread, to prepare their poses."""
    if cache.ahead is not None:
        return
    run, last = cache.run_start.get(frame), frame
    margin = cache.ahead_margin
    while last - frame < margin and last + 1 in cache.states and cache.run_start.get(last + 1) == run:
        last += 1  # at most ``margin`` lookups a frame, however much is cached
    if last >= end or last - frame >= margin:
        return
    stop = min(last + count, end)
    poses = read_direct(list(range(last + 1, min(stop + 1, end) + 1)))
    if poses is None:
        return
    frames = list(range(last + 1, stop + 1))
    reading = read_direct.last() if poses_for_run is not None else None
    finish = poses_for_run(frames, reading[1][:len(frames)], reading[2]) if reading is not None else None
    plan, track, between = _window(cache, frames[0], poses[:len(frames)], read_direct, end,
                                   poses[len(frames)] if len(poses) > len(frames) else None)
    if plan.cuts:
        return
    simulation_cache.simulate_ahead(cache, plan, track, between, finish)


def dynamic_state(scene, obj, depsgraph, index, hand, km, rig_hand, plan, frame, can_read, rendering=False):
    """The live dynamic hand's simulated state at ``frame`` (its ``q``: the DOF angles; see
    :mod:`.simulation_cache`): a cached frame
    as it is (and, played on, the frames after the cached ones started in the background, see
    :func:`_simulate_ahead`); the next frame simulated from the one before (with the frames after it, up to
    READ_AHEAD_FRAMES, where the F-curves give them); a frame up to NEAR_FRAMES past the
    last simulated one (or past the scene's start) resimulated through the frames between
    (``can_read``: the scene may be moved to read them); a render always simulates its lead-in
    from the scene's start, so that it renders what the bake gives; otherwise a restart from
    the static equilibrium there, which the panel says."""
    fps = scene.render.fps / scene.render.fps_base
    cache = simulation_cache.cache_for(obj, hand, km, fps)
    if cache.animation is None:
        cache.animation = simulation_cache.animation_fingerprint(obj, _hand_bones(obj))
    F = int(math.floor(frame + 1e-6))
    position, rotation = scene_reading.forearm_pose(scene, obj.evaluated_get(depsgraph), plan)
    start, end = scene.frame_start, scene.frame_end

    direct = []  # this call's checked F-curve reader, made on first use ([None]: it does not apply)

    def preparing():
        """Whether the runs ahead prepare their frames' poses (see :mod:`.prepared_poses`): asked
        when a reader is made, not every frame (it scans the action's keys)."""
        return can_read and not rendering and prepared_poses.eligible(obj, index, hand, plan)

    def read_direct(frames):
        if not direct:
            captured = plan.capture(obj, obj.evaluated_get(depsgraph)) if preparing() else None
            direct.append(scene_reading.direct_reader(scene, obj, plan, (frame, position, rotation), captured))
        return direct[0](frames) if direct[0] is not None else None

    read_direct.last = lambda: direct[0].last() if direct and direct[0] is not None else None

    def poses_for_run(frames, rotations, capture):
        return prepared_poses.for_run(plan, frames, rotations, capture)

    def keep(frames, states, prepared):
        prepared_poses.keep_run(obj, hand, frames, states, prepared)

    # Frames simulated ahead in the background: stored once done (waited for when this frame
    # is among them).
    simulation_cache.collect(cache, wait=cache.ahead is not None and F in cache.ahead.frames, keep=keep)
    state = cache.states.get(F)
    if state is not None:
        if not cache.matches(F, position, rotation):
            cache.invalidate_from(F)
            cache.note = f"The arm moves otherwise at frame {F} than when it was simulated: simulating again from there."
        elif cache.run_start[F] == F and F - 1 in cache.states and F not in cache.cuts:
            cache.invalidate_from(F)  # a restart made for a jump, now reached by playing up to it: continue instead
        else:
            if can_read and not rendering:
                _simulate_ahead(cache, F, read_direct, end, poses_for_run=poses_for_run)
            return state
    simulation_cache.collect(cache, keep=keep)  # what a run ahead has done counts before this thread simulates

    def read_scene(frames):
        poses = read_direct(frames)
        return poses if poses is not None else scene_reading.evaluated_forearms(scene, obj, [plan], frames, F)[0]

    read = read_scene if can_read else None  # a UI render's thread may not move the scene

    if F - 1 not in cache.states and can_read and F > start:
        K = cache.last_before(F)
        first = K + 1 if K is not None and K >= start else start
        if F - first <= simulation_cache.NEAR_FRAMES or rendering:
            frames = list(range(first, F))
            poses = read(frames)
            if first - 1 not in cache.states:
                cache.record(first, cache.sim.start(cache.time(first), *poses[0]), *poses[0], first)
                frames, poses = frames[1:], poses[1:]
            if frames:
                _step_frames(cache, frames[0], poses, read, end, after=(position, rotation))
            cache.note = (f"Simulated frames {first}-{F - 1} to reach frame {F}" +
                          (f" (a jump ahead from frame {K})." if first != start else " from the scene's start."))
            position, rotation = scene_reading.forearm_pose(scene, obj.evaluated_get(depsgraph), plan)
    if F - 1 in cache.states:
        poses, after = [(position, rotation)], None
        # Played on from the frame before: where the F-curves alone give the arm, the next
        # frames are read from them now and simulated with this one in one MuJoCo call (each is
        # checked against the scene when it is reached, as every cached frame is).  This frame's
        # pose is read from them too, as the bake reads it: the depsgraph's agrees to single
        # precision only, and where the runs split would then show.
        last = max(F, min(F + simulation_cache.READ_AHEAD_FRAMES - 1, end))
        wanted = list(range(F, min(last + 1, end) + 1)) if can_read else []
        ahead = read_direct(wanted) if wanted else None
        if ahead is not None:
            poses = ahead[: last - F + 1]
            after = ahead[last - F + 1] if len(ahead) > last - F + 1 else None
        state = _step_frames(cache, F, poses, read, end, after)[0]
    else:
        state = cache.sim.start(cache.time(F), position, rotation)
        cache.record(F, state, position, rotation, F)
        if F != start:
            cache.note = (f"Started at frame {F} from the relaxed pose (too far from a simulated frame to "
                          f"resimulate); play from frame {start} for the bake's motion.")
        if can_read and not rendering:
            # The next few frames in the background at once: played on right away, the next
            # frame finds them done (or nearly), instead of simulating them in the handler.
            _simulate_ahead(cache, F, read_direct, end, count=simulation_cache.READ_AHEAD_FRAMES, poses_for_run=poses_for_run)
    return state


def apply_hand(obj, obj_eval, index, hand, keyed, frame, scene=None, depsgraph=None, can_read=False):
    """Pose one hand for the current frame.  ``keyed()``: the names of the bones whose
    rotation the active action keys (asked only when the animator's pose is blended in)."""
    km, rig_hand, plan = built_hand(obj, hand)
    rendering = depsgraph is not None and getattr(depsgraph, "mode", "VIEWPORT") == "RENDER"
    state = None
    if hand.live_mode == "DYNAMIC" and depsgraph is not None:
        state = dynamic_state(scene, obj, depsgraph, index, hand, km, rig_hand, plan, frame, can_read, rendering)
        obj_eval = obj.evaluated_get(depsgraph)  # the scene may have been moved and back
    weight = _influence(obj, index, hand, frame)
    prepared = not rendering and prepared_poses.verified(obj, obj_eval, hand, plan, frame, state, weight)
    if not prepared:
        _pose_hand(obj, obj_eval, hand, km, plan, keyed, weight, state.q if state is not None else None)
    if can_read and not rendering and scene is not None and state is None:
        # A dynamic hand's poses are prepared by its runs ahead (see dynamic_state).
        prepared_poses.prepare_ahead(scene, obj, obj_eval, index, hand, km, plan, frame)


def _pose_hand(obj, obj_eval, hand, km, plan, keyed, weight, q=None):
    """Write the hand's pose at the evaluated frame: its relaxed pose at the angles ``q`` (None:
    the lookup's at the evaluated forearm), blended with the animator's by ``weight`` (and
    added to it, for an additive hand)."""
    if q is None:
        q = km.lookup(*plan.orientation(obj_eval))
    relaxed = plan.bases(obj, obj_eval, q)
    if weight >= 1.0 and not hand.additive:
        # The relaxed pose itself is finite (a finite forearm, a checked model).
        armature.write_bases(obj, relaxed)
        return
    # Only the animator's pose, blended in, can bring a NaN.
    keyed = keyed()
    base = snapshot_of(hand.snapshot)
    if hand.additive:
        neutral = plan.bases(obj, obj_eval, km.hand.set_points)
    bones = obj.pose.bones
    blended = {}
    for name, target in relaxed.items():
        pb = bones[name]
        animator = armature.get_basis(pb) if name in keyed or name not in base else Quaternion(base[name])
        if hand.additive:
            target = animator @ (neutral[name].inverted() @ target)
        target = animator.slerp(target, weight) if weight < 1.0 else target
        if all(math.isfinite(c) for c in target):
            blended[name] = target  # else keep the animator's: never a NaN pose
    armature.write_bases(obj, blended)


def _live_armatures(scene):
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


def _sync_animation(obj, obj_eval):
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


def _resync_to_frame(scene):
    """After a render, give the live armatures their animated values at the viewport's frame."""
    frame = scene.frame_current + scene.frame_subframe
    for obj in _live_armatures(scene):
        for fc in object_fcurves(obj):
            if fc.mute:
                continue
            try:
                _write_channel(obj, fc.data_path, fc.array_index, fc.evaluate(frame))
            except (AttributeError, KeyError, IndexError, TypeError, ValueError):
                continue


def apply_scene(scene, depsgraph):
    rendering = getattr(depsgraph, "mode", "VIEWPORT") == "RENDER"
    for obj in _live_armatures(scene):
        obj_eval = obj.evaluated_get(depsgraph)
        if rendering:
            _sync_animation(obj, obj_eval)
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
    armatures = list(_live_armatures(scene))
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


def _hand_bones(obj):
    return {name for hand in obj.relaxed_hand.hands for name in mapping_from_props(hand).bones()[1:]}


def check_caches(scene, objects, full):
    """Invalidate the dynamic hands' caches of ``objects`` (armatures) from the first frame an
    edit can reach (see :func:`.simulation_cache.first_changed_frame`).  ``full``: the action's keys
    may have changed (compare every F-curve); otherwise only the NLA, drivers, constraints and
    parent (cheap: the live hands' own pose writes update the armature every frame)."""
    for obj in objects:
        caches = simulation_cache.caches_of(obj)
        if not caches:
            continue
        fingerprint = simulation_cache.animation_fingerprint(obj, _hand_bones(obj), curves=full)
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


def _animators_pose(scene):
    """Put the animator's pose back on every live hand: keyed rotations as their F-curves give
    them at this frame, unkeyed ones from the toggle-on snapshot.  Used around saving, so a file
    saved with the passive hand on holds the animator's pose (and opens with it where the
    extension is not installed)."""
    frame = scene.frame_current + scene.frame_subframe
    for obj in _live_armatures(scene):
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
                    armature.set_basis(pb, Quaternion(q))
        for name, prop, fc in channels:
            pb = obj.pose.bones.get(name)
            if name in names and pb is not None and not fc.mute:
                getattr(pb, prop)[fc.array_index] = fc.evaluate(frame)


@persistent
def render_done(scene, *_args):
    _resync_to_frame(scene)


@persistent
def save_pre(*_args):
    for scene in bpy.data.scenes:
        _animators_pose(scene)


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
    if scene is not None and any(True for _ in _live_armatures(scene)):
        apply_scene(scene, bpy.context.evaluated_depsgraph_get())


def handlers():
    """(Blender's handler list name, our handler) of the live mode, for the registration list."""
    return (("frame_change_pre", frame_change_pre), ("frame_change_post", frame_change_post),
            ("depsgraph_update_post", depsgraph_update_post), ("load_post", load_post), ("save_pre", save_pre),
            ("save_post", save_post), ("render_complete", render_done), ("render_cancel", render_done))


__all__ = ["apply_scene", "frame_change_post", "on_toggle", "restore"]
