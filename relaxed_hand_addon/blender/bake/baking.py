"""Baking relaxed hands to keyframes: kinematic (the lookup) or dynamic (simulated).

The bake never touches the animator's action: it writes into a copy of it,
"<action> relaxed" (a new action, the same on Blender 4.5 and 5.x), in which
only the mapped hand bones' rotation channels are replaced by baked keys,
and makes that copy active.  The original action stays in the file with a
fake user; restoring it is one assignment (the "Restore Original Action"
operator).  Opening the baked file in a Blender without the extension plays
the baked hands.
"""

import time
import bpy
import numpy as np
from mathutils import Quaternion

from ..common import pose_writing
from ..common import colliders, scene_reading, skin, tension
from ..session import SESSION, hand_key
from ..common.handlers import frame_handlers_paused
from ..common.anim_compat import assign_action, object_fcurves, remove_fcurve, write_keys, new_fcurve
from ...core.errors import RelaxedHandError
from ...core.contact.measure import wrist_inside
from ...core.steps import rescaled, run_to_end, together

MODES = ("kinematic", "dynamic")
ORIGINAL_KEY = "relaxed_hand_original_action"


class Cancelled(Exception):
    """The bake was cancelled; the scene is as before."""


def frame_range(scene, frames=None):
    start, end = (scene.frame_start, scene.frame_end) if frames is None else frames
    if not (isinstance(start, int) and isinstance(end, int)) or end < start:
        raise RelaxedHandError(f"The frame range {start}:{end} is empty or reversed.")
    return start, end


def _from_live_cache(obj, hand, track, start, end, preroll, cut_frames):
    """The live dynamic preview's DOF angles for the bake's frames, when its simulation cache is
    complete and valid for them (see the cache's ``keyed_angles``; no pre-roll or cut asked,
    which the preview does not make); else None.  Then the keys are exactly what the preview
    showed, without simulating again.  The cache is reached through the session registry, so
    the bake needs nothing of the live mode but that one method."""
    cache = SESSION.simulations.get(hand_key(obj, hand.side))
    if cache is None or preroll > 0 or cut_frames or track.colliders:
        return None  # (the live preview does not rest the hands on colliders)
    key = track.key_track
    return cache.keyed_angles(hand.model_id, start, end, key.frames, key.positions, key.rotations,
                              muscles=key.tension is not None)


def _read_tension(obj, tracks, states):
    """Give each track of a hand under tension its per-DOF tensions and keyed poses at the whole
    frames (read from the F-curves, see :mod:`..common.tension`); the sides of the hands whose
    tension is animated."""
    hands = list(obj.relaxed_hand.hands)
    keyed = []
    for track, (hand, _, _, poser) in zip(tracks, states):
        reader = tension.reader_for(obj, hands.index(hand), hand, poser)
        if reader.keyed():
            keyed.append(hand.side)
        if reader.active(hand):
            track.tension, track.keys = reader.read(hand, track.key_frames)
    return keyed


def inside_sentences(report) -> list:
    """One sentence per run of frames where a bake's forearm put a wrist inside a collider."""
    return [f"The {side} forearm puts the wrist inside {w['collider']!r} over frames {w['frames'][0]}-{w['frames'][1]}: "
            "nothing can keep the hand out of it there; move the arm or the collider."
            for side, figures in report.get("contact", {}).items() for w in figures.get("wrist_inside", [])]


def _contact_figures(hand, track, q, touching_m=0.002):
    """{"frames_in_contact": n, "deepest_mm": d}: the frames where a bone axis comes within
    ``touching_m`` of a collider beyond its capsule's radius (the skin touches), and how far the
    deepest axis went inside one (a hull measured by its bounding planes)."""
    from ...core.contact.colliders import signed_distances
    from ...core.contact.measure import bone_axis_points

    points = bone_axis_points(hand, q, track.positions, track.rotations)
    reach = max(g[2] for g in _capsules(hand)) + touching_m
    near = np.zeros(len(q), dtype=bool)
    deepest = 0.0
    for c in track.colliders:
        d = signed_distances(c.collider, c.positions, c.rotations, points).min(axis=1)
        near |= d < reach
        deepest = max(deepest, -float(d.min()))
    return {"frames_in_contact": int(near.sum()), "deepest_mm": round(deepest * 1e3, 3)}


def _capsules(hand):
    from ...core.hand.mjcf import body_layout

    return [b.geom for b in body_layout(hand.geometry) if b.geom is not None and b.geom[0] == "capsule"]


def plan_track(track, fps):
    """The track's :class:`core.pipeline.FramePlan` for a dynamic bake: its cuts and sub-frames,
    as the live preview plans them (a kinematic bake plans nothing)."""
    from ...core.pipeline import plan_frames

    key = track.key_track
    return plan_frames(key.frames, key.positions, key.rotations, fps=fps)


def solve(track, km, mode, preroll=0.0, frame_plan=None, between=None, fps=24.0):
    """DOF angles (K,23) for a track, at its whole (key) frames, from the frame pipeline: the
    lookup's (kinematic) or the simulation's through ``frame_plan`` (dynamic; see :func:`plan_track`)
    with the sub-frame readings ``between``."""
    return run_to_end(solve_steps(track, km, mode, preroll, frame_plan, between, fps))


def solve_steps(track, km, mode, preroll=0.0, frame_plan=None, between=None, fps=24.0):
    """:func:`solve` as a generator: yields the fraction done (a dynamic solve every few
    frames), returns the angles."""
    from ...core import pipeline

    key = track.key_track
    if mode == "kinematic":
        return pipeline.kinematic_track_angles(km, key)
    if mode == "dynamic":
        if len(track.times) < 2:
            raise RelaxedHandError("A dynamic bake needs at least two frames.")
        return (yield from pipeline.simulate_track_steps(km.hand, key, between, fps=fps, preroll=preroll,
                                                         plan=frame_plan, guess=km.lookup))
    raise RelaxedHandError(f"The bake mode must be 'kinematic' or 'dynamic', not {mode!r}.")


def bake(scene, obj, hands=None, mode="kinematic", frames=None, preroll=0.0, progress=None, cancelled=None):
    """Bake the given hands (default: all built) of ``obj``.  Returns a report dict.

    Raises RelaxedHandError or Cancelled, in both cases with nothing changed.
    """
    steps = bake_steps(scene, obj, hands, mode, frames, preroll)
    while True:
        try:
            fraction = next(steps)
        except StopIteration as done:
            return done.value
        if cancelled is not None and cancelled():
            steps.close()  # runs the generator's clean-up: the scene is as before
            raise Cancelled()
        if progress is not None:
            progress(fraction)


def bake_steps(scene, obj, hands=None, mode="kinematic", frames=None, preroll=0.0):
    """The bake as a generator: yields the fraction done (one frame at a time while the
    scene is evaluated), returns the report.  Closing it early leaves the scene as before."""
    t0 = time.perf_counter()
    if mode not in MODES:
        raise RelaxedHandError(f"The bake mode must be 'kinematic' or 'dynamic', not {mode!r}.")
    if obj.library is not None and obj.override_library is None:
        raise RelaxedHandError(f"The armature {obj.name!r} is linked and cannot be baked; make a library override first.")
    hands = [h for h in obj.relaxed_hand.hands if h.model_id] if hands is None else list(hands)
    if not hands:
        raise RelaxedHandError(f"The armature {obj.name!r} has no built hand to bake; build one first.")
    for h in hands:
        if not h.model_id:
            raise RelaxedHandError(f"The {h.side} hand of {obj.name!r} has no model; build it first.")
    start, end = frame_range(scene, frames)
    with frame_handlers_paused():
        t_eval = time.perf_counter()
        fps = scene.render.fps / scene.render.fps_base
        tracks, states = yield from rescaled(scene_reading.read_tracks_steps(scene, obj, hands, start, end), lambda f: 0.6 * f)
        tensed = _read_tension(obj, tracks, states)
        dynamic = mode == "dynamic"
        for track, (hand, _, rig_hand, _) in zip(tracks, states):
            track.colliders = tuple(colliders.collider_tracks(scene, obj, range(start, end + 1), hand))
            if track.colliders:
                track.skin = skin.contact_shapes(obj, rig_hand, hand_key(obj, hand.side))
        plans = [plan_track(track, fps) if dynamic else None for track in tracks]
        cached = {i: q for i, q in ((i, _from_live_cache(obj, states[i][0], track, start, end, preroll, plans[i].cuts))
                                    for i, track in enumerate(tracks)) if q is not None} if dynamic else {}
        wanted = {i: dict(plans[i].subframes) for i in range(len(tracks))
                  if i not in cached} if dynamic else {}
        direct = tracks[0].direct if tracks else None
        between = scene_reading.read_subframes(scene, obj, states, wanted, start, direct) if any(wanted.values()) else {}
        t_eval = time.perf_counter() - t_eval
        yield 0.7
        restarts = {}
        subframes = {}
        for i, (track, (hand, *_)) in enumerate(zip(tracks, states)):
            if plans[i] is not None and plans[i].cuts:
                restarts[hand.side] = sorted(plans[i].cuts)
            if wanted.get(i):
                subframes[hand.side] = len(wanted[i])
        t_sim = time.perf_counter()
        # The hands' solves are independent (core only, no Blender data): a dynamic bake, or one
        # resting on colliders, runs them at once, one thread each (MuJoCo's steps leave Python's
        # lock free).
        todo = [i for i in range(len(tracks)) if i not in cached]
        solved = yield from rescaled(
            together([solve_steps(tracks[i], states[i][1], mode, preroll, plans[i], between.get(i), fps)
                      for i in todo],
                     workers=None if mode == "dynamic" or any(t.colliders for t in tracks) else 1),
            lambda done: 0.7 + 0.2 * done)
        solved = {**dict(zip(todo, solved)), **cached}
        per_hand = []
        touched = {}
        for i, (track, (hand, km, rig_hand, poser)) in enumerate(zip(tracks, states)):
            q = solved[i]
            if not np.all(np.isfinite(q)):
                raise RelaxedHandError(f"The {hand.side} hand's {mode} solution is not finite.")
            per_hand.append((hand, poser, track, q))
            if track.colliders:
                touched[hand.side] = _contact_figures(km.hand, track.key_track, q)
                key = track.key_track
                touched[hand.side]["wrist_inside"] = [
                    {"collider": name, "frames": [a, b]} for name, a, b in wrist_inside(key.frames, key.positions,
                                                                                       key.colliders)]
        yield 0.9
        t_sim = time.perf_counter() - t_sim
        t_write = time.perf_counter()
        keys, action = _write(obj, per_hand, mode)
        t_write = time.perf_counter() - t_write
    scene.frame_set(scene.frame_current)
    return {
        "mode": mode,
        "frames": [int(start), int(end)],
        "hands": [h.side for h in hands],
        "keys_written": int(keys),
        "action": action.name,
        "original_action": obj.get(ORIGINAL_KEY, ""),
        "seconds": time.perf_counter() - t0,
        "scene_evaluation_seconds": t_eval,
        "key_writing_seconds": t_write,
        "simulation_seconds": t_sim,  # or the lookup, for a kinematic bake
        # per hand, the frames where a cut in the animation restarted the simulation
        "cuts": restarts,
        # per hand, how many frames' motion changed fast enough to be read at sub-frames (dynamic)
        "subframe_frames": subframes,
        # the hands whose keys are the live dynamic preview's cached frames (complete and valid)
        "from_live_cache": [states[i][0].side for i in sorted(cached)],
        # the hands whose tension is animated (held, released), and those under any tension
        "tension_keyed": tensed,
        "tensed": [t.side for t in tracks if t.tension is not None],
        # the colliders the hands rest on ("Table (box)"), and per hand the frames in contact, the
        # deepest a bone axis went inside one (mm) and where the forearm put the wrist inside one
        "colliders": colliders.describe(obj),
        "contact": touched,
        # "direct": the bones read straight from the F-curves; else "evaluated (why not)"
        "scene_reading": tracks[0].reading if tracks else "",
    }


def _write(obj, per_hand, mode):
    """Write baked rotations into a copy of the active action (see module doc).

    All or nothing: if anything fails (or is interrupted) while writing, the
    new action is removed and the object is left with its action, slot and
    properties as they were.
    """
    ad = obj.animation_data or obj.animation_data_create()
    before = {"action": ad.action, "slot": getattr(ad, "action_slot", None), "key": obj.get(ORIGINAL_KEY)}
    original = ad.action
    if original is not None and original.get("relaxed_hand_bake"):
        # Re-baking: start again from the animator's action, not from an earlier bake.
        base_name = original.get("relaxed_hand_source", "")
        original = bpy.data.actions.get(base_name, original)
    fake_user = original.use_fake_user if original is not None else None
    slot_like = before["slot"]
    previous = ad.action if ad.action is not None and ad.action.get("relaxed_hand_bake") else None
    action = None
    try:
        if original is not None:
            action = original.copy()
            action.name = f"{original.name} relaxed"
            original.use_fake_user = True
            obj[ORIGINAL_KEY] = original.name
            action["relaxed_hand_source"] = original.name
        else:
            action = bpy.data.actions.new(f"{obj.name} relaxed")
            obj[ORIGINAL_KEY] = ""
        action["relaxed_hand_bake"] = mode
        assign_action(obj, action, like=slot_like)
        keys = _write_channels(obj, action, per_hand)
    except BaseException:
        ad.action = before["action"]
        if before["slot"] is not None and getattr(ad, "action_slot", None) != before["slot"]:
            ad.action_slot = before["slot"]
        if action is not None:
            bpy.data.actions.remove(action)
        if before["key"] is None:
            obj.pop(ORIGINAL_KEY, None)
        else:
            obj[ORIGINAL_KEY] = before["key"]
        if original is not None:
            original.use_fake_user = fake_user
        raise
    if previous is not None and previous.users == 0:
        bpy.data.actions.remove(previous)  # an earlier bake of the same action, now unused
        action.name = f"{original.name} relaxed" if original is not None else action.name
    return keys, action


def _write_channels(obj, action, per_hand):
    """Replace the mapped bones' rotation channels in ``action``; returns the keys written."""
    existing = {(fc.data_path, fc.array_index): fc for fc in object_fcurves(obj)}
    keys = 0
    for hand, poser, track, q in per_hand:
        bases = poser.bases_many(track.captured, q)
        for name, _ in poser.mapped:
            pb = obj.pose.bones[name]
            path_attr, size = pose_writing.rotation_channels(pb)
            path = f'pose.bones["{name}"].{path_attr}'
            values = _channel_values(pb, bases[name])
            for i in range(size):
                old = existing.get((path, i))
                if old is not None:
                    remove_fcurve(obj, action, old)
                fc = new_fcurve(obj, action, path, i, name)
                write_keys(fc, track.key_frames.astype(np.float32), values[:, i])
                keys += len(track.key_frames)
    return keys


def _channel_values(pb, quats):
    """(T, size) channel values in the bone's rotation mode, sign/wrap-continuous.

    ``quats``: (T, 4) quaternions (w, x, y, z)."""
    quats = np.asarray(quats, dtype=float)
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        # Flip signs so that consecutive keys interpolate the short way round.
        flips = np.concatenate([[False], np.sum(quats[1:] * quats[:-1], axis=1) < 0])
        return quats * np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)[:, None]
    out = []
    prev = None
    for q in map(Quaternion, quats):
        if mode == "AXIS_ANGLE":
            axis, angle = q.to_axis_angle()
            out.append((angle, axis[0], axis[1], axis[2]))
        else:
            e = q.to_euler(mode) if prev is None else q.to_euler(mode, prev)
            prev = e
            out.append(tuple(e))
    return np.array(out, dtype=float)


def restore_original(obj):
    """Make the animator's action active again (undoes the bake's assignment)."""
    name = obj.get(ORIGINAL_KEY)
    if name is None:
        raise RelaxedHandError(f"{obj.name!r} has no baked action to undo.")
    original = bpy.data.actions.get(name) if name else None
    ad = obj.animation_data or obj.animation_data_create()
    assign_action(obj, original) if original is not None else setattr(ad, "action", None)
    del obj[ORIGINAL_KEY]
    return original


__all__ = ["Cancelled", "MODES", "bake", "bake_steps", "inside_sentences", "restore_original"]
