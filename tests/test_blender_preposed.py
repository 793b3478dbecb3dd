"""Poses prepared ahead (blender/prepared_poses.py): the live hands written before each frame's
evaluation give the frames the handler alone gives, and anything that makes a prepared pose
wrong (keys, script edits, blending) falls back to it."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import reopen  # noqa: E402

from relaxed_hand_addon.blender.common import built_hands
from relaxed_hand_addon.blender.live import prepared_poses
from relaxed_hand_addon.blender.live import simulation_cache  # noqa: E402

pytestmark = pytest.mark.blender
FRAMES = range(1, 61)


def unnoticed(monkeypatch):
    """Edits that reach the add-on's depsgraph handler drop the prepared frames there; with that
    notice off, only each frame's check stands between an edit and a stale pose."""
    monkeypatch.setattr(prepared_poses, "has", lambda obj_name: False)


def hand_of(obj, side):
    return next(h for h in obj.relaxed_hand.hands if h.side == side)


def evaluated(obj):
    """Every pose bone's evaluated matrix and the deformed mesh's vertices at this frame."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    bones = {pb.name: np.array(pb.matrix) for pb in obj.evaluated_get(depsgraph).pose.bones}
    mesh = bpy.data.objects["arms"].evaluated_get(depsgraph).data
    co = np.empty(3 * len(mesh.vertices))
    mesh.vertices.foreach_get("co", co)
    return bones, co


def play(obj, mode, frames=FRAMES, prepared=True, monkeypatch=None, edit=None):
    """{frame: evaluated()} playing ``frames`` with both hands live in ``mode``; ``edit(f)``
    runs before each frame is set (a script changing the scene between frames)."""
    scene = bpy.context.scene
    if not prepared:  # nothing prepared: a kinematic hand's batches, a dynamic hand's runs
        monkeypatch.setattr(prepared_poses, "prepare_ahead", lambda *a, **k: None)
        monkeypatch.setattr(prepared_poses, "keep_run", lambda *a, **k: None)
    for h in obj.relaxed_hand.hands:
        h.live_mode = mode
        h.enabled = True
    simulation_cache.clear()
    prepared_poses.clear()
    out = {}
    scene.frame_set(frames[0])
    for f in frames:
        if edit is not None:
            edit(f)
        scene.frame_set(f)
        out[f] = evaluated(obj)
    if not prepared:
        monkeypatch.undo()
    return out


def worst(a, b):
    """Largest difference between two plays' bone matrices and vertices, over their frames."""
    bones = max(float(np.max(np.abs(a[f][0][n] - b[f][0][n]))) for f in a for n in a[f][0])
    verts = max(float(np.max(np.abs(a[f][1] - b[f][1]))) for f in a)
    return bones, verts


@pytest.mark.parametrize("mode", ["KINEMATIC", "DYNAMIC"])
def test_prepared_frames_are_the_frames_the_handler_alone_gives(built_file, mode, monkeypatch):
    obj = reopen(built_file)
    alone = play(obj, mode, prepared=False, monkeypatch=monkeypatch)
    assert prepared_poses.state(obj, hand_of(obj, "right")) is None
    with_prepared = play(obj, mode)
    for side in ("left", "right"):
        state = prepared_poses.state(obj, hand_of(obj, side))
        # Most frames were shown as prepared (a dynamic hand's first ones wait for its
        # simulation ahead), none failed its check.
        assert state.used >= (len(FRAMES) - 3 if mode == "KINEMATIC" else len(FRAMES) // 2), (side, state.used)
        assert state.failed == 0
    bones, verts = worst(alone, with_prepared)
    assert bones < 1e-5 and verts < 1e-5, (bones, verts)


def test_a_finger_keyed_by_a_script_between_frames_is_posed_as_the_handler_poses_it(built_file, monkeypatch):
    obj = reopen(built_file)
    hand = hand_of(obj, "right")
    finger = built_hands.built_hand(obj, hand)[2].mapped[5][0]

    def key_finger(f):
        if f == 30:
            pb = bpy.data.objects["metarig"].pose.bones[finger]
            pb.rotation_mode = "QUATERNION"
            pb.rotation_quaternion = (0.9, 0.3, 0.0, 0.0)
            pb.keyframe_insert("rotation_quaternion", frame=1)

    alone = play(obj, "KINEMATIC", prepared=False, monkeypatch=monkeypatch, edit=key_finger)
    obj = reopen(built_file)
    unnoticed(monkeypatch)
    with_prepared = play(obj, "KINEMATIC", edit=key_finger)
    state = prepared_poses.state(obj, hand_of(obj, "right"))
    # Frame 30 evaluated the key, not the written rotation: the check saw it; then a hand with
    # a keyed bone prepares nothing.
    assert state.failed == 1 and state.used >= 25 and not state.frames
    bones, verts = worst(alone, with_prepared)
    assert bones < 1e-5 and verts < 1e-5, (bones, verts)


def test_arm_keys_edited_by_a_script_are_prepared_again(built_file, monkeypatch):
    from relaxed_hand_addon.blender.common.anim_compat import object_fcurves

    def move_arm(f):
        if f == 20:  # every key of the right arm moved
            for fc in object_fcurves(bpy.data.objects["metarig"]):
                if '"upper_arm.R"' in fc.data_path or '"forearm.R"' in fc.data_path:
                    for k in fc.keyframe_points:
                        k.co[1] += 0.3
                        k.handle_left[1] += 0.3
                        k.handle_right[1] += 0.3
                    fc.update()

    alone = play(reopen(built_file), "KINEMATIC", prepared=False, monkeypatch=monkeypatch, edit=move_arm)
    obj = reopen(built_file)
    with_prepared = play(obj, "KINEMATIC", edit=move_arm)
    state = prepared_poses.state(obj, hand_of(obj, "right"))
    # The edited action dropped the frames prepared before; prepared again from the new keys.
    assert state.used >= len(FRAMES) - 22 and state.failed == 0
    bones, verts = worst(alone, with_prepared)
    assert bones < 1e-5 and verts < 1e-5, (bones, verts)


def test_a_constraint_added_by_a_script_fails_the_check_and_falls_back_to_the_handler(built_file, monkeypatch):
    def constrain(f):
        if f == 20:  # the forearm no longer follows its keys alone: nothing prepared holds
            c = bpy.data.objects["metarig"].pose.bones["forearm.R"].constraints.new("LIMIT_ROTATION")
            c.use_limit_x, c.min_x, c.max_x = True, 0.0, 0.2
            c.owner_space = "LOCAL"

    alone = play(reopen(built_file), "KINEMATIC", prepared=False, monkeypatch=monkeypatch, edit=constrain)
    obj = reopen(built_file)
    unnoticed(monkeypatch)
    with_prepared = play(obj, "KINEMATIC", edit=constrain)
    state = prepared_poses.state(obj, hand_of(obj, "right"))
    assert state.failed >= 1 and not state.frames  # the check caught it; none prepared since
    bones, verts = worst(alone, with_prepared)
    assert bones < 1e-5 and verts < 1e-5, (bones, verts)


def test_a_blended_hand_is_never_prepared(built_file, monkeypatch):
    def blended():
        obj = reopen(built_file)
        for h in obj.relaxed_hand.hands:
            h.influence = 0.5
        return obj

    alone = play(blended(), "KINEMATIC", prepared=False, monkeypatch=monkeypatch)
    obj = blended()
    with_prepared = play(obj, "KINEMATIC")
    for side in ("left", "right"):
        state = prepared_poses.state(obj, hand_of(obj, side))
        assert state is None or (not state.frames and state.used == 0)
    bones, verts = worst(alone, with_prepared)
    assert bones < 1e-6 and verts < 1e-6


def test_turning_a_hand_off_forgets_its_prepared_frames_and_the_pre_handler_pauses_for_bakes(built_file):
    from relaxed_hand_addon.blender.common import handlers

    obj = reopen(built_file)
    play(obj, "KINEMATIC", frames=range(1, 11))
    right = hand_of(obj, "right")
    assert prepared_poses.state(obj, right).frames
    right.enabled = False
    assert prepared_poses.state(obj, right) is None
    with handlers.frame_handlers_paused():
        assert not any(handlers.ours(h) for h in bpy.app.handlers.frame_change_pre)
    assert any(handlers.ours(h) for h in bpy.app.handlers.frame_change_pre)
