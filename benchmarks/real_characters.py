"""Speed on imported characters' terms (issue #20, item 7), side by side in one run: building the
sample rig's right hand at human size, as a 0.18 m tall character (object scale, the Mixamo glTF
case) and with its bones in centimetres under a 0.01 object scale; and a dynamic bake of a fast
dance (the sample's gesture played three times as fast, its flick near 2000 degrees/s) against
real time (both hands).

Run by benchmarks/run.py (the pip bpy module).
"""

import os
import shutil
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests"))

from blender_helpers import SAMPLE, variant_rig  # noqa: E402

# (label, unit scale of the bones, object scale): the world-space size is what the add-on builds.
VARIANTS = (("human size", 1.0, 1.0), ("0.18 m character (object scale 0.104)", 1.0, 0.104),
            ("bones in cm, object scale 0.01", 100.0, 0.01))
SPEED_UP = 3.0


def _fast_copy(action, factor):
    """A copy of ``action`` with every key ``factor`` times sooner (handles included)."""
    from relaxed_hand_addon.blender.common.anim_compat import action_fcurves

    fast = action.copy()
    fast.name = f"{action.name} x{factor:g}"
    for fc in action_fcurves(fast):
        for k in fc.keyframe_points:
            for attr in ("co", "handle_left", "handle_right"):
                v = getattr(k, attr)
                setattr(k, attr, (1.0 + (v[0] - 1.0) / factor, v[1]))
    return fast


def _work_counts(obj):
    """The work one build of ``obj``'s right hand does, counted (no clock): poses the statics
    evaluate and MuJoCo steps of the damping fit.  Equal counts make a timing spread this
    machine's noise, not the character's scale."""
    from relaxed_hand_addon import api
    from relaxed_hand_addon.core.physics import dynamics, tree

    counts = {"statics_poses": 0, "statics_calls": 0, "damping_fit_steps": 0}
    statics, step = tree.Tree.statics, dynamics.HandSim.step

    def counted_statics(self, q, *args, **kwargs):
        counts["statics_poses"] += len(q) if getattr(q, "ndim", 1) == 2 else 1
        counts["statics_calls"] += 1
        return statics(self, q, *args, **kwargs)

    def counted_step(self, n):
        counts["damping_fit_steps"] += int(n)
        return step(self, n)

    tree.Tree.statics, dynamics.HandSim.step = counted_statics, counted_step
    try:
        api.build(obj, hands="right", force=True)
    finally:
        tree.Tree.statics, dynamics.HandSim.step = statics, step
    return counts


def real_character_benchmarks(rounds=5):
    import bpy

    from relaxed_hand_addon import api
    from relaxed_hand_addon.blender.bake import baking
    from relaxed_hand_addon.blender.common.anim_compat import assign_action

    tmp = tempfile.mkdtemp(prefix="relaxed_hand_bench_chars_")
    try:
        path = os.path.join(tmp, "gesture.blend")
        shutil.copy(SAMPLE, path)
        bpy.ops.wm.open_mainfile(filepath=path)
        api.ensure_registered()
        source = bpy.data.objects["metarig"]
        out = {"build_seconds_right_hand": {}}
        rigs = [(label, source if unit == 1.0 and scale == 1.0 else
                 variant_rig(source, label[:20], unit_scale=unit, object_scale=scale)) for label, unit, scale in VARIANTS]
        api.build(source, hands="right", force=True)  # the first build of a session pays one-off costs
        for _ in range(rounds):  # alternating, the best of each: this machine's speed drifts by 40 % and more
            for label, obj in rigs:
                try:
                    res = api.build(obj, hands="right", force=True)  # a copied object brings its models
                    best = out["build_seconds_right_hand"].get(label, float("inf"))
                    out["build_seconds_right_hand"][label] = min(best, res.seconds)
                except Exception as exc:  # reported, not hidden: a refused size is a finding too
                    out["build_seconds_right_hand"][label] = f"refused: {exc}"
        builds = [v for v in out["build_seconds_right_hand"].values() if isinstance(v, float)]
        if builds:
            out["build_spread"] = max(builds) / min(builds) - 1.0
        out["build_work_right_hand"] = {label: _work_counts(obj) for label, obj in rigs
                                        if isinstance(out["build_seconds_right_hand"][label], float)}
        # The fast dance on the human-size rig.
        scene = bpy.context.scene
        fast = _fast_copy(source.animation_data.action, SPEED_UP)
        assign_action(source, fast)
        end = int(round(1 + (scene.frame_end - 1) / SPEED_UP))
        fps = scene.render.fps / scene.render.fps_base
        api.build(source, hands="both")
        t = time.perf_counter()
        rep = baking.bake(scene, source, mode="dynamic", frames=(1, end))
        seconds = time.perf_counter() - t
        out["fast_dance_both_hands"] = {"frames": end, "shot_seconds": (end - 1) / fps, "bake_seconds": seconds,
                             "realtime_factor": ((end - 1) / fps) / seconds,
                             "subframe_frames": rep["subframe_frames"], "cuts": rep["cuts"],
                             "scene_reading": rep["scene_reading"]}
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    import json

    print(json.dumps(real_character_benchmarks(), indent=2))
