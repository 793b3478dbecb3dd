"""Bakes and the command line, headless, through the real operators and entry points."""

import hashlib
import json
import math
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import ROOT, activate, pose_forearm, register_addon, reopen, tiny_cycles  # noqa: E402

from relaxed_hand_addon.blender.common import armature
from relaxed_hand_addon.blender.bake import baking
from relaxed_hand_addon.blender.common import built_hands
from relaxed_hand_addon import cli, core
from relaxed_hand_addon.blender.common.anim_compat import action_fcurves, assign_action, object_fcurves

pytestmark = pytest.mark.blender


def keys_of(fcurves):
    return {(fc.data_path, fc.array_index): [tuple(k.co) for k in fc.keyframe_points] for fc in fcurves}


def test_kinematic_bake_keeps_the_animators_keys(built_file):
    obj = reopen(built_file)
    original = obj.animation_data.action
    before = keys_of(action_fcurves(original))
    assert bpy.ops.relaxed_hand.bake(mode="kinematic") == {"FINISHED"}
    baked = obj.animation_data.action
    assert baked != original and baked.name == f"{original.name} relaxed"
    assert keys_of(action_fcurves(original)) == before and original.use_fake_user
    after = keys_of(object_fcurves(obj))
    mapped = {h.bone_hand for h in obj.relaxed_hand.hands} | {
        getattr(h, f"bone_{d}_{i}") for h in obj.relaxed_hand.hands
        for d in ("thumb", "index", "middle", "ring", "little") for i in (1, 2, 3)}
    for key, pts in after.items():
        bone = key[0].split('"')[1]
        if bone in mapped:
            assert len(pts) == 250  # one key per frame
        else:
            assert pts == before[key]  # everything else exactly as the animator keyed it
    # The baked pose is the live pose, bone for bone.
    baked_pose = posed(obj, sorted(mapped), FRAMES)
    assert bpy.ops.relaxed_hand.restore_action() == {"FINISHED"}
    assert obj.animation_data.action == original
    assert_live_pose_matches(obj, baked_pose)


FRAMES = (1, 60, 105, 144, 200)


def posed(obj, bones, frames):
    """{(frame, bone): evaluated 3x3 rotation in armature space} as numpy."""
    sc = bpy.context.scene
    out = {}
    for f in frames:
        sc.frame_set(f)
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        for b in bones:
            out[(f, b)] = np.array(ev.pose.bones[b].matrix.to_3x3().normalized())
    return out


def assert_live_pose_matches(obj, baked_pose, sides=("left", "right"), tolerance_deg=0.05):
    """The live handler (these hands on) poses the bones as the bake played back did."""
    for h in obj.relaxed_hand.hands:
        h.enabled = h.side in sides
    bones = sorted({b for _, b in baked_pose})
    live_pose = posed(obj, bones, sorted({f for f, _ in baked_pose}))
    for h in obj.relaxed_hand.hands:
        h.enabled = False
    for key, R in baked_pose.items():
        cos = np.clip((np.trace(R.T @ live_pose[key]) - 1.0) / 2.0, -1.0, 1.0)
        assert math.degrees(math.acos(cos)) < tolerance_deg, key


def test_bake_writes_each_bones_own_rotation_mode(built_file):
    # Euler and axis-angle bones get keys in their own channels, continuous
    # across frames, and play back the same pose as quaternion bones do.
    obj = reopen(built_file)
    modes = {"f_index.02.R": "XYZ", "f_middle.01.R": "ZXY", "thumb.02.R": "AXIS_ANGLE"}
    for name, mode in modes.items():
        obj.pose.bones[name].rotation_mode = mode
    assert bpy.ops.relaxed_hand.bake(mode="kinematic", hands="right") == {"FINISHED"}
    paths = {fc.data_path for fc in object_fcurves(obj)}
    assert 'pose.bones["f_index.02.R"].rotation_euler' in paths
    assert 'pose.bones["thumb.02.R"].rotation_axis_angle' in paths
    assert 'pose.bones["f_index.02.R"].rotation_quaternion' not in paths
    euler = [fc for fc in object_fcurves(obj) if fc.data_path == 'pose.bones["f_index.02.R"].rotation_euler']
    for fc in euler:
        values = np.array([k.co[1] for k in fc.keyframe_points])
        assert np.max(np.abs(np.diff(values))) < math.radians(90)  # no wrap-around jumps
    right = [h for h in obj.relaxed_hand.hands if h.side == "right"][0]
    bones = [right.bone_hand] + [getattr(right, f"bone_{d}_{i}") for d in ("thumb", "index", "middle", "ring", "little")
                                 for i in (1, 2, 3)]
    baked_pose = posed(obj, bones, FRAMES)
    assert bpy.ops.relaxed_hand.restore_action() == {"FINISHED"}
    assert_live_pose_matches(obj, baked_pose, sides=("right",))


def test_dynamic_bake_lags_in_the_flick_and_starts_relaxed(built_file):
    obj = reopen(built_file)
    sc = bpy.context.scene
    rep_k = baking.bake(sc, obj, mode="kinematic")
    kin = bpy.data.actions[rep_k["action"]]
    kin.use_fake_user = True
    baking.restore_original(obj)
    rep_d = baking.bake(sc, obj, mode="dynamic")
    dyn = obj.animation_data.action

    def angle(action, frame, bone="hand.R"):
        path = f'pose.bones["{bone}"].rotation_quaternion'
        fcs = sorted((fc for fc in action_fcurves(action) if fc.data_path == path), key=lambda f: f.array_index)
        from mathutils import Quaternion

        return Quaternion([fc.evaluate(frame) for fc in fcs])

    lag = [angle(dyn, f).rotation_difference(angle(kin, f)).angle for f in range(140, 152)]
    assert math.degrees(max(lag)) > 3.0  # the flick (frames 140-144) swings the hand
    assert math.degrees(angle(dyn, 1).rotation_difference(angle(kin, 1)).angle) < 0.5  # starts at rest
    assert rep_d["keys_written"] == rep_k["keys_written"] == 2 * 16 * 4 * 250


def test_a_dynamic_bake_of_both_hands_equals_each_hand_baked_alone(built_file):
    # The hands are simulated at once, one thread each: what each gets must not depend on it.
    obj = reopen(built_file)
    sc = bpy.context.scene
    baking.bake(sc, obj, mode="dynamic", frames=(1, 90))
    both = keys_of(object_fcurves(obj))
    for hand in list(obj.relaxed_hand.hands):
        baking.restore_original(obj)
        baking.bake(sc, obj, hands=[hand], mode="dynamic", frames=(1, 90))
        bones = {n for n, _ in built_hands.built_hand(obj, hand)[2].mapped}
        alone = {k: v for k, v in keys_of(object_fcurves(obj)).items()
                 if k[0].split('"')[1] in bones}
        assert len(alone) == 16 * 4 and all(both[k] == v for k, v in alone.items())


def test_bake_refuses_cleanly(built_file):
    obj = reopen(built_file)
    before = keys_of(object_fcurves(obj))
    action = obj.animation_data.action
    with pytest.raises(RuntimeError, match="empty or reversed"):
        bpy.ops.relaxed_hand.bake(use_scene_range=False, frame_start=20, frame_end=10)
    assert obj.animation_data.action == action and keys_of(object_fcurves(obj)) == before
    # Cancelling in the middle of evaluating the scene frame by frame (another script's frame
    # handler makes the bake evaluate it) leaves it as before ...
    def other_script(scene, depsgraph=None):
        pass

    bpy.app.handlers.frame_change_post.append(other_script)
    try:
        steps = baking.bake_steps(bpy.context.scene, obj, mode="kinematic")
        for _ in range(30):
            assert next(steps) < 0.6
        steps.close()
    finally:
        bpy.app.handlers.frame_change_post.remove(other_script)
    assert obj.animation_data.action == action and keys_of(object_fcurves(obj)) == before
    # ... and so does cancelling a dynamic bake in the middle of its simulation (both hands at
    # once, in threads of their own), which tells its progress every few frames (a long shot: a
    # short one simulates within one of the progress reports' 50 ms, and shows none between).
    bpy.context.scene.frame_end = 1200
    steps = baking.bake_steps(bpy.context.scene, obj, mode="dynamic")
    seen = [next(steps)]
    while seen[-1] <= 0.7:
        seen.append(next(steps))
    assert seen == sorted(seen) and 0.7 < seen[-1] < 0.9
    steps.close()
    assert not [t for t in threading.enumerate() if t.name.startswith("relaxed_hand_worker")]
    assert obj.animation_data.action == action and keys_of(object_fcurves(obj)) == before


def sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def test_command_line_bake(built_file, tmp_path, capsys):
    out = tmp_path / "out.blend"
    report = tmp_path / "r.json"
    digest = sha(built_file)
    code = cli.main(["bake", built_file, "-o", str(out), "--mode", "dynamic", "--frames", "1:60",
                     "--hands", "right", "--report", str(report)])
    assert code == 0
    assert sha(built_file) == digest  # the input is never modified
    assert out.exists() and not [p for p in os.listdir(tmp_path) if p.startswith(".relaxed_hand_")]
    data = json.loads(report.read_text())
    assert data["bakes"][0]["mode"] == "dynamic" and data["bakes"][0]["frames"] == [1, 60]
    assert data["bakes"][0]["keys_written"] == 16 * 4 * 60
    hand = data["hands"][0]
    assert hand["side"] == "right" and hand["mapping"]["hand"] == "hand.R"
    assert set(hand["damping_factors_s"]) == {"wrist_flexion", "wrist_deviation", "hand"}
    assert max(abs(v) for v in hand["calibration_residual_deg"].values()) < 0.25
    # The baked file plays the baked hands with no add-on at all.
    code = subprocess.run(
        [sys.executable, "-c", f"import bpy; bpy.ops.wm.open_mainfile(filepath={str(out)!r}); "
         "o = bpy.data.objects['metarig']; a = o.animation_data.action; "
         "print('ACTION', a.name, a.get('relaxed_hand_bake'))"],
        capture_output=True, text=True, env={**os.environ, "PYTHONPATH": ""}, cwd=str(tmp_path))
    assert "ACTION metarigAction relaxed dynamic" in code.stdout, code.stderr[-2000:]


@pytest.mark.parametrize(
    "argv,message",
    [
        (["bake", "/nonexistent.blend", "-o", "/tmp/x.blend"], "does not exist"),
        (["bake", "{built}", "-o", "/tmp/x.blend", "--frames", "9:3"], "end comes before"),
        (["bake", "{built}", "-o", "/tmp/x.blend", "--frames", "abc"], "bad frame range"),
        (["bake", "{built}", "-o", "/tmp/x.blend", "--mode", "wobbly"], "bad --mode"),
        (["bake", "{built}", "-o", "/tmp/x.blend", "--hands", "middle"], "bad --hands"),
        (["bake", "{built}", "-o", "{built}"], "input is never modified"),
        (["bake", "{built}", "-o", "/tmp/x.blend", "--armature", "camera"], "not an armature"),
        (["bake", "{built}", "-o", "/tmp/x.blend", "--colour", "red"], "unrecognized arguments"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_command_line_errors_are_one_line(built_file, argv, message, capsys):
    argv = [a.replace("{built}", built_file) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("relaxed_hand: error:") and message in err[0], err


def test_command_line_no_armature(tmp_path, capsys):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_cube_add()
    path = str(tmp_path / "cube.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    assert cli.main(["bake", path, "-o", str(tmp_path / "o.blend")]) == 2
    assert "no armature" in capsys.readouterr().err


def test_info_lists_hands_and_models(built_file, capsys):
    assert cli.main(["info", built_file]) == 0
    out = capsys.readouterr().out
    assert "armature 'metarig'" in out and "left hand (names): forearm forearm.L, hand hand.L" in out
    assert "stored model, right: Built for hand.R" in out


def test_python_module_entry_point(tmp_path):
    # The real `python -m relaxed_hand_addon` process, exit codes included.
    bad = subprocess.run([sys.executable, "-m", "relaxed_hand_addon", "bake", "/nope.blend", "-o", "x.blend"],
                         capture_output=True, text=True, cwd=str(ROOT))
    assert bad.returncode == 2 and bad.stderr.strip().endswith("does not exist")
    ok = subprocess.run([sys.executable, "-m", "relaxed_hand_addon", "info", str(ROOT / "samples" / "gesture.blend")],
                        capture_output=True, text=True, cwd=str(ROOT))
    assert ok.returncode == 0 and "right hand (names)" in ok.stdout, ok.stderr[-2000:]


def test_blender_cli_command_is_registered():
    register_addon()
    from relaxed_hand_addon import blender

    if hasattr(bpy.utils, "register_cli_command"):
        assert blender._CLI  # `blender -c relaxed_hand ...` reaches cli.main
    assert cli.blender_command(["info", "/nope.blend"]) == 2


def retime(obj, scene, fps):
    """The same shot at another frame rate: keys moved so that times in seconds are kept."""
    k = fps / scene.render.fps
    for fc in object_fcurves(obj):
        for kp in fc.keyframe_points:
            for attr in ("co", "handle_left", "handle_right"):
                v = getattr(kp, attr)
                setattr(kp, attr, (1 + (v[0] - 1) * k, v[1]))
        fc.update()
    scene.frame_end = int(round(1 + (scene.frame_end - 1) * k))
    scene.render.fps = fps


@pytest.mark.parametrize("mode", ["dynamic"])
def test_bakes_at_24_30_60_fps_agree(built_file, mode):
    from mathutils import Quaternion

    results = {}
    for fps in (24, 30, 60):
        obj = reopen(built_file)
        sc = bpy.context.scene
        retime(obj, sc, fps)
        baking.bake(sc, obj, mode=mode, frames=(1, 1 + 7 * fps))
        act = obj.animation_data.action
        series = {}
        for bone in ("hand.R", "f_index.02.R", "f_middle.01.L"):
            path = f'pose.bones["{bone}"].rotation_quaternion'
            fcs = sorted((fc for fc in action_fcurves(act) if fc.data_path == path), key=lambda f: f.array_index)
            series[bone] = [Quaternion([fc.evaluate(1 + t * fps) for fc in fcs]) for t in np.arange(0, 7, 1 / 6)]
        results[fps] = series
    for fps in (24, 30):
        for bone, qs in results[fps].items():
            worst = max(a.rotation_difference(b).angle for a, b in zip(qs, results[60][bone]))
            assert math.degrees(worst) < 1.0, (fps, bone, math.degrees(worst))


@pytest.mark.parametrize("fmt", ["fbx", "glb"])
def test_baked_action_survives_fbx_and_gltf_round_trips(built_file, tmp_path, fmt):
    obj = reopen(built_file)
    sc = bpy.context.scene
    baking.bake(sc, obj, mode="kinematic", frames=(1, 60))
    bones = [h.bone_hand for h in obj.relaxed_hand.hands] + ["f_index.02.L", "thumb.03.R", "f_pinky.03.L",
                                                               "f_middle.01.R", "thumb.01.L"]
    frames = [1, 15, 30, 45, 60]

    def changes(o):
        # World-space rotation of each bone relative to frame 1: importers may turn the
        # bones' own axes (bone orientation heuristics), which this comparison ignores.
        first, out = {}, {}
        for f in frames:
            sc.frame_set(f)
            for b in bones:
                R = (o.matrix_world @ o.pose.bones[b].matrix).to_3x3().normalized()
                first.setdefault(b, R.copy())
                out[(f, b)] = (R @ first[b].inverted()).to_quaternion()
        return out

    before = changes(obj)
    for o in bpy.data.objects:
        o.select_set(False)
    activate(obj)
    path = str(tmp_path / f"baked.{fmt}")
    if fmt == "fbx":
        bpy.ops.export_scene.fbx(filepath=path, use_selection=True, object_types={"ARMATURE"}, bake_anim=True,
                                 add_leaf_bones=False, bake_anim_use_all_actions=False,
                                 bake_anim_use_nla_strips=False, bake_anim_simplify_factor=0.0)
    else:
        bpy.ops.export_scene.gltf(filepath=path, export_format="GLB", use_selection=True, export_animations=True,
                                  export_force_sampling=True, export_animation_mode="ACTIVE_ACTIONS")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.fps = 24
    if fmt == "fbx":
        bpy.ops.import_scene.fbx(filepath=path, anim_offset=0.0)  # the importer's default shifts by a frame
    else:
        bpy.ops.import_scene.gltf(filepath=path)
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    after = changes(arm)
    worst = max(math.degrees(after[k].rotation_difference(before[k]).angle) for k in before)
    assert worst < 0.5, worst
    # and the hands really move over these frames (the comparison is not trivially zero)
    assert max(math.degrees(q.angle) for q in before.values()) > 5.0


def test_dynamic_bake_settles_after_the_arm_stops(built_file):
    # A brisk raise (about 50 degrees in a quarter second) that stops dead and
    # holds for two seconds.  During the move the hand lags its relaxed pose;
    # after the stop it settles at the rate Table 1's relaxation times set
    # (wrist 0.48 s, fingers 0.38 s to 5 %): the lag at the stop falls below a
    # fifth by 0.5 s and below 1 degree by 1 s, without overshooting back.
    obj = reopen(built_file)
    scene = bpy.context.scene
    fps = scene.render.fps / scene.render.fps_base
    hand = [h for h in obj.relaxed_hand.hands if h.side == "right"][0]
    km, rig_hand, _ = built_hands.built_hand(obj, hand)
    assign_action(obj, bpy.data.actions.new("raise and hold"))
    stop = 7
    end = stop + int(2 * fps)
    for f, (inc, rot) in ((1, (-5.0, 0.0)), (stop, (45.0, 60.0)), (end, (45.0, 60.0))):
        scene.frame_set(f)
        pose_forearm(obj, rig_hand, math.radians(inc), math.radians(rot))
        obj.pose.bones[rig_hand.mapping.forearm].keyframe_insert("rotation_quaternion", frame=f)
    assert bpy.ops.relaxed_hand.bake(mode="dynamic", hands="right", use_scene_range=False, frame_start=1,
                                     frame_end=end) == {"FINISHED"}
    angles = {}
    for f in range(stop, end + 1):
        scene.frame_set(f)
        angles[f] = armature.bone_angles(obj.evaluated_get(bpy.context.evaluated_depsgraph_get()), rig_hand)
    settled = angles[end]
    # Settled where the kinematic model says (this 10-degree test grid interpolates to a few degrees).
    ref = core.steady_state(km.hand, *armature.forearm_orientation(
        obj.evaluated_get(bpy.context.evaluated_depsgraph_get()), rig_hand))
    assert math.degrees(np.nanmax(np.abs(settled - ref))) < 3.0

    def residual(f):
        return math.degrees(np.nanmax(np.abs(angles[f] - settled)))

    after = lambda seconds: stop + int(round(seconds * fps))  # noqa: E731
    assert residual(stop) > 10.0  # the hand lags a brisk move
    assert residual(after(0.5)) < 0.2 * residual(stop)
    assert residual(after(1.0)) < 1.0
    assert max(residual(f) for f in range(after(1.0), end + 1)) < 1.0  # no swing back


def _render_pixels(path):
    img = bpy.data.images.load(str(path))
    try:
        px = np.empty(img.size[0] * img.size[1] * 4, dtype=np.float32)
        img.pixels.foreach_get(px)
        return px
    finally:
        bpy.data.images.remove(img)


def test_animation_render_poses_the_hands_in_its_own_depsgraph(built_file, tmp_path):
    # What `blender -b file.blend -a` does: render(animation=True) evaluates a
    # depsgraph of its own at every frame.  The handler poses the hands there
    # too: the animation's frame is the still render of that frame with the
    # hands on, and not the one with them off.
    obj = reopen(built_file)
    sc = bpy.context.scene
    r = tiny_cycles(sc)
    sc.frame_start = sc.frame_end = 144
    for h in obj.relaxed_hand.hands:
        h.enabled = True
    r.filepath = str(tmp_path / "anim_")
    sc.frame_set(1)
    forearm = obj.pose.bones["forearm.R"]
    at_frame_1 = forearm.rotation_quaternion.copy()
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    animated = _render_pixels(tmp_path / "anim_0144.png")
    # Afterwards the rig is back at the viewport's frame.
    assert forearm.rotation_quaternion.rotation_difference(at_frame_1).angle < 1e-6

    def still(name, enabled):
        for h in obj.relaxed_hand.hands:
            h.enabled = enabled
        sc.frame_set(144)
        r.filepath = str(tmp_path / name)
        bpy.ops.render.render(write_still=True)
        return _render_pixels(tmp_path / name)

    on, off = still("on.png", True), still("off.png", False)
    changed = np.abs(off - on) > 0.05
    assert changed.sum() > 50  # the relaxed hands look different from the animator's
    assert np.abs(animated - on).max() < 0.02
    assert np.abs(animated - off)[changed].mean() > 0.05
