"""Poses prepared ahead: the live hands' rotations for the frames to come, written before
Blender evaluates each frame, so that it evaluates the frame once.

The live handler runs in ``frame_change_post``, after Blender has evaluated the frame; what it
writes there must be tagged, and the tag makes Blender copy the whole armature into its
evaluated copy and evaluate it again (its pose and every mesh it deforms): on the sample scene
more than both hands' Python costs (docs/performance.md).  Where the armature's bones follow its action
alone (see :mod:`..common.scene_reading`), the forearm and the few bones a pose depends on are read from
the F-curves for the frames ahead, and the hand's pose at each is computed in one batch
(:meth:`..common.poser.HandPoser.bases_many`): a kinematic hand's for the next BATCH_FRAMES from the
lookup (:func:`prepare_ahead`), a dynamic hand's by each run ahead for its own frames, in its thread
once they are simulated (:func:`for_run`, kept by :func:`keep_run` with the states they came
from).  ``frame_change_pre`` writes the frame's prepared
rotations into the original bones and into the evaluated armature's, tagging nothing
(:func:`.pose_writing.write_prepared`): the frame's one evaluation poses the evaluated armature
with them (its unanimated channels are not reset by a frame change), and should anything tag
the rig meanwhile, the copy it makes holds the same values.

Nothing is taken on trust: ``frame_change_post`` compares the frame's evaluated data with
what its prepared pose was computed from (the forearm's world frame, the bones the pose
depends on, to :data:`.scene_reading.CHECK_TOLERANCE`) and the written rotations with what the
bones hold (a keyed bone's F-curve overrides what was written before evaluation).  Only where
all agree does the handler leave the pose as evaluated; otherwise it computes and writes the
pose as it does without preparation (a second evaluation: a changed rig costs time, never a
wrong pose), forgets the hand's prepared frames and prepares none for COOLDOWN_FRAMES.
Blended hands (influence under 1, additive) are never prepared.  The frames are plain data
(no Blender pointers), per hand in the session registry, emptied on file load, on unregister, when a hand is turned
off or changes mode or model, and when the armature or its action is edited.
"""

import math
from types import MappingProxyType
from dataclasses import dataclass, field

import numpy as np

from ..common import armature
from ..common import pose_writing
from ..common.poser import StackedCapture
from ..common import scene_reading, tension
from ..common.anim_compat import find_object_fcurve, keyed_rotation_bones
from ..session import SESSION, hand_key
from ...core.pipeline import kinematic_angles

# Frames prepared in one batch (one F-curve reader, one bases_many): a third of a batch's cost
# is fixed, so long batches cost a frame little.
BATCH_FRAMES = 96
# A batch is prepared once fewer than this many frames after the current one are.
MARGIN_FRAMES = 24
# The left hand prepares its batches this many frames sooner than the right, so that no frame
# pays for both hands' batches.
STAGGER = MappingProxyType({"left": 12, "right": 0})
# After a prepared frame failed its check, no preparation for this many frames.
COOLDOWN_FRAMES = 48


@dataclass
class Frame:
    """One frame's prepared pose and what it was computed from."""

    written: dict  # bone -> (w, x, y, z)
    forearm: tuple  # the forearm's world frame, 9 floats (row-major)
    evaluated: dict  # bone -> 9 floats: its armature-space rotation (bones the pose depends on, not its own)
    basis: dict  # bone -> 9 floats: its basis rotation
    state: object  # the dynamic cache's state the angles came from (None: the lookup)


@dataclass
class HandFrames:
    """The prepared frames of one hand (one model, one live mode)."""

    key: tuple  # (model_id, live_mode)
    frames: dict = field(default_factory=dict)  # frame -> Frame
    written: tuple = None  # (frame, {bone: (property, values)}) written by frame_change_pre
    cooldown_until: float = -math.inf
    # Every frame of ready_from..ready_until was prepared (kinematic): a frame inside needs no
    # look at the frames (see :func:`prepare_ahead`).
    ready_from: int = None
    ready_until: int = None
    used: int = 0  # frames shown as prepared (counts, for tests and benchmarks)
    failed: int = 0  # prepared frames that failed their check


_MAX_FRAMES = 2400  # kept per hand (100 s at 24 fps, about 5 MB; past that the latest)


def clear(obj=None, side=None):
    """Forget the prepared frames of one hand, one armature, or all."""
    SESSION.forget_prepared(None if obj is None else obj.session_uid, side)


def has(obj):
    """Whether any hand of this armature has prepared frames."""
    uid = obj.session_uid
    return any(k[0] == uid and e.frames for k, e in SESSION.prepared.items())


def has_any():
    """Whether any hand has prepared frames."""
    return any(e.frames for e in SESSION.prepared.values())


def state(obj, hand):
    """The hand's prepared frames (None when there are none): for tests and benchmarks."""
    return SESSION.prepared.get(hand_key(obj, hand.side))


def _entry(obj, hand):
    key = (hand.model_id, hand.live_mode)
    entry = SESSION.prepared.get(hand_key(obj, hand.side))
    if entry is None or entry.key != key:
        entry = SESSION.prepared[hand_key(obj, hand.side)] = HandFrames(key)
    return entry


def write_frame(obj, obj_eval, hand, frame, state=None):
    """In ``frame_change_pre``: write the hand's prepared pose for ``frame`` (an integer frame)
    into ``obj`` and its evaluated copy ``obj_eval`` if it has one (and, dynamic, ``state`` is
    still the cached state it was made from)."""
    entry = SESSION.prepared.get(hand_key(obj, hand.side))
    if entry is None:
        return
    entry.written = None
    prepared = entry.frames.get(frame)
    if prepared is None or entry.key != (hand.model_id, hand.live_mode) or prepared.state is not state:
        return
    entry.written = (frame, pose_writing.write_prepared(obj, obj_eval, prepared.written))


def verified(obj, obj_eval, hand, poser, frame, state, weight):
    """In ``frame_change_post``: whether the frame was evaluated with the pose written for it
    in ``frame_change_pre`` and that pose is the one the handler would compute now (see the
    module doc); a failed check forgets the hand's prepared frames for a while."""
    entry = SESSION.prepared.get(hand_key(obj, hand.side))
    if entry is None or entry.written is None:
        return False
    written_frame, written = entry.written
    entry.written = None
    prepared = entry.frames.get(written_frame)
    if written_frame != frame or prepared is None or prepared.state is not state:
        return False
    tol = scene_reading.CHECK_TOLERANCE
    ok = weight >= 1.0 and not hand.additive and scene_reading.close_enough(scene_reading.flat(poser.forearm_frame(obj_eval)), prepared.forearm, tol)
    if ok:
        eval_bones = obj_eval.pose.bones
        # What the evaluated bones hold is what was written (a keyed bone's F-curve, or a copy
        # from an original something else changed, would show here), to the bit.
        ok = (pose_writing.held_prepared(obj_eval, written)
              and all(scene_reading.close_enough(scene_reading.flat(armature.rotation_part(eval_bones[n].matrix)), v, tol) for n, v in prepared.evaluated.items())
              and all(scene_reading.close_enough(scene_reading.flat(eval_bones[n].matrix_basis.to_3x3().normalized()), v, tol)
                      for n, v in prepared.basis.items()))
    if ok:
        entry.used += 1
        return True
    entry.frames.clear()
    entry.ready_from = entry.ready_until = None
    entry.failed += 1
    entry.cooldown_until = frame + COOLDOWN_FRAMES
    return False


def eligible(obj, index, hand, poser):
    """Whether the hand's pose at a frame is its relaxed pose alone (influence 1, unanimated,
    not additive) written over bones no F-curve of the action sets: the only poses prepared
    (it scans the action's keys: asked once a batch or a run, not every frame)."""
    if hand.additive or hand.influence < 1.0:
        return False
    if find_object_fcurve(obj, f"relaxed_hand.hands[{index}].influence") is not None:
        return False
    if tension.reader_for(obj, index, hand, poser).active(hand):
        return False  # its pose is the tensed equilibrium, solved when the frame is shown
    return not keyed_rotation_bones(obj) & {name for name, _ in poser.mapped}


def _frames(poser, rotations, capture, Q):
    """The prepared poses (as plain data, see :class:`Frame`) of frames whose forearm rotations
    (T,3,3), StackedCapture and angles Q (T,23) are given: numpy only, no Blender data (a
    dynamic hand's run calls it in its thread)."""
    n = len(Q)
    mapped = {name for name, _ in poser.mapped}
    quats = {name: q.tolist() for name, q in poser.bases_many(capture, Q).items()}
    forearms = np.asarray(rotations)[:n].reshape(n, 9).tolist()
    evs = {k: v[:n].reshape(n, 9).tolist() for k, v in capture.evaluated.items() if k not in mapped}
    bas = {k: v[:n].reshape(n, 9).tolist() for k, v in capture.basis.items()}
    return [({name: q[j] for name, q in quats.items()}, tuple(forearms[j]),
             {k: v[j] for k, v in evs.items()}, {k: v[j] for k, v in bas.items()}) for j in range(n)]


def for_run(poser, frames, rotations, capture):
    """For a dynamic hand's run ahead over ``frames`` (their forearm rotations and the
    StackedCapture of the run's reading, from :func:`.live._direct_reader`): the function its
    thread calls with the simulated angles, making the frames' prepared poses
    (:func:`keep_run` keeps them once the run is collected)."""
    n = len(frames)
    capture = StackedCapture({k: v[:n] for k, v in capture.evaluated.items()},
                                      {k: v[:n] for k, v in capture.basis.items()}, n)
    return lambda Q: _frames(poser, rotations, capture, Q)


def keep_run(obj, hand, frames, states, prepared):
    """Keep a dynamic hand's run's prepared poses, each with the cached state it was made from."""
    entry = _entry(obj, hand)
    for f, state, (written, forearm, ev, ba) in zip(frames, states, prepared):
        if f >= entry.cooldown_until:
            entry.frames[f] = Frame(written, forearm, ev, ba, state)
    _trim(entry)


def _trim(entry):
    if len(entry.frames) > _MAX_FRAMES:
        for f in sorted(entry.frames)[:len(entry.frames) - _MAX_FRAMES]:
            del entry.frames[f]


def prepare_ahead(scene, obj, obj_eval, index, hand, km, poser, frame):
    """In ``frame_change_post``, after a kinematic hand's frame: once fewer than MARGIN_FRAMES
    frames after ``frame`` are prepared, prepare the next BATCH_FRAMES, where the F-curves alone
    move the arm (the reading checked against this frame's evaluated scene).  (A dynamic hand's
    runs ahead prepare their frames: :func:`for_run`.)"""
    entry = _entry(obj, hand)
    F = int(frame)
    if frame != F or frame < entry.cooldown_until:
        return
    margin = MARGIN_FRAMES + STAGGER.get(hand.side, 0)
    if entry.ready_from is not None and entry.ready_from - 1 <= F < entry.ready_until - margin:
        return  # enough prepared ahead (most frames: no lookups)
    first = F + 1
    while first - F <= margin and first in entry.frames:
        first += 1
    if first - F > margin:
        entry.ready_from, entry.ready_until = F + 1, first - 1
        return
    last = min(first + BATCH_FRAMES - 1, scene.frame_end)
    if first > last:
        return
    if not eligible(obj, index, hand, poser):
        entry.cooldown_until = frame + COOLDOWN_FRAMES  # asked again after a while, not every frame
        return
    pose_bones, basis_bones = poser.direct_bones()
    reader, _ = scene_reading.fcurve_reader(scene, obj, pose_bones, basis_bones)
    if reader is None:
        entry.cooldown_until = frame + COOLDOWN_FRAMES
        return
    frames = [F, *range(first, last + 1)]
    poses, basis = reader.read(frames)
    R, heads, stacked = poser.from_poses(reader.world, poses, basis)
    # The reading must give this frame's evaluated scene, as a bake's reading must.
    if not (scene_reading.close_enough(scene_reading.flat(poser.forearm_frame(obj_eval)), R[0].ravel().tolist(), scene_reading.CHECK_TOLERANCE)
            and scene_reading.capture_agrees(poser, poser.capture(obj, obj_eval), stacked, 0)):
        entry.cooldown_until = frame + COOLDOWN_FRAMES
        return
    R = R[1:]
    capture = StackedCapture({k: v[1:] for k, v in stacked.evaluated.items()},
                                      {k: v[1:] for k, v in stacked.basis.items()}, len(R))
    for f, (written, forearm, ev, ba) in zip(frames[1:], _frames(poser, R, capture,
                                                                 kinematic_angles(km, R))):
        entry.frames[f] = Frame(written, forearm, ev, ba, None)
    # Frames F+1..first-1 were found prepared above, first..last are now.
    entry.ready_from, entry.ready_until = F + 1, last
    _trim(entry)


__all__ = ["BATCH_FRAMES", "clear", "eligible", "for_run", "has", "has_any", "keep_run", "prepare_ahead", "state",
           "verified", "write_frame"]
