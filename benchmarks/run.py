"""Benchmarks (``make bench``): every figure the issues ask for, side by side, into one JSON file.

Never part of ``make test``.  Timings are wall-clock on this machine; each is
the median of a few repeats after a warm-up.
"""

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from relaxed_hand_addon import core


def timed(fn, repeat=3):
    fn()  # warm-up (imports, page faults)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def sphere(n, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    return np.arcsin(v[:, 2]), np.arctan2(v[:, 1], v[:, 0])


def accuracy(km, hand, n=1000, seed=0):
    inc, rot = sphere(n, seed)
    err = np.degrees(np.abs(km.lookup_many(inc, rot) - core.steady_states(hand, inc, rot)))
    per_point = err.max(axis=1)
    return {
        "max_deg": float(err.max()),
        "median_deg": float(np.median(err)),
        "points_over_1deg": int((per_point > 1.0).sum()),
        "orientations": n,
        "seed": seed,
    }


def core_benchmarks(sweep=True):
    geometry = core.default_hand("right")
    out = {}
    out["tune_seconds"] = timed(lambda: core.tune(geometry))
    hand = core.tune(geometry)
    out["sample_static_seconds"] = timed(lambda: core.sample(hand), repeat=1)
    out["build_seconds_tune_plus_sample"] = out["tune_seconds"] + out["sample_static_seconds"]
    km = core.sample(hand)
    out["grid"] = list(km.shape)
    out["fine_strips"] = int(len(km.fine.strips))
    out["fine_columns"] = int(km.fine.rotations.size)
    inc, rot = sphere(10000, 1)
    pairs = list(zip(inc.tolist(), rot.tolist()))

    def lookups():
        for i, r in pairs:
            km.lookup(i, r)

    out["lookup_microseconds"] = timed(lookups) / len(pairs) * 1e6
    big_i, big_r = sphere(1_000_000, 2)
    out["lookup_many_per_second"] = len(big_i) / timed(lambda: km.lookup_many(big_i, big_r))
    out["static_accuracy"] = [accuracy(km, hand, seed=s) for s in range(3)]
    out["damping_factors_s"] = hand.damping_factors
    out["relaxation_time_simulated_s"] = hand.report["relaxation_time_simulated_s"]
    if sweep:
        t = time.perf_counter()
        kms = core.sample(hand, method="sweep")
        out["sample_sweep_seconds"] = time.perf_counter() - t
        out["sweep_accuracy"] = [accuracy(kms, hand, seed=s) for s in range(3)]
        d = np.degrees(np.abs(kms.angles - km.angles))
        out["sweep_vs_static_grid_deg"] = {"max": float(d.max()), "median": float(np.median(d)),
                                           "p99": float(np.percentile(d, 99))}
    return out


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--output", default="out/bench.json")
    parser.add_argument("--no-sweep", action="store_true", help="skip the (slow) sweep sampler")
    args = parser.parse_args()
    result = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "core": core_benchmarks(sweep=not args.no_sweep),
    }
    try:
        import bpy  # noqa: F401

        from blender_live import live_benchmarks

        result["blender"] = {"version": bpy.app.version_string, **live_benchmarks()}
    except ImportError:
        result["blender"] = "skipped: no bpy module"
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as f:
        json.dump(result, f, indent=2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
