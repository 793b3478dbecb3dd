"""The Blender side, headless: detection, build operator, live handler, acceptance angles."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import (  # noqa: E402
    activate,
    measured_angles,
    mixamo_name,
    open_sample,
    pose_forearm,
    register_addon,
    variant_rig,
)

from relaxed_hand_addon.blender.common import armature
from relaxed_hand_addon.blender.common import poser
from relaxed_hand_addon.blender.common import built_hands
from relaxed_hand_addon.blender.live import handlers as live
from relaxed_hand_addon import core
from relaxed_hand_addon.core.hand import paper_data
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX
from mathutils import Quaternion  # noqa: E402

pytestmark = pytest.mark.blender
GRID = "6"  # calibration orientations are grid nodes at 6 degrees too; builds 4x faster


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    register_addon()
    obj = open_sample(tmp_path_factory.mktemp("live"))
    obj.animation_data.action = None  # pose the forearm by hand
    activate(obj)
    assert bpy.ops.relaxed_hand.detect() == {"FINISHED"}
    for h in obj.relaxed_hand.hands:
        h.grid_step = GRID
    assert bpy.ops.relaxed_hand.build(hand_index=-1) == {"FINISHED"}
    yield obj
    try:
        for h in obj.relaxed_hand.hands:
            h.enabled = False
    except ReferenceError:
        pass  # a later test opened another file


def hand_of(obj, side):
    for i, h in enumerate(obj.relaxed_hand.hands):
        if h.side == side:
            return i, h
    raise KeyError(side)


def relaxed_angles(obj, side, inclination, rotation):
    _, hand = hand_of(obj, side)
    rig_hand = built_hands.built_hand(obj, hand)[1]
    pose_forearm(obj, rig_hand, inclination, rotation)
    hand.enabled = True
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    return measured_angles(obj, rig_hand)


def test_detects_both_metarig_hands(scene):
    sides = sorted(h.side for h in scene.relaxed_hand.hands)
    assert sides == ["left", "right"]
    _, left = hand_of(scene, "left")
    assert left.bone_hand == "hand.L" and left.bone_forearm == "forearm.L"
    assert left.bone_thumb_1 == "thumb.01.L" and left.bone_little_3 == "f_pinky.03.L"
    assert "Built for hand.L" in left.status and "skipped" not in left.status


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("key", list(paper_data.TUNED_IN))
def test_calibration_orientations_match_table_2(scene, side, key):
    inc, rot = (math.radians(x) for x in paper_data.CALIBRATION_ORIENTATIONS_DEG[key])
    if side == "left":
        rot = -rot  # thumb up is -90 degrees for a left hand
    q = relaxed_angles(scene, side, inc, rot)
    for name in paper_data.TUNED_IN[key]:
        rest, dev = paper_data.TABLE2_DEG[name]
        got = math.degrees(q[DOF_INDEX[name]])
        assert abs(got - (rest + dev)) < 3.0, (side, key, name, got, rest + dev)


def test_palm_up_no_finger_past_its_limit(scene):
    for inc in (0.0, math.radians(30), math.radians(-30)):
        q = relaxed_angles(scene, "right", inc, math.pi)
        for i, name in enumerate(core.DOF_NAMES):
            if name.startswith(("index", "middle", "ring", "little")) and name.endswith("flexion"):
                lo, hi = core.joint_range(name)
                assert math.degrees(lo - q[i]) < 0.5 and math.degrees(q[i] - hi) < 0.5, (name, math.degrees(q[i]))


def test_left_and_right_mirror(scene):
    for inc, rot in [(0.3, 0.8), (-0.7, -2.0), (0.0, 1.2)]:
        right = relaxed_angles(scene, "right", inc, rot)
        left = relaxed_angles(scene, "left", inc, -rot)
        skip = DOF_INDEX["thumb_cmc_rotation"]  # axial: not measurable from bone positions
        diff = np.degrees(np.abs(np.delete(right - left, skip)))
        assert diff.max() < 1.0, diff.max()


def test_renamed_rolled_scaled_rig_gives_the_same_angles(scene):
    variant = variant_rig(scene, "mixamo_variant", rename=mixamo_name, roll_seed=7, unit_scale=100.0,
                          object_scale=0.01)
    activate(variant)
    assert bpy.ops.relaxed_hand.detect() == {"FINISHED"}
    _, hand = hand_of(variant, "right")
    assert hand.bone_hand == "mixamorig:RightHand"
    hand.grid_step = GRID
    assert bpy.ops.relaxed_hand.build(hand_index=-1) == {"FINISHED"}
    for inc, rot in [(0.0, 0.0), (-math.pi / 2, 0.0), (0.0, math.pi / 2), (0.4, 2.5)]:
        a = relaxed_angles(scene, "right", inc, rot)
        b = relaxed_angles(variant, "right", inc, rot)
        skip = DOF_INDEX["thumb_cmc_rotation"]
        assert np.degrees(np.abs(np.delete(a - b, skip))).max() < 1.0
    for h in variant.relaxed_hand.hands:
        h.enabled = False
    bpy.data.objects.remove(variant)
    activate(scene)


def test_influence_and_toggle_keep_the_animators_pose(scene):
    _, hand = hand_of(scene, "right")
    hand.enabled = False
    rig_hand = built_hands.built_hand(scene, hand)[1]
    pose_forearm(scene, rig_hand, 0.0, 0.0)
    pb = scene.pose.bones["f_index.02.R"]
    pb.rotation_mode = "QUATERNION"
    pb.rotation_quaternion = (0.98, 0.2, 0.0, 0.0)
    pb.rotation_quaternion.normalize()
    animator = pb.rotation_quaternion.copy()
    hand.influence = 0.0
    hand.enabled = True
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    assert pb.rotation_quaternion.rotation_difference(animator).angle < 1e-6  # influence 0 = exactly keyed
    hand.influence = 1.0
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    full = pb.rotation_quaternion.copy()
    assert full.rotation_difference(animator).angle > math.radians(2)
    hand.influence = 0.5
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    half = pb.rotation_quaternion.copy()
    assert half.rotation_difference(animator).angle == pytest.approx(0.5 * full.rotation_difference(animator).angle,
                                                                      rel=0.05)
    hand.enabled = False
    assert pb.rotation_quaternion.rotation_difference(animator).angle < 1e-6  # toggled off: as the animator left it
    hand.influence = 1.0


def test_live_pose_is_the_same_in_every_rotation_mode(scene):
    # The handler writes a hand's rotations as raw arrays with one pose update
    # (pose_writing.write_bases): each bone in its own mode, and the evaluated
    # pose of the same frame shows it.
    _, hand = hand_of(scene, "right")
    quaternion = relaxed_angles(scene, "right", 0.4, 2.5)
    modes = {"f_index.02.R": "XYZ", "f_middle.01.R": "ZXY", "thumb.02.R": "AXIS_ANGLE", "f_ring.03.R": "YZX"}
    before = {name: scene.pose.bones[name].rotation_mode for name in modes}
    try:
        for name, mode in modes.items():
            pb = scene.pose.bones[name]
            pb.rotation_mode = mode  # converts the rotation: set it back to rest so the handler must write it
            if mode == "AXIS_ANGLE":
                pb.rotation_axis_angle = (0.0, 0.0, 1.0, 0.0)
            else:
                pb.rotation_euler = (0.0, 0.0, 0.0)
        bpy.context.scene.frame_set(bpy.context.scene.frame_current)
        mixed = measured_angles(scene, built_hands.built_hand(scene, hand)[1])
        assert np.degrees(np.abs(mixed - quaternion)).max() < 0.01
        assert tuple(scene.pose.bones["f_index.02.R"].rotation_euler) != (0.0, 0.0, 0.0)
    finally:
        for name, mode in before.items():
            scene.pose.bones[name].rotation_mode = mode
        hand.enabled = False


def _evaluated_pose_and_mesh(obj, names):
    # Read the evaluated data as the frame left it (the view layer's depsgraph
    # evaluates nothing when asked for it, unlike evaluated_depsgraph_get).
    dg = bpy.context.view_layer.depsgraph
    ev = obj.evaluated_get(dg)
    pose = np.array([[list(row) for row in ev.pose.bones[n].matrix] for n in names])
    mesh = bpy.data.objects["arms"].evaluated_get(dg).data
    co = np.zeros(3 * len(mesh.vertices))
    mesh.vertices.foreach_get("co", co)
    return pose, co


def test_live_pose_reaches_the_deformed_mesh_in_the_same_frame(scene):
    _, hand = hand_of(scene, "right")
    rig_hand = built_hands.built_hand(scene, hand)[1]
    names = rig_hand.mapping.bones()
    pose_forearm(scene, rig_hand, 0.0, 0.0)
    hand.enabled = True
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    pose_a, mesh_a = _evaluated_pose_and_mesh(scene, names)
    try:
        # Only the forearm changes here: the hand's new pose comes from the handler alone.
        pose_forearm(scene, rig_hand, 0.9, 2.0)
        bpy.context.scene.frame_set(bpy.context.scene.frame_current)
        pose_b, mesh_b = _evaluated_pose_and_mesh(scene, names)
        # The same as a full re-evaluation of everything, done afterwards.
        scene.update_tag(refresh={"OBJECT", "DATA"})
        bpy.data.objects["arms"].update_tag(refresh={"OBJECT", "DATA"})
        bpy.context.evaluated_depsgraph_get()
        pose_full, mesh_full = _evaluated_pose_and_mesh(scene, names)
        assert np.abs(pose_b - pose_full).max() < 1e-6
        assert np.abs(mesh_b - mesh_full).max() < 1e-6
        assert np.abs(pose_b - pose_a).max() > 0.01 and np.abs(mesh_b - mesh_a).max() > 0.001  # it moved
    finally:
        hand.enabled = False


def test_orientation_read_through_the_depsgraph(scene):
    _, hand = hand_of(scene, "right")
    rig_hand = built_hands.built_hand(scene, hand)[1]
    pose_forearm(scene, rig_hand, 0.25, -1.0, heading=0.7)
    ev = scene.evaluated_get(bpy.context.evaluated_depsgraph_get())
    inc, rot = armature.forearm_orientation(ev, rig_hand)
    assert inc == pytest.approx(0.25, abs=1e-5) and rot == pytest.approx(-1.0, abs=1e-5)
    # The live handler's mathutils path reads the same angles (in single precision, as
    # mathutils computes); at the poles, where rotation means nothing, the same pose.
    km, _, plan = built_hands.built_hand(scene, hand)
    for pose in ((0.25, -1.0, 0.7), (1.2, 3.1, 2.0), (-0.5 * math.pi, 0.3, 0.0), (0.5 * math.pi, 2.0, -1.0)):
        pose_forearm(scene, rig_hand, *pose)
        ev = scene.evaluated_get(bpy.context.evaluated_depsgraph_get())
        fast, ref = plan.orientation(ev), armature.forearm_orientation(ev, rig_hand)
        assert abs(fast[0] - ref[0]) < 1e-6, pose
        assert np.abs(km.lookup(*fast) - km.lookup(*ref)).max() < 1e-4, pose
        if abs(pose[0]) < 1.5:
            assert abs(math.remainder(fast[1] - ref[1], 2 * math.pi)) < 1e-5, pose


def test_models_live_in_hidden_texts_not_on_the_rig(scene):
    # Blender copies a rig's own properties into its evaluated copy whenever a
    # pose bone changes: megabytes of model there made every live frame slow.
    # The models are hidden text datablocks the hands point to; a rebuild
    # replaces its text instead of piling them up.
    obj = scene

    def sizes(idprops):
        return sum(len(v) if isinstance(v, (str, bytes)) else sizes(v) if hasattr(v, "keys") else 0
                   for v in (idprops[k] for k in idprops.keys()))

    texts = {h.side: h.model_text for h in obj.relaxed_hand.hands}
    assert all(t is not None and t.name.startswith(".") and t.users >= 1 for t in texts.values())
    assert sizes(obj) < 100_000 and sizes(obj.data) < 100_000
    assert len(texts["left"]["relaxed_hand_model"]) > 100_000 and len(texts["left"].as_string()) < 1000
    _, hand = hand_of(obj, "left")
    before = {t.name for t in bpy.data.texts}
    hand.stiffness_wrist = 1.5
    assert bpy.ops.relaxed_hand.build(hand_index=list(obj.relaxed_hand.hands).index(hand)) == {"FINISHED"}
    after = {t.name for t in bpy.data.texts}
    assert len(after) == len(before) and hand.model_text.name in after - before
    hand.stiffness_wrist = 1.0
    assert bpy.ops.relaxed_hand.build(hand_index=list(obj.relaxed_hand.hands).index(hand)) == {"FINISHED"}


def test_toggle_writes_no_keys(tmp_path):
    register_addon()
    obj = open_sample(tmp_path)
    from relaxed_hand_addon.blender.common.anim_compat import object_fcurves

    before = {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points] for fc in object_fcurves(obj)}
    activate(obj)
    bpy.ops.relaxed_hand.detect()
    for h in obj.relaxed_hand.hands:
        h.grid_step = "10"
    bpy.ops.relaxed_hand.build(hand_index=-1)
    sc = bpy.context.scene
    sc.frame_set(60)
    keyed = {pb.name: pb.rotation_quaternion.copy() for pb in obj.pose.bones}
    for h in obj.relaxed_hand.hands:
        h.enabled = True
    for f in (10, 60, 120):
        sc.frame_set(f)
    assert obj.pose.bones["f_index.02.L"].rotation_quaternion.rotation_difference(
        keyed["f_index.02.L"]).angle > 1e-3
    for h in obj.relaxed_hand.hands:
        h.enabled = False
    sc.frame_set(60)
    for name, q in keyed.items():
        assert obj.pose.bones[name].rotation_quaternion.rotation_difference(q).angle < 1e-6, name
    after = {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points] for fc in object_fcurves(obj)}
    assert after == before


def test_handler_registered_once_and_removed():
    import relaxed_hand_addon

    register_addon()
    relaxed_hand_addon.unregister()
    relaxed_hand_addon.register()
    ours = [h for h in bpy.app.handlers.frame_change_post if getattr(h, "__module__", "").startswith("relaxed_hand")]
    assert len(ours) == 1
    relaxed_hand_addon.unregister()
    ours = [h for h in bpy.app.handlers.frame_change_post if getattr(h, "__module__", "").startswith("relaxed_hand")]
    assert ours == []
    assert not hasattr(bpy.types.Object, "relaxed_hand")
    relaxed_hand_addon.register()


def test_model_survives_save_and_reload_and_flags_a_changed_rig(tmp_path):
    register_addon()
    obj = open_sample(tmp_path)
    activate(obj)
    bpy.ops.relaxed_hand.detect()
    for h in obj.relaxed_hand.hands:
        h.grid_step = "10"
    bpy.ops.relaxed_hand.build(hand_index=-1)
    path = str(tmp_path / "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["metarig"]
    _, hand = hand_of(obj, "left")
    km, rig_hand, _ = built_hands.built_hand(obj, hand)
    assert km.step_deg == 10.0
    # Lengthen a finger bone: the stored model no longer fits and says why.
    activate(obj)
    bpy.ops.object.mode_set(mode="EDIT")
    eb = obj.data.edit_bones["f_index.02.L"]
    eb.tail = eb.head + (eb.tail - eb.head) * 1.3
    bpy.ops.object.mode_set(mode="OBJECT")
    built_hands.forget()
    hand.enabled = True
    bpy.context.scene.frame_set(5)
    assert "no longer fits" in hand.last_error and "f_index.02.L" in hand.last_error
    hand.enabled = False



def test_operators_report_errors_not_tracebacks(tmp_path):
    register_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    register_addon()
    bpy.ops.object.armature_add()
    obj = bpy.context.active_object
    with pytest.raises(RuntimeError, match="No hand was found"):
        bpy.ops.relaxed_hand.detect()
    bpy.ops.mesh.primitive_cube_add()
    assert not bpy.ops.relaxed_hand.build.poll()
    activate(obj)
    with pytest.raises(RuntimeError, match="No hand was found"):
        bpy.ops.relaxed_hand.build(hand_index=-1)


def _sample_plan(tmp_path):
    """The sample rig's right hand: (object, tuned hand, HandPoser)."""
    register_addon()
    obj = open_sample(tmp_path)
    mapping = [m for m in armature.find_hands(obj) if m.side == "right"][0]
    rig_hand = armature.measure_hand(obj, mapping)
    tuned = core.tune(rig_hand.geometry, fit_damping=False, passive="paper")
    return obj, tuned, poser.HandPoser(obj, rig_hand, tuned.tree)


def test_pose_plan_kinematics_match_the_core_tree(tmp_path):
    _, tuned, plan = _sample_plan(tmp_path)
    q = np.random.default_rng(4).uniform(-0.5, 1.0, 23)
    R_core, _ = tuned.tree.body_frames(q[None])
    for k, R in enumerate(plan.segment_rotations(q)):
        assert np.allclose(np.array(R), R_core[0, k], atol=1e-6)


def test_pose_plan_batch_matches_one_frame_at_a_time(tmp_path):
    # Bakes pose a thousand frames at once (numpy); the live handler one at a
    # time (mathutils).  Same rig, frames and angles: the same local rotations.
    obj, _, plan = _sample_plan(tmp_path)
    assert plan.need_basis  # the metarig's palm bones sit between the hand and the fingers
    scene = bpy.context.scene
    frames = (1, 60, 105, 144, 200)
    captured = []
    for f in frames:
        scene.frame_set(f)
        captured.append(plan.capture(obj, obj.evaluated_get(bpy.context.evaluated_depsgraph_get())))
    Q = np.random.default_rng(7).uniform(-0.6, 1.2, (len(frames), 23))
    batch = plan.bases_many(captured, Q)
    for n in range(len(frames)):
        one = plan.bases_from(captured[n], Q[n])
        for name, _ in plan.mapped:
            q = Quaternion(batch[name][n])
            assert q.rotation_difference(one[name]).angle < 1e-6, (name, frames[n])
    assert all(v.shape == (0, 4) for v in plan.bases_many([], Q[:0]).values())


RIGIFY_FK_BODY = """
from relaxed_hand_addon.core.hand import paper_data
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX
out = {"bones": [hand.bone_forearm, hand.bone_hand, hand.bone_index_2], "ik_warning": hand.last_error}
for pb in rig.pose.bones:
    if "IK_FK" in pb.keys():
        pb["IK_FK"] = 1.0
rig_hand = built_hands.built_hand(rig, hand)[1]
pose_forearm(rig, rig_hand, -math.pi / 2, 0.0)
hand.enabled = True
bpy.context.scene.frame_set(1)
q = measured_angles(rig, rig_hand)
out["errors"] = [abs(math.degrees(q[DOF_INDEX[n]]) - sum(paper_data.TABLE2_DEG[n])) for n in paper_data.TUNED_IN["hanging"]]
print("RESULT " + json.dumps(out), flush=True)
"""


def test_rigify_generated_rig_drives_the_fk_controls(tmp_path):
    from blender_helpers import run_rigify

    out = run_rigify(tmp_path, RIGIFY_FK_BODY)
    assert out["bones"] == ["forearm_fk.R", "hand_fk.R", "f_index.02.R"]
    assert "IK mode" in out["ik_warning"]  # Rigify arms start in IK
    assert max(out["errors"]) < 3.0


@pytest.mark.parametrize("mode,influence,additive", [("KINEMATIC", 0.5, False), ("DYNAMIC", 0.5, False),
                                                     ("KINEMATIC", 1.0, False), ("KINEMATIC", 1.0, True),
                                                     ("DYNAMIC", 0.25, True)])
def test_playing_the_same_frames_twice_gives_the_same_poses(built_file, mode, influence, additive):
    """Turning an already live hand on again (Blender runs the update on every assignment) keeps
    the animator's pose it took when it was turned on: a second play of the same frames in the
    same session shows the same poses, blended or not, in either mode."""
    from blender_helpers import replay_difference, reopen

    obj = reopen(built_file)
    for h in obj.relaxed_hand.hands:
        h.influence = influence
        h.additive = additive

    worst, first = replay_difference(obj, list(obj.relaxed_hand.hands), mode)
    assert worst < 1e-4
    assert any(math.degrees(first[1][n].rotation_difference(Quaternion()).angle) > 1.0
               for n in first[1] if n.startswith("f_index"))  # the hands are posed, not at rest
