"""The live dynamic hand's frame: its state from the simulation cache, or simulated on the
frame pipeline from the cached frame before (with the frames ahead read from the F-curves and,
played on, simulated in the background).  The handler calls :func:`dynamic_state`; the cache
and the runs ahead are :mod:`.simulation_cache`'s."""

import math

import bpy
import numpy as np

from . import prepared_poses, simulation_cache
from ..common import scene_reading
from ..common.built_hands import BuiltHand
from ..common.hand_props import mapping_from_props
from ..common import colliders, tension
from ...core.contact.measure import wrist_inside
from ...core.physics.stepping import SimState


def hand_bones(obj) -> set:
    """The names of every bone a hand of the armature poses and its simulation does not read:
    those of the hands under no tension (a tensed hand's keyed pose is read from its bones'
    F-curves, so their edits reach its simulation)."""
    return {name for index, hand in enumerate(obj.relaxed_hand.hands) if not tension.may_tense(obj, index, hand)
            for name in mapping_from_props(hand).bones()[1:]}


def _window(cache, first, poses, read, end, after=None, tensed=None, contact=None):
    """The frame pipeline's plan for simulating the frames ``first``, ``first`` + 1, ... (their
    forearm ``poses``) on from the cached frame before ``first``: (plan, track, sub-frame
    readings).  ``after`` is the pose after the last frame when the caller has it, else it is
    read if a cut there must see it (none past the scene's ``end``); ``read(frames)`` gives
    poses (None: the scene cannot be moved, and nothing is read at sub-frames); ``contact``: the
    colliders' ColliderTracks over these frames (default: the cache's still ones)."""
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
    t, k = tensed(frames) if tensed is not None else (None, None)
    return plan, Track(np.array(frames), np.array([cache.time(f) for f in frames]), P, R, t, k,
                       _resting_on(cache, len(frames)) if contact is None else contact), between


def _resting_on(cache, n):
    """The cache's static colliders as ColliderTracks of ``n`` frames (none without)."""
    from ...core.contact import ColliderTrack

    if not cache.sim.colliders:
        return ()
    positions, rotations = cache.contact_poses
    return tuple(ColliderTrack(c, np.repeat(positions[i][None], n, 0), np.repeat(rotations[i][None], n, 0))
                 for i, c in enumerate(cache.sim.colliders))


def _colliders_match(cached, now) -> bool:
    """Whether the colliders' poses a state was simulated at ((C, 7), position and quaternion) are
    those of ``now`` ((C, 3) positions, (C, 3, 3) rotations)."""
    from ...core.rotations import matrix_to_quat

    if cached is None or now is None:
        return cached is None and now is None
    quats = matrix_to_quat(np.asarray(now[1], dtype=float))
    turn = np.minimum(np.abs(cached[:, 3:] - quats).max(axis=1), np.abs(cached[:, 3:] + quats).max(axis=1))  # q ~ -q
    return (float(np.max(np.abs(cached[:, :3] - now[0]))) <= simulation_cache.POSE_TOLERANCE_M
            and float(np.max(turn)) <= simulation_cache.POSE_TOLERANCE_RAD)


def _later(track, k):
    """A ColliderTrack from its ``k``-th frame on."""
    from ...core.contact import ColliderTrack

    return ColliderTrack(track.collider, track.positions[k:], track.rotations[k:])


def _step_frames(cache, first, poses, read, end, after=None, tensed=None, contact=None):
    """Simulate the frames ``first``, ``first`` + 1, ... (their forearm ``poses``) from the cached
    frame before ``first`` as the frame pipeline plans them (:func:`_window`); a cut restarts the
    simulation there from the relaxed pose, as the bake does.  ``contact``: the colliders over these
    frames where they move (default: the cache's still ones).  Stores and returns the states."""
    from ...core.pipeline import simulate_plan

    plan, track, between = _window(cache, first, poses, read, end, after, tensed, contact)
    states = simulate_plan(cache.sim, plan, track, between, state=cache.states[first - 1])
    for k, (f, state) in enumerate(zip(plan.frames, states)):
        cache.record(f, state, *track.pose(k), plan.run_start[f])
        if f in plan.cuts:
            cache.cuts.add(f)
            cache.note = f"A cut in the animation at frame {f}: the hand starts again from the relaxed pose, as the bake does."
    return states


def _simulate_ahead(cache, frame, read_direct, end, count=simulation_cache.AHEAD_FRAMES, poses_for_run=None,
                    tensed=None):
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
                                   poses[len(frames)] if len(poses) > len(frames) else None, tensed)
    if plan.cuts:
        return
    simulation_cache.simulate_ahead(cache, plan, track, between, finish)


def dynamic_state(scene: "bpy.types.Scene", obj: "bpy.types.Object", hand, built: BuiltHand, *, depsgraph,
                  index: int, frame: float, can_read: bool, rendering: bool = False) -> SimState:
    """The live dynamic hand's simulated state at ``frame`` (its ``q``: the DOF angles; see
    :mod:`.simulation_cache`): a cached frame
    as it is (and, played on, the frames after the cached ones started in the background, see
    :func:`_simulate_ahead`); the next frame simulated from the one before (with the frames after it, up to
    READ_AHEAD_FRAMES, where the F-curves give them); a frame up to NEAR_FRAMES past the
    last simulated one (or past the scene's start) resimulated through the frames between
    (``can_read``: the scene may be moved to read them); a render always simulates its lead-in
    from the scene's start, so that it renders what the bake gives; otherwise a restart from
    the static equilibrium there, which the panel says.  ``built``: the hand's
    :class:`..common.built_hands.BuiltHand`; ``index``: its place in the armature's hands."""
    km, poser = built.model, built.poser
    fps = scene.render.fps / scene.render.fps_base
    reader = tension.reader_for(obj, index, hand, poser)
    muscles = reader.active(hand)
    contact = colliders.live_contact(scene, obj, hand, built.rig) if len(obj.relaxed_hand.colliders) else None
    cache = simulation_cache.cache_for(obj, hand, km, fps, muscles=muscles, contact=contact)
    cache.contact_poses = contact[2] if contact is not None else None
    resting = cache.contact_poses  # the colliders' poses at this frame
    # Colliders that move are read at each frame (and at the frames before a jump, from the scene):
    # the frame is simulated alone then, nothing ahead.
    moving = contact is not None and contact[4]

    def tensed(frames):
        """(per-DOF tensions, keyed poses) at ``frames`` when the hand may be tensed, else None."""
        return reader.read(hand, frames) if muscles else (None, None)

    def tensed_at(f):
        t, k = tensed([f])
        return None if t is None else (t[0], k[0])

    if cache.animation is None:
        cache.animation = simulation_cache.animation_fingerprint(obj, hand_bones(obj))
    F = int(math.floor(frame + 1e-6))
    position, rotation = scene_reading.forearm_pose(scene, obj.evaluated_get(depsgraph), poser)
    if contact is not None and not cache.said_inside:
        inside = wrist_inside([F], position[None], _resting_on(cache, 1))
        if inside:
            cache.said_inside = True  # once a session: the cache's note says it
            cache.note = (f"The forearm puts the wrist inside {inside[0][0]!r} at frame {F}: nothing can keep the hand "
                          "out of it there; move the arm or the collider.")
    start, end = scene.frame_start, scene.frame_end

    direct = []  # this call's checked F-curve reader, made on first use ([None]: it does not apply)

    def preparing():
        """Whether the runs ahead prepare their frames' poses (see :mod:`.prepared_poses`): asked
        when a reader is made, not every frame (it scans the action's keys)."""
        return can_read and not rendering and prepared_poses.eligible(obj, index, hand, poser)

    def read_direct(frames):
        if not direct:
            captured = poser.capture(obj, obj.evaluated_get(depsgraph)) if preparing() else None
            direct.append(scene_reading.direct_reader(scene, obj, poser, (frame, position, rotation), captured))
        return direct[0](frames) if direct[0] is not None else None

    read_direct.last = lambda: direct[0].last() if direct and direct[0] is not None else None

    def poses_for_run(frames, rotations, capture):
        return prepared_poses.for_run(poser, frames, rotations, capture)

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
        elif moving and not _colliders_match(state.colliders, resting):
            cache.invalidate_from(F)
            cache.note = f"A collider moves otherwise at frame {F} than when it was simulated: simulating again from there."
        elif cache.run_start[F] == F and F - 1 in cache.states and F not in cache.cuts:
            cache.invalidate_from(F)  # a restart made for a jump, now reached by playing up to it: continue instead
        else:
            if can_read and not rendering and not moving:
                _simulate_ahead(cache, F, read_direct, end, poses_for_run=poses_for_run, tensed=tensed)
            return state
    simulation_cache.collect(cache, keep=keep)  # what a run ahead has done counts before this thread simulates

    def read_scene(frames):
        poses = read_direct(frames)
        return poses if poses is not None else scene_reading.evaluated_forearms(scene, obj, [poser], frames, F)[0]

    read = read_scene if can_read else None  # a UI render's thread may not move the scene

    if F - 1 not in cache.states and can_read and F > start:
        K = cache.last_before(F)
        first = K + 1 if K is not None and K >= start else start
        if F - first <= simulation_cache.NEAR_FRAMES or rendering:
            frames = list(range(first, F))
            poses = read(frames)
            tracks = tuple(colliders.collider_tracks(scene, obj, frames, hand)) if moving else None
            if first - 1 not in cache.states:
                at_first = None if tracks is None else (np.array([t.positions[0] for t in tracks]),
                                                         np.array([t.rotations[0] for t in tracks]))
                cache.record(first, cache.sim.start(cache.time(first), *poses[0], tension=tensed_at(first),
                                                    colliders=resting if tracks is None else at_first), *poses[0], first)
                frames, poses = frames[1:], poses[1:]
                tracks = None if tracks is None else tuple(_later(t, 1) for t in tracks)
            if frames:
                _step_frames(cache, frames[0], poses, read, end, after=(position, rotation), tensed=tensed,
                             contact=tracks)
            cache.note = (f"Simulated frames {first}-{F - 1} to reach frame {F}" +
                          (f" (a jump ahead from frame {K})." if first != start else " from the scene's start."))
            position, rotation = scene_reading.forearm_pose(scene, obj.evaluated_get(depsgraph), poser)
    if F - 1 in cache.states:
        poses, after = [(position, rotation)], None
        # Played on from the frame before: where the F-curves alone give the arm, the next
        # frames are read from them now and simulated with this one in one MuJoCo call (each is
        # checked against the scene when it is reached, as every cached frame is).  This frame's
        # pose is read from them too, as the bake reads it: the depsgraph's agrees to single
        # precision only, and where the runs split would then show.
        last = max(F, min(F + simulation_cache.READ_AHEAD_FRAMES - 1, end))
        wanted = list(range(F, min(last + 1, end) + 1)) if can_read and not moving else []
        ahead = read_direct(wanted) if wanted else None
        if ahead is not None:
            poses = ahead[: last - F + 1]
            after = ahead[last - F + 1] if len(ahead) > last - F + 1 else None
        state = _step_frames(cache, F, poses, read, end, after, tensed)[0]
    else:
        state = cache.sim.start(cache.time(F), position, rotation, tension=tensed_at(F), colliders=resting)
        cache.record(F, state, position, rotation, F)
        if F != start:
            cache.note = (f"Started at frame {F} from the relaxed pose (too far from a simulated frame to "
                          f"resimulate); play from frame {start} for the bake's motion.")
        if can_read and not rendering and not moving:
            # The next few frames in the background at once: played on right away, the next
            # frame finds them done (or nearly), instead of simulating them in the handler.
            _simulate_ahead(cache, F, read_direct, end, count=simulation_cache.READ_AHEAD_FRAMES,
                            poses_for_run=poses_for_run, tensed=tensed)
    return state


__all__ = ["dynamic_state", "hand_bones"]
