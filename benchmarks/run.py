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
from timestep import timestep_benchmarks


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


def model_benchmarks(passive, sweep=False):
    """Build time, lookup speed and accuracy of one passive model on the default hand."""
    geometry = core.default_hand("right")
    out = {}
    out["tune_seconds"] = timed(lambda: core.tune(geometry, passive=passive))
    hand = core.tune(geometry, passive=passive)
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
    out["dynamic_realtime_factor"] = realtime_factor(hand)
    if sweep:
        t = time.perf_counter()
        kms = core.sample(hand, method="sweep")
        out["sample_sweep_seconds"] = time.perf_counter() - t
        out["sweep_accuracy"] = [accuracy(kms, hand, seed=s) for s in range(3)]
        d = np.degrees(np.abs(kms.angles - km.angles))
        out["sweep_vs_static_grid_deg"] = {"max": float(d.max()), "median": float(np.median(d)),
                                           "p99": float(np.percentile(d, 99))}
    return out


def realtime_factor(hand, seconds=10.0):
    """Simulated seconds per wall-clock second of core.simulate on a brisk 10 s gesture."""
    from relaxed_hand_addon.core.rotations import matrix_to_quat

    t = np.arange(0.0, seconds, 1.0 / 24.0)
    R = core.forearm_rotation(0.9 * np.sin(1.3 * t) - 0.3, 2.0 * np.sin(0.7 * t))
    return seconds / timed(lambda: core.simulate(hand, t, 0.26 * R[:, :, 0], matrix_to_quat(R)), repeat=3)


def _staircase_as_actuators(hand):
    """The driven hand's MJCF with the earlier realisation of the physiological law: the staircase
    springs (passive.build_springs(law="staircase")) as clamped affine actuators without control,
    on the joint or on one tendon per coupled joint (what the add-on ran before the cubic tendon
    springs), for the side-by-side step cost."""
    import re
    from dataclasses import replace

    from relaxed_hand_addon.core.hand.dofs import DOF_NAMES
    from relaxed_hand_addon.core.physics.passive import FAR

    stairs = replace(hand, spring_law="staircase").springs
    xml = re.sub(r"<tendon>.*?</tendon>", "", replace(hand, spring_law="staircase").mjcf("free"), flags=re.S)
    tendons, actuators = [], []
    for i, name in enumerate(DOF_NAMES):
        coupled = stairs.coupling[i] != 0.0
        if coupled:
            partner = DOF_NAMES[int(stairs.partner[i])]
            tendons.append(f'<fixed name="stairs_{name}"><joint joint="{name}" coef="1"/><joint '
                           f'joint="{partner}" coef="{float(stairs.coupling[i])!r}"/></fixed>')
        where = f'tendon="stairs_{name}"' if coupled else f'joint="{name}"'
        for j in range(stairs.coefficients.shape[1]):
            k = float(stairs.coefficients[i, j, 0])
            if k <= 0.0 or (j == 0 and not coupled):
                continue
            lo, hi = float(stairs.lower[i, j]), float(stairs.upper[i, j])
            end, clamp = ((hi, ' forcelimited="true" forcerange="-1e30 0"') if lo <= -FAR else
                          (lo, ' forcelimited="true" forcerange="0 1e30"') if hi >= FAR else (lo, ""))
            actuators.append(f'<general {where} gainprm="0" biastype="affine" biasprm="{k * end!r} {-k!r} 0"{clamp}/>')
    xml = xml.replace("</actuator>", "".join(actuators) + "</actuator>", 1)
    return xml.replace("<actuator>", "<tendon>" + "".join(tendons) + "</tendon><actuator>", 1)


def step_costs():
    """Microseconds per MuJoCo step (mjcf.TIMESTEP) of the driven hand: the paper's joint springs, the
    physiological law as the add-on realises it (a joint or tendon spring about the rest angle and
    one cubic tendon spring per side), as it realised it before (the staircase of linear springs
    as clamped passive actuators), and as a Python mjcb_passive callback."""
    import mujoco

    from relaxed_hand_addon.core.hand import mjcf

    geometry = core.default_hand("right")
    paper = core.tune(geometry, passive="paper", fit_damping=False)
    phys = core.tune(geometry, fit_damping=False)

    def per_step(model, n=4000):
        data = mujoco.MjData(model)
        mujoco.mj_step(model, data, nstep=100)
        return timed(lambda: mujoco.mj_step(model, data, nstep=n)) / n * 1e6

    plain = mjcf.compile_model(mjcf.build_mjcf(geometry, phys.set_points, np.zeros(23), phys.damping,
                                               phys.limit_mode, "free", phys.ranges))
    qadr, vadr = mjcf.dof_qpos_addresses(plain), mjcf.dof_qvel_addresses(plain)
    springs = phys.springs

    def passive(model, data):
        data.qfrc_passive[vadr] += springs.torques(data.qpos[qadr][None])[0]

    cubic = mjcf.compile_model(phys.mjcf("free"))
    stairs = mjcf.compile_model(_staircase_as_actuators(phys))
    out = {"paper_joint_springs_us": per_step(mjcf.compile_model(paper.mjcf("free"))),
           "physiological_cubic_tendons_us": [], "physiological_staircase_actuators_us": [],
           "cubic_tendons": int(cubic.ntendon), "staircase_actuators": int(stairs.nu - 6),
           "staircase_tendons": int(stairs.ntendon)}
    for _ in range(5):  # alternating, the median of each: this machine's speed drifts
        out["physiological_cubic_tendons_us"].append(per_step(cubic))
        out["physiological_staircase_actuators_us"].append(per_step(stairs))
    for key in ("physiological_cubic_tendons_us", "physiological_staircase_actuators_us"):
        out[key] = float(np.median(out[key]))
    mujoco.set_mjcb_passive(passive)
    try:
        out["physiological_python_callback_us"] = per_step(plain)
    finally:
        mujoco.set_mjcb_passive(None)
    return out


def size_benchmarks(lengths=(0.021, 0.189, 0.5)):
    """Build time (core.build, 2-degree grid) and dynamic speed of the default model at several
    hand sizes (a character's size, or an object scale read through to metres)."""
    out = {}
    for length in lengths:
        geometry = core.default_hand("right", hand_length=length)
        t = time.perf_counter()
        km = core.build(geometry)
        out[f"{length:g} m"] = {"build_seconds": time.perf_counter() - t,
                                "dynamic_realtime_factor": realtime_factor(km.hand)}
    return out


def core_benchmarks(sweep=True):
    return {
        "physiological": model_benchmarks("physiological"),
        "paper": model_benchmarks("paper", sweep=sweep),
        "mujoco_step": step_costs(),
        "hand_sizes": size_benchmarks(),
        "timestep": timestep_benchmarks(),
    }


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--output", default="out/bench.json")
    parser.add_argument("--no-sweep", action="store_true", help="skip the (slow) sweep sampler")
    args = parser.parse_args()
    result = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "core": core_benchmarks(sweep=not args.no_sweep),
    }
    from contact import contact_benchmarks

    result["contact"] = contact_benchmarks()
    try:
        import bpy  # noqa: F401

        from blender_live import live_benchmarks

        result["blender"] = {"version": bpy.app.version_string, **live_benchmarks()}
        from pipelines import pipeline_benchmarks

        result["pipelines"] = pipeline_benchmarks()
        from real_characters import real_character_benchmarks

        result["real_characters"] = real_character_benchmarks()
    except ImportError:
        result["blender"] = "skipped: no bpy module"
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as f:
        json.dump(result, f, indent=2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
