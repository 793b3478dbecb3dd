"""The live kinematic hand under tension: the static equilibrium of its blended muscles at each
frame (:func:`core.pipeline.kinematic_angles`), solved for the frames ahead in one batch.

A frame under tension is a small solve, not a lookup (about a millisecond alone).  Where the arm
follows its F-curves alone (the bakes' condition), the frame shown and the next BATCH_FRAMES are
read from the F-curves (the forearm, the tension, the keyed pose) and solved at once, as a
bake solves them; each later frame uses its solution only if the forearm the scene evaluated
there is the one it was solved for.  Elsewhere (constraints, drivers, a sub-frame) the frame is
solved alone, from the pose solved a frame before.  The solutions are dropped when the action
is edited (with the tension readers, see :func:`..common.tension.forget`).
"""

from __future__ import annotations

import numpy as np

from ..common import scene_reading, tension
from ..session import SESSION, hand_key
from ...core.pipeline import kinematic_angles

BATCH_FRAMES = 48
# A solution is used at a frame whose evaluated forearm agrees with the one it was solved for.
FOREARM_TOLERANCE = scene_reading.CHECK_TOLERANCE


def tensed_angles(scene, obj, obj_eval, index, hand, km, poser, frame, can_read=True):
    """The hand's DOF angles (23,) under tension at ``frame``, or None where it has none (its
    relaxed lookup then)."""
    reader = tension.reader_for(obj, index, hand, poser)
    key = hand_key(obj, hand.side)
    if not reader.active(hand):
        SESSION.tensed.pop(key, None)
        return None
    entry = SESSION.tensed.setdefault(key, {"frames": {}, "last": None, "model": hand.model_id})
    if entry["model"] != hand.model_id:
        entry.update(frames={}, last=None, model=hand.model_id)
    rotation = scene_reading.flat(poser.forearm_frame(obj_eval))
    solved = entry["frames"].get(frame)
    if solved is not None and scene_reading.close_enough(rotation, solved[0], FOREARM_TOLERANCE):
        entry["last"] = solved[1]
        return solved[1]
    if can_read and frame == int(frame) and scene is not None:
        batch = _solve_ahead(scene, obj, obj_eval, hand, km, poser, reader, int(frame))
        if batch is not None:
            entry["frames"] = batch
            solved = batch[frame]
            if scene_reading.close_enough(rotation, solved[0], FOREARM_TOLERANCE):
                entry["last"] = solved[1]
                return solved[1]
    t, keys = reader.read(hand, [frame])
    if not np.any(t > 0.0):
        return None
    last = entry["last"]
    q = kinematic_angles(km, np.array(rotation).reshape(1, 3, 3), t, keys,
                         start=None if last is None else last[None])[0]
    entry["last"] = q
    return q


def _solve_ahead(scene, obj, obj_eval, hand, km, poser, reader, frame):
    """{frame: (forearm rotation, 9 floats, DOF angles (23,))} for ``frame`` and the next
    BATCH_FRAMES (to the scene's end), read from the F-curves and solved at once; None where the
    F-curves alone do not give the arm (then each frame is solved alone)."""
    position, rotation = scene_reading.forearm_pose(scene, obj_eval, poser)
    read = scene_reading.direct_reader(scene, obj, poser, (frame, position, rotation))
    if read is None:
        return None
    frames = list(range(frame, max(frame, min(frame + BATCH_FRAMES, scene.frame_end)) + 1))
    R = np.array([r for _, r in read(frames)], dtype=float).reshape(-1, 3, 3)
    t, keys = reader.read(hand, frames)
    Q = kinematic_angles(km, R, t, keys)
    return {f: (tuple(R[i].ravel().tolist()), Q[i]) for i, f in enumerate(frames)}


def forget(obj=None) -> None:
    """Forget the solved frames of one armature's hands or all (their action was edited)."""
    for key in [k for k in SESSION.tensed if obj is None or k[0] == obj.session_uid]:
        del SESSION.tensed[key]


__all__ = ["BATCH_FRAMES", "forget", "tensed_angles"]
