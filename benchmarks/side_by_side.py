"""The speed figures of the bake and the live mode (and under tension, where the tree has it),
this tree against a baseline revision, side by side in one run (``make bench``; ``BASELINE=<rev>``
picks the revision).

A git worktree of the baseline is made in a temporary folder; then, round after round, a fresh
Blender process (the pip bpy module) measures each tree in turn, so a drift of the machine's
speed falls on both alike.  Each process measures, on the sample scene built once per tree:

- a kinematic bake of one hand over 240 frames right after opening the file (ms a frame);
- a dynamic bake of one hand over 240 frames (ms a frame, best of three);
- live playback of 250 frames with both hands kinematic, and with both dynamic (each frame
  simulated: the cache emptied before every run), over the handler-off playback (ms per hand
  per frame, the median of alternating on/off runs).

Only the add-on's public behaviour is driven (operators, bakes, frame changes), so the same
measurement runs on any revision; the module paths that moved are looked up both ways.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIGURES = ("fresh_kinematic_bake_ms_per_frame", "dynamic_bake_ms_per_frame", "live_kinematic_ms_per_hand_per_frame",
           "live_dynamic_ms_per_hand_per_frame", "tension_fresh_kinematic_bake_ms_per_frame",
           "tension_dynamic_bake_ms_per_frame", "tension_live_kinematic_ms_per_hand_per_frame",
           "contact_free_kinematic_bake_ms_per_frame", "contact_kinematic_bake_ms_per_frame",
           "contact_dynamic_bake_ms_per_frame", "contact_live_kinematic_ms_per_hand_per_frame")
# Tension keyed on both hands over the shot (a gesture held, released, held again in part).
TENSION_KEYS = ((1, 1.0), (60, 1.0), (72, 0.0), (120, 0.0), (132, 0.8), (200, 0.8), (212, 0.2))


def _module(*names):
    import importlib

    for name in names:
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    raise ImportError(names)


def _build(path):
    """Build both hands of the sample scene (default settings) and save it to ``path``."""
    import bpy

    import relaxed_hand_addon

    relaxed_hand_addon.register()
    shutil.copy(os.path.join(ROOT, "samples", "gesture.blend"), path)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["metarig"]
    bpy.context.view_layer.objects.active = obj
    bpy.ops.relaxed_hand.detect()
    assert bpy.ops.relaxed_hand.build(hand_index=-1) == {"FINISHED"}
    bpy.ops.wm.save_as_mainfile(filepath=path)
    if hasattr(obj.relaxed_hand.hands[0], "tension"):  # a tree with tension: the same scene, tensed
        for hand in obj.relaxed_hand.hands:
            for frame, value in TENSION_KEYS:
                hand.tension = value
                hand.keyframe_insert("tension", frame=frame)
        bpy.ops.wm.save_as_mainfile(filepath=_tensed(path))


def _tensed(path):
    return path[:-len(".blend")] + "_tensed.blend"


def _measure(path, frames=240, playback_frames=250, repeats=3):
    """The figures of the scene at ``path``; where the tree has tension, those of its tensed
    copy too (``tension_`` figures)."""
    import relaxed_hand_addon

    relaxed_hand_addon.register()
    out = _figures(path, frames, playback_frames, repeats)
    if os.path.exists(_tensed(path)):
        tensed = _figures(_tensed(path), frames, playback_frames, repeats, dynamic_live=False)
        out.update({f"tension_{k}": v for k, v in tensed.items() if not k.endswith("handler_off_ms_per_frame")})
    return out


def _figures(path, frames, playback_frames, repeats, dynamic_live=True):
    import bpy

    baking = _module("relaxed_hand_addon.blender.bake.baking", "relaxed_hand_addon.blender.baking")
    out = {}

    def scene_obj():
        bpy.ops.wm.open_mainfile(filepath=path)  # the session's caches emptied (load handler)
        return bpy.context.scene, bpy.data.objects["metarig"]

    fresh = []
    for _ in range(repeats):
        scene, obj = scene_obj()
        right = [h for h in obj.relaxed_hand.hands if h.side == "right"]
        t = time.perf_counter()
        baking.bake(scene, obj, hands=right, mode="kinematic", frames=(1, frames))
        fresh.append((time.perf_counter() - t) / frames * 1e3)
    out["fresh_kinematic_bake_ms_per_frame"] = min(fresh)

    scene, obj = scene_obj()
    right = [h for h in obj.relaxed_hand.hands if h.side == "right"]
    dynamic = []
    for _ in range(repeats):
        report = baking.bake(scene, obj, hands=right, mode="dynamic", frames=(1, frames))
        baking.restore_original(obj)
        dynamic.append(report["seconds"] / frames * 1e3)
    out["dynamic_bake_ms_per_frame"] = min(dynamic)

    hands = obj.relaxed_hand.hands

    def playback(enabled, mode):
        for h in hands:
            if h.live_mode != mode:
                h.live_mode = mode  # a change of mode empties the hand's simulation cache
            elif mode == "DYNAMIC" and enabled:
                h.live_mode = "KINEMATIC"
                h.live_mode = "DYNAMIC"
            h.enabled = enabled
        return _played(scene, playback_frames)

    modes = (("KINEMATIC", "live_kinematic_ms_per_hand_per_frame"), ("DYNAMIC", "live_dynamic_ms_per_hand_per_frame"))
    for mode, key in modes if dynamic_live else modes[:1]:
        share, offs = _handler_share(lambda on: playback(on, mode), repeats)
        out[key] = share / len(hands)
        out[key.replace("_ms_per_hand_per_frame", "_handler_off_ms_per_frame")] = statistics.median(offs)
    if dynamic_live and hasattr(obj.relaxed_hand, "colliders"):  # a tree with contact: on a fresh file
        scene, obj = scene_obj()
        out.update(_contact(scene, obj, baking, frames, playback_frames, repeats))
    return out


def _played(scene, frames):
    """ms a frame to play the scene's frames 1..``frames`` from frame 1."""
    scene.frame_set(1)
    t = time.perf_counter()
    for f in range(1, frames + 1):
        scene.frame_set(f)
    return (time.perf_counter() - t) / frames * 1e3


def _handler_share(playback, repeats):
    """(the median of the live hands' share of a frame: each playback with them on, less the mean
    of the handler-off runs either side of it; those handler-off times): ``playback(on)`` ms a frame."""
    offs, ons = [playback(False)], []
    for _ in range(2 * repeats + 1):
        ons.append(playback(True))
        offs.append(playback(False))
    shares = sorted(on - 0.5 * (a + b) for on, a, b in zip(ons, offs[:-1], offs[1:]))
    return shares[len(shares) // 2], offs


def _contact(scene, obj, baking, frames, playback_frames, repeats):
    """The right hand in contact on every frame, its forearm held palm down, its wrist swaying 2-4
    cm over a table that is its collider (ms a frame): the kinematic bake without the table (the
    same shot, its colliders cleared) and with it, the dynamic bake, and (where the tree rests the
    live kinematic hand) its live playback, the right hand alone, over the handler-off playback."""
    import bpy
    import numpy as np
    from mathutils import Matrix

    from relaxed_hand_addon import core
    from relaxed_hand_addon.blender.common import built_hands

    hand = next(h for h in obj.relaxed_hand.hands if h.side == "right")
    rig_hand = built_hands.built_hand(obj, hand)[1]
    obj.animation_data_create().action = bpy.data.actions.new("contact")
    name = rig_hand.mapping.forearm
    pb, rest = obj.pose.bones[name], obj.data.bones[name].matrix_local
    world = np.array(obj.matrix_world.to_3x3().normalized())
    R = world.T @ core.forearm_rotation(0.0, 0.0) @ rig_hand.forearm_frame.T
    M = (Matrix([[float(R[i, j]) for j in range(3)] for i in range(3)]) @ rest.to_3x3().normalized()).to_4x4()
    M.translation = pb.head.copy()
    pb.matrix = M
    bpy.context.view_layer.update()
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    wrist = np.array(ev.matrix_world @ ev.pose.bones[rig_hand.mapping.hand].head)
    pb.keyframe_insert("rotation_quaternion", frame=1)
    for f in range(1, frames + 1, 12):
        obj.location.z = 0.01 * np.sin(f / 12.0)
        obj.keyframe_insert("location", index=2, frame=f)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(wrist[0], wrist[1], wrist[2] - 0.03 - 0.02))
    table = bpy.context.object
    table.scale = (3.0, 3.0, 0.04)
    bpy.context.view_layer.objects.active = obj
    out = {}

    import importlib.util

    # A tree that rests the kinematic hand on colliders (a baseline may predate it).
    rests_kinematic = importlib.util.find_spec("relaxed_hand_addon.core.contact.rest") is not None

    def bake(mode, contact):
        times = []
        for _ in range(repeats):
            report = baking.bake(scene, obj, hands=[hand], mode=mode, frames=(1, frames))
            baking.restore_original(obj)
            if contact:
                assert report["contact"]["right"]["frames_in_contact"] == frames, report["contact"]
            times.append(report["seconds"] / frames * 1e3)
        return min(times)

    out["contact_free_kinematic_bake_ms_per_frame"] = bake("kinematic", False)
    obj.relaxed_hand.colliders.add().object = table
    out["contact_kinematic_bake_ms_per_frame"] = bake("kinematic", rests_kinematic)
    out["contact_dynamic_bake_ms_per_frame"] = bake("dynamic", True)
    if rests_kinematic:
        resting = _module("relaxed_hand_addon.blender.live.resting")
        for h in obj.relaxed_hand.hands:
            h.live_mode = "KINEMATIC"
            h.enabled = False

        def playback(enabled):
            resting.forget()  # every frame rested as it is shown, none from an earlier run
            hand.enabled = enabled
            return _played(scene, playback_frames)

        out["contact_live_kinematic_ms_per_hand_per_frame"] = _handler_share(playback, repeats)[0]
    return out


def _child(args):
    sys.path.insert(0, args.tree)
    os.chdir(args.tree)
    if args.build:
        _build(args.build)
        return
    print("FIGURES " + json.dumps(_measure(args.file)))


def _run(tree, *extra):
    env = {**os.environ, "PYTHONPATH": tree}
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--tree", tree, *extra]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    if res.returncode != 0:
        raise RuntimeError(f"{tree}: {res.stderr[-3000:]}")
    lines = [line for line in res.stdout.splitlines() if line.startswith("FIGURES ")]
    return json.loads(lines[-1][len("FIGURES "):]) if lines else None


def side_by_side(baseline, rounds=3):
    """{"baseline": rev, "rounds": n, "baseline tree" / "this tree": {figure: the best of the
    rounds, "runs": every round's figures}}."""
    tmp = tempfile.mkdtemp(prefix="relaxed_hand_side_by_side_")
    base_tree = os.path.join(tmp, "baseline")
    subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", base_tree, baseline], check=True,
                   capture_output=True)
    trees = {"baseline tree": base_tree, "this tree": ROOT}
    try:
        files = {}
        for label, tree in trees.items():
            files[label] = os.path.join(tmp, label.replace(" ", "_") + ".blend")
            _run(tree, "--build", files[label])
        runs = {label: [] for label in trees}
        for _ in range(rounds):
            for label, tree in trees.items():
                runs[label].append(_run(tree, "--file", files[label]))
        out = {"baseline": baseline, "rounds": rounds}
        for label, results in runs.items():
            out[label] = {k: min(r[k] for r in results) for k in results[0]}
            out[label]["runs"] = results
        return out
    finally:
        subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", base_tree], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--baseline", default="HEAD", help="the revision to compare against (default HEAD)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--output", default="out/side_by_side.json")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--tree", help=argparse.SUPPRESS)
    parser.add_argument("--build", help=argparse.SUPPRESS)
    parser.add_argument("--file", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args)
        return
    result = side_by_side(args.baseline, args.rounds)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as f:
        json.dump(result, f, indent=2)
    print(f"{'figure':46s} {'baseline ' + args.baseline:>22s} {'this tree':>12s}")
    for key in FIGURES:
        base, this = (result[label].get(key) for label in ("baseline tree", "this tree"))
        print(f"{key:46s} {'n/a' if base is None else f'{base:.3f}':>22s} {'n/a' if this is None else f'{this:.3f}':>12s}")

if __name__ == "__main__":
    main()
