"""Run in a fresh interpreter by test_extension_package.py: install a built zip and use it.

    python extension_session.py ZIP SAMPLE.blend OUT.json

The development environment's mujoco is hidden first (a meta-path finder that
looks for ``mujoco`` everywhere except the folders that hold the development
copy), so the add-on can only work with the wheel inside the zip.  The
checkout is not on sys.path either, so the add-on that runs is the installed
one.  Writes what it saw to OUT.json; the test asserts on it.
"""

import importlib.abc
import importlib.machinery
import json
import os
import sys

ZIP, SAMPLE, OUT = sys.argv[1:4]
DEV = [p for p in sys.path if p and os.path.isdir(os.path.join(p, "mujoco"))]


class _NoDevelopmentMujoco(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name != "mujoco":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, [p for p in sys.path if p not in DEV])
        if spec is None:
            raise ImportError("mujoco is hidden outside the extension's own wheels")
        return spec


sys.meta_path.insert(0, _NoDevelopmentMujoco())
seen = {"dev_mujoco_dirs": DEV}
try:
    import mujoco  # noqa: F401

    seen["mujoco_before_install"] = "importable"
except ImportError:
    seen["mujoco_before_install"] = "hidden"

import bpy  # noqa: E402

MODULE = "bl_ext.user_default.relaxed_hand"
HANDLERS = ("frame_change_pre", "frame_change_post", "load_post", "save_pre", "save_post")


def ours(handlers):
    return [h for h in handlers if getattr(h, "__module__", "").startswith(MODULE)]


def handler_counts():
    return {name: len(ours(getattr(bpy.app.handlers, name))) for name in HANDLERS}


seen["install"] = sorted(bpy.ops.extensions.package_install_files(
    filepath=ZIP, repo="user_default", enable_on_install=True))
seen["enabled_after_install"] = MODULE in bpy.context.preferences.addons
import mujoco  # noqa: E402

seen["mujoco_file"] = mujoco.__file__
seen["development_package_imported"] = "relaxed_hand_addon" in sys.modules
seen["handlers_after_install"] = handler_counts()

bpy.ops.wm.open_mainfile(filepath=SAMPLE)
obj = bpy.data.objects["metarig"]
bpy.context.view_layer.objects.active = obj
obj.select_set(True)
seen["detect"] = sorted(bpy.ops.relaxed_hand.detect())
hands = obj.relaxed_hand.hands
right = next(i for i, h in enumerate(hands) if h.side == "right")
hands[right].grid_step = "6"  # a coarse grid: this checks the wheel works, not accuracy
seen["build"] = sorted(bpy.ops.relaxed_hand.build(hand_index=right))
seen["status"] = hands[right].status
seen["model_bytes"] = len(hands[right].model_data)
scene = bpy.context.scene
seen["bake"] = sorted(bpy.ops.relaxed_hand.bake(mode="dynamic", hands="right", use_scene_range=False,
                                                frame_start=scene.frame_start, frame_end=scene.frame_start + 47))
action = obj.animation_data.action
seen["baked_action"] = action.name
seen["mujoco_modules_outside_extension"] = sorted(
    m for m, mod in sys.modules.items()
    if m.split(".")[0] == "mujoco" and getattr(mod, "__file__", None)
    and not os.path.abspath(mod.__file__).startswith(os.environ["BLENDER_USER_RESOURCES"]))

cycles = []
for _ in range(2):
    bpy.ops.preferences.addon_disable(module=MODULE)
    off = {"handlers": handler_counts(), "property": hasattr(bpy.types.Object, "relaxed_hand"),
           "operators": "relaxed_hand" in dir(bpy.ops)}
    bpy.ops.preferences.addon_enable(module=MODULE)
    on = {"handlers": handler_counts(), "property": hasattr(bpy.types.Object, "relaxed_hand"),
          "operators": "relaxed_hand" in dir(bpy.ops)}
    cycles.append({"off": off, "on": on})
seen["cycles"] = cycles
# The live mode works after the churn: the stored model moves the hand again.
obj = bpy.data.objects["metarig"]
hand = obj.relaxed_hand.hands[right]
frame = scene.frame_start + 10


def pose_at(enabled):
    hand.enabled = enabled
    scene.frame_set(frame)
    return [tuple(round(x, 6) for x in pb.matrix_basis.to_quaternion()) for pb in obj.pose.bones]


seen["live_after_reenable_changed_bones"] = sum(a != b for a, b in zip(pose_at(False), pose_at(True)))

with open(OUT, "w") as f:
    json.dump(seen, f, indent=1)
sys.stdout.flush()
os._exit(0)  # bpy 4.5 can crash at interpreter exit after add-on churn; the result is written
