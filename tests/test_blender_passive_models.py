"""The passive model in Blender: per-hand settings, the command line's --passive and info,
models stored before the physiological model; detection on a MakeHuman character."""

import hashlib
import json
import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import ROOT, activate, measured_angles, open_sample, pose_forearm, register_addon, reopen  # noqa: E402

from relaxed_hand_addon import cli, core  # noqa: E402
from relaxed_hand_addon.blender.common import armature
from relaxed_hand_addon.blender.build import building
from relaxed_hand_addon.blender.common import built_hands
from relaxed_hand_addon.blender.common import model_store  # noqa: E402
from relaxed_hand_addon.core.hand import paper_data  # noqa: E402
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX  # noqa: E402

pytestmark = pytest.mark.blender
MAKEHUMAN = ROOT.parent / "shared" / "rigs" / "makehuman_default_rig.blend"


def hand_of(obj, side):
    return next(h for h in obj.relaxed_hand.hands if h.side == side)


def test_hands_build_physiological_by_default_and_the_paper_on_request(built_file):
    obj = reopen(built_file)
    right, left = hand_of(obj, "right"), hand_of(obj, "left")
    km = built_hands.built_hand(obj, right)[0]
    assert right.passive_model == "physiological" and right.tenodesis
    assert km.hand.passive == "physiological" and km.hand.tenodesis
    assert "physiological, tenodesis" in right.status
    left.passive_model = "paper"
    left.tenodesis = False
    activate(obj)
    assert bpy.ops.relaxed_hand.build(hand_index=[h.side for h in obj.relaxed_hand.hands].index("left")) == {"FINISHED"}
    km_left = built_hands.built_hand(obj, left)[0]
    assert km_left.hand.passive == "paper" and "paper 2006" in left.status
    # Table 2 holds in both: the hanging fingers at their observed angles.
    for hand in (right, left):
        rig_hand = built_hands.built_hand(obj, hand)[1]
        pose_forearm(obj, rig_hand, -math.pi / 2, 0.0)
        hand.enabled = True
        bpy.context.scene.frame_set(1)
        q = measured_angles(obj, rig_hand)
        for name in paper_data.TUNED_IN["hanging"]:
            assert abs(math.degrees(q[DOF_INDEX[name]]) - sum(paper_data.TABLE2_DEG[name])) < 3.0, name
        hand.enabled = False
    assert building.settings_differ(right, km.hand) == ""
    right.passive_model = "paper"
    assert "rebuild" in building.settings_differ(right, km.hand)


def test_command_line_passive_option_rebuilds_and_reports(built_file, tmp_path, capsys):
    out, report = tmp_path / "o.blend", tmp_path / "r.json"
    assert cli.main(["bake", built_file, "-o", str(out), "--hands", "right", "--frames", "1:5",
                     "--passive", "paper", "--report", str(report)]) == 0
    log = capsys.readouterr().out
    assert "rebuilding" in log and "paper 2006" in log
    data = json.loads(report.read_text())
    hand = data["hands"][0]
    assert hand["passive_model"] == "paper" and hand["tenodesis"] is False
    assert hand["passive_law"]["index_mcp_flexion"]["law"].startswith("linear spring")
    assert cli.main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert "passive model: paper 2006" in info and "passive model: physiological, tenodesis" in info
    assert cli.main(["bake", built_file, "-o", str(out), "--passive", "linear"]) == 2
    assert "invalid choice: 'linear'" in capsys.readouterr().err


def test_models_stored_before_the_physiological_model_and_its_cubic_springs_still_load(built_file, tmp_path, capsys):
    # The shipped format-2 file as a hand's stored model: it loads, and says it is the paper's.
    obj = reopen(built_file)
    hand = hand_of(obj, "right")
    old = core.load_model(str(ROOT / "samples" / "paper_right_format2.rhand"))
    data = model_store.encode(old)
    hand.model_data = data
    built_hands.forget()
    km = built_hands.built_hand(obj, hand)[0]
    assert km.hand.passive == "paper"
    assert "paper 2006" in building.model_label(km.hand)
    # and a physiological one from before the cubic springs keeps its staircase and says so
    old = core.load_model(str(ROOT / "samples" / "physiological_staircase_right_format3.rhand"))
    hand.model_data = model_store.encode(old)
    built_hands.forget()
    km = built_hands.built_hand(obj, hand)[0]
    assert km.hand.spring_law == "staircase"
    assert "staircase springs (rebuild for the cubic ones)" in building.model_label(km.hand)


def test_models_stored_as_base64_text_by_earlier_versions_still_load_and_a_rebuild_stores_bytes(built_file):
    import base64

    obj = reopen(built_file)
    hand = hand_of(obj, "right")
    raw = hand.model_data
    assert isinstance(raw, bytes) and hand.model_text[model_store.MODEL_PROPERTY] == raw
    expected = built_hands.built_hand(obj, hand)[0]
    # The text as earlier versions wrote it: base64 in lines of 4096 characters, no property.
    text = base64.b64encode(raw).decode()
    legacy = bpy.data.texts.new(model_store.TEXT_PREFIX + "legacy")
    legacy.use_fake_user = False  # kept by the hand, as those versions made it
    legacy.from_string("\n".join(text[k:k + 4096] for k in range(0, len(text), 4096)))
    old_key = hashlib.sha1(text.encode()).hexdigest()
    hand.model_data = b""
    hand.model_text, hand.model_id = legacy, old_key
    built_hands.forget()
    assert hand.model_data == raw
    km = built_hands.built_hand(obj, hand)[0]
    inc, rot = np.radians([-60.0, 10.0, 45.0]), np.radians([0.0, 90.0, -150.0])
    assert np.array_equal(km.lookup_many(inc, rot), expected.lookup_many(inc, rot))
    # Storing the model again replaces the text by the binary form and removes the old one.
    legacy_name = legacy.name
    hand.model_data = raw
    assert hand.model_text.name != legacy_name and hand.model_text.get(model_store.MODEL_PROPERTY) == raw
    assert legacy_name not in bpy.data.texts and hand.model_id == hashlib.sha1(raw).hexdigest()


@pytest.mark.skipif(not MAKEHUMAN.exists(), reason="the shared MakeHuman rig is not beside the checkout")
def test_makehuman_character_has_two_hands_and_no_feet_or_jaw(tmp_path, capsys):
    register_addon()
    assert cli.main(["info", str(MAKEHUMAN)]) == 0
    out = capsys.readouterr().out
    hands = [line for line in out.splitlines() if line.strip().startswith(("left hand", "right hand"))]
    assert len(hands) == 2 and "wrist.L" in out and "wrist.R" in out, out
    assert "foot" not in " ".join(hands) and "jaw" not in " ".join(hands)
    bpy.ops.wm.open_mainfile(filepath=str(MAKEHUMAN))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    activate(obj)
    assert bpy.ops.relaxed_hand.detect() == {"FINISHED"}
    assert sorted(h.side for h in obj.relaxed_hand.hands) == ["left", "right"]
    # Detecting again keeps one hand per side; a hand can be removed and detected again.
    assert bpy.ops.relaxed_hand.detect() == {"FINISHED"}
    assert len(obj.relaxed_hand.hands) == 2
    assert bpy.ops.relaxed_hand.remove_hand(hand_index=0) == {"FINISHED"}
    assert len(obj.relaxed_hand.hands) == 1
    assert bpy.ops.relaxed_hand.detect() == {"FINISHED"}
    assert sorted(h.side for h in obj.relaxed_hand.hands) == ["left", "right"]


def test_remove_hand_takes_its_stored_model_with_it(built_file):
    obj = reopen(built_file)
    activate(obj)
    hand = hand_of(obj, "left")
    text = hand.model_text.name
    index = [h.side for h in obj.relaxed_hand.hands].index("left")
    assert bpy.ops.relaxed_hand.remove_hand(hand_index=index) == {"FINISHED"}
    assert [h.side for h in obj.relaxed_hand.hands] == ["right"] and text not in bpy.data.texts


def test_centimetre_rig_is_refused_with_a_blender_fix(tmp_path):
    register_addon()
    rig = open_sample(tmp_path)
    activate(rig)
    # A rig in centimetres: scaled by 100 with the scale applied (Ctrl+A), as an importer at
    # scale 1 leaves a centimetre BVH.
    rig.scale = (100.0, 100.0, 100.0)
    bpy.ops.object.transform_apply(location=False, rotation=False, scale=True)
    bpy.ops.relaxed_hand.detect()
    hand = rig.relaxed_hand.hands[0]
    with pytest.raises(core.GeometryError) as err:
        building.new_job(rig, hand)
    msg = str(err.value)
    assert "about 100 times a human hand" in msg and "Scale 0.01" in msg and "Ctrl+A > Scale" in msg
    assert msg.count(".") >= 2 and "\n" not in msg


def test_command_line_warns_on_stderr_when_the_arm_is_in_ik_mode(built_file, tmp_path, capsys):
    # A Rigify-style IK/FK switch left in IK (Rigify's default): the keys go onto FK controls.
    obj = reopen(built_file)
    obj.pose.bones["upper_arm.L"]["IK_FK"] = 0.0
    ik_file = str(tmp_path / "ik.blend")
    bpy.ops.wm.save_as_mainfile(filepath=ik_file)
    assert cli.main(["bake", ik_file, "-o", str(tmp_path / "o.blend"), "--frames", "1:3"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("relaxed_hand:")]
    assert len(err) == 1 and err[0].startswith("relaxed_hand: warning: metarig left hand: the arm is in IK mode")
    assert "IK_FK to 1" in err[0]


def test_a_cut_in_the_animation_restarts_the_dynamic_hand(built_file, tmp_path):
    """A forearm that jumps 62 degrees between two frames (a cut, not a motion) restarts
    from the relaxed pose there, says so, and keeps every joint inside its range."""
    obj = reopen(built_file)
    hand = hand_of(obj, "left")
    km, rig_hand, _ = built_hands.built_hand(obj, hand)
    obj.animation_data.action = bpy.data.actions.new("cut")
    pb = obj.pose.bones[rig_hand.mapping.forearm]
    pb.rotation_mode = "QUATERNION"
    for frame, (inc, rot) in ((1, (0.2, 0.3)), (10, (0.2, 0.3)), (11, (0.2 - math.radians(62), 0.3)),
                              (40, (0.2 - math.radians(62), 0.3))):
        pose_forearm(obj, rig_hand, inc, rot)
        pb.keyframe_insert("rotation_quaternion", frame=frame)
    from relaxed_hand_addon.blender.bake import baking
    from relaxed_hand_addon.blender.common.anim_compat import object_fcurves

    for fc in object_fcurves(obj):
        for kp in fc.keyframe_points:
            kp.interpolation = "CONSTANT"
    report = baking.bake(bpy.context.scene, obj, [hand], "dynamic", frames=(1, 40))
    assert report["cuts"] == {"left": [11]}
    angles = []
    for f in range(1, 41):
        bpy.context.scene.frame_set(f)
        angles.append(measured_angles(obj, rig_hand))
    angles = np.array(angles)
    lo, hi = np.asarray(km.hand.ranges).T
    assert np.degrees(np.max(np.maximum(lo - angles, angles - hi))) < 0.5
    # right after the cut the hand is at the relaxed pose of the new orientation
    bpy.context.scene.frame_set(11)
    q11 = measured_angles(obj, rig_hand)
    inc, rot = armature.forearm_orientation(obj.evaluated_get(bpy.context.evaluated_depsgraph_get()), rig_hand)
    assert np.degrees(np.max(np.abs(q11 - km.lookup(inc, rot)))) < 2.0
    # The live dynamic preview finds the same cut by the same rule and restarts there too, so
    # played from the first frame it shows what the bake wrote.
    from relaxed_hand_addon import api
    from relaxed_hand_addon.blender.live import simulation_cache

    baked = {f: angles[f - 1] for f in range(1, 41)}
    api.restore(obj)
    bpy.context.scene.frame_end = 40
    bpy.context.scene.frame_set(1)
    api.live(obj, "left", True, mode="dynamic")
    shown = {}
    for f in range(1, 41):
        bpy.context.scene.frame_set(f)
        shown[f] = measured_angles(obj, rig_hand)
    cache = simulation_cache.existing(obj, hand)
    assert cache.run_start[11] == 11 and cache.run_start[10] == 1 and cache.run_start[40] == 11
    assert "A cut in the animation at frame 11" in cache.note
    assert max(np.degrees(np.max(np.abs(shown[f] - baked[f]))) for f in baked) < 0.05
    api.live(obj, "left", False)
    # a brisk but real motion is not a cut: the sample's flick and twist
    obj2 = reopen(built_file)
    report = baking.bake(bpy.context.scene, obj2, None, "dynamic")
    assert report["cuts"] == {}


def test_a_bad_hand_does_not_stop_the_good_one(built_file, tmp_path, capsys):
    # The left hand mapped by hand onto a bone the rig does not have: the right still bakes.
    obj = reopen(built_file)
    left = hand_of(obj, "left")
    left.manual_mapping = True
    left.bone_hand = "no_such_bone"
    left.model_data = ""
    bad_file = str(tmp_path / "bad.blend")
    bpy.ops.wm.save_as_mainfile(filepath=bad_file)
    out, report = tmp_path / "o.blend", tmp_path / "r.json"
    code = cli.main(["bake", bad_file, "-o", str(out), "--frames", "1:4", "--report", str(report)])
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("relaxed_hand:")]
    assert code == 1 and out.exists()
    assert len(err) == 1 and err[0].startswith("relaxed_hand: error: the left hand of 'metarig' was not baked: ")
    assert "'no_such_bone'" in err[0]
    data = json.loads(report.read_text())
    assert data["bakes"][0]["hands"] == ["right"] and data["failed"][0]["side"] == "left"
    # The right hand's keys are there, nothing for the left.
    bpy.ops.wm.open_mainfile(filepath=str(out))
    from relaxed_hand_addon.blender.common.anim_compat import object_fcurves

    paths = {fc.data_path for fc in object_fcurves(bpy.data.objects["metarig"]) if "rotation" in fc.data_path}
    assert any('"hand.R"' in p for p in paths) and not any('"f_index.02.L"' in p for p in paths)
