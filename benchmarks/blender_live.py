"""Blender-side benchmarks: building a hand from the sample rig, and the live handler's cost.

Run by benchmarks/run.py in the same process (the pip bpy module).
"""

import contextlib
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
    out = {}
    # Both passive models side by side; the physiological one (the default) last, so the
    # playback and bakes below run on it.
    for passive in ("paper", "physiological"):
        key = "build_seconds_per_hand" + ("_paper" if passive == "paper" else "")
        out[key] = {}
        for i, hand in enumerate(obj.relaxed_hand.hands):
            hand.passive_model = passive
            t = time.perf_counter()
            bpy.ops.relaxed_hand.build(hand_index=i)
            out[key][hand.side] = time.perf_counter() - t
    scene = bpy.context.scene

    def playback(enabled, rounds=repeats):
        for h in obj.relaxed_hand.hands:
            h.enabled = enabled
        scene.frame_set(1)
        t = time.perf_counter()
        for _ in range(rounds):
            for f in range(1, frames + 1):
                scene.frame_set(f)
        return (time.perf_counter() - t) / (rounds * frames) * 1000.0

    # Off and on side by side, alternating in short runs so that a drift of the
    # machine's speed falls on both: the handler's share of each on-run is its
    # time less the mean of the off-runs either side, and the median of those
    # is the figure.
    offs, ons = [playback(False, 1)], []
    for _ in range(2 * repeats + 1):
        ons.append(playback(True, 1))
        offs.append(playback(False, 1))
    shares = sorted(on - 0.5 * (a + b) for on, a, b in zip(ons, offs[:-1], offs[1:]))
    share = shares[len(shares) // 2]
    off = sorted(offs)[len(offs) // 2]
    on = off + share
    hands = len(obj.relaxed_hand.hands)
    from relaxed_hand_addon.blender.live import handlers as live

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
            "handler_ms_per_hand_per_frame": share / hands,
            "handler_python_ms_per_hand_per_frame": spent[0] / (repeats * frames + 1) * 1000.0 / hands,
            "hands": hands,
            "frames": frames,
        }
    )
    out.update(dynamic_live_benchmarks(obj, scene, playback, frames, repeats))
    out["paced_playback"] = paced_playback(obj, scene)
    out.update(bake_benchmarks())
    shutil.rmtree(tmp, ignore_errors=True)
    return out


def dynamic_live_benchmarks(obj, scene, playback, frames, repeats):
    """Live dynamic playback from the first frame, the cache emptied before every run (so
    each frame is simulated), alternating with handler-off runs as above."""
    from relaxed_hand_addon.blender.live import simulation_cache

    for h in obj.relaxed_hand.hands:
        h.live_mode = "DYNAMIC"

    def dynamic(enabled):
        simulation_cache.clear()
        return playback(enabled, 1)

    offs, ons, cached = [dynamic(False)], [], {}
    for _ in range(repeats):
        ons.append(dynamic(True))
        caches = simulation_cache.caches_of(obj)
        for c in caches.values():
            simulation_cache.collect(c)  # a run still simulating ahead at the last frame lands, then counts
        cached = {side: len(c.states) for side, c in caches.items()}
        offs.append(dynamic(False))
    shares = sorted(on - 0.5 * (a + b) for on, a, b in zip(ons, offs[:-1], offs[1:]))
    share = shares[len(shares) // 2]
    for h in obj.relaxed_hand.hands:
        h.enabled = False
        h.live_mode = "KINEMATIC"
    hands = len(obj.relaxed_hand.hands)
    return {"dynamic_live_ms_per_hand_per_frame": share / hands,
            "dynamic_live_playback_ms_per_frame_handler_off": sorted(offs)[len(offs) // 2],
            "dynamic_live_cached_frames": cached}


def paced_playback(obj, scene, frames=120):
    """Playback paced at the scene's frame rate, Blender idle between frames as in the viewport
    (where a run simulated ahead in the background gets its time): per frame the time
    ``frame_set`` takes, mean and worst (and worst after frame 2, which simulates the first 12
    frames itself), with the handler off, both hands kinematic and both dynamic (cache emptied)."""
    from relaxed_hand_addon.blender.live import simulation_cache

    fps = scene.render.fps / scene.render.fps_base

    def run(enabled, mode):
        for h in obj.relaxed_hand.hands:
            h.enabled, h.live_mode = enabled, mode
        simulation_cache.clear()
        scene.frame_set(1)
        spent = []
        due = time.perf_counter()
        for f in range(2, frames + 1):
            due += 1.0 / fps
            t = time.perf_counter()
            scene.frame_set(f)
            spent.append((time.perf_counter() - t) * 1e3)
            time.sleep(max(0.0, due - time.perf_counter()))
        return {"mean_ms": sum(spent) / len(spent), "worst_ms": max(spent), "worst_after_frame_2_ms": max(spent[1:])}

    out = {"fps": fps, "frames": frames, "hands": len(obj.relaxed_hand.hands), "handler_off": run(False, "KINEMATIC"),
           "kinematic": run(True, "KINEMATIC"), "dynamic": run(True, "DYNAMIC")}
    for h in obj.relaxed_hand.hands:
        h.enabled, h.live_mode = False, "KINEMATIC"
    simulation_cache.clear()
    return out


def _conventional_bake(scene, obj, hand, start, end):
    """Seconds for the same kinematic bake written the way bone-physics add-ons bake:
    per frame, evaluate the scene, look the pose up, set the bones, keyframe_insert each."""
    import bpy

    from relaxed_hand_addon.blender.common import armature
    from relaxed_hand_addon.blender.common import pose_writing
    from relaxed_hand_addon.blender.common import built_hands
    from relaxed_hand_addon.blender.common.handlers import frame_handlers_paused
    from relaxed_hand_addon import core

    km, rig_hand, plan = built_hands.built_hand(obj, hand)
    with frame_handlers_paused():
        ad = obj.animation_data
        saved = ad.action
        scratch = saved.copy()
        ad.action = scratch
        try:
            t = time.perf_counter()
            for f in range(start, end + 1):
                scene.frame_set(f)
                obj_eval = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
                q = km.lookup(*armature.forearm_orientation(obj_eval, rig_hand))
                bases = plan.bases(obj, obj_eval, q)
                for name, _ in plan.mapped:
                    pb = obj.pose.bones[name]
                    pose_writing.set_basis(pb, bases[name])
                    pb.keyframe_insert(pose_writing.rotation_channels(pb)[0], frame=f)
            seconds = time.perf_counter() - t
        finally:
            ad.action = saved
            bpy.data.actions.remove(scratch)
    scene.frame_set(start)  # with the live hands back, as before the timing
    return seconds


@contextlib.contextmanager
def scene_evaluated():
    """Inside, bakes evaluate the scene at every frame: a frame handler that is not the
    add-on's makes reading the bones straight from the F-curves inapplicable."""
    import bpy

    def other_script(scene, depsgraph=None):
        pass

    bpy.app.handlers.frame_change_post.append(other_script)
    try:
        yield
    finally:
        bpy.app.handlers.frame_change_post.remove(other_script)


def dynamic_bake_one_hand(scene, obj, frames=240):
    """A dynamic bake of the right hand over 240 frames at 24 fps, with its shares, beside the
    same frames read at 120 Hz and simulated along one spline (how the bake worked before)."""
    import numpy as np

    from relaxed_hand_addon import core
    from relaxed_hand_addon.blender.bake import baking
    from relaxed_hand_addon.blender.common import built_hands, scene_reading
    from relaxed_hand_addon.blender.live import simulation_cache
    from relaxed_hand_addon.core.rotations import matrix_to_quat

    hand = [h for h in obj.relaxed_hand.hands if h.side == "right"]
    simulation_cache.clear()

    def best_of(runs=3):
        best = None
        for _ in range(runs):
            rep = baking.bake(scene, obj, hands=hand, mode="dynamic", frames=(1, frames))
            baking.restore_original(obj)
            best = rep if best is None or rep["seconds"] < best["seconds"] else best
        return best

    best = best_of()
    with scene_evaluated():
        evaluated = best_of()
    t = time.perf_counter()
    reader = scene_reading.read_tracks_steps(scene, obj, hand, 1, frames, substeps=5)
    while True:
        try:
            next(reader)
        except StopIteration as done:
            tracks, _ = done.value
            break
    read_120 = time.perf_counter() - t
    km = built_hands.built_hand(obj, hand[0])[0]
    tr = tracks[0]
    t = time.perf_counter()
    old = core.simulate(km.hand, tr.times, tr.positions, matrix_to_quat(tr.rotations))
    sim_120 = time.perf_counter() - t
    return {
        "dynamic_bake_one_hand_240_frames_ms_per_frame": best["seconds"] / frames * 1e3,
        "dynamic_bake_one_hand_shares": {
            "scene_evaluation": best["scene_evaluation_seconds"] / best["seconds"],
            "simulation": best["simulation_seconds"] / best["seconds"],
            "key_writing": best["key_writing_seconds"] / best["seconds"],
        },
        "dynamic_bake_one_hand_subframe_frames": best["subframe_frames"].get("right", 0),
        "dynamic_bake_one_hand_scene_reading": best["scene_reading"],
        # the same bake with the scene evaluated at every frame (a frame handler of "another
        # script" present, as on rigs with constraints)
        "dynamic_bake_one_hand_evaluated_ms_per_frame": evaluated["seconds"] / frames * 1e3,
        "dynamic_bake_one_hand_evaluated_scene_share": evaluated["scene_evaluation_seconds"] / evaluated["seconds"],
        "dynamic_bake_120hz_spline_ms_per_frame": (read_120 + sim_120) / frames * 1e3,
        "dynamic_bake_120hz_spline_reading_ms_per_frame": read_120 / frames * 1e3,
        "frames_read_120hz": len(tr.frames),
    }


def bake_benchmarks():
    """Bakes on the sample scene (after live_benchmarks built its hands in this session)."""
    import bpy

    from relaxed_hand_addon.blender.bake import baking

    scene = bpy.context.scene
    obj = bpy.data.objects["metarig"]
    fps = scene.render.fps / scene.render.fps_base
    out = {}
    # Dynamic bake of the sample scene, both hands.
    rep = baking.bake(scene, obj, mode="dynamic")
    shot = (scene.frame_end - scene.frame_start + 1) / fps
    out["dynamic_bake_seconds"] = rep["seconds"]
    out["dynamic_bake_realtime_factor"] = shot / rep["seconds"]
    out["dynamic_bake_scene_evaluation_share"] = rep["scene_evaluation_seconds"] / rep["seconds"]
    baking.restore_original(obj)
    out.update(dynamic_bake_one_hand(scene, obj))
    rep = baking.bake(scene, obj, mode="kinematic")
    out["kinematic_bake_sample_seconds"] = rep["seconds"]
    out["kinematic_bake_scene_evaluation_share"] = rep["scene_evaluation_seconds"] / rep["seconds"]
    baking.restore_original(obj)
    # 1000 frames, one hand: our bulk bake against keyframe_insert of the same keys.
    hand = [h for h in obj.relaxed_hand.hands if h.side == "right"]
    t = time.perf_counter()
    rep = baking.bake(scene, obj, hands=hand, mode="kinematic", frames=(1, 1000))
    bulk = time.perf_counter() - t
    baked = obj.animation_data.action
    from relaxed_hand_addon.blender.common.anim_compat import action_fcurves

    curves = {}
    for fc in action_fcurves(baked):
        if fc.data_path.endswith("rotation_quaternion"):
            curves.setdefault(fc.data_path.split('"')[1], {})[fc.array_index] = fc
    mapped = [b for b in curves if len(curves[b]) == 4 and len(curves[b][0].keyframe_points) == 1000]
    values = {b: [[curves[b][i].evaluate(f) for i in range(4)] for f in range(1, 1001)] for b in mapped}
    baking.restore_original(obj)
    scratch = bpy.data.actions.new("keyframe_insert_bench")
    ad = obj.animation_data
    saved = ad.action
    ad.action = scratch
    t = time.perf_counter()
    for n, f in enumerate(range(1, 1001)):
        for b in mapped:
            pb = obj.pose.bones[b]
            pb.rotation_quaternion = values[b][n]
            pb.keyframe_insert("rotation_quaternion", frame=f)
    insert = time.perf_counter() - t
    ad.action = saved
    bpy.data.actions.remove(scratch)
    conventional = _conventional_bake(scene, obj, hand[0], 1, 1000)
    out.update({
        "kinematic_bake_1000_frames_one_hand_seconds": bulk,
        "keyframe_insert_same_keys_seconds": insert,
        "bulk_speedup_over_keyframe_insert": insert / bulk,
        # The same bake with keyframe_insert doing the writing: our reading and posing time plus theirs.
        "bake_speedup_over_keyframe_insert_bake": (bulk - rep["key_writing_seconds"] + insert) / bulk,
        # A whole bake done the usual way (frame_set, pose the bones, keyframe_insert each, frame by frame).
        "conventional_keyframe_insert_bake_seconds": conventional,
        "bake_speedup_over_conventional_keyframe_insert_bake": conventional / bulk,
        "key_writing_seconds_bulk": rep["key_writing_seconds"],
        "key_writing_speedup": insert / rep["key_writing_seconds"],
        "keys_1000_frames": rep["keys_written"],
        "bones": len(mapped),
    })
    return out
