"""Blender-side benchmarks: building a hand from the sample rig, and the live handler's cost.

Run by benchmarks/run.py in the same process (the pip bpy module).
"""

import os
import shutil
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def live_benchmarks(frames=250, repeats=3):
    import bpy

    import relaxed_hand_addon

    try:
        relaxed_hand_addon.unregister()
    except Exception:
        pass
    relaxed_hand_addon.register()
    tmp = tempfile.mkdtemp(prefix="relaxed_hand_bench_")
    path = os.path.join(tmp, "gesture.blend")
    shutil.copy(os.path.join(ROOT, "samples", "gesture.blend"), path)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["metarig"]
    bpy.context.view_layer.objects.active = obj
    bpy.ops.relaxed_hand.detect()
    out = {"build_seconds_per_hand": {}}
    for i, hand in enumerate(obj.relaxed_hand.hands):
        t = time.perf_counter()
        bpy.ops.relaxed_hand.build(hand_index=i)
        out["build_seconds_per_hand"][hand.side] = time.perf_counter() - t
    scene = bpy.context.scene

    def playback(enabled):
        for h in obj.relaxed_hand.hands:
            h.enabled = enabled
        scene.frame_set(1)
        t = time.perf_counter()
        for _ in range(repeats):
            for f in range(1, frames + 1):
                scene.frame_set(f)
        return (time.perf_counter() - t) / (repeats * frames) * 1000.0

    # Off / on / off, side by side in one run; the handler's share is on minus off.
    off_a = playback(False)
    on = playback(True)
    off_b = playback(False)
    off = 0.5 * (off_a + off_b)
    hands = len(obj.relaxed_hand.hands)
    from relaxed_hand_addon import live

    spent = [0.0]
    original = live.apply_scene

    def timed(scene_, depsgraph):
        t = time.perf_counter()
        original(scene_, depsgraph)
        spent[0] += time.perf_counter() - t

    live.apply_scene = timed
    try:
        playback(True)
    finally:
        live.apply_scene = original
        playback(False)
    out.update(
        {
            "playback_ms_per_frame_handler_off": off,
            "playback_ms_per_frame_handler_on": on,
            "handler_ms_per_hand_per_frame": (on - off) / hands,
            "handler_python_ms_per_hand_per_frame": spent[0] / (repeats * frames + 1) * 1000.0 / hands,
            "hands": hands,
            "frames": frames,
        }
    )
    shutil.rmtree(tmp, ignore_errors=True)
    return out
