"""Tension in Blender: a keyed hand pose held, released into relaxation; bakes, live modes, reports."""

import json
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import pose_forearm, reopen, replay_difference  # noqa: E402

from relaxed_hand_addon import cli  # noqa: E402
from relaxed_hand_addon.blender.common import armature, built_hands, pose_writing  # noqa: E402
from relaxed_hand_addon.blender.common.anim_compat import assign_action, object_fcurves  # noqa: E402
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX, FINGERS  # noqa: E402
from relaxed_hand_addon.core.physics.muscles import HOLD_GROUPS  # noqa: E402
from relaxed_hand_addon.core.tuning.damping import LOOSE_FIST_FRACTION  # noqa: E402

pytestmark = pytest.mark.blender

FLEXIONS = [DOF_INDEX[f"{f}_{j}_flexion"] for f in FINGERS for j in ("mcp", "pip", "dip")]
RELEASE = 30  # tension 1 up to this frame, 0 from the next


def right(obj):
    return next(h for h in obj.relaxed_hand.hands if h.side == "right")


def evaluated(obj):
    return obj.evaluated_get(bpy.context.evaluated_depsgraph_get())


def loose_fist(km):
    """The paper's loose fist (each finger flexion halfway from rest to its range's end)."""
    hand = km.hand
    q = np.array(hand.set_points, dtype=float)
    hi = np.array(hand.ranges)[:, 1]
    q[FLEXIONS] += LOOSE_FIST_FRACTION * (hi - q)[FLEXIONS]
    return q


def key_gesture(obj, inclination, end=60, keys=None, tension=((1, 1.0), (RELEASE, 1.0), (RELEASE + 1, 0.0))):
    """A new action: the right forearm held at ``inclination`` (degrees), the right hand's bones
    keyed in a loose fist (or at the DOF angles ``keys``) at frame 1, its tension keyed as given
    ((frame, value) pairs, constant between keys where they are equal); returns the hand's
    measured keyed angles (what an animator reads off the posed rig)."""
    scene = bpy.context.scene
    hand = right(obj)
    km, rig_hand, poser = built_hands.built_hand(obj, hand)
    for h in obj.relaxed_hand.hands:
        h.enabled = False
    assign_action(obj, bpy.data.actions.new("gesture"))
    scene.frame_start, scene.frame_end = 1, end
    scene.frame_set(1)
    pose_forearm(obj, rig_hand, math.radians(inclination), 0.0)
    obj.pose.bones[rig_hand.mapping.forearm].keyframe_insert("rotation_quaternion", frame=1)
    q = loose_fist(km) if keys is None else keys
    for name, quat in poser.bases(obj, evaluated(obj), q).items():
        pb = obj.pose.bones[name]
        pose_writing.set_basis(pb, quat)
        pb.keyframe_insert(pose_writing.rotation_channels(pb)[0], frame=1)
    for frame, value in tension:
        hand.tension = value
        hand.keyframe_insert("tension", frame=frame)
    bpy.context.view_layer.update()
    return armature.bone_angles(evaluated(obj), rig_hand)


def baked_angles(obj, mode, frames):
    scene = bpy.context.scene
    assert bpy.ops.relaxed_hand.bake(mode=mode, hands="right") == {"FINISHED"}
    rig_hand = built_hands.built_hand(obj, right(obj))[1]
    out = {}
    for f in frames:
        scene.frame_set(f)
        out[f] = armature.bone_angles(evaluated(obj), rig_hand)
    assert bpy.ops.relaxed_hand.restore_action() == {"FINISHED"}
    return out


def deg(a):
    return np.degrees(np.nanmax(np.abs(a)))


@pytest.mark.parametrize("inclination", [0.0, -90.0], ids=["palm down", "hanging"])
def test_a_held_fist_is_kept_and_released_in_both_bakes(built_file, inclination):
    obj = reopen(built_file)
    keyed = key_gesture(obj, inclination)
    frames = range(1, 61)
    kinematic = baked_angles(obj, "kinematic", frames)
    dynamic = baked_angles(obj, "dynamic", frames)
    # Held: every finger flexion within 5 degrees of its key (sagging a little) in both bakes.
    for baked in (kinematic, dynamic):
        for f in (5, RELEASE):
            assert deg((baked[f] - keyed)[FLEXIONS]) < 5.0
    # Released: the relaxed hand of a bake without tension.
    for fc in [fc for fc in object_fcurves(obj) if fc.data_path.endswith(".tension")]:
        fc.mute = True
    relaxed_k = baked_angles(obj, "kinematic", frames)
    relaxed_d = baked_angles(obj, "dynamic", frames)
    assert deg((relaxed_k[RELEASE] - keyed)[FLEXIONS]) > 20.0  # the hold is a real difference
    for f in range(RELEASE + 1, 61):
        assert deg(kinematic[f] - relaxed_k[f]) < 0.5
    assert deg(dynamic[60] - relaxed_d[60]) < 1.0
    # The dynamic hand falls: not there at once, most of the way within half a second.
    assert deg(dynamic[RELEASE + 2] - relaxed_d[RELEASE + 2]) > 5.0


def test_tension_zero_bakes_and_plays_exactly_as_before(built_file):
    obj = reopen(built_file)

    def bake_values(mode):
        assert bpy.ops.relaxed_hand.bake(mode=mode) == {"FINISHED"}
        out = {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points] for fc in object_fcurves(obj)
               if fc.data_path.startswith("pose.bones")}
        assert bpy.ops.relaxed_hand.restore_action() == {"FINISHED"}
        return out

    def live_values(mode):
        scene = bpy.context.scene
        for h in obj.relaxed_hand.hands:
            h.live_mode = mode
            h.enabled = True
        out = {}
        for f in range(1, 41):
            scene.frame_set(f)
            out[f] = {pb.name: pb.matrix_basis.to_quaternion() for pb in obj.pose.bones}
        for h in obj.relaxed_hand.hands:
            h.enabled = False
        return out

    before = {m: bake_values(m) for m in ("kinematic", "dynamic")}
    live_before = {m: live_values(m) for m in ("KINEMATIC", "DYNAMIC")}
    for h in obj.relaxed_hand.hands:
        h.tension = 0.0
        h.keyframe_insert("tension", frame=1)
        h.keyframe_insert("tension", frame=100)
    after = {m: bake_values(m) for m in ("kinematic", "dynamic")}
    for m in before:
        for key, values in before[m].items():
            assert np.max(np.abs(np.array(values) - np.array(after[m][key]))) < 1e-6, (m, key)
    for m, shown in live_before.items():
        now = live_values(m)
        worst = max(math.degrees(shown[f][n].rotation_difference(now[f][n]).angle) for f in shown for n in shown[f])
        assert worst < 1e-6, m


@pytest.mark.parametrize("mode", ["KINEMATIC", "DYNAMIC"])
def test_live_under_tension_is_its_bake(built_file, mode):
    obj = reopen(built_file)
    key_gesture(obj, -30.0, end=48)
    names = [pb.name for pb in obj.pose.bones if pb.name.startswith(("f_", "thumb", "hand"))]
    scene = bpy.context.scene
    assert bpy.ops.relaxed_hand.bake(mode=mode.lower(), hands="right") == {"FINISHED"}
    baked = {}
    for f in range(1, 49):
        scene.frame_set(f)
        baked[f] = {n: evaluated(obj).pose.bones[n].matrix.to_quaternion() for n in names}
    assert bpy.ops.relaxed_hand.restore_action() == {"FINISHED"}
    hand = right(obj)
    hand.live_mode = mode
    hand.enabled = True
    worst = (0.0,)
    for f in range(1, 49):
        scene.frame_set(f)
        for n in names:
            live = evaluated(obj).pose.bones[n].matrix.to_quaternion()
            worst = max(worst, (math.degrees(live.rotation_difference(baked[f][n]).angle), f, n))
    assert worst[0] < 1e-3, worst


@pytest.mark.parametrize("mode", ["KINEMATIC", "DYNAMIC"])
@pytest.mark.parametrize("influence", [1.0, 0.5])
def test_playing_tensed_frames_twice_gives_the_same_poses(built_file, mode, influence):
    obj = reopen(built_file)
    key_gesture(obj, -20.0, end=60, tension=((1, 0.0), (10, 1.0), (RELEASE, 1.0), (RELEASE + 8, 0.0)))
    hand = right(obj)
    hand.influence = influence
    assert replay_difference(obj, [hand], mode)[0] < 1e-4


def test_hold_per_part_points_the_index_on_a_loose_wrist(built_file):
    obj = reopen(built_file)
    km = built_hands.built_hand(obj, right(obj))[0]
    q = loose_fist(km)
    point = [DOF_INDEX[f"index_{j}_flexion"] for j in ("mcp", "pip", "dip")]
    q[point] = np.radians([5.0, 5.0, 3.0])
    q[DOF_INDEX["wrist_flexion"]] = math.radians(-45.0)
    keyed = key_gesture(obj, 0.0, end=20, keys=q, tension=((1, 1.0), (20, 1.0)))
    hand = right(obj)
    hand.hold[HOLD_GROUPS.index("wrist")] = 0.0
    held = baked_angles(obj, "kinematic", [10])[10]
    assert deg((held - keyed)[FLEXIONS]) < 5.0
    hand.tension = 0.0
    for fc in [fc for fc in object_fcurves(obj) if fc.data_path.endswith(".tension")]:
        fc.mute = True
    relaxed = baked_angles(obj, "kinematic", [10])[10]
    wrist = DOF_INDEX["wrist_flexion"]
    assert abs(math.degrees(held[wrist] - relaxed[wrist])) < 5.0  # the wrist hangs as it did
    assert abs(math.degrees(held[wrist] - keyed[wrist])) > 20.0


def test_info_and_report_say_which_hands_have_tension_keyed(built_file, tmp_path, capsys):
    obj = reopen(built_file)
    key_gesture(obj, 0.0, end=40)
    right(obj).hold[HOLD_GROUPS.index("little")] = 0.5
    path = tmp_path / "tensed.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    assert cli.main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "tension keyed, hold set for little" in out and "relaxed (tension 0)" in out
    report = tmp_path / "report.json"
    assert cli.main(["bake", str(path), "--mode", "kinematic", "--output", str(tmp_path / "out.blend"),
                     "--report", str(report)]) == 0
    data = json.loads(report.read_text())
    entry = data["armatures"][0] if "armatures" in data else data
    text = json.dumps(entry)
    assert '"tension_keyed": ["right"]' in text


RIGIFY_TENSION_BODY = """
from relaxed_hand_addon.blender.common.anim_compat import object_fcurves
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX, FINGERS
for pb in rig.pose.bones:
    if "IK_FK" in pb.keys():
        pb["IK_FK"] = 1.0
km, rig_hand, poser = built_hands.built_hand(rig, hand)
scene = bpy.context.scene
scene.frame_start, scene.frame_end = 1, 20
pose_forearm(rig, rig_hand, -math.pi / 2, 0.0)
rig.pose.bones[rig_hand.mapping.forearm].keyframe_insert("rotation_quaternion", frame=1)
fl = [DOF_INDEX[f + "_" + j + "_flexion"] for f in FINGERS for j in ("mcp", "pip", "dip")]
q = np.array(km.hand.set_points)
hi = np.array(km.hand.ranges)[:, 1]
q[fl] += 0.5 * (hi - q)[fl]
for name, quat in poser.bases(rig, rig.evaluated_get(bpy.context.evaluated_depsgraph_get()), q).items():
    pb = rig.pose.bones[name]
    pose_writing.set_basis(pb, quat)
    pb.keyframe_insert(pose_writing.rotation_channels(pb)[0], frame=1)
bpy.context.view_layer.update()
keyed = measured_angles(rig, rig_hand)
hand.tension = 1.0
hand.keyframe_insert("tension", frame=1)
out = {"bake": list(bpy.ops.relaxed_hand.bake(mode="kinematic", hands="right")), "error": hand.last_error}
scene.frame_set(10)
out["held"] = float(np.degrees(np.nanmax(np.abs(measured_angles(rig, rig_hand) - keyed)[fl])))
bpy.ops.relaxed_hand.restore_action()
for fc in object_fcurves(rig):
    if fc.data_path.endswith(".tension"):
        fc.mute = True
hand.tension = 0.0
bpy.ops.relaxed_hand.bake(mode="kinematic", hands="right")
scene.frame_set(10)
out["relaxed"] = float(np.degrees(np.nanmax(np.abs(measured_angles(rig, rig_hand) - keyed)[fl])))
print("RESULT " + json.dumps(out), flush=True)
"""


def test_a_generated_rigify_rig_holds_its_keyed_fk_fingers(tmp_path):
    """On a generated Rigify rig the fingers' controls hang from palm bones that follow the hand
    by constraints: the keyed pose is read from the hand's own controls, relative to the forearm."""
    from blender_helpers import run_rigify

    out = run_rigify(tmp_path, RIGIFY_TENSION_BODY)
    assert out["bake"] == ["FINISHED"], out
    assert out["held"] < 5.0, out
    assert out["relaxed"] > 20.0, out  # the hold is a real difference


def test_a_live_dynamic_hand_under_tension_follows_edits_of_its_gesture(built_file):
    """The live dynamic cache of a hand under tension is cleared when its keyed pose or its
    tension changes (the arm alone moves a relaxed hand's simulation; a tensed hand's reads its
    bones' keys too), and a hand whose tension appears is simulated with its muscles."""
    from relaxed_hand_addon.blender.live import simulation_cache

    obj = reopen(built_file)
    key_gesture(obj, -30.0, end=48)
    scene = bpy.context.scene
    hand = right(obj)
    hand.live_mode = "DYNAMIC"
    hand.enabled = True
    for f in range(1, 31):
        scene.frame_set(f)
    cache = simulation_cache.existing(obj, hand)
    assert cache.sim.muscles and min(cache.states) == 1 and max(cache.states) >= 30
    # An edit of a finger's key (the gesture) reaches the cache.
    rig_hand = built_hands.built_hand(obj, hand)[1]
    bone = rig_hand.mapping.digits["index"][1]
    fc = next(fc for fc in object_fcurves(obj) if fc.data_path == f'pose.bones["{bone}"].rotation_quaternion'
              and fc.array_index == 1)
    fc.keyframe_points[0].co[1] += 0.2
    fc.update()
    bpy.context.view_layer.update()
    assert not simulation_cache.existing(obj, hand).states
    # A change of the hand's tension (not keyed here: its property) starts a new cache.
    for f in range(1, 11):
        scene.frame_set(f)
    for fc in [fc for fc in object_fcurves(obj) if fc.data_path.endswith(".tension")]:
        fc.mute = True
    hand.tension = 0.0
    scene.frame_set(11)
    cache = simulation_cache.existing(obj, hand)
    assert cache is not None and not cache.sim.muscles
