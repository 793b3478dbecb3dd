"""Pipeline benchmarks: a kinematic bake right after opening a file (the model decoded on the
way), and eight copies of the sample scene baked one after another, and by bake-many with one
and two jobs, with and without its model cache, side by side in one run.

Run by benchmarks/run.py (the pip bpy module); bake-many runs as the real command line.
"""

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, "samples", "gesture.blend")


def _cli(*args):
    env = {**os.environ, "PYTHONPATH": ROOT}
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "relaxed_hand_addon", *map(str, args)], capture_output=True,
                         text=True, env=env, cwd=ROOT)
    if res.returncode != 0:
        raise RuntimeError(res.stderr[-2000:])
    return time.perf_counter() - t


def fresh_kinematic_bake(built, frames=240, repeats=3):
    """ms per frame of a one-hand kinematic bake of ``frames`` frames: right after opening the
    file (its model decoded, its rig measured on the way) and again in the same session; with
    the bones read from the F-curves and, beside it, with the scene evaluated every frame."""
    import bpy

    from relaxed_hand_addon import api
    from relaxed_hand_addon.blender.bake import baking

    from blender_live import scene_evaluated

    def runs(evaluated):
        fresh, again, shares, reading = [], [], [], ""
        for _ in range(repeats):
            bpy.ops.wm.open_mainfile(filepath=built)  # empties the decoded-model caches (load handler)
            obj = bpy.data.objects["metarig"]
            api.ensure_registered()
            hand = [h for h in obj.relaxed_hand.hands if h.side == "right"]
            with scene_evaluated() if evaluated else contextlib.nullcontext():
                t = time.perf_counter()
                baking.bake(bpy.context.scene, obj, hands=hand, mode="kinematic", frames=(1, frames))
                fresh.append((time.perf_counter() - t) / frames * 1e3)
                baking.restore_original(obj)
                t = time.perf_counter()
                rep = baking.bake(bpy.context.scene, obj, hands=hand, mode="kinematic", frames=(1, frames))
                again.append((time.perf_counter() - t) / frames * 1e3)
            reading = rep["scene_reading"]
            shares.append((rep["scene_evaluation_seconds"] / rep["seconds"],
                           rep["key_writing_seconds"] / rep["seconds"]))
        best = min(range(repeats), key=lambda k: fresh[k])
        return {"fresh_ms_per_frame": min(fresh), "repeated_ms_per_frame": min(again), "frames": frames,
                "scene_reading": reading, "repeated_scene_evaluation_share": shares[best][0],
                "repeated_key_writing_share": shares[best][1]}

    # Side by side: the bones read from the F-curves (the sample's arm has no constraints) and
    # the scene evaluated at every frame (as on rigs where the direct reading does not apply).
    return {**runs(False), "scene_evaluated": runs(True)}


def bake_many(copies=8):
    """Seconds to bake ``copies`` copies of the sample scene (each shot's rig has no stored model,
    as a studio's shots of one character): one `bake` after another (what a shell loop does
    today), and bake-many with 1 and 2 jobs, with its model cache (the default) and without."""
    tmp = tempfile.mkdtemp(prefix="relaxed_hand_bench_many_")
    try:
        shots = []
        for k in range(copies):
            path = os.path.join(tmp, f"shot{k:02d}.blend")
            shutil.copy(SAMPLE, path)
            shots.append(path)
        out = {"copies": copies, "cpus": os.cpu_count()}
        os.makedirs(os.path.join(tmp, "loop"))
        t = time.perf_counter()
        for shot in shots:
            _cli("bake", shot, "-o", os.path.join(tmp, "loop", os.path.basename(shot)))
        out["bake_one_after_another_seconds"] = time.perf_counter() - t
        for jobs, cache in ((1, True), (2, True), (1, False), (2, False)):
            name = f"jobs_{jobs}" + ("" if cache else "_no_model_cache")
            report = os.path.join(tmp, name + ".json")
            out[name + "_seconds"] = _cli("bake-many", *shots, "--out-dir", os.path.join(tmp, name), "--jobs", jobs,
                                          "--report", report, *([] if cache else ["--no-model-cache"]))
            with open(report) as f:
                out[name + "_failed"] = json.load(f)["failed"]
        one_by_one = out["bake_one_after_another_seconds"]
        out["ratio_jobs_2_to_one_after_another"] = out["jobs_2_seconds"] / one_by_one
        out["ratio_jobs_2_to_jobs_1"] = out["jobs_2_seconds"] / out["jobs_1_seconds"]
        out["ratio_jobs_2_to_jobs_1_no_model_cache"] = (out["jobs_2_no_model_cache_seconds"]
                                                        / out["jobs_1_no_model_cache_seconds"])
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def pipeline_benchmarks():
    tmp = tempfile.mkdtemp(prefix="relaxed_hand_bench_pipe_")
    try:
        built = os.path.join(tmp, "built.blend")
        build_seconds = _cli("build", SAMPLE, "-o", built)
        return {"build_command_seconds_both_hands": build_seconds,
                "kinematic_bake_one_hand": fresh_kinematic_bake(built),
                "bake_many": bake_many()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    print(json.dumps(pipeline_benchmarks(), indent=2))
