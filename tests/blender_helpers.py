"""Helpers for the Blender tests: scenes, posing the forearm, renaming rigs."""

import math
import os
import pathlib
import random
import shutil

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "gesture.blend"

MIXAMO = {"forearm": "ForeArm", "hand": "Hand", "thumb.01": "HandThumb1", "thumb.02": "HandThumb2",
          "thumb.03": "HandThumb3", "upper_arm": "Arm", "shoulder": "Shoulder"}
for _f, _m in (("index", "Index"), ("middle", "Middle"), ("ring", "Ring"), ("pinky", "Pinky")):
    for _i in (1, 2, 3):
        MIXAMO[f"f_{_f}.0{_i}"] = f"Hand{_m}{_i}"


def register_addon():
    import relaxed_hand_addon

    try:
        relaxed_hand_addon.unregister()
    except Exception:
        pass
    relaxed_hand_addon.register()
    return relaxed_hand_addon


def open_sample(tmp_path):
    import bpy

    path = pathlib.Path(tmp_path) / "gesture.blend"
    shutil.copy(SAMPLE, path)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.data.objects["metarig"]


def reopen(path):
    """Open a saved file with the add-on registered; returns its "metarig" (active) or None."""
    import bpy

    register_addon()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    obj = bpy.data.objects.get("metarig")
    if obj is not None:
        activate(obj)
    return obj


def activate(obj):
    import bpy

    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)


def pose_forearm(obj, rig_hand, inclination, rotation, heading=0.0):
    """Pose the mapped forearm bone so its world frame has this orientation."""
    import bpy
    from mathutils import Matrix

    from relaxed_hand_addon import core

    target = core.forearm_rotation(inclination, rotation, heading)
    world = np.array(obj.matrix_world.to_3x3().normalized())
    R_posed = world.T @ target @ rig_hand.forearm_frame.T
    name = rig_hand.mapping.forearm
    pb = obj.pose.bones[name]
    rest = obj.data.bones[name].matrix_local
    M = (Matrix([[float(R_posed[i, j]) for j in range(3)] for i in range(3)]) @ rest.to_3x3().normalized()).to_4x4()
    M.translation = pb.head.copy()
    pb.matrix = M
    bpy.context.view_layer.update()


def measured_angles(obj, rig_hand):
    """Bone angles (23,) read off the evaluated pose."""
    import bpy

    from relaxed_hand_addon.blender.common import armature

    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return armature.bone_angles(ev, rig_hand)


def variant_rig(obj, name="variant", rename=None, roll_seed=None, unit_scale=1.0, object_scale=1.0):
    """A copy of an armature with renamed bones, random rolls and scaled bones/object."""
    import bpy

    new = obj.copy()
    new.data = obj.data.copy()
    new.name = name
    new.animation_data_clear()
    bpy.context.scene.collection.objects.link(new)
    activate(new)
    from mathutils import Matrix

    new.data.transform(Matrix.Scale(unit_scale, 4))  # bones in other units (cm when 100)
    bpy.ops.object.mode_set(mode="EDIT")
    rng = random.Random(roll_seed)
    for eb in new.data.edit_bones:
        if roll_seed is not None:
            eb.roll = rng.uniform(-math.pi, math.pi)
    bpy.ops.object.mode_set(mode="OBJECT")
    if rename:
        for b in new.data.bones:
            b.name = rename(b.name)
    new.scale = (object_scale,) * 3
    new.location = obj.location
    bpy.context.view_layer.update()
    return new


def mixamo_name(n):
    base, _, side = n.rpartition(".")
    if side in ("L", "R") and base in MIXAMO:
        return "mixamorig:" + ("Left" if side == "L" else "Right") + MIXAMO[base]
    return "mixamorig:" + n.replace(".", "_")


def _plain(v, r):
    import bpy

    if v is None or isinstance(v, bpy.types.ID):  # a stored model's text: by name (model_id keys its content)
        return None if v is None else v.name
    return v if isinstance(v, (str, bool, int, float)) else r(v)


def file_state():
    """Everything the animator made that Relaxed Hand could touch, as plain data: every action's
    F-curves and keys, every object's transform, every armature's rest bones and pose channels, and
    the add-on's settings (its status and message lines excepted)."""
    import bpy

    from relaxed_hand_addon.blender.common.anim_compat import action_fcurves

    def r(v):  # NaN as a string, so that an unchanged NaN compares equal
        return tuple(round(float(x), 7) if math.isfinite(float(x)) else repr(float(x)) for x in v)

    state = {"actions": {}, "objects": {}, "texts": sorted(t.name for t in bpy.data.texts)}
    for act in bpy.data.actions:
        state["actions"][act.name] = {
            (fc.data_path, fc.array_index): [r(k.co) + r(k.handle_left) + r(k.handle_right)
                                             for k in fc.keyframe_points]
            for fc in action_fcurves(act)}
    for obj in bpy.data.objects:
        entry = {"matrix": [r(row) for row in obj.matrix_basis],
                 "action": getattr(obj.animation_data, "action", None) and obj.animation_data.action.name,
                 "props": sorted(k for k in obj.keys() if k != "relaxed_hand")}
        if obj.type == "ARMATURE":
            entry["bones"] = {b.name: r(b.head_local) + r(b.tail_local) + tuple(r(row) for row in b.matrix_local)
                              for b in obj.data.bones}
            entry["pose"] = {pb.name: r(pb.location) + r(pb.rotation_quaternion) + r(pb.rotation_euler)
                             + r(pb.rotation_axis_angle) + r(pb.scale) for pb in obj.pose.bones}
            settings = getattr(obj, "relaxed_hand", None)
            if settings is not None:
                entry["hands"] = [{k: _plain(getattr(h, k), r) for k in h.bl_rna.properties.keys()
                                   if k not in ("rna_type", "name", "status", "last_error")}
                                  for h in settings.hands]
        state["objects"][obj.name] = entry
    return state


__all__ = ["file_state", "reopen", "ROOT", "SAMPLE", "activate", "measured_angles", "mixamo_name", "open_sample", "pose_forearm",
           "register_addon", "variant_rig", "os"]


def tiny_cycles(scene, width=128, height=72):
    """Cycles on the CPU, one sample, no denoising, a tiny PNG: renders in a second or two."""
    r = scene.render
    r.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
    r.image_settings.file_format = "PNG"
    return r


def replay_difference(obj, hands, mode, frames=range(1, 61)):
    """Play ``frames`` twice with ``hands`` live in ``mode`` (the second time turning on hands that
    are live already, as Blender runs the update on every assignment): (the largest difference
    between the two plays' bone rotations in degrees, the first play's {frame: {bone: basis}})."""
    import bpy

    scene = bpy.context.scene

    def play():
        for h in hands:
            h.live_mode = mode
            h.enabled = True
        shown = {}
        for f in frames:
            scene.frame_set(f)
            shown[f] = {pb.name: pb.matrix_basis.to_quaternion() for pb in obj.pose.bones}
        return shown

    first, second = play(), play()
    worst = max(math.degrees(first[f][n].rotation_difference(second[f][n]).angle) for f in first for n in first[f])
    return worst, first


# What a script run by run_rigify has made before its body: a generated Rigify rig ("rig"), active,
# its hands detected and the right one (``hand``) built on a 10-degree grid, before its arms are
# set to FK (the body sees the build's IK warning in ``hand.last_error``).
RIGIFY_PRELUDE = """
import json, math, os, sys
sys.path[:0] = [{root!r}, {tests!r}]
import bpy, addon_utils
import numpy as np
from blender_helpers import activate, measured_angles, pose_forearm, register_addon
from relaxed_hand_addon.blender.common import built_hands, pose_writing
register_addon()
addon_utils.enable("rigify", default_set=True)
bpy.ops.object.armature_human_metarig_add()
bpy.ops.pose.rigify_generate()
rig = bpy.data.objects["rig"]
activate(rig)
bpy.ops.relaxed_hand.detect()
hand = [h for h in rig.relaxed_hand.hands if h.side == "right"][0]
hand.grid_step = "10"
bpy.ops.relaxed_hand.build(hand_index=-1)
"""


def run_rigify(tmp_path, body):
    """Run ``body`` after RIGIFY_PRELUDE in a Python process of its own (bpy 4.5 crashes at
    interpreter exit after generating a Rigify rig, so the script ends with os._exit); the body
    prints one line "RESULT <json>", returned parsed."""
    import json
    import subprocess
    import sys
    import textwrap

    script = (RIGIFY_PRELUDE.format(root=str(ROOT), tests=str(ROOT / "tests")) + textwrap.dedent(body)
              + '\nos._exit(0)\n')
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=str(tmp_path),
                         env={**os.environ, "BLENDER_USER_RESOURCES": str(pathlib.Path(tmp_path) / "user")},
                         timeout=300)
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert lines, run.stderr[-3000:]
    return json.loads(lines[0][7:])
