"""Bakes that read a constraint-free arm straight from its F-curves: the same keys as evaluating
the scene at every frame, on rotation modes, keyed location and scale and a turned object; the
reason when it does not apply; and the check against the scene that catches a wrong reading."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import reopen  # noqa: E402

from relaxed_hand_addon.blender.bake import baking
from relaxed_hand_addon.blender.common import scene_reading  # noqa: E402
from relaxed_hand_addon.blender.common.anim_compat import action_fcurves  # noqa: E402
from relaxed_hand_addon.rig import posing  # noqa: E402

pytestmark = pytest.mark.blender


def other_script(scene, depsgraph=None):
    """A frame handler that is not the add-on's: the bakes evaluate the scene then."""


def bake_keys(obj, mode, frames, evaluated=False):
    """(report, {(path, index): values}) of the hands' rotation channels; the bake undone."""
    if evaluated:
        bpy.app.handlers.frame_change_post.append(other_script)
    try:
        rep = baking.bake(bpy.context.scene, obj, mode=mode, frames=frames)
    finally:
        if evaluated:
            bpy.app.handlers.frame_change_post.remove(other_script)
    out = {}
    for fc in action_fcurves(obj.animation_data.action):
        if ".rotation" in fc.data_path and len(fc.keyframe_points) == frames[1] - frames[0] + 1:
            co = np.empty(2 * len(fc.keyframe_points))
            fc.keyframe_points.foreach_get("co", co)
            out[(fc.data_path, fc.array_index)] = co[1::2]
    baking.restore_original(obj)
    return rep, out


def arm_chain(obj, side="right"):
    hand = next(h for h in obj.relaxed_hand.hands if h.side == side)
    names, b = [], obj.data.bones[hand.bone_forearm]
    while b is not None:
        names.append(b.name)
        b = b.parent
    return names  # forearm first, root last


def stress_the_rig(obj):
    """Every channel kind on the arm's chain: Euler orders, axis-angle, an unnormalised
    quaternion, keyed location (on a connected bone too) and non-uniform scale; the object turned and moved (its scale is
    the model's: a scaled rig needs a new build)."""
    chain = arm_chain(obj)
    pbs = [obj.pose.bones[n] for n in chain]
    assert obj.data.bones[chain[0]].use_connect  # its keyed location is ignored, as Blender does
    pbs[0].rotation_mode = "AXIS_ANGLE"
    pbs[1].rotation_mode = "ZXY"
    if len(pbs) > 2:
        pbs[2].rotation_mode = "YZX"
    for k, f in enumerate((1, 80, 140, 145, 250)):
        s = math.sin(0.7 * k + 0.3)
        pbs[0].rotation_axis_angle = (0.6 * s + 0.2, 0.3, 1.0, 0.2 * k)
        pbs[0].keyframe_insert("rotation_axis_angle", frame=f)
        pbs[0].location = (0.05 * s, 0.0, 0.02 * k)
        pbs[0].keyframe_insert("location", frame=f)
        pbs[1].rotation_euler = (0.4 * s, -0.3 * k / 4, 0.5 * math.cos(k))
        pbs[1].keyframe_insert("rotation_euler", frame=f)
        pbs[1].scale = (1.0 + 0.1 * s, 1.0, 1.0 - 0.05 * k / 4)
        pbs[1].keyframe_insert("scale", frame=f)
        if len(pbs) > 2:
            pbs[2].rotation_euler = (0.2 * k / 4, 0.3 * s, 0.1)
            pbs[2].keyframe_insert("rotation_euler", frame=f)
            pbs[2].location = (0.01 * s, 0.02 * k / 4, -0.01)
            pbs[2].keyframe_insert("location", frame=f)
    root = pbs[-1]
    root.rotation_mode = "QUATERNION"
    root.rotation_quaternion = (2.0, 0.1, -0.2, 0.3)  # not normalised: Blender normalises it
    for i in range(4):  # unkeyed from here on: the static value counts
        fc = next((fc for fc in action_fcurves(obj.animation_data.action)
                   if fc.data_path == f'pose.bones["{root.name}"].rotation_quaternion' and fc.array_index == i), None)
        if fc is not None:
            fc.mute = True
    obj.rotation_euler = (0.3, -0.2, 1.1)
    obj.location = (0.5, -1.0, 0.2)
    bpy.context.view_layer.update()


def test_blender_rotation_rules_match_mathutils():
    from mathutils import Euler, Quaternion

    rng = np.random.default_rng(3)
    angles = rng.uniform(-3, 3, (5, 3))
    for order in posing.EULER_ORDERS:
        expected = np.array([np.array(Euler(a, order).to_matrix()) for a in angles])
        assert np.allclose(posing.euler_matrices(angles, order), expected, atol=1e-6), order
    quats = rng.normal(size=(5, 4))
    expected = np.array([np.array(Quaternion(q).normalized().to_matrix()) for q in quats])
    assert np.allclose(posing.quaternion_matrices(quats), expected, atol=1e-6)
    aa = np.column_stack([rng.uniform(-3, 3, 5), rng.normal(size=(5, 3))])
    expected = np.array([np.array(Quaternion(a[1:] / np.linalg.norm(a[1:]), a[0]).to_matrix()) for a in aa])
    assert np.allclose(posing.axis_angle_matrices(aa), expected, atol=1e-6)
    assert np.allclose(posing.axis_angle_matrices([[1.0, 0, 0, 0]]), np.eye(3))


def test_direct_reading_gives_the_evaluated_scenes_keys(built_file):
    obj = reopen(built_file)
    stress_the_rig(obj)
    rep, direct = bake_keys(obj, "kinematic", (1, 250))
    assert rep["scene_reading"] == "direct"
    rep_e, evaluated = bake_keys(obj, "kinematic", (1, 250), evaluated=True)
    assert rep_e["scene_reading"] == "evaluated (another add-on or script has a frame handler)"
    assert direct.keys() == evaluated.keys() and len(direct) == 2 * 16 * 4  # both hands' mapped bones
    assert max(np.max(np.abs(direct[k] - evaluated[k])) for k in direct) < 1e-5
    # A dynamic bake through the flick: its sub-frames are read from the F-curves too.
    rep, direct = bake_keys(obj, "dynamic", (120, 170))
    rep_e, evaluated = bake_keys(obj, "dynamic", (120, 170), evaluated=True)
    assert rep["scene_reading"] == "direct" and rep["subframe_frames"] == rep_e["subframe_frames"]
    assert sum(rep["subframe_frames"].values()) > 0
    assert max(np.max(np.abs(direct[k] - evaluated[k])) for k in direct) < 1e-4


def _constraint(obj):
    c = obj.pose.bones[arm_chain(obj)[1]].constraints.new("COPY_ROTATION")
    c.target = bpy.data.objects["camera"]


def _inherit(obj):
    obj.data.bones[arm_chain(obj)[1]].use_inherit_rotation = False


def _nla(obj):
    track = obj.animation_data.nla_tracks.new()
    track.strips.new("base", 1, obj.animation_data.action)


def _object_keys(obj):
    obj.keyframe_insert("location", frame=1)


def _parent(obj):
    obj.parent = bpy.data.objects["camera"]


@pytest.mark.parametrize("edit, reason", [
    (_constraint, "bones have constraints"),
    (_inherit, "does not inherit its parent's rotation and scale the default way"),
    (_nla, "the armature has NLA tracks"),
    (_object_keys, "the armature object itself is animated"),
    (_parent, "the armature has a parent"),
])
def test_where_direct_reading_does_not_apply_the_scene_is_evaluated(built_file, edit, reason):
    obj = reopen(built_file)
    edit(obj)
    bpy.context.view_layer.update()
    rep, keys = bake_keys(obj, "kinematic", (1, 30))
    assert rep["scene_reading"].startswith("evaluated (") and reason in rep["scene_reading"]
    assert len(keys) == 2 * 16 * 4


def test_a_reading_that_disagrees_with_the_scene_is_not_used(built_file, monkeypatch):
    obj = reopen(built_file)
    _, evaluated = bake_keys(obj, "kinematic", (1, 40), evaluated=True)
    real = posing.pose_matrices

    def off_by_a_little(*args, **kwargs):
        out = real(*args, **kwargs)
        return {n: m + 1e-3 for n, m in out.items()}

    monkeypatch.setattr(scene_reading.posing, "pose_matrices", off_by_a_little)
    rep, keys = bake_keys(obj, "kinematic", (1, 40))
    assert rep["scene_reading"] == "evaluated (reading the F-curves disagreed with the scene at frame 1)"
    assert max(np.max(np.abs(keys[k] - evaluated[k])) for k in keys) < 1e-6
