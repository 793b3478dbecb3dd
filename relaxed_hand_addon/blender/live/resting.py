"""The live kinematic hand on its colliders: the bake's rest (:mod:`core.contact.rest`), solved
frame by frame from the frame before.

A frame with no collider within reach (nor at the frame before) is the kinematic pose as it
always is (the handler's lookup, or the tensed pose).  A frame in reach continues the rest from
the cached frame before it (with the frames after it, up to AHEAD_FRAMES, where the F-curves
alone give the arm: played on, they are cached already); where that frame is not cached (a jump, the first frame shown), the
frames from up to WALK_BACK_FRAMES before (from the scene's start where it is that near, which is
what the bake does) are read and rested first, so the frame shows what the bake gives.  Colliders
that move (their own keys, a parent: body colliders) are read at each frame from the evaluated
scene (at the frames before too, where the scene may be moved; no frames ahead then).  A frame is
taken from the cache only where the scene gives the forearm and the colliders it was solved for,
and the cache is dropped when the colliders, the model, the frame rate or the action change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..common import colliders, scene_reading, tension
from ..session import SESSION, hand_key

# A frame not cached is reached by resting the frames up to this many before it first.
WALK_BACK_FRAMES = 240
# Played on, a frame solved is solved with this many after it (fewer MuJoCo calls: a frame costs
# about what it costs in a bake).
AHEAD_FRAMES = 24
POSE_TOLERANCE = scene_reading.CHECK_TOLERANCE


@dataclass
class RestCache:
    """One hand's rested frames (frame -> :class:`core.contact.rest.RestFrame`) and what they were
    solved with."""

    key: tuple
    rest: object  # core.contact.rest.ContactRest
    shapes: tuple  # the colliders (core.contact.Collider)
    frames: dict = field(default_factory=dict)
    note: str = ""
    not_direct_at: int = None  # the frame where the F-curves alone did not give the arm
    inside: str = ""  # said once a session: where the forearm put the wrist inside a collider
    animation: tuple = None  # what the frames were read from (see :func:`check`)


def _cache(obj, hand, km, contact, fps, muscles) -> RestCache:
    from ...core.contact.rest import ContactRest

    slot = hand_key(obj, hand.side)
    key = (hand.model_id, contact[0], fps, muscles)
    cache = SESSION.rests.get(slot)
    if cache is None or cache.key != key:
        cache = RestCache(key, ContactRest(km.hand, contact[1], skin=contact[3]), tuple(contact[1]),
                          animation=_fingerprint(obj))
        SESSION.rests[slot] = cache
    return cache


def _fingerprint(obj) -> tuple:
    """(the armature's animation fingerprint, its colliders' own keys): what a rested frame was
    read from, besides the frame itself."""
    from .dynamic import hand_bones
    from .simulation_cache import animation_fingerprint

    def keys(o):
        out = []
        while o is not None:
            ad = o.animation_data
            if ad is not None and ad.action is not None:
                from ..common.anim_compat import action_fcurves

                out += [(fc.data_path, fc.array_index, tuple(tuple(k.co) for k in fc.keyframe_points))
                        for fc in action_fcurves(ad.action)]
            o = o.parent if o.parent is not obj else None  # the armature's own: its fingerprint
        return tuple(out)

    return (animation_fingerprint(obj, hand_bones(obj)),
            tuple(keys(c.object) for c in obj.relaxed_hand.colliders if c.object is not None))


def check(scene) -> None:
    """After an action changed: drop each live rest's frames from the first frame the change can
    reach (all of them where a collider's keys or anything but the armature's keys changed).  The
    scene's own frame changes (a walk back moves it) change nothing, and keep every frame."""
    from .simulation_cache import first_changed_frame

    for obj in [o for o in scene.objects if o.type == "ARMATURE"]:
        caches = [c for k, c in SESSION.rests.items() if k[0] == obj.session_uid]
        if not caches:
            continue
        new = _fingerprint(obj)
        for cache in caches:
            old = cache.animation
            cache.animation = new
            if old is None or old[1] != new[1]:
                first = -math.inf
            else:
                first = first_changed_frame(old[0], new[0])
            if first is None:
                continue
            for f in [f for f in cache.frames if f >= first]:
                del cache.frames[f]


def _tracks(cache, positions, rotations):
    """The colliders as ColliderTracks over frames: ``positions`` (N, C, 3), ``rotations`` (N, C,
    3, 3)."""
    from ...core.contact import ColliderTrack

    return tuple(ColliderTrack(c, positions[:, i], rotations[:, i]) for i, c in enumerate(cache.shapes))


def _solve(cache, frames, fps, positions, rotations, targets, act, before, colliders):
    """Rest ``frames`` (consecutive) from ``before`` (the frame before's RestFrame, or None: a
    fresh start) on the colliders at their poses ``colliders`` ((N, C, 3), (N, C, 3, 3)) and cache
    them; returns their RestFrames."""
    from ...core.contact.rest import rest_track

    times = np.asarray(frames, dtype=float) / fps
    result = rest_track(cache.rest, times, np.asarray(positions, float).reshape(-1, 3),
                        np.asarray(rotations, float).reshape(-1, 3, 3), targets, act, _tracks(cache, *colliders), before)
    for f, rf in zip(frames, result.frames):
        cache.frames[f] = rf
    return result.frames


def _targets(km, hand, reader, muscles, frames, rotations):
    """(kinematic poses (N, 23), muscles' controls (N, 46)) at ``frames`` for these forearms."""
    from ...core.forearm import orientation
    from ...core.physics.muscles import activation
    from ...core.pipeline import kinematic_angles

    R = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
    if not muscles:
        q = kinematic_angles(km, R)
        return q, np.zeros((len(q), 2 * q.shape[1]))
    t, keys = reader.read(hand, frames)
    q = kinematic_angles(km, R, t, keys)
    return q, activation(km.hand, t, keys, km.lookup_many(*orientation(R)))


def rested_angles(scene, obj, obj_eval, index, hand, km, poser, frame, can_read=True, rig=None) -> Optional[np.ndarray]:
    """The hand's DOF angles (23,) at ``frame`` rested on its colliders, or None where it has none
    or none is within reach (its kinematic pose then).  ``rig``: the built hand's measured rig (its
    collision shapes are then sized from its skin)."""
    from ...core.contact.rest import collider_rows

    slot = hand_key(obj, hand.side)
    contact = colliders.live_contact(scene, obj, hand, rig) if len(obj.relaxed_hand.colliders) else None
    if contact is None:
        SESSION.rests.pop(slot, None)
        return None
    fps = scene.render.fps / scene.render.fps_base
    reader = tension.reader_for(obj, index, hand, poser)
    muscles = reader.active(hand)
    cache = _cache(obj, hand, km, contact, fps, muscles)
    moving = contact[4]
    now = (contact[2][0][None], contact[2][1][None])  # the colliders' poses at this frame, (1, C, .)
    F = int(math.floor(frame + 1e-6))
    position, rotation = scene_reading.forearm_pose(scene, obj_eval, poser)
    position, rotation = np.asarray(position, float), np.asarray(rotation, float)
    rows = collider_rows(_tracks(cache, *now))[0]
    if not cache.inside:
        from ...core.contact.measure import wrist_inside

        inside = wrist_inside([F], position[None], _tracks(cache, *now))
        if inside:
            cache.inside = (f"The forearm puts the wrist inside {inside[0][0]!r} at frame {F}: nothing can keep the "
                            "hand out of it there; move the arm or the collider.")
    hit = cache.frames.get(F)
    if hit is not None and _same(hit, position, rotation, rows):
        return None if hit.state is None else hit.q
    # Solved otherwise now: what was cached after it came from another history.
    for f in [f for f in cache.frames if f >= F]:
        del cache.frames[f]
    before = cache.frames.get(F - 1)
    start = scene.frame_start
    if before is None and F > start:
        first = max(start, F - WALK_BACK_FRAMES)
        frames = list(range(first, F))
        poses = _read(scene, obj, poser, frames, F, (frame, position, rotation), can_read)
        around = _collider_poses(scene, obj, hand, frames, now, moving, can_read)
        if poses is not None and around is not None:
            R = [r for _, r in poses]
            targets, act = _targets(km, hand, reader, muscles, frames, R)
            before = _solve(cache, frames, fps, [p for p, _ in poses], R, targets, act, None, around)[-1]
            cache.note = (f"Rested frames {first}-{F - 1} on the colliders to reach frame {F}" +
                          (" from the scene's start." if first == start else "."))
        else:
            cache.note = (f"Rested from frame {F} (the frames before could not be read); play from frame {start} "
                          "for the bake's rest.")
    # This frame, and where the F-curves alone give the arm (and no collider moves) the frames
    # after it too, in one solve (read as the bake reads them; each is used only where the scene
    # then gives its forearm and colliders).
    frames, poses = [F], [(position, rotation)]
    tried = cache.not_direct_at
    if (not moving and F < scene.frame_end and frame == F
            and (tried is None or not tried <= F < tried + AHEAD_FRAMES)):
        read = scene_reading.direct_reader(scene, obj, poser, (frame, position, rotation))
        if read is not None:
            frames = list(range(F, min(F + AHEAD_FRAMES, scene.frame_end + 1)))
            poses = read(frames)
            cache.not_direct_at = None
        else:
            cache.not_direct_at = F  # asked again a while later, not every frame
    R = [r for _, r in poses]
    targets, act = _targets(km, hand, reader, muscles, frames, R)
    n = len(frames)
    out = _solve(cache, frames, fps, [p for p, _ in poses], R, targets, act, before,
                 (np.repeat(now[0], n, 0), np.repeat(now[1], n, 0)))[0]
    return None if out.state is None else out.q


def _collider_poses(scene, obj, hand, frames, now, moving, can_read):
    """The colliders' poses ((N, C, 3), (N, C, 3, 3)) at ``frames``: those of this frame where none
    moves, else read from the evaluated scene where it may be moved, else None."""
    n = len(frames)
    if not moving:
        return np.repeat(now[0], n, 0), np.repeat(now[1], n, 0)
    if not can_read:
        return None
    tracks = colliders.collider_tracks(scene, obj, frames, hand)
    return (np.stack([t.positions for t in tracks], axis=1), np.stack([t.rotations for t in tracks], axis=1))


def _same(rf, position, rotation, rows) -> bool:
    """Whether a cached frame was solved for this forearm and these colliders' poses (C, 7)."""
    a, b = rf.rows[:, 3:], rows[:, 3:]
    turn = np.minimum(np.abs(a - b).max(axis=1), np.abs(a + b).max(axis=1))  # q and -q are one turn
    return (float(np.max(np.abs(rf.position - position))) <= POSE_TOLERANCE
            and float(np.max(np.abs(rf.rotation - rotation))) <= POSE_TOLERANCE
            and float(np.max(np.abs(rf.rows[:, :3] - rows[:, :3]))) <= POSE_TOLERANCE
            and float(np.max(turn)) <= POSE_TOLERANCE)


def _read(scene, obj, poser, frames, F, at, can_read):
    """Forearm poses at ``frames``: from the F-curves where they give the arm, else from the
    evaluated scene where it may be moved (then put back at ``F``), else None."""
    read = scene_reading.direct_reader(scene, obj, poser, at)
    if read is not None:
        return read(frames)
    if not can_read:
        return None
    return scene_reading.evaluated_forearms(scene, obj, [poser], frames, F)[0]


def note(obj, hand) -> str:
    """What the hand's live rest says: where the forearm put the wrist inside a collider (once a
    session), and what it did last (a walk back, a start); or ""."""
    cache = SESSION.rests.get(hand_key(obj, hand.side))
    return " ".join(t for t in (cache.inside, cache.note) if t) if cache is not None else ""


def forget(obj=None) -> None:
    """Forget the rested frames of one armature's hands or all (their animation was edited)."""
    for key in [k for k in SESSION.rests if obj is None or k[0] == obj.session_uid]:
        del SESSION.rests[key]


__all__ = ["AHEAD_FRAMES", "WALK_BACK_FRAMES", "check", "forget", "note", "rested_angles"]
